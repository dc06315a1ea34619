"""Imitation losses as TorchRL ``LossModule``\\ s (configurable keys, ``loss_*`` outputs).

:class:`BehaviourCloningLoss` is the negative log-likelihood of the expert's action under the
actor's distribution (``actor.get_dist``), for categorical and continuous actors alike, or the
squared error of the actor's deterministic action (``loss_function="mse"``, continuous only).
TorchRL's own :class:`~torchrl.objectives.BCLoss` handles continuous actors but not a
categorical ``ProbabilisticActor`` with integer actions (it compares the *sampled* action with
the expert's by cross-entropy and fails on long targets), hence this module.

:class:`ConditionalGANLoss` returns the generator and discriminator losses of a conditional GAN
in one pass; each loss only carries gradients to its own network, so
``(loss_generator + loss_discriminator).backward()`` followed by a step of each optimiser is a
simultaneous GAN update.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import InteractionType, TensorDictModule, dispatch, set_interaction_type
from tensordict.utils import NestedKey
from torch.nn import functional as F
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import _reduce

__all__ = ["BehaviourCloningLoss", "ConditionalGANLoss"]

Reduction = Literal["mean", "sum", "none"]


def _check_reduction(reduction: str) -> None:
    if reduction not in ("mean", "sum", "none"):
        raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")


def _check_action(action: torch.Tensor, dist: torch.distributions.Distribution) -> None:
    """The expert action must match the actor's distribution (integers for categoricals)."""
    categorical = isinstance(dist, torch.distributions.Categorical)
    if categorical and (action.is_floating_point() or action.dtype == torch.bool):
        raise ValueError(
            f"a categorical actor needs integer expert actions, got {action.dtype} (one-hot "
            "actions are not accepted)"
        )
    if not categorical and not action.is_floating_point():
        raise ValueError(f"a continuous actor needs float expert actions, got {action.dtype}")
    expected = dist.batch_shape + dist.event_shape
    if action.shape != expected:
        raise ValueError(
            f"expert actions of shape {tuple(action.shape)} do not match the actor's "
            f"{tuple(expected)}"
        )


class BehaviourCloningLoss(LossModule):
    """Behavioural cloning: ``-log π(a_expert | z)`` (or the squared error of ``π``'s mode).

    Args:
        actor_network: a probabilistic actor (``get_dist``), e.g. from
            :func:`~cil_torchrl.policies.make_bc_actor`.

    Keyword Args:
        loss_function: ``"nll"`` (default; categorical or continuous) or ``"mse"`` (continuous:
            squared error of the distribution's deterministic sample, summed over the event).
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"``.

    Keys (``set_keys``): ``action`` — the expert action (default ``"action"``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> from cil_torchrl.policies import make_bc_actor
        >>> actor = make_bc_actor(4, Variable("X", "discrete", observed=True, n=2), horizon=1)
        >>> data = TensorDict(
        ...     {
        ...         "observation": torch.zeros(8, 4),
        ...         "observation_mask": torch.ones(8, 4, dtype=torch.bool),
        ...         "step_count": torch.zeros(8, 1, dtype=torch.int64),
        ...         "action": torch.ones(8, dtype=torch.int64),
        ...     },
        ...     [8],
        ... )
        >>> loss = BehaviourCloningLoss(actor)
        >>> loss(data)["loss_bc"].shape
        torch.Size([])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys.

        Attributes:
            action: the expert action in the input. Defaults to ``"action"``.
        """

        action: NestedKey = "action"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_bc"]
    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        *,
        loss_function: Literal["nll", "mse"] = "nll",
        reduction: Reduction = "mean",
    ) -> None:
        if loss_function not in ("nll", "mse"):
            raise ValueError(f"loss_function must be 'nll' or 'mse', got {loss_function!r}")
        _check_reduction(reduction)
        super().__init__()
        self.convert_to_functional(actor_network, "actor_network")
        self.loss_function, self.reduction = loss_function, reduction

    @property
    def in_keys(self) -> list[NestedKey]:
        return sorted({self.tensor_keys.action, *self.actor_network.in_keys}, key=str)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Computes ``loss_bc`` on a batch of expert steps."""
        action = tensordict.get(self.tensor_keys.action)
        with self.actor_network_params.to_module(self.actor_network):
            dist = self.actor_network.get_dist(tensordict.copy())
        _check_action(action, dist)
        if self.loss_function == "nll":
            loss = -dist.log_prob(action)
        elif isinstance(dist, torch.distributions.Categorical):
            raise ValueError(
                "loss_function='mse' needs a continuous actor; use 'nll' for categorical actions"
            )
        else:
            prediction = (
                dist.deterministic_sample if hasattr(dist, "deterministic_sample") else dist.mean
            )
            loss = (prediction - action).pow(2).reshape(*dist.batch_shape, -1).sum(-1)
        return TensorDict({"loss_bc": _reduce(loss, self.reduction)})


class ConditionalGANLoss(LossModule):
    """Generator and discriminator losses of a conditional GAN for ``P(x | z)``, discrete ``x``.

    The discriminator scores ``(z, one_hot(a_expert))`` as real and ``(z, gumbel_softmax(G(z,
    noise)))`` as fake (binary cross-entropy on logits); the generator's loss is the
    non-saturating ``BCE(D(z, fake), real)``. ``loss_discriminator`` sees detached fakes and
    ``loss_generator`` a detached copy of the discriminator's parameters.

    Args:
        generator_actor: the GAN imitator (:func:`~cil_torchrl.policies.make_gan_actor`).
        discriminator_network: a module reading the actor's inputs and an action vector
            (:func:`~cil_torchrl.policies.make_gan_discriminator`).

    Keyword Args:
        tau: Gumbel-softmax temperature.
        straight_through: feed hard one-hot fakes (gradients through the soft sample).
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"``.

    Keys (``set_keys``): ``action`` (expert action, ``"action"``), ``action_value`` (the
    discriminator's action-vector input, ``"action_value"``), ``discriminator_pred``
    (its output, ``"d_logits"``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> from cil_torchrl.policies import make_gan_discriminator, make_gan_actor
        >>> x = Variable("X", "discrete", observed=True, n=3)
        >>> loss = ConditionalGANLoss(make_gan_actor(4, x), make_gan_discriminator(4, x))
        >>> data = TensorDict(
        ...     {
        ...         "observation": torch.zeros(8, 4),
        ...         "observation_mask": torch.ones(8, 4, dtype=torch.bool),
        ...         "action": torch.zeros(8, dtype=torch.int64),
        ...     },
        ...     [8],
        ... )
        >>> sorted(loss(data).keys())
        ['loss_discriminator', 'loss_generator']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys.

        Attributes:
            action: the expert action. Defaults to ``"action"``.
            action_value: the discriminator's action-vector input. Defaults to ``"action_value"``.
            discriminator_pred: the discriminator's logit. Defaults to ``"d_logits"``.
        """

        action: NestedKey = "action"
        action_value: NestedKey = "action_value"
        discriminator_pred: NestedKey = "d_logits"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_generator", "loss_discriminator"]
    generator_actor: TensorDictModule
    generator_actor_params: TensorDictParams
    target_generator_actor_params: TensorDictParams
    discriminator_network: TensorDictModule
    discriminator_network_params: TensorDictParams
    target_discriminator_network_params: TensorDictParams

    def __init__(
        self,
        generator_actor: TensorDictModule,
        discriminator_network: TensorDictModule,
        *,
        tau: float = 1.0,
        straight_through: bool = True,
        reduction: Reduction = "mean",
    ) -> None:
        if not tau > 0:
            raise ValueError(f"tau must be > 0, got {tau!r}")
        _check_reduction(reduction)
        super().__init__()
        self.convert_to_functional(generator_actor, "generator_actor")
        self.convert_to_functional(discriminator_network, "discriminator_network")
        self.tau, self.straight_through, self.reduction = float(tau), straight_through, reduction

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = {self.tensor_keys.action, *self.generator_actor.in_keys}
        keys |= set(self.discriminator_network.in_keys) - {self.tensor_keys.action_value}
        return sorted(keys, key=str)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _conditions(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The discriminator's inputs other than the action vector."""
        keys = [k for k in self.discriminator_network.in_keys if k != self.tensor_keys.action_value]
        return tensordict.select(*keys)

    def _discriminate(
        self, conditions: TensorDictBase, action_value: torch.Tensor, params: TensorDictParams
    ) -> torch.Tensor:
        inputs = conditions.clone(False)
        inputs.set(self.tensor_keys.action_value, action_value)
        with params.to_module(self.discriminator_network):
            return self.discriminator_network(inputs).get(self.tensor_keys.discriminator_pred)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Computes ``loss_generator`` and ``loss_discriminator`` on a batch of expert steps."""
        action = tensordict.get(self.tensor_keys.action)
        with (
            self.generator_actor_params.to_module(self.generator_actor),
            set_interaction_type(InteractionType.RANDOM),
        ):
            dist = self.generator_actor.get_dist(tensordict.copy())
        _check_action(action, dist)
        n = dist.logits.shape[-1]
        if ((action < 0) | (action >= n)).any():
            raise ValueError(f"expert actions must lie in 0..{n - 1}")
        fake = F.gumbel_softmax(dist.logits, tau=self.tau, hard=self.straight_through)
        real = F.one_hot(action.long(), n).to(fake.dtype)
        conditions = self._conditions(tensordict)
        doubled = torch.cat([conditions, conditions], 0)
        both = torch.cat([real, fake.detach()], 0)
        d_real, d_fake = self._discriminate(doubled, both, self.discriminator_network_params).chunk(
            2, 0
        )
        loss_d = 0.5 * (
            F.binary_cross_entropy_with_logits(d_real, torch.ones_like(d_real), reduction="none")
            + F.binary_cross_entropy_with_logits(d_fake, torch.zeros_like(d_fake), reduction="none")
        )
        d_gen = self._discriminate(conditions, fake, self.discriminator_network_params.detach())
        loss_g = F.binary_cross_entropy_with_logits(d_gen, torch.ones_like(d_gen), reduction="none")
        return TensorDict(
            {
                "loss_generator": _reduce(loss_g.squeeze(-1), self.reduction),
                "loss_discriminator": _reduce(loss_d.squeeze(-1), self.reduction),
            }
        )
