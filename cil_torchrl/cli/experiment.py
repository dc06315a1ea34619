"""``cil-torchrl experiment ENV``: identify -> collect -> train -> evaluate -> report."""

from __future__ import annotations

import argparse
import dataclasses
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cil_torchrl.cli._common import (
    add_command,
    add_env_argument,
    add_mnist_root_argument,
    add_num_envs_argument,
    add_simulator_arguments,
    comma_values,
)

if TYPE_CHECKING:
    from cil_torchrl.pipeline.runs import RunFolder

__all__ = [
    "add_parser",
    "add_env_arguments",
    "run",
    "parse_seeds",
    "parse_gamma",
    "check_out",
    "add_cell_options",
    "cell_settings",
]

_EPILOG = """\
examples:
  cil-torchrl experiment highway --horizon 20 --episodes 200 --seeds 5
  cil-torchrl experiment highway --preset paper --brake-light exogenous --horizon 20
  cil-torchrl experiment highway --fog markov --strength 0.5 --logger csv --out outputs/markov
  cil-torchrl experiment single-step-highway --episodes 128 --seeds 10
  cil-torchrl experiment racetrack --horizon 50 --methods causal-bc,naive-bc
  cil-torchrl experiment highway --imitator gru --episodes 1000 --seeds 5
  cil-torchrl experiment mnist --mnist-root tests/data/mnist

The default preset is the env's biting one ("confounded" for the highway envs: naive imitation
provably costs return there); --preset paper is the reference parameterisation (its physical
brake light is not π-backdoor imitable: add --brake-light exogenous, the reference's effective one).

Outputs under --out: results.json (with the bias certificate), summary.md, PNG plots, logs/ (wandb
offline run: `wandb sync <out>/logs/wandb/offline-run-*` uploads it later), cache/ (expert data and
finished seeds). results.json is written last and only by a complete run. The same command again is
a no-op once complete, and resumes (skipping finished seeds) after an interruption; other
settings into a used --out are refused unless --force.
"""


#: how fog is drawn (highway, racetrack)
FOG_MODES = ("per_step", "episode", "markov")


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"3"`` -> ``(0, 1, 2)``; ``"4,7"`` -> ``(4, 7)``; ``"0,"`` -> ``(0,)``.

    Examples:
        >>> parse_seeds("3"), parse_seeds("4,7"), parse_seeds("0,")
        ((0, 1, 2), (4, 7), (0,))
    """
    invalid = f"--seeds takes a count (3) or a comma list (0,4,7), got {text!r}"
    if "," in text:
        empty = f"--seeds needs at least one seed, got {text!r}"
        seeds = tuple(comma_values(text, int, invalid, empty))
    else:
        try:
            count = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(invalid) from None
        if count < 1:
            raise argparse.ArgumentTypeError(
                f"--seeds {text}: a single number is a count of seeds (3 means 0,1,2) and "
                "must be >= 1; for seed 0 alone write --seeds 0,"
            )
        from cil_torchrl.pipeline.validate import MAX_SEEDS

        if count > MAX_SEEDS:
            raise argparse.ArgumentTypeError(
                f"--seeds {text}: at most {MAX_SEEDS:,} training seeds (each trains every method)"
            )
        seeds = tuple(range(count))
    if any(s < 0 for s in seeds):
        raise argparse.ArgumentTypeError(f"--seeds: seeds must be non-negative, got {text!r}")
    return seeds


def check_out(out: str | os.PathLike) -> Path:
    """``--out`` as a path that is, or can become, a folder (nothing is created).

    Raises:
        ValueError: ``out`` or one of its parents exists and is not a folder.
    """
    path = Path(out)
    for candidate in (path, *path.parents):
        if candidate.exists():
            if not candidate.is_dir():
                what = "is" if candidate == path else f"lies under {candidate}, which is"
                raise ValueError(f"--out {out} {what} a file, not a folder; choose another --out")
            break
    return path


def _method_list(text: str) -> list[str]:
    """``--methods``: a non-empty comma list (``""`` is refused, not read as the default)."""
    return comma_values(
        text,
        str,
        f"--methods takes a comma list of methods, got {text!r}",
        f"--methods needs at least one method, got {text!r} (leave it out for the default)",
    )


def parse_gamma(text: str) -> float:
    """``--robust-gamma``: a number >= 1 or ``inf``.

    Examples:
        >>> parse_gamma("inf"), parse_gamma("2")
        (inf, 2.0)
    """
    from cil_torchrl.bounds import check_gamma

    try:
        return check_gamma(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _positive_int(text: str) -> int:
    """An integer ``>= 1`` (``--frames``: 0 is no budget, not the default)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def _int_list(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def cell_settings(args: argparse.Namespace) -> dict[str, Any]:
    """:class:`~cil_torchrl.pipeline.ExperimentConfig` settings of the :func:`add_cell_options` in
    ``args``.

    Options missing from ``args`` (``defaults=False`` and not given) are left out, so the
    config's own defaults (or a sweep file's values) apply; ``"brake_light"`` is an env
    argument, for the caller to place in ``env_kwargs``.
    """
    given = vars(args)
    renamed = {"no_progress": "progress", "frames": "baseline_options"}
    settings = {}
    for name in _CELL_OPTIONS:
        if name not in given:
            continue
        value = given[name]
        if name == "no_progress":
            value = not value
        elif name == "frames":
            value = {} if value is None else {"frames": value}
        settings[renamed.get(name, name)] = value
    return settings


def run(args: argparse.Namespace) -> int:
    import torch

    from cil_torchrl.pipeline import ExperimentConfig, print_report, run_experiment
    from cil_torchrl.pipeline.experiment import run_folder

    if args.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {args.threads}")
    check_out(args.out)
    torch.set_num_threads(args.threads)

    if args.env == "mnist":
        from cil_torchrl.pipeline.mnist import mnist_run_folder, run_mnist_experiment

        root = args.mnist_root or os.environ.get("CIL_MNIST_ROOT")
        if root is None:
            raise ValueError(
                "the mnist experiment needs --mnist-root (or $CIL_MNIST_ROOT) pointing at the "
                "MNIST IDX files"
            )
        if args.preset not in (None, "paper"):
            raise ValueError(
                f"unknown preset {args.preset!r} for MNISTDigitsEnv; choose one of ['paper']"
            )
        settings = {
            "episodes": args.episodes,
            "eval_episodes": args.eval_episodes,
            **({} if args.seeds is None else {"seeds": args.seeds}),
            "strength": args.strength,
            "out": args.out,
            "logger": args.logger,
            "progress": not args.no_progress,
        }
        _announce(mnist_run_folder(root, **settings), args.out)
        results = run_mnist_experiment(root, **settings, force=args.force)
        print_report(results, args.out)
        return 0
    settings = cell_settings(args)
    env_kwargs = {}
    if args.fog is not None:
        env_kwargs["fog"] = args.fog
    brake_light = settings.pop("brake_light", None)
    if brake_light is not None:
        if args.env not in ("highway", "highway-mdp"):
            raise ValueError(f"--brake-light applies to highway and highway-mdp, not {args.env}")
        env_kwargs["brake_light"] = brake_light
    if settings.get("seeds") is None:
        settings.pop("seeds", None)  # ExperimentConfig's default (5 seeds)
    config = ExperimentConfig(
        env=args.env,
        strength=args.strength,
        preset=args.preset,
        out=args.out,
        env_kwargs=env_kwargs,
        certificate=not args.no_certificate,
        **settings,
    )
    _announce(run_folder(config), args.out)
    results = run_experiment(config, force=args.force)
    print_report(results, args.out)
    return 0


def _announce(folder: RunFolder, out: str) -> None:
    """Says when ``folder`` is complete (nothing to do) or resumed."""
    state = folder.state()
    if state == "complete":
        print(f"{out} already holds this run, complete (config hash {folder.hash}): nothing to do")
    elif state == "resume":
        print(
            f"{out} holds an unfinished run of this configuration (config hash {folder.hash}): "
            "resuming"
        )


def add_cell_options(parser: argparse.ArgumentParser, *, defaults: bool = True) -> None:
    """The options of one experiment besides ENV, ``--strength``, ``--fog`` and ``--out``.

    ``cil-torchrl sweep`` takes them too, for every cell of its grid; there (``defaults=False``)
    an option not given is absent from the parsed namespace, so a grid file's value can apply.
    """

    from cil_torchrl.evaluation import LOGGER_KINDS
    from cil_torchrl.pipeline.config import VIEW_KINDS, ExperimentConfig
    from cil_torchrl.pipeline.methods import METHODS
    from cil_torchrl.policies import DISTRIBUTIONS, IMITATORS, MIXTURE_COMPONENTS

    # each option's default is its ExperimentConfig field's, written once there
    field_defaults = {
        f.name: f.default
        for f in dataclasses.fields(ExperimentConfig)
        if f.default is not dataclasses.MISSING
    }

    def default(value: Any) -> Any:
        return value if defaults else argparse.SUPPRESS

    def typed(flag: str, kind: Callable[[str], Any], value: Any, text: str) -> None:
        """``flag`` read by ``kind``, with the cell default ``value`` (suppressed by a sweep)."""
        parser.add_argument(flag, type=kind, default=default(value), help=text)

    def field(flag: str, kind: Callable[[str], Any], text: str, note: str = "") -> None:
        """``flag`` for the ExperimentConfig field of its name, defaulting to the field's
        default (named in the help, before ``note``)."""
        value = field_defaults[flag[2:].replace("-", "_")]
        shown = ",".join(map(str, value)) if isinstance(value, tuple) else f"{value:g}"
        typed(flag, kind, value, f"{text} (default: {shown}{note})")

    typed("--horizon", int, None, "decisions per episode (default: the env's, 100 for highway)")
    field("--episodes", int, "expert episodes per training seed")
    field("--eval-episodes", int, "evaluation episodes per method and seed")
    typed(
        "--seeds",
        parse_seeds,
        None,
        "training seeds: a count or a comma list (default: ExperimentConfig's, 5 seeds)",
    )
    add_simulator_arguments(parser, default=default)
    parser.add_argument(
        "--methods",
        type=_method_list,
        default=default(None),
        help=f"comma list of {', '.join(METHODS)} (default: causal-bc,naive-bc; the GANs for "
        "single-step-highway)",
    )
    typed(
        "--frames",
        _positive_int,
        None,
        "env frames for the on-policy baselines gail, causal-gail, ppo-reward (default: 20000)",
    )
    add_num_envs_argument(parser, default)
    field(
        "--workers",
        int,
        "processes collecting the seeds' expert data side by side",
        "; worth it on the slow highway-env backend; the data and results are the same for any "
        "number",
    )
    typed(
        "--robust-gamma",
        parse_gamma,
        None,
        "the sensitivity Γ >= 1 robust-bc guards against: 1 trusts the data as if unconfounded, "
        "'inf' assumes nothing beyond bounded rewards (default: inf)",
    )
    field("--epochs", int, "max BC epochs, early stopping on validation")
    field(
        "--patience",
        int,
        "BC epochs without a better validation loss before stopping",
        "; a mixture head on racetrack needs the whole budget, e.g. --epochs 200 --patience 200",
    )
    typed(
        "--dagger-refit-epochs",
        _positive_int,
        None,
        "epochs of DAgger's refits between its first fit and its last, each warm-started "
        "(default: --epochs)",
    )
    field("--batch-size", int, "BC minibatch size")
    field("--lr", float, "learning rate")
    field("--hidden", _int_list, "hidden widths")
    parser.add_argument(
        "--view",
        choices=VIEW_KINDS,
        default=default(field_defaults["view"]),
        help="the causal learner's sets: minimal valid ones (default) or the identification "
        "result's own",
    )
    typed(
        "--window",
        int,
        None,
        "keep only the last K steps of each set (refused unless still a valid π-backdoor; "
        "default: exact, over the shortest window holding the minimal sets); the naive "
        "learner gets the same",
    )
    parser.add_argument(
        "--allow-invalid-view",
        action="store_true",
        default=default(field_defaults["allow_invalid_view"]),
        help="train the causal learner even on sets that are not a valid π-backdoor; every "
        "output then labels it 'not a π-backdoor imitator'",
    )
    parser.add_argument(
        "--imitator",
        choices=IMITATORS,
        default=default(field_defaults["imitator"]),
        help="network of the BC methods: 'mlp' over the whole Z_t, or a sequence imitator ('gru', "
        "'lstm', or 'transformer': causal attention over the episode so far) reading each step's "
        "own slots once, for exact histories of any length (default: "
        f"{field_defaults['imitator']})",
    )
    parser.add_argument(
        "--distribution",
        choices=[d for d in DISTRIBUTIONS if d != "categorical"],
        default=default(field_defaults["distribution"]),
        help="action distribution of the BC methods and DAgger for a continuous action: "
        "'normal' (the default), 'tanh_normal', or 'mixture' (a mixture of "
        f"{MIXTURE_COMPONENTS} Gaussians, for an expert whose action given the view is "
        "multimodal, as the causal imitator's is when the expert reacts to a hidden cue)",
    )
    field("--sequence-batch-size", int, "episodes per minibatch of a sequence imitator")
    parser.add_argument(
        "--logger",
        choices=LOGGER_KINDS,
        default=default(field_defaults["logger"]),
        help="dashboard backend (default: wandb, offline)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace a run of other settings in --out: delete only what that run wrote (the "
        "files its manifest and ledger list, and the folders they leave empty; a file of yours "
        "stays, even inside cache/, logs/, data/ or policies/) and start over",
    )
    parser.add_argument(
        "--save-data",
        action="store_true",
        default=default(field_defaults["save_data"]),
        help="also save the expert datasets under OUT/data",
    )
    parser.add_argument(
        "--save-policies",
        action="store_true",
        default=default(field_defaults["save_policies"]),
        help="also save the trained policies as OUT/policies/seedS/METHOD.pt (whole modules)",
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (default: 1 — fastest for these small networks on few cores, "
        "and runs repeat bit for bit)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


#: the destinations of :func:`add_cell_options` that configure the experiment itself
_CELL_OPTIONS = (
    "horizon",
    "episodes",
    "eval_episodes",
    "seeds",
    "backend",
    "brake_light",
    "methods",
    "frames",
    "robust_gamma",
    "num_envs",
    "workers",
    "epochs",
    "patience",
    "dagger_refit_epochs",
    "batch_size",
    "lr",
    "hidden",
    "view",
    "window",
    "allow_invalid_view",
    "imitator",
    "distribution",
    "sequence_batch_size",
    "logger",
    "save_data",
    "save_policies",
    "no_progress",
)


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers,
        "experiment",
        run,
        "run causal vs naive imitation on a confounded env",
        "Identify the π-backdoor sets of ENV, collect expert episodes, train causal and naive "
        "imitators on the same data, evaluate them by interventional rollouts on held-out seeds, "
        "and report.",
        _EPILOG,
        interrupted="no results.json was written; the same command resumes the run",
    )
    add_env_argument(parser)
    add_env_arguments(parser, simulator=False)
    parser.add_argument(
        "--out", default="outputs/experiment", help="output folder (default: outputs/experiment)"
    )
    add_mnist_root_argument(parser)
    add_cell_options(parser)
    parser.add_argument("--no-certificate", action="store_true", help="skip the bias certificate")


def add_env_arguments(parser: argparse.ArgumentParser, *, simulator: bool = True) -> None:
    """The env options of one cell: ``--preset``, ``--strength``, ``--fog`` (``experiment`` and
    ``certify``), and with ``simulator`` ``--backend`` and ``--brake-light`` (``certify``; the
    experiment takes those from :func:`add_cell_options`)."""
    parser.add_argument(
        "--preset",
        default=None,
        help="the env's preset (default: its biting one, 'confounded' for the highway envs; "
        "'paper' is the reference; `cil-torchrl envs` lists them)",
    )
    parser.add_argument(
        "--strength",
        type=float,
        default=1.0,
        help="confounding_strength in [0, 1]: 0 makes W independent of the confounder (default: 1)",
    )
    parser.add_argument(
        "--fog",
        choices=FOG_MODES,
        default=None,
        help="how fog is drawn (highway, racetrack; default: the preset's)",
    )
    if simulator:
        add_simulator_arguments(parser)
