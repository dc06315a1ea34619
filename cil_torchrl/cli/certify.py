"""``cil-torchrl certify ENV``: the bias certificate of an env setting, before any training."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cil_torchrl.cli._common import add_command, add_env_argument, add_num_envs_argument
from cil_torchrl.cli.experiment import add_env_arguments, check_out

__all__ = ["CERTIFICATE_FILENAME", "add_parser", "run"]

_EPILOG = """\
examples:
  cil-torchrl certify highway --horizon 20
  cil-torchrl certify highway --preset paper --brake-light exogenous --horizon 100 --episodes 1000
  cil-torchrl certify highway --strength 0 --fog markov --out outputs/certificate

Gaps are causal - naive (the sign of the experiment's `gap`), with 95 % intervals over episodes.
"""


#: the file ``--out`` receives
CERTIFICATE_FILENAME = "certificate.json"


def _check_target(out: str | None, force: bool) -> Path | None:
    """``OUT/certificate.json``, refused before any work when it exists (unless ``force``
    and it is a certificate this command wrote).

    Raises:
        ValueError: the target exists (without ``force``), or is not this command's.
    """
    if out is None:
        return None
    target = check_out(out) / CERTIFICATE_FILENAME
    if not target.exists() and not target.is_symlink():
        return target
    try:
        record = json.loads(target.read_text(encoding="utf-8"))
        ours = isinstance(record, dict) and {"env", "certificate"} <= set(record)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        ours = False
    if not ours or target.is_symlink():
        raise ValueError(
            f"{target} exists and is not a certificate cil-torchrl wrote; choose another --out"
        )
    if not force:
        raise ValueError(
            f"{target} already holds a certificate; choose another --out, or pass --force to "
            "replace it"
        )
    return target


def run(args: argparse.Namespace) -> int:
    import torch

    from cil_torchrl import envs
    from cil_torchrl._io import atomic_write_text
    from cil_torchrl.evaluation import certify, to_jsonable
    from cil_torchrl.pipeline.experiment import (
        CERTIFICATE_SEED_OFFSET,
        EVAL_SEED_OFFSET,
        ExperimentConfig,
    )

    for flag, value in (
        ("--num-envs", args.num_envs),
        ("--episodes", args.episodes),
        ("--eval-episodes", args.eval_episodes),
    ):
        if value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    target = _check_target(args.out, args.force)
    torch.set_num_threads(1)
    env_kwargs = {"fog": args.fog} if args.fog is not None else {}
    if args.brake_light is not None:
        env_kwargs["brake_light"] = args.brake_light
    # the experiment's settings resolution (preset default, accepted arguments) without training
    config = ExperimentConfig(
        env=args.env,
        horizon=args.horizon,
        strength=args.strength,
        preset=args.preset,
        backend=args.backend,
        env_kwargs=env_kwargs,
    )
    kwargs = config.env_arguments()
    cls = getattr(envs, envs.ENVIRONMENTS[args.env])

    def make_env(seed: int):
        return cls(batch_size=[args.num_envs], seed=seed, **kwargs)

    certificate = certify(
        make_env,
        episodes=args.episodes,
        eval_episodes=args.eval_episodes,
        data_seed=CERTIFICATE_SEED_OFFSET + args.seed,
        eval_seed=EVAL_SEED_OFFSET + args.seed,
        progress=not args.no_progress,
    )
    record = {
        "env": args.env,
        "preset": config.preset,
        "confounding_strength": args.strength,
        "env_arguments": kwargs,
        "seed": args.seed,
        "certificate": certificate.to_dict(),
    }
    for key in ("expert", "oracle_causal", "oracle_naive", "oracle_gap", "first_order"):
        est = record["certificate"][key]
        print(f"{key:<14} {est['mean']:10.2f}  [{est['ci95'][0]:.2f}, {est['ci95'][1]:.2f}]")
    if target is not None:
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(target, json.dumps(to_jsonable(record), indent=2) + "\n")
        print(f"\ncertificate: {target}")
    return 0


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers,
        "certify",
        run,
        "bias certificate: oracle causal vs naive imitators and the first-order gap, no training",
        "Estimate, inside ENV where the latents are known, what a perfectly fitted naive imitator "
        "loses against a perfectly fitted causal one: oracle imitators rolled out on held-out "
        "seeds, and the first-order (importance-weighted) gap from an expert collection with "
        "latents.",
        _EPILOG,
    )
    add_env_argument(parser)
    parser.add_argument(
        "--horizon", type=int, default=None, help="decisions per episode (default: the env's)"
    )
    parser.add_argument(
        "--episodes", type=int, default=1000, help="expert episodes per collection (default: 1000)"
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=1000,
        help="episodes per oracle rollout (default: 1000)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed (the experiment's first training seed; default: 0)",
    )
    add_num_envs_argument(parser)
    add_env_arguments(parser)
    parser.add_argument("--out", default=None, help="also write OUT/certificate.json")
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace a certificate.json an earlier certify wrote in --out",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
