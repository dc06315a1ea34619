"""Parser pieces the subcommands share: registering a subcommand, and the options that mean the
same in several of them (defined once, so their names, defaults and help cannot drift apart)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

__all__ = [
    "BRAKE_LIGHT_HELP",
    "add_command",
    "add_env_argument",
    "add_mnist_root_argument",
    "add_num_envs_argument",
    "add_simulator_arguments",
    "comma_values",
]

#: highway brake light help where the default is the preset's
BRAKE_LIGHT_HELP = (
    "highway brake light (default: the preset's, 'exogenous' in 'confounded', 'physical' in "
    "'paper'): 'exogenous' is the reference's effective one, where the π-backdoor sets exist; "
    "'physical' follows the front car's real braking and its honest diagram is not π-backdoor "
    "imitable (docs/environments.md)"
)


def _same(value: Any) -> Any:
    return value


def comma_values(text: str, kind: Callable[[str], Any], invalid: str, empty: str) -> list[Any]:
    """The comma-separated items of ``text`` read by ``kind``, blank items skipped.

    Args:
        text: the option's value.
        kind: reads one item (``int``, ``float``, ``str``, ...).
        invalid: the error when ``kind`` refuses an item.
        empty: the error when no item is left.

    Raises:
        argparse.ArgumentTypeError: with ``invalid`` or ``empty``.

    Examples:
        >>> comma_values("4, 7,", int, "not integers", "no integers")
        [4, 7]
    """
    try:
        values = [kind(v.strip()) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(invalid) from None
    if not values:
        raise argparse.ArgumentTypeError(empty)
    return values


def add_command(
    subparsers: argparse._SubParsersAction,
    name: str,
    run: Callable[[argparse.Namespace], int],
    summary: str,
    description: str,
    epilog: str | None = None,
    **defaults: Any,
) -> argparse.ArgumentParser:
    """Registers the subcommand ``name``, dispatched to ``run`` (``args.func``).

    Args:
        subparsers: the top-level parser's subcommands.
        name: the subcommand.
        run: called with the parsed arguments; returns the exit status.
        summary: the one line of ``cil-torchrl --help``.
        description: the paragraph of ``cil-torchrl NAME --help``.
        epilog: examples and notes after the options, line breaks kept.
        **defaults: further namespace defaults (e.g. ``interrupted``, the hint printed on Ctrl-C).

    Returns:
        The subcommand's parser, for its own options.
    """
    layout: dict[str, Any] = {}
    if epilog is not None:
        layout = {"epilog": epilog, "formatter_class": argparse.RawDescriptionHelpFormatter}
    parser = subparsers.add_parser(name, help=summary, description=description, **layout)
    parser.set_defaults(func=run, **defaults)
    return parser


def add_env_argument(parser: argparse.ArgumentParser) -> None:
    """The positional ``ENV``: a key of :data:`cil_torchrl.envs.ENVIRONMENTS`."""
    from cil_torchrl.envs import ENVIRONMENTS

    parser.add_argument(
        "env",
        choices=sorted(ENVIRONMENTS),
        metavar="ENV",
        help=f"one of: {', '.join(ENVIRONMENTS)}",
    )


def add_num_envs_argument(
    parser: argparse.ArgumentParser, default: Callable[[Any], Any] = _same
) -> None:
    """``--num-envs`` (``ExperimentConfig``'s default); ``default`` maps the default (``sweep``
    suppresses it)."""
    from cil_torchrl.pipeline.config import ExperimentConfig

    value = ExperimentConfig.num_envs
    parser.add_argument(
        "--num-envs",
        type=int,
        default=default(value),
        help=f"envs stepped side by side (default: {value})",
    )


def add_mnist_root_argument(parser: argparse.ArgumentParser) -> None:
    """``--mnist-root``: where the MNIST IDX files are."""
    parser.add_argument(
        "--mnist-root", default=None, help="folder of the MNIST IDX files (mnist only)"
    )


def add_simulator_arguments(
    parser: argparse.ArgumentParser,
    *,
    brake_light: str | None = None,
    brake_light_help: str = BRAKE_LIGHT_HELP,
    default: Callable[[Any], Any] = _same,
) -> None:
    """``--backend`` (the traffic simulator) and ``--brake-light`` of the highway envs.

    Args:
        parser: the subcommand's parser.
        brake_light: the ``--brake-light`` default (``None``: the preset's).
        brake_light_help: its help.
        default: maps each default (``sweep`` suppresses them).
    """
    from cil_torchrl.envs.backends import BACKEND_NAMES
    from cil_torchrl.pipeline.config import ExperimentConfig

    parser.add_argument(
        "--backend",
        choices=BACKEND_NAMES,
        default=default(ExperimentConfig.backend),
        help=f"traffic simulator of the highway envs (default: {ExperimentConfig.backend})",
    )
    parser.add_argument(
        "--brake-light",
        choices=("exogenous", "physical"),
        default=default(brake_light),
        help=brake_light_help,
    )
