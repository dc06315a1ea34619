"""Bridges to the ecosystems around TorchRL: gymnasium, CausalGym's PCH interface and Minari.

* :mod:`cil_torchrl.interop.registration` — the ``cil_torchrl/<Name>-v0`` gymnasium ids, registered
  when ``cil_torchrl`` is imported (no torch import);
* :mod:`cil_torchrl.interop.gym` — :class:`ConfoundedGymEnv`, one env in one learner's view
  (``"causal"``, ``"naive"`` or ``"expert"``) with numpy observations;
* :mod:`cil_torchrl.interop.vector` — :class:`ConfoundedVectorEnv`, ``N`` envs in one view as a
  gymnasium ``VectorEnv`` stepped by one batched TorchRL env (``gymnasium.make_vec``);
* :mod:`cil_torchrl.interop.pch` — :class:`PCH`, CausalGym's ``see`` / ``do`` / ``ctf_do`` on top of
  the gymnasium view;
* :mod:`cil_torchrl.interop.minari` — expert datasets to and from Minari.

The classes are imported lazily, so ``import cil_torchrl.interop`` stays cheap.
"""

from __future__ import annotations

from cil_torchrl._lazy import lazy_getattr
from cil_torchrl.interop.registration import GYM_IDS, gym_id, register_gym_envs

__all__ = [
    "GYM_IDS",
    "LEARNING_REGIMES",
    "PCH",
    "VIEWS",
    "ConfoundedGymEnv",
    "ConfoundedVectorEnv",
    "from_minari",
    "gym_id",
    "make_view",
    "register_gym_envs",
    "to_minari",
]

_LAZY = {
    "VIEWS": "cil_torchrl.interop.gym",
    "ConfoundedGymEnv": "cil_torchrl.interop.gym",
    "make_view": "cil_torchrl.interop.gym",
    "ConfoundedVectorEnv": "cil_torchrl.interop.vector",
    "PCH": "cil_torchrl.interop.pch",
    "LEARNING_REGIMES": "cil_torchrl.interop.pch",
    "to_minari": "cil_torchrl.interop.minari",
    "from_minari": "cil_torchrl.interop.minari",
}


__getattr__ = lazy_getattr(__name__, _LAZY)


def __dir__() -> list[str]:
    return sorted(__all__)
