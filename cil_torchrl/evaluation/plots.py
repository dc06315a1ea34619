"""Figures of the paper's evaluation, saved as files (PNG by default).

One function per figure; each takes the plain dicts / lists that :mod:`.metrics` returns, saves
the figure to ``path`` (parent folders created) and returns the saved :class:`~pathlib.Path`:

==============================  ===============================================================
:func:`plot_returns`            expected return per method with 95 % CI error bars (Fig. 8, 11, 13a)
:func:`plot_confusion_matrices` imitator vs expert actions, side by side (Fig. 9)
:func:`plot_action_variation`   ``P(a | W=1) - P(a | W=0)`` per action and method (Fig. 10)
:func:`plot_histograms`         outcome / action histograms, expert vs imitators (Fig. 13b)
:func:`plot_learning_curves`    train / validation loss per epoch and method
:func:`plot_strength_sweep`     a statistic vs ``confounding_strength`` with CI bands
:func:`plot_causal_diagram`     any object with a ``draw(ax=...)`` method (e.g. ``CausalDiagram``)
==============================  ===============================================================

Figures are built with :class:`matplotlib.figure.Figure` and rendered by the Agg canvas: no
pyplot, no global figure state, no display needed, and the caller's matplotlib backend is left
alone. Methods keep one colour across all figures (expert grey, causal blue, naive orange).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cil_torchrl.evaluation.metrics import l1_distance, total_variation

__all__ = [
    "METHOD_COLORS",
    "method_color",
    "plot_returns",
    "plot_confusion_matrices",
    "plot_action_variation",
    "plot_histograms",
    "plot_learning_curves",
    "plot_strength_sweep",
    "plot_causal_diagram",
]

#: fixed colours of the protocol's methods; other methods take the remaining tab10 colours
METHOD_COLORS = {"expert": "#4d4d4d", "causal": "#1f77b4", "naive": "#ff7f0e"}
_EXTRA_COLORS = ("#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
_STYLE = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "legend.fontsize": 9,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "savefig.dpi": 150,
}
_SPLIT_STYLES = {"train": "-", "val": "--", "validation": "--", "test": ":"}


def method_color(name: str, index: int = 0) -> str:
    """The colour of method ``name`` (``index``: its position, for methods without a fixed one).

    Examples:
        >>> method_color("causal"), method_color("gan", 0)
        ('#1f77b4', '#2ca02c')
    """
    return METHOD_COLORS.get(name, _EXTRA_COLORS[index % len(_EXTRA_COLORS)])


def _colors(names: Sequence[str]) -> list[str]:
    extra = [n for n in names if n not in METHOD_COLORS]
    return [method_color(n, extra.index(n) if n in extra else 0) for n in names]


def _nonempty(mapping: Mapping[str, Any], what: str) -> list[str]:
    if not isinstance(mapping, Mapping) or not mapping:
        raise ValueError(f"{what} must be a non-empty mapping of method name -> values")
    return list(mapping)


def _mean_and_ci(entry: Mapping[str, Any], where: str) -> tuple[float, float, float]:
    """``(mean, lo, hi)`` of a metrics entry (``mean_return`` or ``mean``, and ``ci95``)."""
    if not isinstance(entry, Mapping):
        raise ValueError(f"{where} must be a mapping with 'mean_return' (or 'mean') and 'ci95'")
    key = "mean_return" if "mean_return" in entry else "mean"
    if key not in entry or "ci95" not in entry:
        raise ValueError(
            f"{where} must have 'mean_return' (or 'mean') and 'ci95'; it has {sorted(entry)}"
        )
    lo, hi = (math.nan if v is None else float(v) for v in entry["ci95"])
    return float(entry[key]), lo, hi


def _figure(ncols: int = 1, width: float = 5.0, height: float = 3.6) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(width * ncols, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, ncols, i + 1) for i in range(ncols)]
    return fig, axes


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def _legend(ax: Axes) -> None:
    """A legend beside the axes, so it never hides data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)


def _bar_offsets(n_groups: int) -> tuple[np.ndarray, float]:
    width = 0.8 / n_groups
    return (np.arange(n_groups) - (n_groups - 1) / 2) * width, width


def _tick_labels(
    given: Sequence[str] | None,
    n: int,
    mismatch: str = "action_names has {got} names for {n} actions",
) -> list[str]:
    """``given`` as ``n`` tick labels (default ``"0".."n-1"``).

    Raises:
        ValueError: ``mismatch`` (a template of ``{got}`` and ``{n}``) when ``given`` has
            another length.
    """
    labels = list(given) if given is not None else [str(i) for i in range(n)]
    if len(labels) != n:
        raise ValueError(mismatch.format(got=len(labels), n=n))
    return labels


@matplotlib.rc_context(_STYLE)
def plot_returns(
    stats: Mapping[str, Mapping[str, Any]],
    path: str | os.PathLike,
    *,
    title: str = "Expected cumulative reward",
    ylabel: str = "mean episode return",
) -> Path:
    """Bar chart of each method's mean return with its 95 % CI as error bars (Fig. 8, 11, 13a).

    Args:
        stats: method -> ``{"mean_return" (or "mean"), "ci95": [lo, hi]}``, e.g. the output of
            :func:`~cil_torchrl.evaluation.metrics.aggregate_returns`. A method whose interval
            is not estimable (NaN / None, one seed) gets no error bar.
        path: where to save the figure (parent folders are created).
        title: the figure title.
        ylabel: the y-axis label.

    Returns:
        The saved path.

    Examples:
        >>> import tempfile, pathlib
        >>> out = plot_returns(
        ...     {
        ...         "expert": {"mean_return": 1.0, "ci95": [0.9, 1.1]},
        ...         "causal": {"mean_return": 0.8, "ci95": [0.7, 0.9]},
        ...     },
        ...     pathlib.Path(tempfile.mkdtemp()) / "returns.png",
        ... )
        >>> out.stat().st_size > 0
        True
    """
    names = _nonempty(stats, "stats")
    values = np.array([_mean_and_ci(stats[n], f"stats[{n!r}]") for n in names])
    means, lo, hi = values.T
    yerr = np.nan_to_num(np.stack([means - lo, hi - means]), nan=0.0)
    fig, (ax,) = _figure(width=max(3.5, 1.2 * len(names) + 1.5))
    bars = ax.bar(
        names, means, color=_colors(names), yerr=yerr, capsize=6, ecolor="black", zorder=2
    )
    ax.bar_label(bars, labels=[f"{m:.4g}" for m in means], padding=3)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="x", visible=False)
    return _save(fig, path)


@matplotlib.rc_context(_STYLE)
def plot_confusion_matrices(
    matrices: Mapping[str, Any],
    path: str | os.PathLike,
    *,
    action_names: Sequence[str] | None = None,
    normalized: bool = True,
    title: str = "Imitator actions on expert trajectories",
) -> Path:
    """Confusion matrices of several imitators side by side (Fig. 9).

    Args:
        matrices: method -> the dict of
            :func:`~cil_torchrl.evaluation.metrics.confusion_matrix` or an ``n x n`` array.
        path: where to save the figure (parent folders are created).
        action_names: tick labels (default ``0..n-1``).
        normalized: show row-normalised frequencies (shared 0-1 colour scale) instead of counts.
        title: the figure title.

    Returns:
        The saved path.
    """
    names = _nonempty(matrices, "matrices")
    arrays = []
    for name in names:
        entry = matrices[name]
        if isinstance(entry, Mapping):
            entry = entry["normalized" if normalized else "counts"]
        array = np.array(entry, dtype=float)  # None (JSON null) -> NaN
        if array.ndim != 2 or array.shape[0] != array.shape[1]:
            raise ValueError(f"matrices[{name!r}] must be square n x n, got shape {array.shape}")
        arrays.append(array)
    n = arrays[0].shape[0]
    if any(a.shape != (n, n) for a in arrays):
        raise ValueError(
            f"all confusion matrices must be {n} x {n}, got {[a.shape for a in arrays]}"
        )
    labels = _tick_labels(action_names, n)
    vmax = 1.0 if normalized else max(float(np.nanmax(a)) for a in arrays) or 1.0
    fig, axes = _figure(len(names), width=max(3.6, 0.7 * n + 1.4), height=max(3.4, 0.7 * n + 1.2))
    for ax, name, array in zip(axes, names, arrays, strict=True):
        image = ax.imshow(array, vmin=0.0, vmax=vmax, cmap="Blues")
        for (i, j), value in np.ndenumerate(array):
            text = "-" if math.isnan(value) else (f"{value:.2f}" if normalized else f"{value:.0f}")
            ax.text(
                j,
                i,
                text,
                ha="center",
                va="center",
                fontsize=8,
                color="white" if not math.isnan(value) and value > 0.6 * vmax else "black",
            )
        ax.set_xticks(range(n), labels, rotation=45 if max(map(len, labels)) > 3 else 0)
        ax.set_yticks(range(n), labels)
        ax.set_xlabel("imitator action")
        ax.set_ylabel("expert action")
        ax.set_title(name)
        ax.grid(False)
    label = "P(imitator | expert)" if normalized else "count"
    fig.colorbar(image, ax=axes, shrink=0.8, label=label)
    fig.suptitle(title)
    return _save(fig, path)


@matplotlib.rc_context(_STYLE)
def plot_action_variation(
    variations: Mapping[str, Any],
    path: str | os.PathLike,
    *,
    action_names: Sequence[str] | None = None,
    title: str = "Action variation across W = 0 and W = 1",
) -> Path:
    """Grouped bars of ``P(a | W=1) - P(a | W=0)`` per action, one group per action (Fig. 10).

    Args:
        variations: method -> the dict of
            :func:`~cil_torchrl.evaluation.metrics.action_variation` or a list of ``n`` values.
        path: where to save the figure (parent folders are created).
        action_names: tick labels (default ``0..n-1``).
        title: the figure title.

    Returns:
        The saved path.
    """
    names = _nonempty(variations, "variations")
    rows = [
        np.asarray(v["variation"] if isinstance(v, Mapping) else v, dtype=float)
        for v in (variations[n] for n in names)
    ]
    n = rows[0].size
    if any(r.ndim != 1 or r.size != n for r in rows):
        raise ValueError(
            f"every variation must be a list of {n} values, got sizes {[r.size for r in rows]}"
        )
    labels = _tick_labels(action_names, n)
    offsets, width = _bar_offsets(len(names))
    fig, (ax,) = _figure(width=max(4.5, 0.9 * n * max(1, len(names) / 2) + 1.5))
    for offset, name, row, color in zip(offsets, names, rows, _colors(names), strict=True):
        ax.bar(np.arange(n) + offset, row, width, label=name, color=color, zorder=2)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xticks(range(n), labels)
    ax.set_xlabel("action")
    ax.set_ylabel("P(a | W=1) - P(a | W=0)")
    ax.set_title(title)
    ax.grid(axis="x", visible=False)
    _legend(ax)
    return _save(fig, path)


@matplotlib.rc_context(_STYLE)
def plot_histograms(
    histograms: Mapping[str, Sequence[float]],
    path: str | os.PathLike,
    *,
    bin_labels: Sequence[str] | None = None,
    reference: str | None = "expert",
    distance: str = "l1",
    xlabel: str = "outcome",
    title: str = "Outcome distribution: expert vs imitators",
) -> Path:
    """Grouped bars of probability histograms, expert vs imitators (Fig. 13b).

    Args:
        histograms: method -> probabilities over the same bins (e.g. from
            :func:`~cil_torchrl.evaluation.metrics.action_histogram`).
        path: where to save the figure (parent folders are created).
        bin_labels: tick labels (default ``0..K-1``).
        reference: the method the others are compared with; when present, each other
            method's legend entry shows its distance to it. ``None`` shows no distances.
        distance: ``"l1"`` (``sum |p - q|``) or ``"tv"`` (half of it).
        xlabel: the x-axis label.
        title: the figure title.

    Returns:
        The saved path.
    """
    names = _nonempty(histograms, "histograms")
    if distance not in ("l1", "tv"):
        raise ValueError(f"distance must be 'l1' or 'tv', got {distance!r}")
    rows = [np.asarray(histograms[n], dtype=float) for n in names]
    k = rows[0].size
    if any(r.ndim != 1 or r.size != k for r in rows):
        raise ValueError(f"every histogram must have {k} bins, got {[r.size for r in rows]}")
    labels = _tick_labels(bin_labels, k, "bin_labels has {got} labels for {n} bins")
    measure = l1_distance if distance == "l1" else total_variation
    offsets, width = _bar_offsets(len(names))
    fig, (ax,) = _figure(width=max(4.5, 0.8 * k * max(1, len(names) / 2) + 1.5))
    for offset, name, row, color in zip(offsets, names, rows, _colors(names), strict=True):
        label = name
        if reference in histograms and name != reference:
            label = f"{name} ({distance.upper()} = {measure(row, histograms[reference]):.3f})"
        ax.bar(np.arange(k) + offset, row, width, label=label, color=color, zorder=2)
    ax.set_xticks(range(k), labels)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("probability")
    ax.set_title(title)
    ax.grid(axis="x", visible=False)
    _legend(ax)
    return _save(fig, path)


@matplotlib.rc_context(_STYLE)
def plot_learning_curves(
    curves: Mapping[str, Mapping[str, Sequence[float]]],
    path: str | os.PathLike,
    *,
    ylabel: str = "loss",
    title: str = "Learning curves",
    log_y: bool = False,
) -> Path:
    """Loss per epoch: one colour per method, one line style per split (train solid, val dashed).

    Args:
        curves: method -> split name -> one value per epoch, e.g.
            ``{"causal": {"train": [...], "val": [...]}, "naive": {...}}``.
        path: where to save the figure (parent folders are created).
        ylabel: the y-axis label.
        title: the figure title.
        log_y: logarithmic y axis.

    Returns:
        The saved path.
    """
    names = _nonempty(curves, "curves")
    fig, (ax,) = _figure(width=6.0)
    for name, color in zip(names, _colors(names), strict=True):
        splits = curves[name]
        if not isinstance(splits, Mapping) or not splits:
            raise ValueError(
                f"curves[{name!r}] must map split names (e.g. 'train', 'val') to values"
            )
        for split, values in splits.items():
            values = np.asarray(values, dtype=float)
            if values.ndim != 1 or values.size == 0:
                raise ValueError(
                    f"curves[{name!r}][{split!r}] must be a non-empty list of per-epoch values"
                )
            ax.plot(
                np.arange(1, values.size + 1),
                values,
                _SPLIT_STYLES.get(split, "-."),
                color=color,
                label=f"{name} ({split})",
                marker="." if values.size < 30 else None,
            )
    ax.set_xlabel("epoch")
    ax.set_ylabel(ylabel)
    if log_y:
        ax.set_yscale("log")
    ax.set_title(title)
    _legend(ax)
    return _save(fig, path)


@matplotlib.rc_context(_STYLE)
def plot_strength_sweep(
    strengths: Sequence[float],
    series: Mapping[str, Sequence[Mapping[str, Any]]],
    path: str | os.PathLike,
    *,
    xlabel: str = "confounding strength",
    ylabel: str = "causal - naive return gap",
    title: str = "Effect of confounding strength",
) -> Path:
    """Lines of a statistic against ``confounding_strength``, with shaded 95 % CI bands.

    Args:
        strengths: the swept ``confounding_strength`` values (the x axis).
        series: name -> one ``{"mean" (or "mean_return"), "ci95"}`` entry per strength, e.g.
            :func:`~cil_torchrl.evaluation.metrics.paired_gap` per strength, or each method's
            :func:`~cil_torchrl.evaluation.metrics.aggregate_returns`.
        path: where to save the figure (parent folders are created).
        xlabel: the x-axis label.
        ylabel: the y-axis label.
        title: the figure title.

    Returns:
        The saved path.
    """
    x = np.asarray(strengths, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ValueError("strengths must be a non-empty list of numbers")
    names = _nonempty(series, "series")
    fig, (ax,) = _figure(width=5.5)
    for name, color in zip(names, _colors(names), strict=True):
        entries = series[name]
        if len(entries) != x.size:
            raise ValueError(f"series[{name!r}] has {len(entries)} entries for {x.size} strengths")
        values = np.array(
            [_mean_and_ci(e, f"series[{name!r}][{i}]") for i, e in enumerate(entries)]
        )
        ax.plot(x, values[:, 0], "-o", color=color, label=name, markersize=4)
        ax.fill_between(x, values[:, 1], values[:, 2], color=color, alpha=0.2, linewidth=0)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    _legend(ax)
    return _save(fig, path)


@matplotlib.rc_context(_STYLE)
def plot_causal_diagram(
    diagram: Any,
    path: str | os.PathLike,
    *,
    title: str | None = None,
    width: float = 6.0,
    height: float = 4.5,
) -> Path:
    """Draws a causal diagram with its own ``draw(ax=...)`` method and saves it.

    Args:
        diagram: any object with a ``draw(ax=...)`` method that draws onto a matplotlib ``Axes``
            (e.g. :class:`~cil_torchrl.identify.CausalDiagram`).
        path: where to save the figure (parent folders are created).
        title: an optional title.
        width: figure width in inches.
        height: figure height in inches.

    Returns:
        The saved path.
    """
    draw = getattr(diagram, "draw", None)
    if not callable(draw):
        raise ValueError(f"{type(diagram).__name__} has no draw(ax=...) method to plot it with")
    fig, (ax,) = _figure(width=width, height=height)
    draw(ax=ax)
    ax.grid(False)
    ax.set_axis_off()
    if title:
        ax.set_title(title)
    return _save(fig, path)
