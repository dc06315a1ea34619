"""The gymnasium ids of the confounded environments, registered without importing torch.

``import cil_torchrl`` calls :func:`register_gym_envs`, after which every environment of
:data:`cil_torchrl.envs.ENVIRONMENTS` is available as ``gymnasium.make("cil_torchrl/<Name>-v0",
view=...)`` (see :class:`~cil_torchrl.interop.gym.ConfoundedGymEnv` for the arguments). Only the
entry point's import path is registered; the env module (and torch, torchrl, highway-env) is
imported by the first ``gymnasium.make``.
"""

from __future__ import annotations

import gymnasium

__all__ = ["GYM_IDS", "gym_id", "register_gym_envs"]

#: gymnasium id -> command-line name of the environment (``cil_torchrl.envs.ENVIRONMENTS``)
GYM_IDS: dict[str, str] = {
    "cil_torchrl/MNISTDigits-v0": "mnist",
    "cil_torchrl/SingleStepHighway-v0": "single-step-highway",
    "cil_torchrl/Highway-v0": "highway",
    "cil_torchrl/HighwayMDP-v0": "highway-mdp",
    "cil_torchrl/Racetrack-v0": "racetrack",
    "cil_torchrl/LunarLander-v0": "lunar-lander",
    "cil_torchrl/LunarLanderContinuous-v0": "lunar-lander-continuous",
    "cil_torchrl/CopycatHighway-v0": "copycat",
    "cil_torchrl/Merge-v0": "merge",
    "cil_torchrl/Roundabout-v0": "roundabout",
}

_ENTRY_POINT = "cil_torchrl.interop.gym:ConfoundedGymEnv"


def gym_id(name: str) -> str:
    """The gymnasium id of the environment called ``name`` on the command line.

    Examples:
        >>> gym_id("highway")
        'cil_torchrl/Highway-v0'
    """
    for env_id, env_name in GYM_IDS.items():
        if env_name == name:
            return env_id
    raise ValueError(f"no gymnasium id for environment {name!r}; known: {sorted(GYM_IDS.values())}")


def register_gym_envs() -> None:
    """Registers every id of :data:`GYM_IDS` with gymnasium (idempotent).

    Examples:
        >>> import gymnasium
        >>> register_gym_envs()
        >>> gymnasium.spec("cil_torchrl/Highway-v0").kwargs
        {'env': 'highway'}
    """
    for env_id, name in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                env_id, entry_point=_ENTRY_POINT, kwargs={"env": name}, nondeterministic=False
            )
