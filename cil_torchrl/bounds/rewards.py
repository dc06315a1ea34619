"""What the learner is assumed to know of an env's reward: the range of every step reward.

Assumption R of ``docs/bounds.md``: each step reward of every policy lies in ``[a, b]`` with
``a <= 0 <= b``. For the highway envs ``a = -20`` (the fog's reckless-driving penalty, the lowest
of the penalties) and ``b = 40`` m/s (highway-env's ``Vehicle.MAX_SPEED``, which the torch
backend clips to as well); the ego's speed controller targets 20-30 m/s and never reverses, so
a speed reward stays in ``[0, 40]``.
"""

from __future__ import annotations

from cil_torchrl.envs import HighwayEnv
from cil_torchrl.envs._highway_scm import RECKLESS_PENALTY

__all__ = ["HIGHWAY_REWARD_RANGE", "known_reward_range"]

#: ``(a, b)`` of the highway envs' step reward
HIGHWAY_REWARD_RANGE = (min(RECKLESS_PENALTY.values()), 40.0)


def known_reward_range(env) -> tuple[float, float] | None:
    """The step-reward range of ``env`` (or of an env in a ``TransformedEnv``), ``None`` when the
    library knows none.

    Examples:
        >>> known_reward_range(HighwayEnv(horizon=2, backend="torch", seed=0))
        (-20.0, 40.0)
    """
    base = getattr(env, "base_env", env)
    if isinstance(base, HighwayEnv):
        return HIGHWAY_REWARD_RANGE
    return None
