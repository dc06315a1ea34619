"""Shared plumbing of the ``benchmarks/run_*.py`` experiment scripts.

Every script runs one of the paper's experiments through :func:`cil_torchrl.pipeline.run_experiment`
(or the MNIST route) at a ``--scale`` (``default``: fits in about ten minutes on two shared CPU
cores; ``full``: the paper's scale), writes its outputs under ``benchmarks/results/<experiment>/``
and records the exact command line and wall time next to them (``run.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "RESULTS",
    "REPO",
    "make_parser",
    "add_device_argument",
    "device_of",
    "setup",
    "headline",
    "write_json",
    "write_run_record",
    "prune_outputs",
    "timed",
    "run_fresh",
]

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "results"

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
    parser.add_argument("--out", type=Path, default=RESULTS / experiment, help="output folder")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (1 measured fastest on the shared 2-core machine)",
    )
    parser.add_argument("--progress", action="store_true", help="progress bars")
    return parser


def add_device_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """``--device`` (default ``cpu``): the torch device ``what`` runs on."""
    parser.add_argument("--device", default="cpu", help=f"torch device of {what}")


def device_of(parser: argparse.ArgumentParser, name: str, *, cpu_only: str | None = None):
    """The ``torch.device`` named by ``--device``, refused through ``parser.error`` before any
    work when it does not parse, is a CUDA device without CUDA, or is not the CPU where
    ``cpu_only`` (the reason) says the benchmark cannot leave it."""
    import torch

    try:
        device = torch.device(name)
    except RuntimeError as error:
        parser.error(f"--device {name!r}: {error}")
    if cpu_only is not None and device.type != "cpu":
        parser.error(f"--device {name}: {cpu_only}; only 'cpu' is accepted")
    if device.type == "cuda" and not torch.cuda.is_available():
        parser.error(f"--device {name}: CUDA is not available on this machine")
    return device


def setup(threads: int) -> None:
    """Headless rendering, offline wandb, quiet TorchRL, ``threads`` torch threads."""
    import torch

    if threads < 1:
        raise ValueError(f"--threads must be >= 1, got {threads}")
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("WANDB_MODE", "offline")
    os.environ.setdefault("RL_WARNINGS", "0")
    torch.set_num_threads(threads)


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


def write_json(path: Path, data: Any) -> Path:
    """Writes ``data`` as indented JSON (NaN written as ``null``), creating parent folders."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_finite(data), indent=2) + "\n")
    return path


def _finite(data: Any) -> Any:
    if isinstance(data, float) and data != data:
        return None
    if isinstance(data, Mapping):
        return {str(k): _finite(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [_finite(v) for v in data]
    return data


def write_run_record(
    out: Path,
    scale: str,
    wall_time_s: float,
    settings: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """``out/run.json``: the command that produced the folder, its scale, settings and wall time."""
    command = "python " + " ".join([os.path.relpath(sys.argv[0], REPO), *sys.argv[1:]])
    import torch

    record = {
        "command": command,
        "scale": scale,
        "wall_time_s": wall_time_s,
        "settings": dict(settings),
        "machine": {
            "cpus": os.cpu_count(),
            "cpu": cpu_model(),
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
        },
        **(dict(extra) if extra else {}),
    }
    return write_json(out / "run.json", record)


def cpu_model() -> str:
    """The CPU's model and family (Linux ``/proc/cpuinfo``; else ``platform.processor()``):
    runs repeat bit for bit on one machine, so a record says which one."""
    import platform

    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor() or "unknown"
    fields = dict(line.split(":", 1) for line in lines if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    model = fields.get("model name", platform.processor() or "unknown")
    family = fields.get("cpu family")
    return f"{model} (family {family}, model {fields.get('model')})" if family else model


def prune_outputs(out: Path, keep: Sequence[str] = ()) -> None:
    """Removes from a run_experiment folder everything but its small JSON, Markdown and PNG
    files and the folders named in ``keep``."""
    for path in list(out.iterdir()):
        if path.is_dir() and path.name in keep:
            continue
        if path.is_dir():
            shutil.rmtree(path)
        elif path.suffix not in _KEPT_SUFFIXES:
            path.unlink()


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """``(fn(), seconds)``."""
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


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
