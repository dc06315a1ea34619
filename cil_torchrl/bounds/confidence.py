"""Finite-sample confidence for the plug-in bounds (``docs/bounds.md`` §5).

The trajectory and DP bounds are functions of the population tables; from ``n`` episodes they are
plug-in estimates, and a bound whose population value sits on the truth (the XOR bandit's natural
lower end is exactly its truth) misses it about half the time by sampling error alone. The
confidence intervals here widen each bound by its sampling error, so that the interval covers the
population bounds — and so the truth, under the bounds' assumptions — with probability about
``confidence``:

* trajectory bounds: each end is a mean of per-episode terms, so the lower end is lowered by
  ``z · SE`` and the upper raised by ``z · SE``, with ``z`` the standard normal's
  ``1 - α / 2`` quantile (``α = 1 - confidence``; the two one-sided misses add up to ``α``);
* DP bounds: an episode bootstrap. Each replicate resamples the ``n`` episodes with replacement,
  refits the tables and recomputes the bounds of the same policy; the lower end is the ``α / 2``
  quantile of the replicates' lower ends, the upper end the ``1 - α / 2`` quantile of their
  upper ends, and neither is ever narrower than the plug-in interval.

The policy is held fixed across replicates. A policy fitted to the same episodes (naive BC, the
robust imitator) keeps an in-sample selection effect that no resampling of the bounds alone
removes; it is of the same order as the sampling error at these sizes, and the measured coverage
of ``cil-torchrl bounds`` is reported rather than assumed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from scipy import stats

from cil_torchrl.bounds.dp import ValueBounds, dp_bounds
from cil_torchrl.bounds.tabular import Episodes, fit_tabular
from cil_torchrl.bounds.trajectory import trajectory_terms

__all__ = ["check_confidence", "trajectory_confidence", "bootstrap_dp_bounds"]


def check_confidence(confidence: float) -> float:
    """``confidence`` as a float in ``(0, 1)``; ValueError otherwise.

    Examples:
        >>> check_confidence(0.95)
        0.95
        >>> check_confidence(1)
        Traceback (most recent call last):
        ...
        ValueError: confidence must be a number in (0, 1), got 1
    """
    try:
        c = float(confidence)
    except (TypeError, ValueError):
        raise ValueError(f"confidence must be a number in (0, 1), got {confidence!r}") from None
    if not 0.0 < c < 1.0:
        raise ValueError(f"confidence must be a number in (0, 1), got {confidence!r}")
    return c


def trajectory_confidence(
    episodes: Episodes,
    policy: torch.Tensor,
    reward_range: tuple[float, float],
    confidence: float = 0.95,
) -> ValueBounds:
    """The trajectory (natural) bounds widened by ``z · SE`` at each end.

    Examples:
        >>> from cil_torchrl.bounds.scm import TabularSCM
        >>> data = TabularSCM.xor_bandit().sample(1000, 1, torch.Generator().manual_seed(0))
        >>> greedy = torch.tensor([[1.0, 0.0]])  # always x = 0; its truth is 0.5
        >>> ci = trajectory_confidence(data, greedy, (0.0, 1.0))
        >>> ci.contains(0.5), round(ci.lower, 3), round(ci.upper, 3)
        (True, 0.49, 1.0)
    """
    z = float(stats.norm.ppf(1.0 - (1.0 - check_confidence(confidence)) / 2.0))
    lower, upper = trajectory_terms(episodes, policy, reward_range)
    n = lower.numel()
    if n < 2:
        return ValueBounds(-math.inf, math.inf)
    lo = float(lower.mean()) - z * float(lower.std()) / n**0.5
    hi = float(upper.mean()) + z * float(upper.std()) / n**0.5
    return ValueBounds(lo, hi)


def bootstrap_dp_bounds(
    episodes: Episodes,
    n_states: int,
    n_actions: int,
    policies: Mapping[str, torch.Tensor],
    reward_range: tuple[float, float],
    gammas: Sequence[float],
    *,
    replicates: int = 200,
    confidence: float = 0.95,
    generator: torch.Generator | None = None,
) -> dict[str, dict[float, ValueBounds]]:
    """Episode-bootstrap confidence intervals of each policy's DP bounds at each Γ.

    Args:
        episodes: the expert's episodes the plug-in bounds were computed from.
        n_states, n_actions: the learner's state and action counts.
        policies: name -> ``[S, X]`` or ``[H, S, X]`` action probabilities (held fixed).
        reward_range: assumption R's ``(a, b)``.
        gammas: the Γ grid.
        replicates: bootstrap resamples (each refits the tables once).
        confidence: the intervals' nominal coverage of the population bounds.
        generator: the resampling's random stream (``None``: a fresh one seeded 0, so the
            intervals are a function of the data).

    Returns:
        name -> Γ -> :class:`~cil_torchrl.bounds.ValueBounds`, never narrower than the
        plug-in bounds.

    Raises:
        ValueError: fewer than 2 replicates, a bad confidence, or what :func:`dp_bounds` refuses.

    Examples:
        >>> from cil_torchrl.bounds.scm import TabularSCM
        >>> data = TabularSCM.xor_bandit().sample(1000, 1, torch.Generator().manual_seed(0))
        >>> ci = bootstrap_dp_bounds(
        ...     data, 1, 2, {"u": torch.full((1, 2), 0.5)}, (0.0, 1.0), [math.inf], replicates=50
        ... )
        >>> ci["u"][math.inf].lower <= 0.5  # the truth; the plug-in lower end is above it
        True
    """
    alpha = 1.0 - check_confidence(confidence)
    if isinstance(replicates, bool) or not isinstance(replicates, int) or replicates < 2:
        raise ValueError(f"replicates must be an integer >= 2, got {replicates!r}")
    generator = generator if generator is not None else torch.Generator().manual_seed(0)
    horizon = episodes.horizon
    model = fit_tabular(episodes, n_states, n_actions)
    point = {
        (name, g): dp_bounds(model, table, horizon, reward_range, g)
        for name, table in policies.items()
        for g in gammas
    }
    n = episodes.states.shape[0]
    draws: dict[tuple[str, float], list[ValueBounds]] = {key: [] for key in point}
    for _ in range(replicates):
        idx = torch.randint(n, (n,), generator=generator)
        resampled = Episodes(
            states=episodes.states[idx],
            actions=episodes.actions[idx],
            rewards=episodes.rewards[idx],
            mask=episodes.mask[idx],
        )
        replica = fit_tabular(resampled, n_states, n_actions)
        for name, g in point:
            draws[name, g].append(dp_bounds(replica, policies[name], horizon, reward_range, g))
    out: dict[str, dict[float, ValueBounds]] = {name: {} for name in policies}
    for (name, g), bounds in draws.items():
        lows = torch.tensor([b.lower for b in bounds], dtype=torch.float64)
        highs = torch.tensor([b.upper for b in bounds], dtype=torch.float64)
        lo = float(torch.quantile(lows, alpha / 2.0))
        hi = float(torch.quantile(highs, 1.0 - alpha / 2.0))
        out[name][g] = ValueBounds(min(lo, point[name, g].lower), max(hi, point[name, g].upper))
    return out
