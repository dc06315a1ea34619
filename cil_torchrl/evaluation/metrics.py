"""Evaluation metrics of the paper's protocol, on plain tensors.

Everything here takes torch tensors, numpy arrays or (nested) lists and returns Python floats,
lists and dicts, so a result can go straight into ``results.json`` or a logger.

* **Returns** (paper Fig. 8, 11, 13a): :func:`aggregate_returns` reduces evaluation returns of
  shape ``[seeds, episodes]`` to a mean with a 95 % Student-t interval over *training seeds*
  (each seed's mean return is one observation), :func:`paired_gap` the causal - naive gap per
  seed, :func:`mean_ci95` the interval itself. One seed gives a NaN half-width — an interval
  cannot be estimated from one observation, and pretending it is 0 would be a lie.
* **Distributions** (Fig. 13b): :func:`action_histogram`, :func:`binned_histogram`, and the
  distances :func:`l1_distance` (``sum |p - q|``, in ``[0, 2]``) and :func:`total_variation`
  (``1/2 sum |p - q|``, in ``[0, 1]``). The reference implementation (Causal-RL) calls
  ``0.5 * sum |p - q|`` "l1_distance": its numbers are total-variation distances, to be compared
  with :func:`total_variation`, not with :func:`l1_distance`.
* **Behaviour diagnostics**: :func:`confusion_matrix` of imitator against expert actions on the
  expert's own trajectories (Fig. 9), :func:`action_variation` — ``P(a | W=1) - P(a | W=0)``
  per action (Fig. 10) — and :func:`continuous_action_variation` for continuous actions.

Padded episodes are handled by an optional boolean ``mask`` (``True`` on valid steps) wherever
per-step values are counted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, TypedDict

import numpy as np
import torch
from scipy import stats

__all__ = [
    "ArrayLike",
    "MeanCI",
    "t_critical_value",
    "mean_ci95",
    "aggregate_returns",
    "paired_gap",
    "l1_distance",
    "total_variation",
    "action_histogram",
    "binned_histogram",
    "confusion_matrix",
    "action_variation",
    "continuous_action_variation",
]

#: what the metrics accept: a tensor, an array, a (nested) list of numbers or a scalar
ArrayLike = torch.Tensor | np.ndarray | Sequence[Any] | float | int

#: tolerance on a probability vector's sum
_PROB_ATOL = 1e-6


class MeanCI(TypedDict):
    """A mean with its 95 % Student-t confidence interval (what :func:`mean_ci95` returns).

    Examples:
        >>> stats = mean_ci95([1.0, 2.0, 3.0])
        >>> stats["mean"], stats["n"], sorted(stats)
        (2.0, 3, ['ci95', 'half_width', 'mean', 'n', 'std'])
    """

    mean: float
    ci95: list[float]
    half_width: float
    std: float
    n: int


# ---------------------------------------------------------------------------- input checks
def _as_tensor(values: ArrayLike, name: str, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Converts ``values`` to a CPU tensor of ``dtype``; rejects ragged, empty and NaN input."""
    if isinstance(values, torch.Tensor):
        tensor = values.detach().cpu()
    else:
        try:
            array = np.asarray(values)
        except ValueError as err:  # ragged nested lists
            raise ValueError(f"{name} must be a rectangular array of numbers: {err}") from err
        if not (np.issubdtype(array.dtype, np.number) or array.dtype == bool):
            raise ValueError(f"{name} must hold numbers, got an array of dtype {array.dtype}")
        tensor = torch.from_numpy(np.ascontiguousarray(array))
    if tensor.is_complex():
        raise ValueError(f"{name} must be real, got dtype {tensor.dtype}")
    if tensor.numel() == 0:
        raise ValueError(f"{name} is empty")
    if tensor.is_floating_point() and not torch.isfinite(tensor).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return tensor.to(dtype)


def _as_categories(values: ArrayLike, name: str, n: int) -> torch.Tensor:
    """Converts discrete values to int64 and checks they are integers in ``[0, n)``."""
    tensor = _as_tensor(values, name)
    if not torch.equal(tensor, tensor.round()):
        raise ValueError(f"{name} must hold integer categories, got non-integer values")
    low, high = tensor.min().item(), tensor.max().item()
    if low < 0 or high >= n:
        raise ValueError(
            f"{name} must lie in [0, {n - 1}] (n={n}), got values in [{low:g}, {high:g}]"
        )
    return tensor.long()


def _check_n(n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n (the number of categories) must be a positive int, got {n!r}")
    return n


def _as_mask(mask: ArrayLike | None, shape: torch.Size, name: str = "mask") -> torch.Tensor:
    """A boolean mask of ``shape`` (all ``True`` when ``mask`` is None)."""
    if mask is None:
        return torch.ones(shape, dtype=torch.bool)
    tensor = _as_tensor(mask, name)
    if tensor.shape != shape:
        raise ValueError(
            f"{name} has shape {tuple(tensor.shape)} but the values have shape {tuple(shape)}"
        )
    if not ((tensor == 0) | (tensor == 1)).all():
        raise ValueError(f"{name} must be boolean (0/1)")
    if not tensor.any():
        raise ValueError(f"{name} selects no value")
    return tensor.bool()


def _as_binary_group(w: ArrayLike, shape: torch.Size) -> torch.Tensor:
    """The binary grouping variable ``W`` as a bool tensor of ``shape``."""
    tensor = _as_tensor(w, "w")
    if tensor.shape != shape:
        raise ValueError(f"w has shape {tuple(tensor.shape)} but must have shape {tuple(shape)}")
    if not ((tensor == 0) | (tensor == 1)).all():
        raise ValueError("w must be binary (values 0 or 1)")
    return tensor.bool()


def _to_python(tensor: torch.Tensor) -> float | list:
    """A 0-d tensor as a float, any other as a nested list of floats."""
    return float(tensor.item()) if tensor.dim() == 0 else tensor.tolist()


# ---------------------------------------------------------------------------- intervals
def t_critical_value(df: int, confidence: float = 0.95) -> float:
    """The two-sided Student-t critical value ``t*`` with ``P(|T_df| <= t*) = confidence``.

    :data:`scipy.stats.t`'s quantile function (``ppf``) at ``(1 + confidence) / 2``.

    Args:
        df: degrees of freedom, a positive int (``n - 1`` for a mean of ``n`` values).
        confidence: the interval's coverage, in ``(0, 1)``.

    Examples:
        >>> round(t_critical_value(1), 4)  # tan(0.475 pi)
        12.7062
        >>> round(t_critical_value(9), 4)
        2.2622
    """
    if isinstance(df, bool) or not isinstance(df, int) or df < 1:
        raise ValueError(f"df must be a positive int, got {df!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    return float(stats.t.ppf(0.5 + confidence / 2, df))


def mean_ci95(values: ArrayLike, dim: int = 0) -> MeanCI:
    """Mean and 95 % Student-t confidence interval of ``values`` along ``dim``.

    ``mean +- t*_{n-1} * s / sqrt(n)`` with ``s`` the sample standard deviation (ddof 1). With
    ``n == 1`` the spread is unknown: ``std``, ``half_width`` and both interval ends are NaN.

    Args:
        values: the observations (e.g. one mean return per training seed); any shape.
        dim: the dimension of the observations; the others are kept (lists out).

    Returns:
        ``{"mean", "ci95": [lo, hi], "half_width", "std", "n"}`` — floats for 1-D input, lists
        of the remaining shape otherwise (``ci95`` is then ``[lo_list, hi_list]``).

    Examples:
        >>> stats = mean_ci95([1.0, 2.0, 3.0])
        >>> stats["mean"], round(stats["half_width"], 4)  # 4.3027 * 1 / sqrt(3)
        (2.0, 2.4841)
        >>> mean_ci95([5.0])["half_width"]
        nan
    """
    tensor = _as_tensor(values, "values")
    if tensor.dim() == 0:
        tensor = tensor.reshape(1)
    if not -tensor.dim() <= dim < tensor.dim():
        raise ValueError(f"dim={dim} is out of range for values of shape {tuple(tensor.shape)}")
    n = tensor.shape[dim]
    mean = tensor.mean(dim)
    if n > 1:
        std = tensor.std(dim, correction=1)
        half = t_critical_value(n - 1) * std / math.sqrt(n)
    else:
        std = torch.full_like(mean, math.nan)
        half = std.clone()
    return MeanCI(
        mean=_to_python(mean),
        ci95=[_to_python(mean - half), _to_python(mean + half)],
        half_width=_to_python(half),
        std=_to_python(std),
        n=int(n),
    )


def _per_seed_returns(returns: ArrayLike | Sequence[ArrayLike]) -> list[torch.Tensor]:
    """Rows of a ``[seeds, episodes]`` array, or a ragged list of per-seed 1-D arrays."""
    if isinstance(returns, (torch.Tensor, np.ndarray)):
        rows = [returns[i] for i in range(len(returns))] if returns.ndim == 2 else None
    elif (
        isinstance(returns, Sequence)
        and len(returns) > 0
        and all(isinstance(r, (torch.Tensor, np.ndarray, Sequence)) for r in returns)
    ):
        rows = list(returns)
    else:
        rows = None
    if rows is None:
        raise ValueError(
            "returns must have shape [seeds, episodes] (a 2-D array, or one 1-D array of episode "
            "returns per training seed)"
        )
    tensors = [_as_tensor(r, f"returns[{i}]") for i, r in enumerate(rows)]
    for i, t in enumerate(tensors):
        if t.dim() != 1:
            raise ValueError(
                f"returns[{i}] must be 1-D (episode returns), got shape {tuple(t.shape)}"
            )
    return tensors


def aggregate_returns(
    returns: ArrayLike | Sequence[ArrayLike], over: Literal["seeds", "episodes"] = "seeds"
) -> dict[str, Any]:
    """Summarises evaluation returns of shape ``[seeds, episodes]``.

    Args:
        returns: episode returns, one row per training seed (a 2-D array, or a list of 1-D
            arrays when seeds have different episode counts).
        over: what the confidence interval is over. ``"seeds"`` (default, the protocol's
            choice): the per-seed mean returns are the observations, so the interval covers
            training variability and ``mean_return`` is the mean of per-seed means.
            ``"episodes"``: all episodes pooled as i.i.d. observations (e.g. the expert, which is
            not trained).

    Returns:
        ``{"mean_return", "ci95": [lo, hi], "std", "n_episodes", "n_seeds", "per_seed"}``.
        ``std`` is the standard deviation of the individual episode returns (the spread of the
        return distribution, all seeds pooled); ``per_seed`` lists each seed's mean return.

    Examples:
        >>> stats = aggregate_returns([[1.0, 3.0], [3.0, 5.0]])
        >>> stats["mean_return"], stats["per_seed"], stats["n_episodes"]
        (3.0, [2.0, 4.0], 4)
        >>> round(stats["ci95"][1], 3)  # 3 + 12.706 * sqrt(2) / sqrt(2)
        15.706
    """
    if over not in ("seeds", "episodes"):
        raise ValueError(f"over must be 'seeds' or 'episodes', got {over!r}")
    rows = _per_seed_returns(returns)
    per_seed = torch.stack([r.mean() for r in rows])
    pooled = torch.cat(rows)
    ci = mean_ci95(per_seed if over == "seeds" else pooled)
    std = pooled.std(correction=1).item() if pooled.numel() > 1 else math.nan
    return {
        "mean_return": ci["mean"],
        "ci95": ci["ci95"],
        "std": std,
        "n_episodes": int(pooled.numel()),
        "n_seeds": len(rows),
        "per_seed": per_seed.tolist(),
    }


def paired_gap(a: ArrayLike, b: ArrayLike) -> dict[str, Any]:
    """The paired difference ``a - b`` per training seed (e.g. causal - naive), with its CI.

    Seed ``i`` of ``a`` and of ``b`` were trained on the same expert data, so the difference is
    taken per seed before averaging: the interval is the paired-t interval, tighter than one
    built from two independent intervals.

    Args:
        a: returns of shape ``[seeds]`` (one mean per seed) or ``[seeds, episodes]``.
        b: the same for the baseline, with the same number of seeds.

    Returns:
        ``{"mean", "ci95": [lo, hi], "half_width", "std", "n", "per_seed"}`` of the differences.

    Examples:
        >>> gap = paired_gap([3.0, 4.0, 5.0], [1.0, 3.0, 3.0])
        >>> gap["per_seed"], round(gap["mean"], 4)
        ([2.0, 1.0, 2.0], 1.6667)
    """
    seed_means = []
    for name, values in (("a", a), ("b", b)):
        tensor = _as_tensor(values, name)
        if tensor.dim() not in (1, 2):
            raise ValueError(
                f"{name} must have shape [seeds] or [seeds, episodes], got {tuple(tensor.shape)}"
            )
        seed_means.append(tensor if tensor.dim() == 1 else tensor.mean(-1))
    if seed_means[0].shape != seed_means[1].shape:
        raise ValueError(f"a has {seed_means[0].numel()} seeds but b has {seed_means[1].numel()}")
    diff = seed_means[0] - seed_means[1]
    return {**mean_ci95(diff), "per_seed": diff.tolist()}


# ---------------------------------------------------------------------------- distributions
def _as_distributions(p: ArrayLike, q: ArrayLike) -> tuple[torch.Tensor, torch.Tensor]:
    p_t, q_t = _as_tensor(p, "p"), _as_tensor(q, "q")
    if p_t.shape != q_t.shape or p_t.dim() == 0:
        raise ValueError(
            "p and q must be distributions of one shape [..., K]; "
            f"got {tuple(p_t.shape)} and {tuple(q_t.shape)}"
        )
    for name, t in (("p", p_t), ("q", q_t)):
        if (t < 0).any():
            raise ValueError(f"{name} has negative entries; it must be a probability vector")
        sums = t.sum(-1)
        if not torch.allclose(sums, torch.ones_like(sums), atol=_PROB_ATOL, rtol=0.0):
            raise ValueError(
                f"{name} must sum to 1 along its last dim "
                f"(got sums {sums.flatten()[:4].tolist()}); "
                "pass normalised histograms, e.g. from action_histogram"
            )
    return p_t, q_t


def l1_distance(p: ArrayLike, q: ArrayLike) -> float | list:
    """The L1 distance ``sum_k |p_k - q_k|`` between distributions (in ``[0, 2]``).

    Twice the total variation. The reference implementation's ``l1_distance`` is
    ``0.5 * sum |p - q|``, i.e. :func:`total_variation`.

    Args:
        p: probability vector(s) ``[..., K]``.
        q: probability vector(s) of the same shape.

    Returns:
        A float, or a list for batched input (one distance per leading index).

    Examples:
        >>> l1_distance([0.5, 0.5], [0.9, 0.1])
        0.8
    """
    p_t, q_t = _as_distributions(p, q)
    return _to_python((p_t - q_t).abs().sum(-1))


def total_variation(p: ArrayLike, q: ArrayLike) -> float | list:
    """The total-variation distance ``1/2 sum_k |p_k - q_k|`` (in ``[0, 1]``).

    What the reference implementation reports under the name ``l1_distance``.

    Examples:
        >>> total_variation([0.5, 0.5], [0.9, 0.1])
        0.4
    """
    p_t, q_t = _as_distributions(p, q)
    return _to_python(0.5 * (p_t - q_t).abs().sum(-1))


def action_histogram(
    values: ArrayLike, n: int, *, mask: ArrayLike | None = None, normalize: bool = True
) -> list[float]:
    """Histogram of a discrete variable (actions, or discrete outcomes like ``Y``) over ``0..n-1``.

    Args:
        values: integer categories in ``[0, n)``, any shape.
        n: the number of categories.
        mask: optional boolean mask of ``values``' shape; ``False`` entries (padding) are ignored.
        normalize: return frequencies summing to 1 (default) instead of counts.

    Examples:
        >>> action_histogram([0, 2, 2, 1], n=4)
        [0.25, 0.25, 0.5, 0.0]
        >>> mask = [[True, True], [True, False]]
        >>> action_histogram([[0, 1], [1, 1]], n=2, mask=mask, normalize=False)
        [1.0, 2.0]
    """
    n = _check_n(n)
    cats = _as_categories(values, "values", n)
    keep = _as_mask(mask, cats.shape)
    counts = torch.bincount(cats[keep], minlength=n).double()
    return (counts / counts.sum() if normalize else counts).tolist()


def binned_histogram(
    values: ArrayLike,
    bins: int,
    range: tuple[float, float],
    *,
    mask: ArrayLike | None = None,
) -> dict[str, list[float]]:
    """Histogram of a continuous variable on ``bins`` equal bins over ``range``.

    Values outside ``range`` raise (they would be silently dropped otherwise); the last bin is
    closed on the right.

    Returns:
        ``{"edges": [...bins + 1...], "probs": [...bins...]}`` with ``probs`` summing to 1.

    Examples:
        >>> binned_histogram([-1.0, -0.2, 0.3, 1.0], bins=2, range=(-1.0, 1.0))
        {'edges': [-1.0, 0.0, 1.0], 'probs': [0.5, 0.5]}
    """
    low, high = float(range[0]), float(range[1])
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
        raise ValueError(f"bins must be a positive int, got {bins!r}")
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ValueError(f"range must be finite with low < high, got {range!r}")
    tensor = _as_tensor(values, "values")
    kept = tensor[_as_mask(mask, tensor.shape)]
    if kept.min() < low or kept.max() > high:
        raise ValueError(
            f"values span [{kept.min():g}, {kept.max():g}], outside range [{low:g}, {high:g}]"
        )
    index = ((kept - low) / (high - low) * bins).long().clamp_(max=bins - 1)
    counts = torch.bincount(index, minlength=bins).double()
    edges = torch.linspace(low, high, bins + 1, dtype=torch.float64)
    return {"edges": edges.tolist(), "probs": (counts / counts.sum()).tolist()}


# ---------------------------------------------------------------------------- behaviour
def confusion_matrix(
    expert_actions: ArrayLike, imitator_actions: ArrayLike, n: int, *, mask: ArrayLike | None = None
) -> dict[str, Any]:
    """Confusion matrix of an imitator's actions against the expert's, on the same states.

    Rows are the expert's action, columns the imitator's (paper Fig. 9: imitators applied to the
    expert's own trajectories).

    Returns:
        ``{"counts": n x n ints, "normalized": n x n row-normalised frequencies (NaN rows where
        the expert never took that action), "accuracy": float, "n": int}``.

    Examples:
        >>> cm = confusion_matrix([0, 0, 1, 1], [0, 1, 1, 1], n=2)
        >>> cm["counts"], cm["normalized"], cm["accuracy"]
        ([[1, 1], [0, 2]], [[0.5, 0.5], [0.0, 1.0]], 0.75)
    """
    n = _check_n(n)
    expert = _as_categories(expert_actions, "expert_actions", n)
    imitator = _as_categories(imitator_actions, "imitator_actions", n)
    if expert.shape != imitator.shape:
        raise ValueError(
            f"expert_actions has shape {tuple(expert.shape)} "
            f"but imitator_actions has shape {tuple(imitator.shape)}"
        )
    keep = _as_mask(mask, expert.shape)
    counts = torch.bincount(expert[keep] * n + imitator[keep], minlength=n * n).view(n, n)
    rows = counts.sum(1, keepdim=True).double()
    normalized = torch.where(rows > 0, counts / rows, torch.full_like(rows, math.nan))
    total = int(counts.sum())
    return {
        "counts": counts.tolist(),
        "normalized": normalized.tolist(),
        "accuracy": counts.diagonal().sum().item() / total,
        "n": total,
    }


def action_variation(
    actions: ArrayLike, w: ArrayLike, n: int, *, mask: ArrayLike | None = None
) -> dict[str, Any]:
    """Per-action variation ``P(a | W=1) - P(a | W=0)`` of a discrete policy (paper Fig. 10).

    A policy that ignores ``W`` has variation ~0 on every action; a naive imitator copies the
    expert's spurious (confounded) variation and turns it into a causal effect of ``W``.

    Args:
        actions: actions in ``[0, n)``, e.g. ``[episodes, T]``.
        w: the binary variable to split on, same shape as ``actions``.
        n: the number of actions.
        mask: optional boolean mask of valid steps.

    Returns:
        ``{"variation": [n], "p_w1": [n], "p_w0": [n], "n_w1": int, "n_w0": int}``.

    Examples:
        >>> v = action_variation([0, 1, 1, 1], w=[0, 0, 1, 1], n=2)
        >>> v["variation"], v["p_w0"], v["p_w1"]
        ([-0.5, 0.5], [0.5, 0.5], [0.0, 1.0])
    """
    n = _check_n(n)
    cats = _as_categories(actions, "actions", n)
    group = _as_binary_group(w, cats.shape)
    keep = _as_mask(mask, cats.shape)
    out: dict[str, Any] = {}
    for value in (1, 0):
        selected = cats[keep & (group == bool(value))]
        if selected.numel() == 0:
            raise ValueError(f"no valid step has W={value}; the variation is undefined")
        counts = torch.bincount(selected, minlength=n).double()
        out[f"p_w{value}"] = counts / counts.sum()
        out[f"n_w{value}"] = int(selected.numel())
    return {
        "variation": (out["p_w1"] - out["p_w0"]).tolist(),
        "p_w1": out["p_w1"].tolist(),
        "p_w0": out["p_w0"].tolist(),
        "n_w1": out["n_w1"],
        "n_w0": out["n_w0"],
    }


def continuous_action_variation(
    actions: ArrayLike, w: ArrayLike, *, mask: ArrayLike | None = None
) -> dict[str, Any]:
    """Mean and spread of a continuous action in the ``W = 0`` and ``W = 1`` groups.

    The continuous counterpart of :func:`action_variation` (racetrack steering, Fig. 11):
    ``mean_difference = E[a | W=1] - E[a | W=0]``.

    Args:
        actions: actions of shape ``w.shape`` (scalar actions) or ``w.shape + (D,)``.
        w: the binary variable to split on.
        mask: optional boolean mask of valid steps, of ``w``'s shape.

    Returns:
        ``{"mean_w1", "mean_w0", "std_w1", "std_w0", "mean_difference", "n_w1", "n_w0"}``;
        floats for scalar actions, lists of length ``D`` otherwise. A group of one value has a
        NaN std.

    Examples:
        >>> v = continuous_action_variation([0.1, 0.3, -0.2, -0.4], w=[1, 1, 0, 0])
        >>> round(v["mean_difference"], 6), v["n_w1"]
        (0.5, 2)
    """
    values = _as_tensor(actions, "actions")
    w_t = _as_tensor(w, "w")
    if values.shape[: w_t.dim()] != w_t.shape or values.dim() > w_t.dim() + 1:
        raise ValueError(
            "actions must have shape w.shape or w.shape + (D,); "
            f"got {tuple(values.shape)} for w of shape {tuple(w_t.shape)}"
        )
    group = _as_binary_group(w_t, w_t.shape)
    keep = _as_mask(mask, w_t.shape)
    stats: dict[str, Any] = {}
    for value in (1, 0):
        selected = values[keep & (group == bool(value))]
        if selected.shape[0] == 0:
            raise ValueError(f"no valid step has W={value}; the variation is undefined")
        if selected.shape[0] > 1:
            std = selected.std(0, correction=1)
        else:
            std = torch.full_like(selected[0], math.nan)
        stats[value] = (selected.mean(0), std, int(selected.shape[0]))
    return {
        "mean_w1": _to_python(stats[1][0]),
        "mean_w0": _to_python(stats[0][0]),
        "std_w1": _to_python(stats[1][1]),
        "std_w0": _to_python(stats[0][1]),
        "mean_difference": _to_python(stats[1][0] - stats[0][0]),
        "n_w1": stats[1][2],
        "n_w0": stats[0][2],
    }
