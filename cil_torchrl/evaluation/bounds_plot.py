"""The plot of ``cil-torchrl bounds``: each policy's bounds against Γ, with its true value."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cil_torchrl.evaluation.plots import _figure, _legend, _save, method_color

__all__ = ["plot_bounds"]


def plot_bounds(record: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """One panel per bounded policy: the DP lower and upper bounds (mean over seeds) against Γ
    on a log axis, Γ = ∞ drawn at the right edge, the assumption-free trajectory bounds as a
    dashed band, the truth as a horizontal line, the expert's identified value dotted and, where
    it is finite, the true Γ (the largest over seeds) as a vertical line.

    Args:
        record: a ``bounds.json`` record (:func:`cil_torchrl.pipeline.bounds.run_bounds`).
        path: the PNG to write.

    Examples:
        >>> import tempfile, pathlib
        >>> from cil_torchrl.pipeline.bounds import BoundsConfig, run_bounds
        >>> record = run_bounds(BoundsConfig(env="xor-bandit", episodes=100, seeds=(0,)), log=None)
        >>> plot_bounds(record, pathlib.Path(tempfile.mkdtemp()) / "b.png").exists()
        True
    """
    summary = record["summary"]
    names = [n for n in summary if isinstance(summary[n], Mapping) and "dp" in summary[n]]
    fig, axes = _figure(ncols=len(names), width=3.6, height=3.2)
    finite = [float(g) for g in record["gammas"] if g != "inf"]
    right = (max(finite) if finite else 1.0) * 3.0
    expert = summary["expert"]["identified"]
    for i, (ax, name) in enumerate(zip(axes, names, strict=True)):
        entry = summary[name]
        xs = [right if g == "inf" else float(g) for g in record["gammas"]]
        lo = [entry["dp"][g][0] for g in record["gammas"]]
        hi = [entry["dp"][g][1] for g in record["gammas"]]
        color = method_color(name, i)
        ax.fill_between(xs, lo, hi, color=color, alpha=0.25, label="DP Γ-bounds")
        ax.plot(xs, lo, color=color)
        ax.plot(xs, hi, color=color)
        tr = entry["trajectory"]
        for end in tr:
            ax.axhline(end, color="grey", linestyle="--", linewidth=0.8)
        truth = entry["truth"]
        truth = truth["mean"] if isinstance(truth, Mapping) else truth
        ax.axhline(truth, color="black", linewidth=1.5, label="truth (rollout)")
        ax.axhline(expert, color="black", linestyle=":", linewidth=1.0, label="expert")
        if summary.get("true_gamma", "inf") != "inf":
            ax.axvline(float(summary["true_gamma"]), color="red", linewidth=0.8, label="true Γ")
        ax.set_xscale("log")
        ticks = [*finite, right]
        labels = [f"{g:g}" if g in (1, 2, 5) or g >= 10 else "" for g in finite]
        ax.set_xticks(ticks, [*labels, "∞"], fontsize=7)
        ax.set_xlim(1.0, right * 1.05 if not math.isclose(right, 1.0) else 2.0)
        ax.set_title(name)
        ax.set_xlabel("Γ")
    axes[0].set_ylabel(f"value over H = {record['horizon']}")
    axes[-1].plot([], [], color="grey", linestyle="--", label="trajectory bounds")
    _legend(axes[-1])
    return _save(fig, path)
