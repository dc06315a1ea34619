"""A confounded env as a :class:`gymnasium.Env` that shows exactly one learner's view.

TorchRL's own ``register_gym`` exposes the whole TensorDict of a step, latent confounders and the
expert's action included. :class:`ConfoundedGymEnv` instead hands gymnasium users (SB3, CleanRL,
``imitation``) numpy observations holding exactly one view of the current step:

===============  ==============================================================================
view             observation
===============  ==============================================================================
``"causal"``     the π-backdoor view: :class:`~cil_torchrl.transforms.AdjustmentSetTransform`
                 over the sets the env's causal diagram identifies (a float ``Box``)
``"naive"``      every observed node before the action (``AdjustmentSetTransform.naive``)
``"expert"``     everything the SCM holds at this step: observed and latent nodes, the expert's
                 action and the step count (a ``Dict``); the only view with latents
===============  ==============================================================================

In the two learner views the ``Box`` is ``[observation, observation_mask]`` (the mask as 0/1
floats, ``2 F`` features), or only ``observation`` with ``include_mask=False``: the mask tells an
absent slot from a present zero, which matters for continuous nodes. Discrete features lie in
``[0, 1]`` (one-hot), bounded continuous ones in ``[-1, 1]``. The learner views are compact by
default (:func:`make_view`, ``window="fit"``): a view valid on a window of ``w`` steps has at
most ``w × F`` features whatever the horizon; ``window=None`` pads to the horizon instead.

The reward is the env's per-step reward as a float. The ``info`` policy: a learner view's
``info`` is empty by default, so nothing the learner is denied reaches code that reads ``info``;
``info_keys`` switches entries on for analysis: ``"expert_action"`` (what the expert would do at
the returned observation) and ``"latent"`` (the latent nodes of the returned step). Every
mechanism is the TorchRL env's: the gymnasium class only converts between numpy and TensorDicts.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from cil_torchrl.envs import ConfoundedEnv, Variable, make_env
from cil_torchrl.transforms import AdjustmentSetTransform

__all__ = [
    "FIT",
    "INFO_KEYS",
    "VIEWS",
    "ConfoundedGymEnv",
    "make_view",
    "no_view_message",
    "variable_space",
    "view_features",
    "view_space",
]

#: the views a :class:`ConfoundedGymEnv` can show
VIEWS = ("causal", "naive", "expert")

#: the extra ``info`` entries one may ask for
INFO_KEYS = ("expert_action", "latent")

#: gymnasium view -> the ``view`` argument of the highway envs' ``render``
_RENDER_VIEW = {"causal": "imitator", "naive": "imitator", "expert": "expert"}


#: ``window`` of a learner view: the shortest window holding the minimal valid sets
FIT = "fit"


def make_view(
    env: ConfoundedEnv, view: str, *, window: int | str | None = FIT
) -> AdjustmentSetTransform:
    """The :class:`~cil_torchrl.transforms.AdjustmentSetTransform` of a learner view of ``env``.

    By default (``window="fit"``) the view is compact and exact, as ``cil-torchrl experiment``
    builds it: the causal view holds the identified sets reduced to minimal valid ones, laid out
    by lag over the shortest window ``w`` that holds them, so it has at most ``w × F`` features
    whatever the horizon; the naive view has every observed node over the same ``w`` steps (the
    whole history where the env has no causal view). ``window=None`` is the exact layout by
    absolute time, padded to the horizon (the identification result's own sets): the TorchRL
    layout where one network serves every step. An int ``k`` keeps the last ``k`` steps (refused
    for the causal view unless still a valid π-backdoor).

    Args:
        env: the confounded env.
        view: ``"causal"`` (the π-backdoor sets of ``env.causal_diagram()``) or ``"naive"``
            (every observed node before each action).
        window: ``"fit"`` (default), ``None`` or an int ``k >= 1`` (see above).

    Raises:
        ValueError: an unknown view, or ``"causal"`` on an env with no π-backdoor set (the
            first line gives the reason and the fix; the open path follows).

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> env = HighwayEnv(horizon=20, backend="torch", seed=0, brake_light="exogenous")
        >>> causal, naive = make_view(env, "causal"), make_view(env, "naive")
        >>> causal.window, causal.observation_size, naive.observation_size
        (2, 19, 29)
        >>> sorted({s.variable for s in naive.slots} - {s.variable for s in causal.slots})
        ['W']
        >>> make_view(env, "causal", window=None).observation_size  # padded to the horizon
        295
    """
    from cil_torchrl.pipeline.views import build_views

    if view not in ("causal", "naive"):
        raise ValueError(f"a learner view is 'causal' or 'naive', got {view!r}")
    if view == "naive" and window != FIT:
        return AdjustmentSetTransform.naive(env, window=window)
    result = env.identify()
    if not result.imitable:
        if view == "naive":
            return AdjustmentSetTransform.naive(env)
        raise ValueError(no_view_message(env, result.reason))
    if window == FIT:
        return build_views(env, result)[view]
    return AdjustmentSetTransform.from_env(env, result.z_sets, window=window)


def no_view_message(env: ConfoundedEnv, reason: str) -> str:
    """The error of a causal view asked of an env without a π-backdoor set: a first line under
    200 characters with the reason and the fix, then ``reason`` (the open path) and the other
    routes.

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> env = HighwayEnv(horizon=2, backend="torch", seed=0)
        >>> first = no_view_message(env, "X0: an open path").splitlines()[0]
        >>> len(first) < 200, "brake_light='exogenous'" in first, "bounds highway" in first
        (True, True, True)
    """
    from cil_torchrl.envs import ENVIRONMENTS

    cls = type(env).__name__
    name = next((n for n, c in ENVIRONMENTS.items() if c == cls), "<env>")
    bounds = f"see `cil-torchrl bounds {name}` for bounds and a robust imitator"
    if getattr(env, "brake_light", None) == "physical":
        from cil_torchrl.interop.registration import gym_id

        first = (
            f"{cls} has no π-backdoor set with brake_light='physical': use "
            f"brake_light='exogenous' ({gym_id(name)}) or {bounds}"
        )
    else:
        first = f"{cls} has no π-backdoor set: {bounds}"
    return (
        f"{first}\nwhy: {reason}\nother routes: view='naive' (biased), view='expert', or the "
        "surrogate route (cil_torchrl.identify.find_imitation_surrogate)"
    )


def view_features(
    view: AdjustmentSetTransform, tensordict: TensorDictBase, *, include_mask: bool = True
) -> torch.Tensor:
    """The learner-view features of a TensorDict the ``view`` has written: ``[..., F]`` or ``[...,
    2F]``.

    The gymnasium observation of a learner view: ``observation`` followed, when ``include_mask``,
    by ``observation_mask`` as 0/1 floats. Works on one step (the online env) and on whole
    episodes ``view(episodes)`` alike, so offline expert data and the live env agree bit for bit.

    Examples:
        >>> from cil_torchrl.envs import SingleStepHighwayEnv
        >>> env = SingleStepHighwayEnv(batch_size=[2], backend="torch", seed=0)
        >>> view = make_view(env, "causal")
        >>> episodes = env.rollout(1, env.expert_policy())
        >>> view_features(view, view(episodes)).shape
        torch.Size([2, 1, 2])
    """
    parts = [tensordict.get(view.out_keys[0]).to(torch.float32)]
    if include_mask:
        parts.append(tensordict.get(view.out_keys[1]).to(torch.float32))
    return torch.cat(parts, -1)


def variable_space(var: Variable) -> spaces.Space:
    """The gymnasium space of one SCM variable's value (as the ``"expert"`` view holds it).

    Examples:
        >>> from cil_torchrl.variables import Variable
        >>> variable_space(Variable("L", "discrete", observed=True, n=4))
        Discrete(4)
        >>> variable_space(Variable("C", "continuous", observed=True, low=-1.0, high=1.0))
        Box(-1.0, 1.0, (), float32)
    """
    if var.kind == "discrete":
        return spaces.Discrete(var.n)
    low = -np.inf if var.low is None else var.low
    high = np.inf if var.high is None else var.high
    return spaces.Box(low, high, shape=tuple(var.shape), dtype=np.float32)


def _to_numpy(var: Variable, value: torch.Tensor) -> Any:
    if var.kind == "discrete":
        return np.int64(value.item())
    return value.detach().cpu().numpy().astype(np.float32).reshape(var.shape)


def view_space(view: AdjustmentSetTransform, *, include_mask: bool = True) -> spaces.Box:
    """The ``Box`` of :func:`view_features`: ``[0, 1]`` for one-hot and mask features, ``[-1, 1]``
    for bounded continuous ones, unbounded otherwise (the encoding of
    ``transforms._layout.encode``).

    Examples:
        >>> from cil_torchrl.envs import SingleStepHighwayEnv
        >>> view_space(make_view(SingleStepHighwayEnv(backend="torch", seed=0), "causal"))
        Box([-1.  0.], 1.0, (2,), float32)
    """
    low, high = [], []
    for block in view.layout.blocks:
        var = block.variable
        if var.kind == "discrete":
            lo, hi = 0.0, 1.0
        elif var.low is not None and var.high is not None:
            lo, hi = -1.0, 1.0
        else:
            lo, hi = -np.inf, np.inf
        low.append(np.full(block.size, lo, dtype=np.float32))
        high.append(np.full(block.size, hi, dtype=np.float32))
    if include_mask:
        low.append(np.zeros(view.observation_size, dtype=np.float32))
        high.append(np.ones(view.observation_size, dtype=np.float32))
    empty = np.zeros(0, dtype=np.float32)
    return spaces.Box(
        np.concatenate([empty, *low]), np.concatenate([empty, *high]), dtype=np.float32
    )


class ConfoundedGymEnv(gymnasium.Env):
    """One confounded env in one view, with gymnasium's API (see the module docstring).

    Usually built by ``gymnasium.make("cil_torchrl/<Name>-v0", view=..., **env_kwargs)``, which
    passes the id's regime (``gymnasium.spec(id).kwargs``) as ``env_kwargs``.

    Args:
        env: a command-line env name (``cil_torchrl.envs.ENVIRONMENTS``) or an unbatched
            :class:`~cil_torchrl.envs.ConfoundedEnv`.
        view: ``"causal"``, ``"naive"``, ``"expert"``, or an
            :class:`~cil_torchrl.transforms.AdjustmentSetTransform` of your own.
        include_mask: learner views: append the 0/1 mask to the observation.
        info_keys: extra ``info`` entries, a subset of ``("expert_action", "latent")``.
        window: learner views: ``"fit"`` (default: compact, the shortest window holding the
            minimal valid sets, independent of the horizon), ``None`` (exact, padded to the
            horizon) or a window length (see :func:`make_view`).
        render_mode: ``None`` or ``"rgb_array"`` (the env's own frame with the SCM overlays; the
            learner views hide the brake light).
        **env_kwargs: constructor arguments of the env (``horizon``, ``backend``, ``seed``, ...).

    Raises:
        ValueError: an unknown view or info key, a batched env, env arguments given with an
            env instance, a view built for another horizon, or a causal view of an env without
            a π-backdoor set.
        TypeError: ``env`` is neither a name nor a :class:`~cil_torchrl.envs.ConfoundedEnv`.

    Examples:
        >>> import gymnasium, cil_torchrl
        >>> env = gymnasium.make("cil_torchrl/Highway-v0", view="causal", horizon=3)
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, obs.dtype, info  # a 2-step window, whatever the horizon
        ((38,), dtype('float32'), {})
        >>> obs, reward, terminated, truncated, info = env.step(3)
        >>> type(reward), obs in env.observation_space
        (<class 'float'>, True)
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(
        self,
        env: str | ConfoundedEnv,
        view: str | AdjustmentSetTransform = "causal",
        *,
        include_mask: bool = True,
        info_keys: Sequence[str] = (),
        window: int | str | None = FIT,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        if isinstance(env, str):
            if "batch_size" in env_kwargs:
                raise ValueError(
                    "a gymnasium env is unbatched; use gymnasium.make_vec for several envs"
                )
            env = make_env(env, **env_kwargs)
        elif env_kwargs:
            raise ValueError(f"env arguments {sorted(env_kwargs)} given with an env instance")
        if not isinstance(env, ConfoundedEnv):
            raise TypeError(f"env must be an env name or a ConfoundedEnv, got {type(env).__name__}")
        if env.batch_size != torch.Size([]):
            raise ValueError(
                f"a gymnasium env is unbatched, got batch_size={tuple(env.batch_size)}"
            )
        unknown = sorted(set(info_keys) - set(INFO_KEYS))
        if unknown:
            raise ValueError(f"unknown info_keys {unknown}; choose from {INFO_KEYS}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got "
                f"{render_mode!r}"
            )
        if isinstance(view, AdjustmentSetTransform):
            self.view_name, transform = "custom", view
        elif view == "expert":
            self.view_name, transform = "expert", None
        elif view in VIEWS:
            self.view_name, transform = view, make_view(env, view, window=window)
        else:
            raise ValueError(
                f"view must be one of {VIEWS} or an AdjustmentSetTransform, got {view!r}"
            )
        if transform is not None and transform.horizon != env.horizon:
            raise ValueError(
                f"the view is built for horizon {transform.horizon}, the env has horizon "
                f"{env.horizon}"
            )
        self.base_env = env
        self.view = transform
        self.torchrl_env = env if transform is None else TransformedEnv(env, transform)
        self.include_mask = bool(include_mask)
        self.info_keys = tuple(info_keys)
        self.render_mode = render_mode
        self.action_space = variable_space(env.action)
        self.observation_space = self._observation_space()
        self._td: TensorDictBase | None = None
        self._done = True

    # ------------------------------------------------------------------ spaces
    def _observation_space(self) -> spaces.Space:
        if self.view is None:
            return self.expert_space
        return view_space(self.view, include_mask=self.include_mask)

    # ------------------------------------------------------------------ conversion
    def _observation(self, td: TensorDictBase) -> Any:
        if self.view is None:
            return self._expert_observation(td)
        return (
            view_features(self.view, td, include_mask=self.include_mask)
            .detach()
            .cpu()
            .numpy()
            .copy()
        )

    def _expert_observation(self, td: TensorDictBase) -> dict[str, Any]:
        env = self.base_env
        return {
            "observed": {
                v.name: _to_numpy(v, td.get(("observed", v.name)))
                for v in env.variables
                if v.observed
            },
            "latent": {
                v.name: _to_numpy(v, td.get(("latent", v.name)))
                for v in env.variables
                if not v.observed
            },
            "expert_action": _to_numpy(env.action, td.get("expert_action")),
            "step_count": np.int64(td.get("step_count").item()),
        }

    def _info(self, td: TensorDictBase) -> dict[str, Any]:
        env, info = self.base_env, {}
        if "expert_action" in self.info_keys:
            info["expert_action"] = _to_numpy(env.action, td.get("expert_action"))
        if "latent" in self.info_keys:
            info["latent"] = {
                v.name: _to_numpy(v, td.get(("latent", v.name)))
                for v in env.variables
                if not v.observed
            }
        return info

    def _action(self, action: Any) -> torch.Tensor:
        var = self.base_env.action
        if var.kind == "discrete":
            value = np.asarray(action)
            if value.shape != () or not np.issubdtype(value.dtype, np.integer):
                raise ValueError(
                    f"a {var.name} action must be one integer in 0..{var.n - 1}, got {action!r}"
                )
            return torch.tensor(int(value), dtype=torch.int64, device=self.base_env.device)
        value = np.asarray(action, dtype=np.float32)
        if value.size != int(np.prod(var.shape)):
            raise ValueError(
                f"a {var.name} action must have shape {tuple(var.shape)}, got {value.shape}"
            )
        return torch.as_tensor(value.reshape(var.shape), device=self.base_env.device)

    # ------------------------------------------------------------------ the whole step
    @property
    def expert_space(self) -> spaces.Dict:
        """The space of the ``"expert"`` view: observed and latent nodes, expert action, step."""
        env = self.base_env
        return spaces.Dict(
            {
                "observed": spaces.Dict(
                    {v.name: variable_space(v) for v in env.variables if v.observed}
                ),
                "latent": spaces.Dict(
                    {v.name: variable_space(v) for v in env.variables if not v.observed}
                ),
                "expert_action": variable_space(env.action),
                "step_count": spaces.Discrete(env.horizon + 1),
            }
        )

    @property
    def current(self) -> TensorDictBase:
        """The TorchRL TensorDict of the current step (every node, latents included)."""
        if self._td is None:
            raise RuntimeError("call reset() first")
        return self._td

    def observation(self) -> Any:
        """The current step in this env's view (what ``reset`` / ``step`` last returned)."""
        return self._observation(self.current)

    def expert_observation(self) -> dict[str, Any]:
        """The current step in the ``"expert"`` view (what the expert's rule may read), whatever
        the env's own view is."""
        return self._expert_observation(self.current)

    def expert_action(self) -> Any:
        """What the expert does at the current step (its natural action), as a gymnasium action."""
        return _to_numpy(self.base_env.action, self.current.get("expert_action"))

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[Any, dict]:
        """Starts an episode; ``seed`` re-seeds the env's SCM stream (exactly reproducible)."""
        super().reset(seed=seed)
        if seed is not None:
            self.torchrl_env.set_seed(int(seed))
        self._td = self.torchrl_env.reset()
        self._done = False
        return self._observation(self._td), self._info(self._td)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        """Applies ``action``; returns ``(observation, reward, terminated, truncated, info)``.

        Raises:
            RuntimeError: the env was not reset, or the episode is over.
            ValueError: an action outside the action space.
        """
        if self._td is None or self._done:
            raise RuntimeError("the episode is over (or never started): call reset() before step()")
        td = self._td.clone(False).set("action", self._action(action))
        nxt = self.torchrl_env.step(td).get("next")
        self._td = nxt
        terminated = bool(nxt.get("terminated").item())
        truncated = bool(nxt.get("truncated").item())
        self._done = terminated or truncated
        reward = float(nxt.get("reward").item())
        return self._observation(nxt), reward, terminated, truncated, self._info(nxt)

    def render(self) -> np.ndarray | None:
        """The env's ``rgb_array`` frame (``None`` when ``render_mode`` is ``None``)."""
        if self.render_mode is None:
            return None
        if self._td is None:
            raise RuntimeError("call reset() before render()")
        kwargs = {}
        if "view" in inspect.signature(self.base_env.render).parameters:
            kwargs["view"] = _RENDER_VIEW.get(self.view_name, "imitator")
        return self.base_env.render(**kwargs)

    def close(self) -> None:
        """Closes the TorchRL env (calling it twice is allowed)."""
        if not self.base_env.is_closed:
            self.base_env.close()
        super().close()
