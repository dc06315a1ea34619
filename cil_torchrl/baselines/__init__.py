"""TorchRL baselines to compare causal imitation against: GAIL, causal GAIL, PPO on the reward,
DAgger in the causal and the naive view.

All of them train in a learner's view (a ``TransformedEnv`` holding an
:class:`~cil_torchrl.transforms.AdjustmentSetTransform`) with TorchRL's own pieces: a
:class:`~torchrl.collectors.Collector` for on-policy rollouts,
:class:`~torchrl.objectives.ClipPPOLoss` with :class:`~torchrl.objectives.value.GAE`, and
:class:`~torchrl.objectives.GAILLoss` for the discriminator; DAgger rolls the BC imitator in with
the same collector and labels its states with the env's ``"expert_action"``.
:data:`BASELINE_METHODS` is the registry the experiment runner uses.
"""

from cil_torchrl.baselines.common import (
    BaselineResult,
    LearnerView,
    completed_episode_returns,
    expert_steps_from_episodes,
    make_actor,
    make_critic,
    validate_expert_steps,
)
from cil_torchrl.baselines.dagger import (
    EXPERT_ACTION_KEY,
    BetaMixture,
    DAggerConfig,
    train_dagger,
)
from cil_torchrl.baselines.gail import (
    DISCRIMINATOR_ACTION_KEY,
    DISCRIMINATOR_LOGIT_KEY,
    DISCRIMINATOR_OBSERVATION_KEY,
    DISCRIMINATOR_PROB_KEY,
    GAILConfig,
    GAILDiscriminator,
    GAILDiscriminatorInput,
    make_gail_discriminator,
    make_gail_loss,
    train_gail,
)
from cil_torchrl.baselines.methods import BASELINE_METHODS, BaselineMethod
from cil_torchrl.baselines.ppo import PPOConfig, run_ppo, train_ppo_reward

__all__ = [
    "BASELINE_METHODS",
    "BaselineMethod",
    "BaselineResult",
    "LearnerView",
    "PPOConfig",
    "GAILConfig",
    "DAggerConfig",
    "BetaMixture",
    "train_gail",
    "train_dagger",
    "train_ppo_reward",
    "run_ppo",
    "make_actor",
    "make_critic",
    "make_gail_discriminator",
    "make_gail_loss",
    "GAILDiscriminator",
    "GAILDiscriminatorInput",
    "expert_steps_from_episodes",
    "validate_expert_steps",
    "completed_episode_returns",
    "DISCRIMINATOR_OBSERVATION_KEY",
    "DISCRIMINATOR_ACTION_KEY",
    "DISCRIMINATOR_PROB_KEY",
    "DISCRIMINATOR_LOGIT_KEY",
    "EXPERT_ACTION_KEY",
]
