"""Collects the performance numbers and the experiments' headline results into one table.

Reads the benchmarks' records (``benchmarks/results/``) and the experiments'
(``experiments/results/``):

* ``identify.json`` (``bench_identify.py``): identification time against the horizon;
* ``bench_torch_backend.json`` (``bench_torch_backend.py``) and ``envs.json`` (``bench_envs.py``):
  env frames per second per backend, each next to its same-run baseline;
* ``<experiment>/run.json`` (``run_*.py``): the command, scale, wall time and headline returns.

Writes ``experiments/results/summary.json`` and prints a Markdown version. Missing inputs are
listed, not guessed.

Usage::

    python experiments/summary.py
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from _study import BENCHMARKS, RESULTS, write_json

#: experiment folder -> run.json paths below it (one per setting)
EXPERIMENTS = (
    "highway",
    "highway_full_confounded",
    "racetrack/confounded",
    "racetrack/paper",
    "single_step",
    "mnist",
    "strength_sweep",
    "single_step_confounded",
    "methods/highway",
    "methods/racetrack",
)


def _load(path: Path) -> Any:
    return json.loads(path.read_text()) if path.exists() else None


def identification_rows(data: Any) -> list[dict[str, Any]]:
    """``(diagram, horizon, nodes, diagram + solve seconds, shrink seconds)`` per sequential row."""
    if not data:
        return []
    return [
        {
            "diagram": r["diagram"],
            "horizon": r["horizon"],
            "nodes": r["nodes"],
            "identify_s": r["diagram_s"] + r["solve_s"],
            "shrink_s": r.get("shrink_s"),
            "networkx_check_over_solve": r.get("networkx_check_over_solve"),
        }
        for r in data.get("sequential", [])
    ]


def throughput_rows(torch_backend: Any, envs: Any) -> list[dict[str, Any]]:
    """Frames (decisions) per second per backend, with the baseline each was measured against."""
    rows = []
    if torch_backend:
        rows.append(
            {
                "name": "highway-env highway-v0, 1 simulation",
                "frames_per_s": torch_backend["highway_env_steps_per_s"],
                "source": "bench_torch_backend.json",
            }
        )
        rows += [
            {
                "name": f"TorchTrafficBackend N={r['N']} threads={r['torch_threads']}",
                "frames_per_s": r["steps_per_s"],
                "ratio_vs_baseline": r["ratio_vs_highway_env"],
                "source": "bench_torch_backend.json",
            }
            for r in torch_backend["torch"]
        ]
    if envs:
        rows += [
            {
                "name": r["name"],
                "frames_per_s": r["frames_per_s"],
                "ratio_vs_baseline": r.get("ratio"),
                "overhead_in_run": r.get("overhead_in_run"),
                "source": "envs.json",
            }
            for r in envs["rows"]
        ]
    return rows


def experiment_rows() -> tuple[list[dict[str, Any]], list[str]]:
    """Command, scale, wall time and headline of every experiment folder that has a run.json."""
    rows, missing = [], []
    for name in EXPERIMENTS:
        record = _load(RESULTS / name / "run.json")
        if record is None:
            missing.append(f"{name}/run.json")
            continue
        rows.append(
            {
                "experiment": name,
                "command": record["command"],
                "scale": record["scale"],
                "wall_time_s": record["wall_time_s"],
                "headline": record.get("headline"),
            }
        )
    return rows, missing


def _fmt(value: float | None, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def to_markdown(summary: dict[str, Any]) -> str:
    """The summary as Markdown tables."""
    lines = ["| diagram | horizon | nodes | identify (s) | shrink (s) |", "|---|---|---|---|---|"]
    lines += [
        f"| {r['diagram']} | {r['horizon']} | {r['nodes']} | {r['identify_s']:.4f} "
        f"| {_fmt(r['shrink_s'], 4)} |"
        for r in summary["identification"]
    ]
    lines += ["", "| env / backend | frames/s | ratio vs baseline |", "|---|---|---|"]
    lines += [
        f"| {r['name']} | {_fmt(r['frames_per_s'])} | {_fmt(r.get('ratio_vs_baseline'))} |"
        for r in summary["throughput"]
    ]
    lines += ["", "| experiment | scale | wall time (s) | command |", "|---|---|---|---|"]
    lines += [
        f"| {r['experiment']} | {r['scale']} | {r['wall_time_s']:.0f} | `{r['command']}` |"
        for r in summary["experiments"]
    ]
    if summary["missing"]:
        lines += ["", "missing: " + ", ".join(summary["missing"])]
    return "\n".join(lines)


def main() -> None:
    identify = _load(BENCHMARKS / "identify.json")
    torch_backend = _load(BENCHMARKS / "bench_torch_backend.json")
    envs = _load(BENCHMARKS / "envs.json")
    experiments, missing = experiment_rows()
    missing += [
        name
        for name, data in (
            ("identify.json", identify),
            ("bench_torch_backend.json", torch_backend),
            ("envs.json", envs),
        )
        if data is None
    ]
    summary = {
        "identification": identification_rows(identify),
        "throughput": throughput_rows(torch_backend, envs),
        "experiments": experiments,
        "missing": missing,
    }
    write_json(RESULTS / "summary.json", summary)
    print(to_markdown(summary))


if __name__ == "__main__":
    main()
