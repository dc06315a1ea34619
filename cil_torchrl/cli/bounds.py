"""``cil-torchrl bounds ENV``: bounds on what imitation can reach where no π-backdoor set exists."""

from __future__ import annotations

import argparse
import math

from cil_torchrl.cli._common import add_command, comma_values

__all__ = ["add_parser", "run", "parse_gammas"]

_EPILOG = """\
examples:
  cil-torchrl bounds xor-bandit
  cil-torchrl bounds highway --horizon 20 --episodes 1000 --seeds 5
  cil-torchrl bounds highway-mdp --horizon 100 --gammas 1,2,5,inf --robust-gamma 2
  cil-torchrl bounds highway --expert-noise 0.3 --gammas 1,2,5,10,20,50,100,inf

The highway envs run with the physical brake light (no π-backdoor set) unless --brake-light says
otherwise. docs/bounds.md derives every bound and states what each assumes.
"""


def parse_gammas(text: str) -> tuple[float, ...]:
    """``"1,2,inf"`` -> ``(1.0, 2.0, inf)``.

    Examples:
        >>> parse_gammas("1,2.5,inf")
        (1.0, 2.5, inf)
    """
    values = comma_values(
        text,
        float,
        f"--gammas takes a comma list of numbers >= 1 or inf, got {text!r}",
        f"--gammas needs at least one value, got {text!r}",
    )
    if any(not v >= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"--gammas: every Γ must be >= 1, got {text!r}")
    return tuple(values)


def run(args: argparse.Namespace) -> int:
    import torch

    from cil_torchrl.cli.experiment import check_out
    from cil_torchrl.pipeline.bounds import BoundsConfig, run_bounds, write_bounds

    torch.set_num_threads(1)
    env_kwargs = {} if args.preset is None else {"preset": args.preset}
    if args.brake_light is not None:
        env_kwargs["brake_light"] = args.brake_light
    if args.fog is not None:
        env_kwargs["fog"] = args.fog
    if args.expert_noise is not None:
        env_kwargs["expert_noise"] = args.expert_noise
    config = BoundsConfig(
        env=args.env,
        horizon=args.horizon,
        episodes=args.episodes,
        eval_episodes=args.eval_episodes,
        seeds=args.seeds,
        gammas=args.gammas,
        robust_gamma=args.robust_gamma,
        confidence=args.confidence,
        bootstrap=args.bootstrap,
        env_kwargs=env_kwargs if args.env != "xor-bandit" else {},
        num_envs=args.num_envs,
    )
    out = check_out(args.out or f"outputs/bounds-{args.env}")
    if (out / "bounds.json").exists() and not args.force:
        raise ValueError(f"{out / 'bounds.json'} exists; choose another --out or pass --force")
    record = run_bounds(config, log=None if args.no_progress else print)
    paths = write_bounds(record, out)
    print((out / "summary.md").read_text(encoding="utf-8"))
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0


def add_parser(subparsers) -> None:
    from cil_torchrl.cli.experiment import parse_gamma, parse_seeds
    from cil_torchrl.pipeline.bounds import BOUNDS_ENVS, DEFAULT_GAMMAS, BoundsConfig

    parser = add_command(
        subparsers,
        "bounds",
        run,
        "bounds on each imitator's value where no π-backdoor set exists, against the truth",
        "Collect expert episodes of ENV, compute for the expert, naive BC, the robust imitator "
        "and a random policy the assumption-free natural bounds and the Γ-sensitivity bounds "
        "(worst-case DP) on a Γ grid, and roll each out on held-out seeds for its true value. "
        "Writes OUT/bounds.json, OUT/summary.md and OUT/bounds.png.",
        _EPILOG,
    )
    parser.add_argument("env", choices=BOUNDS_ENVS, metavar="ENV", help=", ".join(BOUNDS_ENVS))
    parser.add_argument(
        "--horizon", type=int, default=None, help="decisions per episode (default: 20; XOR: 1)"
    )
    parser.add_argument(
        "--episodes", type=int, default=1000, help="expert episodes per seed (default: 1000)"
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=200,
        help="rollout episodes per policy and seed for the truth (default: 200)",
    )
    parser.add_argument(
        "--seeds", type=parse_seeds, default=(0, 1, 2, 3, 4), help="count or list (default: 5)"
    )
    parser.add_argument(
        "--gammas",
        type=parse_gammas,
        default=DEFAULT_GAMMAS,
        help="the Γ grid (default: " + ",".join(f"{g:g}" for g in DEFAULT_GAMMAS) + ")",
    )
    parser.add_argument(
        "--robust-gamma",
        type=parse_gamma,
        default=math.inf,
        help="the Γ the robust imitator guards against (default: inf, the natural bounds)",
    )
    parser.add_argument(
        "--confidence",
        type=float,
        default=BoundsConfig.confidence,
        help="nominal coverage of the finite-sample intervals around the plug-in bounds "
        f"(default: {BoundsConfig.confidence:g})",
    )
    parser.add_argument(
        "--bootstrap",
        type=int,
        default=BoundsConfig.bootstrap,
        help="episode-bootstrap replicates of the DP bounds' intervals (0: none; default: "
        f"{BoundsConfig.bootstrap})",
    )
    parser.add_argument("--preset", default=None, help="the highway preset (default: paper)")
    parser.add_argument(
        "--brake-light",
        choices=("exogenous", "physical"),
        default=None,
        help="the highway brake light (default: physical, not imitable)",
    )
    parser.add_argument(
        "--fog",
        choices=("per_step", "episode", "markov"),
        default=None,
        help="the highway fog process (default: per_step); 'episode' and 'markov' make the "
        "confounder persistent, which the DP bounds' assumption M does not allow and the "
        "trajectory bounds do",
    )
    parser.add_argument(
        "--expert-noise",
        type=float,
        default=None,
        help="the highway expert trembles: a uniformly random action with this probability per "
        "step (default: 0); the true Γ is then finite, and the DP bounds at it are checked",
    )
    parser.add_argument(
        "--num-envs", type=int, default=100, help="envs stepped side by side (default: 100)"
    )
    parser.add_argument("--out", default=None, help="output folder (default: outputs/bounds-ENV)")
    parser.add_argument("--force", action="store_true", help="overwrite OUT/bounds.json")
    parser.add_argument("--no-progress", action="store_true", help="no per-seed lines")
