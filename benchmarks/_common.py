"""Shared plumbing of the ``benchmarks/bench_*.py`` scripts (and, through
``experiments/_study.py``, of the experiment scripts): device options, headless set-up, and the
JSON records a script leaves next to its measurements (``run.json``: the exact command line, the
machine and the wall time).

``benchmarks/`` holds performance measurements only; their small records live in
``benchmarks/results/``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "RESULTS",
    "REPO",
    "add_device_argument",
    "device_of",
    "setup",
    "write_json",
    "write_run_record",
    "cpu_model",
    "timed",
]

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "results"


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


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """``(fn(), seconds)``."""
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start
