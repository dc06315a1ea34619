"""Behavioural-cloning actors: TorchRL ``ProbabilisticActor``\\ s over a masked view.

An imitator fits ``P(x_t | z_t)`` and, by default, *samples* from it: the π-backdoor guarantee
holds for the conditional distribution, not for its argmax. ``deterministic=True`` makes the
actor take the mode (argmax for categorical actions, the location for Gaussians) when no
exploration context is set; an explicit ``set_exploration_type(...)`` context (collectors set
one) takes precedence, as everywhere in TorchRL.

Continuous actions get a Gaussian by default. When the expert's action given the view is
multimodal — the causal imitator's ``P(x | Z)`` averages the expert's rule over a hidden cue, a
mixture by construction — ``distribution="mixture"`` fits a mixture of Gaussians instead
(:class:`GaussianMixture`), so that sampling from the fit is sampling from that conditional.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Literal, get_args

import torch
from tensordict.nn import InteractionType, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor, TanhNormal

from cil_torchrl.policies.networks import ImitatorNetwork
from cil_torchrl.transforms import VIEW_KEYS, ViewKeys
from cil_torchrl.variables import Variable

__all__ = [
    "DISTRIBUTIONS",
    "make_bc_actor",
    "GaussianHead",
    "MixtureHead",
    "GaussianMixture",
    "MIXTURE_COMPONENTS",
    "ActionHead",
    "action_head",
    "probabilistic_actor",
]

Distribution = Literal["categorical", "normal", "tanh_normal", "mixture"]
#: the names :func:`action_head` takes
DISTRIBUTIONS: tuple[str, ...] = get_args(Distribution)

#: components of ``distribution="mixture"`` unless asked otherwise
MIXTURE_COMPONENTS = 5

_SCALE_BIAS = math.log(math.expm1(1.0))


def _positive_scale(raw: torch.Tensor, min_scale: float) -> torch.Tensor:
    """``softplus(raw + b) + min_scale``, with ``b`` such that a zero ``raw`` gives about 1."""
    return nn.functional.softplus(raw + _SCALE_BIAS) + min_scale


def _check_components(components: int) -> None:
    if isinstance(components, bool) or not isinstance(components, int) or components < 1:
        raise ValueError(f"components must be an integer >= 1, got {components!r}")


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

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw = self.net(*inputs).chunk(2, -1)
        scale = _positive_scale(raw, self.min_scale)
        shape = (*loc.shape[:-1], *self.event_shape)
        return loc.reshape(shape), scale.reshape(shape)


class MixtureHead(nn.Module):
    """Wraps a network emitting ``[..., K (1 + 2 d)]`` into a ``K``-component mixture's
    ``(mix_logits, loc, scale)``: ``[..., K]``, ``[..., K, *event_shape]`` twice.

    Scales as in :class:`GaussianHead`.

    Examples:
        >>> import torch
        >>> head = MixtureHead(torch.nn.Linear(3, 3 * (1 + 2)), event_shape=(), components=3)
        >>> logits, loc, scale = head(torch.zeros(4, 3))
        >>> logits.shape, loc.shape, bool((scale > 0).all())
        (torch.Size([4, 3]), torch.Size([4, 3]), True)
    """

    def __init__(
        self,
        net: nn.Module,
        event_shape: Sequence[int],
        components: int,
        min_scale: float = 1e-4,
    ) -> None:
        super().__init__()
        _check_components(components)
        self.net, self.event_shape, self.components = net, tuple(event_shape), components
        self.min_scale = min_scale

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        out = self.net(*inputs)
        k = self.components
        logits, rest = out[..., :k], out[..., k:].unflatten(-1, (k, -1))
        loc, raw = rest.chunk(2, -1)
        scale = _positive_scale(raw, self.min_scale)
        shape = (*loc.shape[:-1], *self.event_shape)
        return logits, loc.reshape(shape), scale.reshape(shape)


class GaussianMixture(torch.distributions.MixtureSameFamily):
    """A mixture of diagonal Gaussians with ``mix_logits [..., K]`` and ``loc``, ``scale``
    ``[..., K, *event]``: the ``distribution="mixture"`` head of a continuous BC actor.

    ``deterministic_sample`` (TorchRL's deterministic action) is the mean of the most probable
    component: a mode of a well-separated mixture, where the mixture's mean can fall between
    its modes on an action no mode would take.

    Args:
        mix_logits: unnormalised log-weights of the components.
        loc, scale: each component's mean and standard deviation.
        event_dim: the action's dimensions (0: a scalar action).

    Examples:
        >>> import torch
        >>> dist = GaussianMixture(
        ...     torch.tensor([0.0, 2.0]), torch.tensor([-1.0, 1.0]), torch.tensor([0.1, 0.1])
        ... )
        >>> dist.deterministic_sample
        tensor(1.)
        >>> round(float(dist.mean), 3)
        0.762
    """

    def __init__(
        self,
        mix_logits: torch.Tensor,
        loc: torch.Tensor,
        scale: torch.Tensor,
        event_dim: int = 0,
    ) -> None:
        component = torch.distributions.Independent(
            torch.distributions.Normal(loc, scale, validate_args=False), event_dim
        )
        super().__init__(
            torch.distributions.Categorical(logits=mix_logits, validate_args=False),
            component,
            validate_args=False,
        )

    @property
    def deterministic_sample(self) -> torch.Tensor:
        best = self.mixture_distribution.logits.argmax(-1)
        loc = self.component_distribution.mean  # [..., K, *event]
        event = self.event_shape
        index = best.reshape(*best.shape, 1, *([1] * len(event))).expand(*best.shape, 1, *event)
        return loc.gather(best.dim(), index).squeeze(best.dim())

    @property
    def mode(self) -> torch.Tensor:
        return self.deterministic_sample


def make_bc_actor(
    observation_size: int,
    action: Variable,
    horizon: int,
    *,
    shared: bool = True,
    hidden: Sequence[int] = (128, 128),
    time_embedding: int = 16,
    distribution: Distribution | None = None,
    components: int = MIXTURE_COMPONENTS,
    deterministic: bool = False,
    keys: ViewKeys = VIEW_KEYS,
    allow_empty_view: bool = False,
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
            ``"tanh_normal"`` (continuous with bounds; squashed into them, exact likelihood) or
            ``"mixture"`` (continuous: a mixture of ``components`` Gaussians, for a multimodal
            expert; samples are clipped to the action bounds).
        components: the mixture's components (``distribution="mixture"`` only).
        deterministic: take the mode instead of sampling when no exploration context is set.
        keys: the view's keys (``transform.keys``): the actor reads
            ``keys.network_inputs`` and writes ``keys.action``.
        allow_empty_view: accept ``observation_size=0``, an imitator of ``P(x_t)`` per step
            that reads no input. Only right when the empty conditioning sets are themselves
            valid (an imitable result whose every ``Z`` set is empty).

    Returns:
        A ``ProbabilisticActor`` writing ``"action"`` and its distribution's parameters
        (``"logits"``; ``"loc"``, ``"scale"``; or ``"mix_logits"``, ``"loc"``, ``"scale"``).

    Raises:
        ValueError: unsupported action shape or distribution, or bad sizes; in particular
            ``observation_size=0`` without ``allow_empty_view`` (an empty view: the actor would
            ignore every input, as after building a view from the empty ``z_sets`` of a
            non-imitable result).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> actor = make_bc_actor(6, Variable("X", "discrete", observed=True, n=3), horizon=4)
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.zeros(5, 6),
        ...         "observation_mask": torch.ones(5, 6, dtype=torch.bool),
        ...         "step_count": torch.zeros(5, 1, dtype=torch.int64),
        ...     },
        ...     [5],
        ... )
        >>> actor(td)["action"].shape
        torch.Size([5])
    """
    if (
        isinstance(observation_size, bool)
        or not isinstance(observation_size, int)
        or observation_size < 0
    ):
        raise ValueError(
            f"observation_size must be a non-negative integer, got {observation_size!r}"
        )
    if observation_size == 0 and not allow_empty_view:
        raise ValueError(
            "observation_size=0: the view has no features, so the imitator would ignore every "
            "input. This is what AdjustmentSetTransform.from_env builds from the empty z_sets "
            "of a non-imitable ImitationResult (e.g. the default HighwayEnv, "
            "brake_light='physical', where an open backdoor path through the brake light "
            "remains): check result.imitable and result.reason, and use brake_light='exogenous' "
            "or the surrogate route (cil_torchrl.identify.find_imitation_surrogate) instead. If "
            "the empty sets are valid (an imitable result whose every Z set is empty), pass "
            "allow_empty_view=True"
        )
    head = action_head(action, distribution, components)
    net = ImitatorNetwork(
        observation_size,
        head.out_features,
        horizon,
        shared=shared,
        hidden=hidden,
        time_embedding=time_embedding,
    )
    return probabilistic_actor(
        TensorDictModule(
            head.wrap(net), in_keys=list(keys.network_inputs), out_keys=head.dist_keys
        ),
        action,
        head,
        deterministic,
        keys.action,
    )


@dataclasses.dataclass(frozen=True)
class ActionHead:
    """How a network's output becomes an action distribution (see :func:`action_head`).

    Attributes:
        out_features: width of the network's output (logits, or ``2 d`` Gaussian parameters).
        dist_keys: the distribution's parameter keys (``["logits"]`` or ``["loc", "scale"]``).
        event_shape: ``None`` for logits, else the action's shape (wrap the net in
            :class:`GaussianHead`).
        dist_class, dist_kwargs: the distribution of :class:`~torchrl.modules.ProbabilisticActor`.
        safe: project samples onto the action spec (clipping a ``"normal"`` to its bounds).
        components: mixture components (``0``: not a mixture).

    Examples:
        >>> head = action_head(Variable("X", "discrete", observed=True, n=3))
        >>> head.out_features, head.dist_keys, head.event_shape
        (3, ['logits'], None)
    """

    out_features: int
    dist_keys: list[str]
    event_shape: tuple[int, ...] | None
    dist_class: type
    dist_kwargs: dict
    safe: bool
    components: int = 0

    def wrap(self, net: nn.Module) -> nn.Module:
        """``net`` (emitting ``out_features``) emitting this head's ``dist_keys`` instead."""
        if self.event_shape is None:
            return net
        if self.components:
            return MixtureHead(net, self.event_shape, self.components)
        return GaussianHead(net, self.event_shape)


def action_head(
    action: Variable,
    distribution: Distribution | None = None,
    components: int = MIXTURE_COMPONENTS,
) -> ActionHead:
    """The output head of a BC actor for ``action``: categorical, normal, tanh-normal or a
    mixture of ``components`` Gaussians (``"mixture"``; its samples are clipped to the bounds).

    Raises:
        ValueError: unsupported action shape or distribution.

    Examples:
        >>> from cil_torchrl.variables import Variable
        >>> action_head(Variable("X", "discrete", observed=True, n=5)).out_features
        5
        >>> action_head(Variable("A", "continuous", observed=True, low=-1.0, high=1.0)).dist_keys
        ['loc', 'scale']
        >>> action_head(Variable("A", "continuous", observed=True), "mixture", 3).out_features
        9
    """
    if not isinstance(action, Variable):
        raise ValueError(f"action must be a Variable, got {type(action).__name__}")
    if action.kind == "discrete":
        if distribution not in (None, "categorical"):
            raise ValueError(
                f"a discrete action needs distribution='categorical', got {distribution!r}"
            )
        if action.shape != ():
            raise ValueError(f"discrete actions must be scalars, got shape {action.shape}")
        return ActionHead(action.n, ["logits"], None, torch.distributions.Categorical, {}, False)
    distribution = distribution or "normal"
    if len(action.shape) > 1:
        raise ValueError(f"continuous actions must be scalars or vectors, got shape {action.shape}")
    bounded = action.low is not None and action.high is not None
    width = action.shape[0] if action.shape else 1
    keys, shape = ["loc", "scale"], tuple(action.shape)
    if distribution == "normal":
        return ActionHead(
            2 * width, keys, shape, IndependentNormal, {"event_dim": len(shape)}, bounded
        )
    if distribution == "tanh_normal":
        if not bounded:
            raise ValueError(
                f"distribution='tanh_normal' needs a bounded action; {action.name!r} has no "
                "low/high"
            )
        kwargs = {"low": action.low, "high": action.high, "event_dims": len(shape)}
        return ActionHead(2 * width, keys, shape, TanhNormal, kwargs, False)
    if distribution == "mixture":
        _check_components(components)
        return ActionHead(
            components * (1 + 2 * width),
            ["mix_logits", *keys],
            shape,
            GaussianMixture,
            {"event_dim": len(shape)},
            bounded,
            components,
        )
    raise ValueError(
        "a continuous action needs distribution 'normal', 'tanh_normal' or 'mixture', got "
        f"{distribution!r}"
    )


def probabilistic_actor(
    module,
    action: Variable | None,
    head: ActionHead,
    deterministic: bool = False,
    action_key: NestedKey = VIEW_KEYS.action,
    *,
    spec=None,
    return_log_prob: bool = False,
) -> ProbabilisticActor:
    """The one actor factory: wraps ``module`` (writing ``head.dist_keys``) into a
    ``ProbabilisticActor`` writing ``action_key``.

    Every actor of the package is built here, whatever its network: the BC imitators (MLP and
    sequence), and the TorchRL baselines' policies (which add ``"action_log_prob"`` for PPO).

    Args:
        module: a TensorDict module writing ``head.dist_keys``.
        action: the env's action variable (its spec is the actor's), or ``None`` with ``spec``.
        head: the distribution (:func:`action_head`, or a baseline's own :class:`ActionHead`).
        deterministic: take the mode when no exploration context is set (default: sample).
        action_key: where the action goes.
        spec: the action spec (default: ``action.spec()``).
        return_log_prob: also write ``"action_log_prob"`` (on-policy training).

    Examples:
        >>> import torch
        >>> from tensordict.nn import TensorDictModule
        >>> head = ActionHead(3, ["logits"], None, torch.distributions.Categorical, {}, False)
        >>> actor = probabilistic_actor(
        ...     TensorDictModule(torch.nn.Linear(2, 3), ["x"], ["logits"]),
        ...     Variable("X", "discrete", observed=True, n=3),
        ...     head,
        ...     return_log_prob=True,
        ... )
        >>> from tensordict import TensorDict
        >>> sorted(actor(TensorDict({"x": torch.zeros(4, 2)}, [4])).keys())
        ['action', 'action_log_prob', 'logits', 'x']
    """
    if spec is None:
        if action is None:
            raise ValueError("probabilistic_actor needs the action variable or its spec")
        spec = action.spec(torch.Size([]))
    return ProbabilisticActor(
        module,
        in_keys=head.dist_keys,
        out_keys=[action_key],
        spec=spec,
        safe=head.safe,
        distribution_class=head.dist_class,
        distribution_kwargs=head.dist_kwargs,
        return_log_prob=return_log_prob,
        default_interaction_type=InteractionType.DETERMINISTIC
        if deterministic
        else InteractionType.RANDOM,
    )
