"""The ``cil-torchrl`` command line: one module per subcommand, each with ``add_parser``."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from cil_torchrl._signals import (
    TERMINATED,
    Terminated,
    interrupts_kept,
    sigterm_as_interrupt,
    sigterm_received,
)

__all__ = ["main", "build_parser"]

#: subcommand modules under ``cil_torchrl.cli``; each defines ``add_parser(subparsers)``
#: which registers its parser with ``set_defaults(func=...)``.
_COMMANDS = (
    "identify",
    "envs",
    "experiment",
    "certify",
    "bounds",
    "sweep",
    "benchmark",
    "collect",
    "bench",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="cil-torchrl",
        description="Causal imitation learning under unobserved confounding (TorchRL-native).",
    )
    from cil_torchrl import __version__

    parser.add_argument("--version", action="version", version=f"cil-torchrl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in _COMMANDS:
        importlib.import_module(f"cil_torchrl.cli.{name}").add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cil-torchrl`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # a kill unwinds like Ctrl-C (nothing half-written is left), and stays an interrupt
        with sigterm_as_interrupt(), interrupts_kept():
            return int(args.func(args) or 0)
    except (
        ValueError,
        OSError,
        ImportError,
    ) as err:  # bad input, an unusable path, a missing extra: a message
        print(f"cil-torchrl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        # one line, not a traceback; 130 = 128 + SIGINT (Ctrl-C), 143 = 128 + SIGTERM (kill)
        hint = _interrupt_hint(err) or getattr(args, "interrupted", None)
        killed = isinstance(err, Terminated) or sigterm_received()
        what = "terminated" if killed else "interrupted"
        print(
            f"cil-torchrl {args.command}: {what}" + (f"; {hint}" if hint else ""), file=sys.stderr
        )
        return 143 if killed else 130


def _interrupt_hint(err: KeyboardInterrupt) -> str | None:
    """What the interrupted command says it left (a sweep's count of cells), if it said so."""
    if err.args == (TERMINATED,):
        return None  # the bare signal: the command's own hint applies
    return str(err.args[0]) if err.args and isinstance(err.args[0], str) else None


if __name__ == "__main__":
    raise SystemExit(main())
