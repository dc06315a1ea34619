"""``cil-torchrl bench NAME [ARGS...]``: run one of the repository's benchmark or study scripts.

They ship with a source checkout, not with the package: performance measurements in
``benchmarks/bench_<NAME>.py`` and the studies behind ``docs/results.md`` in
``experiments/run_<NAME>.py``. This subcommand finds the checkout from the current folder upwards
and runs the script with the remaining arguments.
"""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path

from cil_torchrl.cli._common import add_command

__all__ = ["add_parser", "run", "find_benchmarks"]


def find_benchmarks(start: Path | None = None) -> Path:
    """The ``benchmarks/`` folder of the checkout containing ``start`` (default: the cwd)."""
    start = (start or Path.cwd()).resolve()
    for folder in (start, *start.parents):
        candidate = folder / "benchmarks"
        if candidate.is_dir() and (folder / "pyproject.toml").is_file():
            return candidate
    raise FileNotFoundError(
        f"no benchmarks/ folder above {start}: the benchmarks ship with the source checkout; run "
        "this from inside it"
    )


def _scripts(benchmarks: Path) -> dict[str, Path]:
    """NAME -> script: ``experiments/run_NAME.py`` and ``benchmarks/bench_NAME.py`` (a
    benchmark wins a name both use)."""
    scripts = {}
    for folder, prefix in ((benchmarks.parent / "experiments", "run_"), (benchmarks, "bench_")):
        for path in sorted(folder.glob(f"{prefix}*.py")):
            scripts[path.stem[len(prefix) :]] = path
    return scripts


def _summary(path: Path) -> str:
    """First line of a script's module docstring."""
    parts = path.read_text().split('"""')
    return parts[1].strip().splitlines()[0] if len(parts) > 2 and parts[1].strip() else ""


def run(args: argparse.Namespace) -> int:
    scripts = _scripts(find_benchmarks())
    if args.name in (None, "list"):
        for name, path in scripts.items():
            print(f"{name:<20} {path.name}: {_summary(path)}")
        return 0
    if args.name not in scripts:
        raise ValueError(f"unknown benchmark {args.name!r}; choose one of {', '.join(scripts)}")
    path = scripts[args.name]
    sys.argv = [str(path), *args.args]
    runpy.run_path(str(path), run_name="__main__")
    return 0


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers,
        "bench",
        run,
        "run a benchmark or reproduction script of the checkout",
        "Run benchmarks/bench_NAME.py or experiments/run_NAME.py of the source checkout "
        "(`cil-torchrl bench list` shows them); arguments after NAME go to the script "
        "(`-- --help` for its options).",
    )
    parser.add_argument(
        "name", nargs="?", default=None, metavar="NAME", help="benchmark name, or 'list'"
    )
    parser.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the script")
