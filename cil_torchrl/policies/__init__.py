"""Imitators of confounded experts: BC actors, a conditional GAN, their losses and fitting.

Every imitator reads a learner's view (``"observation"``, ``"observation_mask"`` and, for
sequential problems, ``"step_count"``) produced by
:class:`~cil_torchrl.transforms.AdjustmentSetTransform` (MLP imitators: the whole ``Z_t`` at
each step) or :class:`~cil_torchrl.transforms.StepSlotTransform` (sequence imitators: each
step's own slots, remembered in a recurrent state), writes ``"action"``, and samples from its
fitted conditional by default.
"""

from cil_torchrl.policies.bc import DEFAULT_IN_KEYS, GaussianHead, make_bc_actor
from cil_torchrl.policies.fit import FitResult, fit_bc, fit_gan, fit_sequence_bc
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
from cil_torchrl.policies.sequence import (
    IMITATORS,
    SEQUENCE_CELLS,
    make_sequence_actor,
    sequence_env_transforms,
)

__all__ = [
    "DEFAULT_IN_KEYS",
    "GAN_IN_KEYS",
    "ImitatorNetwork",
    "GaussianHead",
    "make_bc_actor",
    "IMITATORS",
    "SEQUENCE_CELLS",
    "make_sequence_actor",
    "sequence_env_transforms",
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
    "fit_sequence_bc",
]
