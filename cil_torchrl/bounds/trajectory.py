"""Assumption-free (natural) bounds on a policy's value from whole trajectories.

On the same exogenous noise, the world where ``π`` acts and the expert's world agree on every
node up to ``r_t`` as long as ``π``'s actions equal the expert's; given the observed trajectory
that happens with probability ``w_t = Π_{k≤t} π_k(x_k | s_k)``. So
``E[r_t^π] ∈ E[w_t r_t] + [a, b] (1 - E[w_t])`` for any SCM, Markov or not
(``docs/bounds.md`` §2).

References:
    * C. F. Manski. "Nonparametric Bounds on Treatment Effects". American Economic Review, 1990.
"""

from __future__ import annotations

import torch

from cil_torchrl.bounds.dp import ValueBounds, check_policy, check_reward_range
from cil_torchrl.bounds.tabular import Episodes

__all__ = ["agreement_weights", "trajectory_terms", "trajectory_bounds", "check_rewards_in_range"]


def check_rewards_in_range(episodes: Episodes, reward_range: tuple[float, float]) -> None:
    """Raise ValueError if a recorded step reward lies outside ``reward_range`` (assumption R
    would be violated and no bound would hold)."""
    a, b = check_reward_range(reward_range)
    r = episodes.rewards[episodes.mask]
    if r.numel() and (r.min() < a or r.max() > b):
        raise ValueError(
            f"recorded rewards span [{float(r.min()):g}, {float(r.max()):g}], outside the "
            f"assumed reward range [{a:g}, {b:g}]"
        )


def agreement_weights(episodes: Episodes, policy: torch.Tensor) -> torch.Tensor:
    """``[N, H]``: ``w_t``, the probability that ``policy`` took the expert's action at every step
    up to ``t`` (it stays constant after an episode's end)."""
    n, horizon = episodes.states.shape
    n_states, n_actions = int(policy.shape[-2]), int(policy.shape[-1])
    policy = check_policy(policy, horizon, n_states, n_actions)
    steps = torch.arange(horizon).expand(n, horizon)
    probs = policy[steps, episodes.states.clamp(min=0), episodes.actions.clamp(min=0)]
    return torch.where(episodes.mask, probs, 1.0).cumprod(1)


def trajectory_terms(
    episodes: Episodes, policy: torch.Tensor, reward_range: tuple[float, float]
) -> tuple[torch.Tensor, torch.Tensor]:
    """``([N], [N])``: each episode's contribution ``Σ_t w_t r_t + a|b (1 - w_t)`` to the lower
    and upper bound; :func:`trajectory_bounds` is their mean (their spread gives its standard
    error)."""
    a, b = check_reward_range(reward_range)
    check_rewards_in_range(episodes, reward_range)
    w = agreement_weights(episodes, policy)
    known = (w * episodes.rewards).sum(1)
    unknown = (1.0 - w).sum(1)
    return known + a * unknown, known + b * unknown


def trajectory_bounds(
    episodes: Episodes, policy: torch.Tensor, reward_range: tuple[float, float]
) -> ValueBounds:
    """Natural bounds on ``policy``'s value, estimated by the mean over ``episodes``.

    Args:
        episodes: the expert's demonstrations in the learner's state.
        policy: ``[S, X]`` or ``[H, S, X]`` action probabilities (``S, X`` from its shape).
        reward_range: ``(a, b)`` with ``a <= 0 <= b``: every step reward's range.

    Raises:
        ValueError: a bad range, a policy of the wrong shape, or a recorded reward outside the
            range.

    Examples:
        >>> ep = Episodes(
        ...     states=torch.zeros(2, 1, dtype=torch.long),
        ...     actions=torch.tensor([[0], [1]]),
        ...     rewards=torch.ones(2, 1),
        ...     mask=torch.ones(2, 1, dtype=torch.bool),
        ... )  # the XOR bandit: the expert always earns 1
        >>> trajectory_bounds(ep, torch.tensor([[0.0, 1.0]]), (0.0, 1.0))
        ValueBounds(lower=0.5, upper=1.0)
    """
    lower, upper = trajectory_terms(episodes, policy, reward_range)
    return ValueBounds(float(lower.mean()), float(upper.mean()))
