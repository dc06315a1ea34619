"""Imitators of confounded experts: BC actors, a conditional GAN, their losses and fitting.

Every imitator reads a learner's view (``"observation"``, ``"observation_mask"`` and, for
sequential problems, ``"step_count"``) produced by
:class:`~cil_torchrl.transforms.AdjustmentSetTransform`, writes ``"action"``, and samples from
its fitted conditional by default.
"""
from cil_torchrl.policies.bc import DEFAULT_IN_KEYS, GaussianHead, make_bc_actor
from cil_torchrl.policies.fit import FitResult, fit_bc, fit_gan
from cil_torchrl.policies.gan import (
    GAN_IN_KEYS,
    ConditionalGenerator,
    Discriminator,
    gan_action_probs,
    make_discriminator,
    make_gan_actor,
)
from cil_torchrl.policies.losses import BehaviourCloningLoss, ConditionalGANLoss
from cil_torchrl.policies.networks import ImitatorNetwork

__all__ = [
    "DEFAULT_IN_KEYS",
    "GAN_IN_KEYS",
    "ImitatorNetwork",
    "GaussianHead",
    "make_bc_actor",
    "ConditionalGenerator",
    "Discriminator",
    "make_gan_actor",
    "make_discriminator",
    "gan_action_probs",
    "BehaviourCloningLoss",
    "ConditionalGANLoss",
    "FitResult",
    "fit_bc",
    "fit_gan",
]
