"""Imitators of confounded experts: BC actors, a conditional GAN, their losses and fitting.

Every imitator reads a learner's view (the keys of
:class:`~cil_torchrl.transforms.ViewKeys`: observation, mask and step) produced by
:class:`~cil_torchrl.transforms.AdjustmentSetTransform` (MLP imitators: the whole ``Z_t`` at
each step) or :class:`~cil_torchrl.transforms.StepSlotTransform` (sequence imitators: each
step's own slots, remembered in a recurrent state), writes ``"action"``, and samples from its
fitted conditional by default.
"""

from cil_torchrl.policies.bc import (
    DISTRIBUTIONS,
    MIXTURE_COMPONENTS,
    GaussianHead,
    GaussianMixture,
    MixtureHead,
    make_bc_actor,
)
from cil_torchrl.policies.fit import FitResult, fit_bc, fit_gan, fit_sequence_bc
from cil_torchrl.policies.gan import (
    ConditionalGenerator,
    GANDiscriminator,
    gan_action_probs,
    make_gan_actor,
    make_gan_discriminator,
)
from cil_torchrl.policies.losses import BehaviourCloningLoss, ConditionalGANLoss
from cil_torchrl.policies.networks import ImitatorNetwork
from cil_torchrl.policies.random import UniformRandomPolicy
from cil_torchrl.policies.sequence import (
    IMITATORS,
    SEQUENCE_CELLS,
    CausalTransformerModule,
    make_sequence_actor,
    memory_keys,
    sequence_env_transforms,
)

__all__ = [
    "ImitatorNetwork",
    "GaussianHead",
    "MixtureHead",
    "GaussianMixture",
    "MIXTURE_COMPONENTS",
    "DISTRIBUTIONS",
    "make_bc_actor",
    "IMITATORS",
    "SEQUENCE_CELLS",
    "CausalTransformerModule",
    "make_sequence_actor",
    "memory_keys",
    "sequence_env_transforms",
    "ConditionalGenerator",
    "GANDiscriminator",
    "make_gan_actor",
    "make_gan_discriminator",
    "gan_action_probs",
    "BehaviourCloningLoss",
    "ConditionalGANLoss",
    "FitResult",
    "fit_bc",
    "fit_gan",
    "fit_sequence_bc",
    "UniformRandomPolicy",
]
