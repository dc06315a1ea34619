"""The gymnasium ids of the confounded environments, registered without importing torch.

``import cil_torchrl`` calls :func:`register_gym_envs`, after which every environment of
:data:`cil_torchrl.envs.ENVIRONMENTS` is available as ``gymnasium.make("cil_torchrl/<Name>-v0",
view=...)`` (see :class:`~cil_torchrl.interop.gym.ConfoundedGymEnv` for the arguments) and, for a
batch stepped by the vectorised torch backend, as ``gymnasium.make_vec("cil_torchrl/<Name>-v0",
num_envs=N, ...)`` (:class:`~cil_torchrl.interop.vector.ConfoundedVectorEnv`).

One name, one regime. ``cil_torchrl/<Name>-v0`` is the *benchmark regime*, what ``cil-torchrl
experiment``, ``cil-torchrl collect`` and ``ExperimentConfig`` build by default: the env's
``experiment_preset`` (``"confounded"`` for the highway envs and the racetrack: exogenous brake
light, naive imitation provably costs return) on the vectorised ``"torch"`` traffic backend.
Where the class's own defaults differ (the paper's reference parameterisation, on highway-env's
simulator for the highway envs), that setup has its own id, ``cil_torchrl/<Name>-paper-v0``. The
regime's arguments are the spec's ``kwargs`` (``gymnasium.spec(id).kwargs``); any of them can be
overridden in ``gymnasium.make``.

Only the entry points' import paths are registered; the env module (and torch, torchrl,
highway-env) is imported by the first ``gymnasium.make``.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Any

import gymnasium

__all__ = ["GYM_IDS", "GYM_REGIMES", "gym_id", "register_gym_envs", "regime_arguments"]

#: the benchmark regime's arguments per env (``experiment_preset``, the torch traffic backend
#: where the env has a choice); ``tests/interop/test_gym.py`` checks them against the classes
_BENCHMARK = MappingProxyType({
    "mnist": {"preset": "paper"},
    "single-step-highway": {"preset": "confounded", "backend": "torch"},
    "highway": {"preset": "confounded", "backend": "torch"},
    "highway-mdp": {"preset": "confounded", "backend": "torch"},
    "racetrack": {"preset": "confounded"},
    "lunar-lander": {"preset": "confounded"},
    "lunar-lander-continuous": {"preset": "confounded"},
    "copycat": {"preset": "copycat", "backend": "torch"},
    "merge": {"preset": "confounded"},
    "roundabout": {"preset": "confounded"},
})  # fmt: skip

#: the class defaults where they are not the benchmark regime (the ``-paper-v0`` ids)
_PAPER = MappingProxyType({
    "single-step-highway": {"preset": "paper", "backend": "highway-env"},
    "highway": {"preset": "paper", "backend": "highway-env"},
    "highway-mdp": {"preset": "paper", "backend": "highway-env"},
    "racetrack": {"preset": "paper"},
})  # fmt: skip

#: regime name -> env name -> constructor arguments of that regime
GYM_REGIMES: MappingProxyType[str, MappingProxyType[str, dict[str, Any]]] = MappingProxyType(
    {"benchmark": _BENCHMARK, "paper": _PAPER}
)

_NAMES = {
    "mnist": "MNISTDigits",
    "single-step-highway": "SingleStepHighway",
    "highway": "Highway",
    "highway-mdp": "HighwayMDP",
    "racetrack": "Racetrack",
    "lunar-lander": "LunarLander",
    "lunar-lander-continuous": "LunarLanderContinuous",
    "copycat": "CopycatHighway",
    "merge": "Merge",
    "roundabout": "Roundabout",
}

#: gymnasium id -> command-line name of the environment (``cil_torchrl.envs.ENVIRONMENTS``)
GYM_IDS: dict[str, str] = {
    **{f"cil_torchrl/{title}-v0": name for name, title in _NAMES.items()},
    **{f"cil_torchrl/{_NAMES[name]}-paper-v0": name for name in _PAPER},
}

_ENTRY_POINT = "cil_torchrl.interop.gym:ConfoundedGymEnv"
_VECTOR_ENTRY_POINT = "cil_torchrl.interop.vector:ConfoundedVectorEnv"


def regime_arguments(env_id: str) -> dict[str, Any]:
    """The constructor arguments the id ``env_id`` fixes (its regime), as its spec holds them.

    Examples:
        >>> regime_arguments("cil_torchrl/Highway-v0")
        {'preset': 'confounded', 'backend': 'torch'}
        >>> regime_arguments("cil_torchrl/Highway-paper-v0")
        {'preset': 'paper', 'backend': 'highway-env'}
    """
    if env_id not in GYM_IDS:
        raise ValueError(f"unknown id {env_id!r}; known: {sorted(GYM_IDS)}")
    regime = "paper" if env_id.endswith("-paper-v0") else "benchmark"
    return dict(GYM_REGIMES[regime][GYM_IDS[env_id]])


def gym_id(name: str, regime: str = "benchmark") -> str:
    """The gymnasium id of the environment called ``name`` on the command line.

    Args:
        name: a key of :data:`cil_torchrl.envs.ENVIRONMENTS`.
        regime: ``"benchmark"`` (the ``-v0`` id) or ``"paper"`` (the ``-paper-v0`` id, for the
            envs whose class defaults are not the benchmark regime).

    Examples:
        >>> gym_id("highway"), gym_id("highway", "paper")
        ('cil_torchrl/Highway-v0', 'cil_torchrl/Highway-paper-v0')
    """
    if regime not in GYM_REGIMES:
        raise ValueError(f"regime must be one of {list(GYM_REGIMES)}, got {regime!r}")
    if name not in GYM_REGIMES[regime]:
        known = sorted(GYM_REGIMES[regime])
        raise ValueError(f"no {regime} gymnasium id for environment {name!r}; known: {known}")
    suffix = "-paper-v0" if regime == "paper" else "-v0"
    return f"cil_torchrl/{_NAMES[name]}{suffix}"


def register_gym_envs() -> None:
    """Registers every id of :data:`GYM_IDS` with gymnasium (idempotent).

    Examples:
        >>> import gymnasium
        >>> register_gym_envs()
        >>> gymnasium.spec("cil_torchrl/Highway-v0").kwargs
        {'env': 'highway', 'preset': 'confounded', 'backend': 'torch'}
    """
    for env_id, name in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                env_id,
                entry_point=_ENTRY_POINT,
                vector_entry_point=_VECTOR_ENTRY_POINT,
                kwargs={"env": name, **regime_arguments(env_id)},
                nondeterministic=False,
            )
