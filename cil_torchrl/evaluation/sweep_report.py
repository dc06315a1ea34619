"""A sweep's merged outputs: ``sweep.json``, ``summary.md`` and gap-vs-strength plots.

The *sweep record* is a plain dict (written by :func:`~cil_torchrl.pipeline.sweep.run_sweep`):

.. code-block:: python

    {
        "sweep_id": "sweep-3fa2c1",
        "grid": {"envs": [...], "strengths": [...], ..., "options": {...}},
        "engine": {"name": "ray", "ray_version": "2.60.0", "address": "local", ...},
        "cells": [
            {"name": "highway-s0.5", "config": {...}, "config_hash": "...",
             "status": "done" | "skipped" | "failed" | "interrupted" | "pending",
             "results": {...},            # the cell's results.json (done / skipped)
             "error": "ValueError: ...",  # failed
             "wall_time_s": 12.3},        # done
            ...
        ],
    }

``skipped`` cells were complete before this invocation (their results are read back).
:func:`write_sweep_outputs` writes the record and its summary atomically (temporary file, then
rename), and one plot per environment, preset, fog mode and horizon: the trained causal - naive
gap against ``confounding_strength`` with its 95 % interval, and the bias certificate's oracle
gap where the cells' results carry one (``results["certificate"]["oracle_gap"]``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cil_torchrl._io import atomic_write_text, temporary_sibling
from cil_torchrl.evaluation.plots import plot_strength_sweep
from cil_torchrl.evaluation.report import to_jsonable

__all__ = ["SWEEP_FILENAME", "sweep_series", "format_sweep_table", "write_sweep_outputs"]

SWEEP_FILENAME = "sweep.json"
_FINISHED = ("done", "skipped")


def _fmt(value: Any) -> str:
    return "n/a" if value is None else f"{value:.4g}"


def _interval(entry: Mapping[str, Any] | None, centre: str = "mean") -> str:
    if not entry:
        return "n/a"
    lo, hi = entry.get("ci95", (None, None))
    ci = "" if lo is None or hi is None else f" [{_fmt(lo)}, {_fmt(hi)}]"
    return f"{_fmt(entry.get(centre))}{ci}"


def _series_key(config: Mapping[str, Any]) -> tuple[str, ...]:
    """The plot a cell belongs to: its env, preset, fog mode and horizon (not its strength)."""
    env_kwargs = config.get("env_kwargs", {})
    preset = config.get("preset", env_kwargs.get("preset"))
    parts = [config["env"]]
    if preset is not None:
        parts.append(str(preset))
    if env_kwargs.get("fog") is not None:
        parts.append(f"fog {env_kwargs['fog']}")
    if config.get("horizon") is not None:
        parts.append(f"H={config['horizon']}")
    return tuple(parts)


def sweep_series(record: Mapping[str, Any]) -> dict[tuple[str, ...], dict[str, Any]]:
    """The finished cells grouped for plotting: key -> strengths, gaps and oracle gaps (sorted).

    Examples:
        >>> cell = lambda s, gap: {
        ...     "status": "done",
        ...     "config": {"env": "highway", "strength": s},
        ...     "results": {"gap": {"mean": gap, "ci95": [gap - 1, gap + 1]}},
        ... }
        >>> series = sweep_series({"cells": [cell(1.0, 5.0), cell(0.0, 0.5), {"status": "failed"}]})
        >>> series[("highway",)]["strengths"], [g["mean"] for g in series[("highway",)]["gap"]]
        ([0.0, 1.0], [0.5, 5.0])
        >>> series[("highway",)]["oracle_gap"] is None
        True
    """
    groups: dict[tuple[str, ...], list[tuple[float, Mapping[str, Any]]]] = {}
    for cell in record["cells"]:
        if cell.get("status") in _FINISHED and "gap" in cell.get("results", {}):
            groups.setdefault(_series_key(cell["config"]), []).append(
                (cell["config"]["strength"], cell["results"])
            )
    series = {}
    for key, points in groups.items():
        points.sort(key=lambda p: p[0])
        oracle = [r.get("certificate", {}).get("oracle_gap") for _, r in points]
        series[key] = {
            "strengths": [s for s, _ in points],
            "gap": [r["gap"] for _, r in points],
            "oracle_gap": oracle if all(isinstance(o, Mapping) for o in oracle) else None,
        }
    return series


def format_sweep_table(record: Mapping[str, Any]) -> str:
    """One Markdown row per cell: status, mean returns, the paired gap and the oracle gap.

    Examples:
        >>> print(
        ...     format_sweep_table(
        ...         {"cells": [{"name": "highway-s1", "status": "failed", "error": "boom"}]}
        ...     )
        ... )
        | cell | status | expert | causal | naive | causal - naive [95% CI] | seeds | oracle gap |
        |---|---|---|---|---|---|---|---|
        | highway-s1 | failed: boom | n/a | n/a | n/a | n/a | n/a | n/a |
    """
    header = [
        "cell",
        "status",
        "expert",
        "causal",
        "naive",
        "causal - naive [95% CI]",
        "seeds",
        "oracle gap",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for cell in record["cells"]:
        results = cell.get("results") or {}
        status = cell["status"] + (f": {cell['error']}" if cell.get("error") else "")
        means = [
            _fmt(results[m]["mean_return"]) if m in results else "n/a"
            for m in ("expert", "causal", "naive")
        ]
        seeds = str(len(results["seeds"])) if "seeds" in results else "n/a"
        oracle = (results.get("certificate") or {}).get("oracle_gap")
        row = [
            cell["name"],
            status.replace("|", "/"),
            *means,
            _interval(results.get("gap")),
            seeds,
            _interval(oracle),
        ]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def write_sweep_outputs(out: str | os.PathLike, record: Mapping[str, Any]) -> dict[str, Path]:
    """Writes ``sweep.json``, ``summary.md`` and the gap-vs-strength plots of ``record``.

    Returns:
        Name -> path of every file written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    safe = to_jsonable(record, "sweep")
    written: dict[str, Path] = {}
    plots = []
    for key, series in sweep_series(safe).items():
        lines = {"trained (causal - naive)": series["gap"]}
        if series["oracle_gap"] is not None:
            lines["oracle gap (certificate)"] = series["oracle_gap"]
        name = (
            "gap_vs_strength_"
            + "_".join(k.replace(" ", "-").replace("=", "") for k in key)
            + ".png"
        )
        tmp = temporary_sibling(out / name).with_suffix(
            ".png"
        )  # matplotlib reads the format from the suffix
        plot_strength_sweep(
            series["strengths"], lines, tmp, title=f"causal - naive gap: {', '.join(key)}"
        )
        os.replace(tmp, out / name)
        written[name] = out / name
        plots.append((", ".join(key), name))
    counts: dict[str, int] = {}
    for cell in safe["cells"]:
        counts[cell["status"]] = counts.get(cell["status"], 0) + 1
    engine = safe.get("engine", {})
    lines = [
        f"# Sweep {safe.get('sweep_id', '')}",
        "",
        f"- cells: {len(safe['cells'])} "
        f"({', '.join(f'{n} {s}' for s, n in sorted(counts.items()))})",
        f"- engine: {engine.get('name', 'n/a')} {engine.get('ray_version', '')} at "
        f"{engine.get('address', 'n/a')} ({_fmt(engine.get('cluster_cpus'))} CPUs, "
        f"{engine.get('cpus_per_cell', 'n/a')} per cell)",
        "- gaps are causal - naive, paired over each cell's training seeds, with 95 % t-intervals;"
        " a gap is significant only where its interval excludes 0",
        "",
        "## Cells",
        "",
        format_sweep_table(safe),
    ]
    if plots:
        lines += ["", "## Gap vs confounding strength", ""]
        for caption, name in plots:
            lines += [f"### {caption}", "", f"![{caption}]({name})", ""]
    written["summary.md"] = atomic_write_text(out / "summary.md", "\n".join(lines).rstrip() + "\n")
    written[SWEEP_FILENAME] = atomic_write_text(
        out / SWEEP_FILENAME, json.dumps(safe, indent=2, allow_nan=False) + "\n"
    )
    return written
