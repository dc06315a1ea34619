"""``N`` confounded envs in one learner view as a :class:`gymnasium.vector.VectorEnv`, stepped by
one batched TorchRL env.

``gymnasium.make_vec("cil_torchrl/<Name>-v0", num_envs=N, view=...)`` builds a
:class:`ConfoundedVectorEnv` (the ids' ``vector_entry_point``): one TorchRL env of
``batch_size=[N]`` (the vectorised torch traffic backend for the highway envs) inside one
:class:`~cil_torchrl.transforms.AdjustmentSetTransform`, so a step of all ``N`` envs is one
batched tensor step, not ``N`` Python steps as gymnasium's ``"sync"`` / ``"async"`` modes take
(those still work: ``vectorization_mode="sync"``).

Each sub-env's observations, rewards and ``info`` are the single env's
(:class:`~cil_torchrl.interop.gym.ConfoundedGymEnv`, same view, same ``include_mask``,
``info_keys`` and ``window``). Sub-envs reset on their own when their episode ends, in the same
step (gymnasium's ``AutoresetMode.SAME_STEP``): the returned observation of a finished sub-env is
the first of its next episode, and ``info["final_obs"]`` holds every sub-env's observation
before any reset, with ``info["_final_obs"]`` marking the finished ones. The ``N`` envs draw from
one SCM stream, seeded by ``reset(seed=s)``: the same seed repeats the same batch of episodes
(sub-env ``i`` is not the single env seeded ``s + i``, as it is in the ``"sync"`` mode).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from cil_torchrl.envs import make_env
from cil_torchrl.interop.gym import (
    FIT,
    INFO_KEYS,
    make_view,
    variable_space,
    view_features,
    view_space,
)

__all__ = ["ConfoundedVectorEnv"]


class ConfoundedVectorEnv(VectorEnv):
    """``num_envs`` envs of one name in one learner view, stepped as one batch (see the module
    docstring).

    Args:
        env: a command-line env name (``cil_torchrl.envs.ENVIRONMENTS``).
        num_envs: the batch size ``N >= 1``.
        view: ``"causal"`` or ``"naive"`` (:func:`~cil_torchrl.interop.gym.make_view`).
        include_mask: append the 0/1 mask to each observation.
        info_keys: extra ``info`` entries, a subset of ``("expert_action", "latent")``, each
            batched over the sub-envs.
        window: ``"fit"`` (compact, default), ``None`` (padded to the horizon) or an int.
        **env_kwargs: constructor arguments of the env (``horizon``, ``backend``, ``seed``, ...).

    Raises:
        ValueError: ``num_envs < 1``, an unknown view or info key, ``batch_size`` in the env
            arguments, or a causal view of an env without a π-backdoor set.

    Examples:
        >>> import gymnasium, numpy as np, cil_torchrl
        >>> venv = gymnasium.make_vec(
        ...     "cil_torchrl/Highway-v0", num_envs=8, view="causal", horizon=3
        ... )
        >>> obs, info = venv.reset(seed=0)
        >>> obs.shape, info
        ((8, 38), {})
        >>> obs, reward, terminated, truncated, info = venv.step(np.full(8, 3))
        >>> reward.shape, bool(truncated.any()), obs in venv.observation_space
        ((8,), False, True)
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        env: str,
        num_envs: int,
        view: str = "causal",
        *,
        include_mask: bool = True,
        info_keys: Sequence[str] = (),
        window: int | str | None = FIT,
        **env_kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if "batch_size" in env_kwargs:
            raise ValueError("the batch size of a vector env is num_envs, not batch_size")
        if view not in ("causal", "naive"):
            raise ValueError(f"a vector env shows 'causal' or 'naive', got {view!r}")
        unknown = sorted(set(info_keys) - set(INFO_KEYS))
        if unknown:
            raise ValueError(f"unknown info_keys {unknown}; choose from {INFO_KEYS}")
        base = make_env(env, batch_size=[num_envs], **env_kwargs)
        self.base_env = base
        self.view = make_view(base, view, window=window)
        self.torchrl_env = TransformedEnv(base, self.view)
        self.view_name = view
        self.num_envs = num_envs
        self.include_mask = bool(include_mask)
        self.info_keys = tuple(info_keys)
        self.single_observation_space = view_space(self.view, include_mask=self.include_mask)
        self.single_action_space = variable_space(base.action)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._td: TensorDictBase | None = None

    def _observation(self, td: TensorDictBase) -> np.ndarray:
        features = view_features(self.view, td, include_mask=self.include_mask)
        return features.detach().cpu().numpy().copy()

    def _info(self, td: TensorDictBase) -> dict[str, Any]:
        info: dict[str, Any] = {}
        if "expert_action" in self.info_keys:
            info["expert_action"] = td.get("expert_action").cpu().numpy().copy()
        if "latent" in self.info_keys:
            info["latent"] = {
                v.name: td.get(("latent", v.name)).cpu().numpy().copy()
                for v in self.base_env.variables
                if not v.observed
            }
        return info

    def _action(self, actions: Any) -> torch.Tensor:
        var, n = self.base_env.action, self.num_envs
        if var.kind == "discrete":
            value = np.asarray(actions)
            if value.shape != (n,) or not np.issubdtype(value.dtype, np.integer):
                raise ValueError(f"actions must be {n} integers in 0..{var.n - 1}, got {actions!r}")
            if value.min() < 0 or value.max() >= var.n:
                raise ValueError(f"actions must lie in 0..{var.n - 1}, got {value.tolist()}")
            return torch.as_tensor(value, dtype=torch.int64, device=self.base_env.device)
        value = np.asarray(actions, dtype=np.float32)
        shape = (n, *var.shape)
        if value.size != int(np.prod(shape)):
            raise ValueError(f"actions must have shape {shape}, got {value.shape}")
        return torch.as_tensor(value.reshape(shape), device=self.base_env.device)

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts a new episode in every sub-env; ``seed`` re-seeds the batch's SCM stream."""
        super().reset(seed=seed)
        if seed is not None:
            self.torchrl_env.set_seed(int(seed))
        self._td = self.torchrl_env.reset()
        return self._observation(self._td), self._info(self._td)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every sub-env; finished ones start their next episode in the same call.

        Raises:
            RuntimeError: the env was not reset.
            ValueError: actions outside the batched action space.
        """
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        td = self._td.set("action", self._action(actions))
        stepped, root = self.torchrl_env.step_and_maybe_reset(td)
        nxt = stepped.get("next")
        terminated = nxt.get("terminated").reshape(self.num_envs).cpu().numpy().copy()
        truncated = nxt.get("truncated").reshape(self.num_envs).cpu().numpy().copy()
        reward = nxt.get("reward").reshape(self.num_envs).double().cpu().numpy().copy()
        info = self._info(root)
        done = terminated | truncated
        if done.any():
            info["final_obs"], info["_final_obs"] = self._observation(nxt), done
        self._td = root
        return self._observation(root), reward, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        """Closes the TorchRL env (``close()`` calls it once)."""
        if not self.base_env.is_closed:
            self.base_env.close()
