"""Behavioural-cloning actors: TorchRL ``ProbabilisticActor``\\ s over a masked view.

An imitator fits ``P(x_t | z_t)`` and, by default, *samples* from it: the π-backdoor guarantee
holds for the conditional distribution, not for its argmax. ``deterministic=True`` makes the
actor take the mode (argmax for categorical actions, the location for Gaussians) when no
exploration context is set; an explicit ``set_exploration_type(...)`` context (collectors set
one) takes precedence, as everywhere in TorchRL.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict.nn import InteractionType, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor, TanhNormal

from cil_torchrl.envs.common import Variable
from cil_torchrl.policies.networks import ImitatorNetwork

__all__ = ["make_bc_actor", "GaussianHead", "DEFAULT_IN_KEYS"]

#: what an imitator reads: the transform's outputs and the env's step counter
DEFAULT_IN_KEYS: tuple[NestedKey, ...] = ("observation", "observation_mask", "step_count")

Distribution = Literal["categorical", "normal", "tanh_normal"]


class GaussianHead(nn.Module):
    """Wraps a network emitting ``[..., 2 d]`` into ``(loc, scale)`` shaped ``[..., *event_shape]``.

    ``scale = softplus(raw) + min_scale`` starts near 1 for a zero ``raw``.

    Examples:
        >>> import torch
        >>> head = GaussianHead(torch.nn.Linear(3, 2), event_shape=())
        >>> loc, scale = head(torch.zeros(4, 3))
        >>> loc.shape, bool((scale > 0).all())
        (torch.Size([4]), True)
    """

    def __init__(self, net: nn.Module, event_shape: Sequence[int], min_scale: float = 1e-4) -> None:
        super().__init__()
        self.net, self.event_shape, self.min_scale = net, tuple(event_shape), min_scale
        self._bias = math.log(math.expm1(1.0))

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw = self.net(*inputs).chunk(2, -1)
        scale = nn.functional.softplus(raw + self._bias) + self.min_scale
        shape = (*loc.shape[:-1], *self.event_shape)
        return loc.reshape(shape), scale.reshape(shape)


def make_bc_actor(
    observation_size: int,
    action: Variable,
    horizon: int,
    *,
    shared: bool = True,
    hidden: Sequence[int] = (128, 128),
    time_embedding: int = 16,
    distribution: Distribution | None = None,
    deterministic: bool = False,
    in_keys: Sequence[NestedKey] = DEFAULT_IN_KEYS,
) -> ProbabilisticActor:
    """A BC imitator for ``action`` reading ``(observation, observation_mask, step_count)``.

    Args:
        observation_size: ``F`` of the :class:`~cil_torchrl.transforms.AdjustmentSetTransform`.
        action: the env's action variable (discrete: categorical; continuous: Gaussian).
        horizon: decisions per episode.
        shared: one network with a time embedding (``True``) or one head per step.
        hidden: hidden layer widths.
        time_embedding: width of the shared network's step embedding (0: stationary).
        distribution: ``"categorical"`` (discrete actions, the default for them),
            ``"normal"`` (continuous default; samples are clipped to the action bounds) or
            ``"tanh_normal"`` (continuous with bounds; squashed into them, exact likelihood).
        deterministic: take the mode instead of sampling when no exploration context is set.
        in_keys: the three keys read, in the order (observation, mask, step count).

    Returns:
        A ``ProbabilisticActor`` writing ``"action"`` (and ``"logits"`` or ``"loc"``/``"scale"``).

    Raises:
        ValueError: unsupported action shape or distribution, or bad sizes.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.envs import Variable
        >>> actor = make_bc_actor(6, Variable("X", "discrete", observed=True, n=3), horizon=4)
        >>> td = TensorDict({"observation": torch.zeros(5, 6), "observation_mask": torch.ones(5, 6, dtype=torch.bool),
        ...                  "step_count": torch.zeros(5, 1, dtype=torch.int64)}, [5])
        >>> actor(td)["action"].shape
        torch.Size([5])
    """
    if not isinstance(action, Variable):
        raise ValueError(f"action must be a Variable, got {type(action).__name__}")
    in_keys = list(in_keys)
    if len(in_keys) != 3:
        raise ValueError(f"in_keys must name (observation, mask, step count), got {in_keys}")
    net_kwargs = {"shared": shared, "hidden": hidden, "time_embedding": time_embedding}
    if action.kind == "discrete":
        if distribution not in (None, "categorical"):
            raise ValueError(f"a discrete action needs distribution='categorical', got {distribution!r}")
        if action.shape != ():
            raise ValueError(f"discrete actions must be scalars, got shape {action.shape}")
        net = ImitatorNetwork(observation_size, action.n, horizon, **net_kwargs)
        module = TensorDictModule(net, in_keys=in_keys, out_keys=["logits"])
        dist_keys, dist_class, dist_kwargs, safe = ["logits"], torch.distributions.Categorical, {}, False
    else:
        distribution = distribution or "normal"
        if len(action.shape) > 1:
            raise ValueError(f"continuous actions must be scalars or vectors, got shape {action.shape}")
        bounded = action.low is not None and action.high is not None
        width = action.shape[0] if action.shape else 1
        net = GaussianHead(ImitatorNetwork(observation_size, 2 * width, horizon, **net_kwargs), action.shape)
        module = TensorDictModule(net, in_keys=in_keys, out_keys=["loc", "scale"])
        dist_keys = ["loc", "scale"]
        if distribution == "normal":
            dist_class, dist_kwargs, safe = IndependentNormal, {"event_dim": len(action.shape)}, bounded
        elif distribution == "tanh_normal":
            if not bounded:
                raise ValueError(f"distribution='tanh_normal' needs a bounded action; {action.name!r} has no low/high")
            dist_class, safe = TanhNormal, False
            dist_kwargs = {"low": action.low, "high": action.high, "event_dims": len(action.shape)}
        else:
            raise ValueError(f"a continuous action needs distribution 'normal' or 'tanh_normal', got {distribution!r}")
    return ProbabilisticActor(
        module,
        in_keys=dist_keys,
        out_keys=["action"],
        spec=action.spec(torch.Size([])),
        safe=safe,
        distribution_class=dist_class,
        distribution_kwargs=dist_kwargs,
        default_interaction_type=InteractionType.DETERMINISTIC if deterministic else InteractionType.RANDOM,
    )
