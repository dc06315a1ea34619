"""The worst-case dynamic program: Γ-bounds on a policy's value and the robust policy.

Under assumption M of ``docs/bounds.md`` §3 (Markov state, per-step confounding) the kernel of
``do(x)`` at ``s`` is ``e_Γ P(· | s, x) + (1 - e_Γ) R`` with ``e_Γ = e + (1 - e)/Γ``,
``e = P(x | s)`` and ``R`` any law on ``[a, b] × (states ∪ {end})``. The minimum of
``E[r + V(s')]`` over that set puts the slack on the lowest reward and the lowest-value
successor; the time-indexed DP of these minima is the exact worst case over the
(step, state, action)-rectangular set.

References:
    * C. F. Manski. "Nonparametric Bounds on Treatment Effects". American Economic Review, 1990.
    * N. Kallus and A. Zhou. "Confounding-Robust Policy Evaluation in Infinite-Horizon
      Reinforcement Learning". NeurIPS, 2020.
    * K. Ruan, J. Zhang, X. Di and E. Bareinboim. "Causal Imitation for Markov Decision
      Processes: a Partial Identification Approach". NeurIPS, 2024.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from cil_torchrl.bounds.tabular import TabularModel

__all__ = [
    "ValueBounds",
    "check_gamma",
    "check_reward_range",
    "check_policy",
    "agreement",
    "dp_bounds",
    "robust_policy",
]


class ValueBounds(NamedTuple):
    """An interval ``[lower, upper]`` for a policy's value."""

    lower: float
    upper: float

    @property
    def width(self) -> float:
        """``upper - lower``."""
        return self.upper - self.lower

    def contains(self, value: float, tol: float = 0.0) -> bool:
        """Whether ``value`` lies in the interval widened by ``tol`` on each side."""
        return self.lower - tol <= value <= self.upper + tol


def check_gamma(gamma: float) -> float:
    """``gamma`` as a float in ``[1, ∞]``; ValueError (NaN included) otherwise."""
    try:
        g = float(gamma)
    except (TypeError, ValueError):
        raise ValueError(f"gamma must be a number >= 1 (or inf), got {gamma!r}") from None
    if not g >= 1.0:
        raise ValueError(f"gamma must be a number >= 1 (or inf), got {gamma!r}")
    return g


def check_reward_range(reward_range: tuple[float, float]) -> tuple[float, float]:
    """``(a, b)`` with ``a <= 0 <= b``, finite, ``a < b`` (0 is the reward after the end)."""
    try:
        a, b = (float(v) for v in reward_range)
    except (TypeError, ValueError):
        raise ValueError(f"reward_range must be two numbers (a, b), got {reward_range!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and a <= 0.0 <= b and a < b):
        raise ValueError(
            f"reward_range must be finite with a <= 0 <= b and a < b, got {reward_range!r}"
        )
    return a, b


def check_policy(policy: torch.Tensor, horizon: int, n_states: int, n_actions: int) -> torch.Tensor:
    """``policy`` (``[S, X]`` stationary or ``[H, S, X]``) as ``[H, S, X]`` float64 rows that sum to
    one; ValueError otherwise."""
    policy = torch.as_tensor(policy, dtype=torch.float64)
    if policy.dim() == 2:
        policy = policy.expand(horizon, *policy.shape)
    if tuple(policy.shape) != (horizon, n_states, n_actions):
        raise ValueError(
            f"policy must be [S, X] = [{n_states}, {n_actions}] or [H, S, X] = "
            f"[{horizon}, {n_states}, {n_actions}], got {list(policy.shape)}"
        )
    if (policy < 0).any() or not torch.allclose(
        policy.sum(-1), torch.ones((), dtype=torch.float64), atol=1e-6
    ):
        raise ValueError("policy rows must be probabilities summing to 1")
    return policy


def agreement(model: TabularModel, gamma: float) -> torch.Tensor:
    """``[S, X]``: the weight ``e_Γ = e + (1 - e)/Γ`` the data keep at ``(s, x)`` (0 where the
    expert never took ``x`` at ``s``: the natural box, whatever Γ).

    Examples:
        >>> from cil_torchrl.bounds.scm import TabularSCM
        >>> model = TabularSCM.xor_bandit().model(horizon=1)
        >>> agreement(model, 1.0).tolist(), agreement(model, math.inf).tolist()
        ([[1.0, 1.0]], [[0.5, 0.5]])
    """
    g = check_gamma(gamma)
    e = model.propensity
    e_gamma = e + (1.0 - e) / g if math.isfinite(g) else e
    return torch.where(model.counts > 0, e_gamma, torch.zeros_like(e))


def _q_values(
    model: TabularModel, following: torch.Tensor, e_gamma: torch.Tensor, worst_reward: float, low
) -> torch.Tensor:
    """``[S, X]`` worst (``low``) or best case of ``E[r + V(s')]`` given next-step values."""
    extremum = torch.minimum if low else torch.maximum
    worst_next = extremum(following.min() if low else following.max(), following.new_zeros(()))
    extended = torch.cat([following, following.new_zeros(1)])  # V(end) = 0
    expected = torch.where(model.has_successor, model.successor @ extended, worst_next)
    return e_gamma * (model.reward + expected) + (1.0 - e_gamma) * (worst_reward + worst_next)


def dp_bounds(
    model: TabularModel,
    policy: torch.Tensor,
    horizon: int,
    reward_range: tuple[float, float],
    gamma: float = math.inf,
) -> ValueBounds:
    """The Γ-bounds on ``policy``'s value over ``horizon`` steps (``docs/bounds.md`` §3).

    Args:
        model: the expert's tables (:func:`~cil_torchrl.bounds.fit_tabular`).
        policy: ``[S, X]`` or ``[H, S, X]`` action probabilities.
        horizon: decisions per episode.
        reward_range: ``(a, b)``, every step reward's range (assumption R).
        gamma: the sensitivity ``Γ >= 1``; 1 is the naive plug-in, ``inf`` the natural bounds.

    Returns:
        :class:`ValueBounds` (equal ends at ``Γ = 1`` where every action is seen).

    Raises:
        ValueError: bad ``gamma``, ``reward_range`` or ``policy``.

    Examples:
        >>> from cil_torchrl.bounds.scm import TabularSCM
        >>> model = TabularSCM.xor_bandit().model(horizon=1)
        >>> ones = torch.tensor([[0.0, 1.0]])
        >>> dp_bounds(model, ones, 1, (0.0, 1.0), gamma=1.0)
        ValueBounds(lower=1.0, upper=1.0)
        >>> dp_bounds(model, ones, 1, (0.0, 1.0))  # natural: the truth is 0.5
        ValueBounds(lower=0.5, upper=1.0)
    """
    a, b = check_reward_range(reward_range)
    policy = check_policy(policy, horizon, model.n_states, model.n_actions)
    e_gamma = agreement(model, gamma)
    low = high = torch.zeros(model.n_states, dtype=torch.float64)
    for t in reversed(range(horizon)):
        low = (policy[t] * _q_values(model, low, e_gamma, a, True)).sum(-1)
        high = (policy[t] * _q_values(model, high, e_gamma, b, False)).sum(-1)
    return ValueBounds(float(model.initial @ low), float(model.initial @ high))


def robust_policy(
    model: TabularModel,
    horizon: int,
    reward_range: tuple[float, float],
    gamma: float = math.inf,
) -> tuple[torch.Tensor, float]:
    """The policy with the largest Γ-lower bound: ``π_t(s) = argmax_x Q↓_t(s, x)``.

    Returns:
        ``([H, S, X] one-hot policy, its lower bound)``; ties go to the expert's most frequent
        action at ``s`` (then the lowest index).

    Examples:
        >>> from cil_torchrl.bounds.scm import TabularSCM
        >>> model = TabularSCM.xor_bandit().model(horizon=1)
        >>> policy, worst = robust_policy(model, 1, (0.0, 1.0), gamma=2.0)
        >>> worst  # 1/2 + 1/(2Γ) < V^E = 1 for every Γ > 1
        0.75
    """
    a, _ = check_reward_range(reward_range)
    e_gamma = agreement(model, gamma)
    value = torch.zeros(model.n_states, dtype=torch.float64)
    # a tiny preference for the expert's frequent actions breaks exact ties only
    tie_break = 1e-9 * model.propensity
    policy = torch.zeros(horizon, model.n_states, model.n_actions, dtype=torch.float64)
    for t in reversed(range(horizon)):
        q = _q_values(model, value, e_gamma, a, True)
        best = (q + tie_break).argmax(-1)
        policy[t] = torch.nn.functional.one_hot(best, model.n_actions).double()
        value = q.gather(-1, best[:, None]).squeeze(-1)
    return policy, float(model.initial @ value)
