"""Confounded SCM environments as TorchRL ``EnvBase``\\ s.

The environment classes are imported lazily, so ``import cil_torchrl.envs`` does not start
highway-env (and pygame) until an environment is actually used.
"""

from __future__ import annotations

from cil_torchrl._lazy import lazy_getattr
from cil_torchrl.envs.common import ConfoundedEnv, Variable, check_device
from cil_torchrl.envs.expert import ExpertPolicy, SwitchPolicy

__all__ = [
    "ConfoundedEnv",
    "Variable",
    "check_device",
    "ExpertPolicy",
    "SwitchPolicy",
    "MNISTDigitsEnv",
    "SingleStepHighwayEnv",
    "HighwayEnv",
    "HighwayMDPEnv",
    "RacetrackEnv",
    "LunarLanderEnv",
    "LunarLanderContinuousEnv",
    "CopycatHighwayEnv",
    "MergeEnv",
    "RoundaboutEnv",
    "ENVIRONMENTS",
    "make_env",
]

_LAZY = {
    "MNISTDigitsEnv": "cil_torchrl.envs.mnist",
    "SingleStepHighwayEnv": "cil_torchrl.envs.single_step_highway",
    "HighwayEnv": "cil_torchrl.envs.highway",
    "HighwayMDPEnv": "cil_torchrl.envs.highway_mdp",
    "RacetrackEnv": "cil_torchrl.envs.racetrack",
    "LunarLanderEnv": "cil_torchrl.envs.lunar_lander",
    "LunarLanderContinuousEnv": "cil_torchrl.envs.lunar_lander",
    "CopycatHighwayEnv": "cil_torchrl.envs.copycat",
    "MergeEnv": "cil_torchrl.envs.merge",
    "RoundaboutEnv": "cil_torchrl.envs.roundabout",
}

#: command-line name -> environment class name
ENVIRONMENTS = {
    "mnist": "MNISTDigitsEnv",
    "single-step-highway": "SingleStepHighwayEnv",
    "highway": "HighwayEnv",
    "highway-mdp": "HighwayMDPEnv",
    "racetrack": "RacetrackEnv",
    "lunar-lander": "LunarLanderEnv",
    "lunar-lander-continuous": "LunarLanderContinuousEnv",
    "copycat": "CopycatHighwayEnv",
    "merge": "MergeEnv",
    "roundabout": "RoundaboutEnv",
}


__getattr__ = lazy_getattr(__name__, _LAZY)


def __dir__() -> list[str]:
    # the lazy classes are listed too, for dir() and tab completion
    return sorted({*globals(), *__all__})


def make_env(name: str, **kwargs) -> ConfoundedEnv:
    """Builds an environment from its command-line name (see :data:`ENVIRONMENTS`).

    Examples:
        >>> from cil_torchrl.envs import make_env
        >>> env = make_env("highway", horizon=5, backend="torch", seed=0)
        >>> env.horizon
        5
    """
    if name not in ENVIRONMENTS:
        raise ValueError(f"unknown environment {name!r}; choose one of {sorted(ENVIRONMENTS)}")
    return __getattr__(ENVIRONMENTS[name])(**kwargs)
