"""The robust imitator: the policy with the best worst case, and what that worst case proves."""

from __future__ import annotations

import dataclasses
import math

import torch

from cil_torchrl.bounds.certificate import RobustCertificate, certify
from cil_torchrl.bounds.dp import robust_policy
from cil_torchrl.bounds.tabular import Episodes, TabularModel, fit_tabular
from cil_torchrl.bounds.trajectory import check_rewards_in_range, trajectory_bounds

__all__ = ["RobustImitator", "fit_robust"]


@dataclasses.dataclass(frozen=True)
class RobustImitator:
    """A fitted robust imitator.

    Attributes:
        policy: ``[H, S, X]`` one-hot: ``argmax_x`` of the worst-case Q at each step and state.
        model: the expert's tables it was computed from.
        certificate: its worst case against the expert's value (never a fallback to naive BC:
            a policy that cannot be guaranteed is returned with ``"cannot guarantee"``).
    """

    policy: torch.Tensor
    model: TabularModel
    certificate: RobustCertificate


def fit_robust(
    episodes: Episodes,
    n_states: int,
    n_actions: int,
    reward_range: tuple[float, float],
    gamma: float = math.inf,
) -> RobustImitator:
    """Fit the tables of ``episodes`` and solve ``max_π V↓_Γ(π)`` (``docs/bounds.md`` §4).

    Raises:
        ValueError: a recorded reward outside ``reward_range``, a bad range or Γ.

    Examples:
        >>> from cil_torchrl.bounds.scm import TabularSCM
        >>> data = TabularSCM.xor_bandit().sample(200, 1, torch.Generator().manual_seed(0))
        >>> robust = fit_robust(data, 1, 2, (0.0, 1.0))
        >>> robust.certificate.verdict
        'cannot guarantee'
    """
    check_rewards_in_range(episodes, reward_range)
    model = fit_tabular(episodes, n_states, n_actions)
    policy, worst = robust_policy(model, episodes.horizon, reward_range, gamma)
    traj = trajectory_bounds(episodes, policy, reward_range).lower
    cert = certify(
        gamma=gamma, worst_case=worst, expert_value=model.expert_value, trajectory_lower=traj
    )
    return RobustImitator(policy, model, cert)
