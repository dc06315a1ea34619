"""``cil-torchrl collect``: expert episodes of one env, saved as an ExpertDataset and/or to
Minari."""

from __future__ import annotations

import argparse
import inspect
import os
from pathlib import Path
from typing import Any

from cil_torchrl.cli._common import (
    add_command,
    add_env_argument,
    add_mnist_root_argument,
    add_num_envs_argument,
)
from cil_torchrl.cli.experiment import add_env_arguments

__all__ = ["add_parser", "env_arguments", "parse_window", "run"]


def parse_window(text: str) -> int | str | None:
    """``--window``: ``"fit"`` (compact), ``"full"`` (padded to the horizon: ``None``) or ``k``.

    Examples:
        >>> parse_window("fit"), parse_window("full"), parse_window("2")
        ('fit', None, 2)
    """
    if text in ("fit", "full"):
        return None if text == "full" else text
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise ValueError(f"--window is 'fit', 'full' or an integer >= 1, got {text!r}")
    return value


def env_arguments(args: argparse.Namespace) -> dict[str, Any]:
    """Constructor arguments of ``args.env`` from the command line (those its class accepts),
    resolved as ``cil-torchrl experiment`` resolves them: the env's ``experiment_preset`` unless
    ``--preset`` names another, the ``--backend`` (torch by default) where the env has one."""
    from cil_torchrl import envs

    cls = getattr(envs, envs.ENVIRONMENTS[args.env])
    accepted = inspect.signature(cls.__init__).parameters
    preset = cls.check_preset(cls.experiment_preset if args.preset is None else args.preset)
    kwargs: dict[str, Any] = {"confounding_strength": args.strength, "preset": preset}
    if args.horizon is not None:
        if "horizon" not in accepted:
            raise ValueError(f"{args.env} is a single-step env: it takes no --horizon")
        kwargs["horizon"] = args.horizon
    if "backend" in accepted:
        kwargs["backend"] = args.backend
    if args.brake_light is not None:
        if "brake_light" not in accepted:
            raise ValueError(f"--brake-light applies to highway and highway-mdp, not {args.env}")
        kwargs["brake_light"] = args.brake_light
    if args.fog is not None:
        if "fog" not in accepted:
            raise ValueError(f"{args.env} has no fog setting")
        kwargs["fog"] = args.fog
    if args.env == "mnist" and (args.mnist_root or os.environ.get("CIL_MNIST_ROOT")):
        kwargs["root"] = args.mnist_root or os.environ["CIL_MNIST_ROOT"]
    return kwargs


def _check_destinations(args: argparse.Namespace) -> None:
    """Refuses unusable destinations before anything is collected or created."""
    if args.out is None and args.minari_id is None:
        raise ValueError("nothing to write: give --out DIR and/or --minari-id ID")
    if args.episodes < 1 or args.num_envs < 1:
        raise ValueError("--episodes and --num-envs must be >= 1")
    if args.view is not None and args.minari_id is None:
        raise ValueError("--view is stored in the Minari dataset: it needs --minari-id")
    if args.no_latent and args.minari_id is None:
        raise ValueError("--no-latent shapes the Minari dataset: it needs --minari-id")
    if args.window is not None:
        parse_window(args.window)
        if args.view is None:
            raise ValueError("--window shapes the exported view: it needs --view")
    if args.out is not None:
        out = Path(args.out)
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise ValueError(f"--out {out} must be an empty or new folder")
    if args.minari_id is not None:
        from cil_torchrl.interop.minari import check_dataset_id, datasets_root

        if (datasets_root() / check_dataset_id(args.minari_id)).exists():
            raise ValueError(
                f"Minari dataset {args.minari_id} already exists under MINARI_DATASETS_PATH"
            )


def run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    _check_destinations(args)
    from cil_torchrl.envs import make_env
    from cil_torchrl.interop.gym import FIT, make_view
    from cil_torchrl.interop.minari import to_minari
    from cil_torchrl.pipeline import ExpertDataset, collect_episodes

    kwargs = env_arguments(args)
    env = make_env(
        args.env, batch_size=[min(args.num_envs, args.episodes)], seed=args.seed, **kwargs
    )
    try:
        window = FIT if args.window is None else parse_window(args.window)
        view = None if args.view is None else make_view(env, args.view, window=window)
        episodes = collect_episodes(
            env, env.expert_policy(), args.episodes, progress=not args.no_progress
        )
        metadata = {
            "env": args.env,
            "seed": args.seed,
            "num_envs": env.batch_size[0],
            "horizon": env.horizon,
            "env_kwargs": {k: v for k, v in kwargs.items() if k != "root"},
        }
        if view is not None:
            metadata["view"] = {"name": args.view, "window": view.window}
        data = ExpertDataset(episodes, metadata)
        if args.out is not None:
            print(
                f"saved {data.num_episodes} episodes ({data.num_steps} steps) to "
                f"{data.save(args.out)}"
            )
        if args.minari_id is not None:
            exported = to_minari(
                data,
                args.minari_id,
                env=env,
                view=view,
                latent=not args.no_latent,
                author=args.author,
            )
            print(
                f"wrote Minari dataset {args.minari_id}: {exported.total_episodes} episodes, "
                f"{exported.total_steps} steps"
            )
    finally:
        env.close()
    return 0


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers,
        "collect",
        run,
        "collect expert episodes (an ExpertDataset folder and/or a Minari dataset)",
        "Collect expert (observational, `see`) episodes of ENV in the regime `cil-torchrl "
        "experiment` uses (the same --preset, --strength, --fog, --backend and --brake-light "
        "defaults; all recorded in the metadata) and write them as an ExpertDataset "
        "folder (--out) and/or a Minari dataset under $MINARI_DATASETS_PATH (--minari-id): "
        "observed nodes as observations, latents under infos['latent'], optionally a learner "
        "view's features (--view).",
    )
    add_env_argument(parser)
    parser.add_argument(
        "--episodes", type=int, default=200, help="episodes to collect (default: 200)"
    )
    parser.add_argument(
        "--horizon", type=int, default=None, help="decisions per episode (default: the env's)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the env's SCM stream (default: 0)"
    )
    add_env_arguments(parser)
    add_num_envs_argument(parser)
    parser.add_argument(
        "--out", default=None, help="write an ExpertDataset folder here (new or empty)"
    )
    parser.add_argument(
        "--minari-id",
        default=None,
        help="write a Minari dataset with this id, e.g. cil_torchrl/highway-expert-v0",
    )
    parser.add_argument(
        "--view",
        choices=("causal", "naive"),
        default=None,
        help="export this learner view (Minari only): its features as observations['view'] and "
        "only the observed nodes it reads (a causal export holds no W)",
    )
    parser.add_argument(
        "--window",
        default=None,
        help="the exported view's window: 'fit' (default: the shortest window holding the "
        "minimal valid sets, compact), 'full' (padded to the horizon) or K (the last K steps; "
        "refused for --view causal unless still a valid π-backdoor)",
    )
    parser.add_argument(
        "--no-latent",
        action="store_true",
        help="leave the latent nodes out of the Minari dataset (by default they are stored under "
        "infos['latent'] for analysis, never among the observations)",
    )
    parser.add_argument("--author", default=None, help="Minari author field")
    add_mnist_root_argument(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
