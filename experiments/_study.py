"""Shared plumbing of the experiment scripts (``experiments/run_*.py`` and
``experiments/diagnostics/*.py``).

Every ``run_*.py`` script runs one study through :func:`cil_torchrl.pipeline.run_experiment` (or
the MNIST route) at a ``--scale`` (``default``: about ten minutes on two shared CPU cores;
``full``: the paper's scale). It writes its outputs under ``outputs/experiments/<experiment>/``,
outside the tracked tree, with the exact command line and wall time next to them (``run.json``).
The small records ``docs/results.md`` cites are kept in ``experiments/results/``.

The record helpers are the benchmarks' (``benchmarks/_common.py``), shared, not copied.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

from _common import REPO, setup, timed, write_json, write_run_record
from _common import RESULTS as BENCHMARKS

__all__ = [
    "REPO",
    "RESULTS",
    "OUTPUTS",
    "BENCHMARKS",
    "make_parser",
    "setup",
    "headline",
    "write_json",
    "write_run_record",
    "prune_outputs",
    "timed",
    "run_fresh",
]

#: the tracked, curated records the docs cite
RESULTS = REPO / "experiments" / "results"
#: where the scripts write by default (ignored by git: bulk per-run outputs stay out of the tree)
OUTPUTS = REPO / "outputs" / "experiments"
#: files of a run_experiment output folder that are kept (small; no datasets or logger runs)
_KEPT_SUFFIXES = (".json", ".md", ".png")


def make_parser(description: str, experiment: str) -> argparse.ArgumentParser:
    """The options every script shares: ``--scale``, ``--out``, ``--threads``, ``--progress``."""
    parser = argparse.ArgumentParser(
        description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument(
        "--scale",
        choices=("default", "full"),
        default="default",
        help="'default' fits in ~10 min on 2 CPU cores; 'full' is the paper's scale",
    )
    parser.add_argument("--out", type=Path, default=OUTPUTS / experiment, help="output folder")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (1 measured fastest on the shared 2-core machine)",
    )
    parser.add_argument("--progress", action="store_true", help="progress bars")
    return parser


def headline(
    results: Mapping[str, Any], keys: tuple[str, ...] = ("expert", "causal", "naive")
) -> dict[str, Any]:
    """Mean return and 95 % interval of each method of a results dict, plus the paired gap."""
    out: dict[str, Any] = {}
    for key in keys:
        if key in results:
            stats = results[key]
            out[key] = {
                "mean": stats["mean_return"],
                "ci95": stats["ci95"],
                "per_seed": stats.get("per_seed"),
            }
            if "l1" in stats:
                out[key]["l1"] = stats["l1"]
    if "gap" in results:
        out["gap"] = {
            "mean": results["gap"]["mean"],
            "ci95": results["gap"]["ci95"],
            "per_seed": results["gap"]["per_seed"],
        }
    if "certificate" in results:
        out["certificate"] = {
            k: v for k, v in results["certificate"].items() if isinstance(v, Mapping)
        }
    return out


def prune_outputs(out: Path, keep: Sequence[str] = ()) -> None:
    """Removes from a run_experiment folder the bulk its run wrote: every entry of the run's
    manifest but its small JSON, Markdown and PNG files and the folders named in ``keep``.
    Entries the run did not write (a user's files in ``--out``) are never touched, nor, inside
    the run's folders, files its ledger does not list."""
    from cil_torchrl.pipeline.runs import LEDGER_FILENAME, Ledger, check_run_marker

    ledger = Ledger(out)
    for name in check_run_marker(out)["written"]:
        path = out / name
        if path.is_symlink() or (path.is_dir() and name in keep) or name == LEDGER_FILENAME:
            continue
        if path.is_dir():
            ledger.remove(path)
        elif path.is_file() and path.suffix not in _KEPT_SUFFIXES:
            path.unlink()


def run_fresh(config: Any) -> tuple[dict[str, Any], float]:
    """``(results, seconds)`` of :func:`~cil_torchrl.pipeline.run_experiment` from scratch.

    A script regenerates (and times) its folder: a run a previous invocation left there is
    cleared first, so neither its results nor its cached seeds are reused.
    """
    from cil_torchrl.pipeline import run_experiment
    from cil_torchrl.pipeline.experiment import run_folder

    folder = run_folder(config)
    if folder.path.is_dir() and folder.is_run_folder():
        folder.clear()
    return timed(lambda: run_experiment(config))
