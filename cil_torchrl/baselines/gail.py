"""GAIL and causal GAIL with TorchRL's :class:`~torchrl.objectives.GAILLoss` and PPO.

Generative adversarial imitation (Ho & Ermon 2016) matches the occupancy of the learner's
``(view_t, x_t)`` pairs to the expert's: a discriminator ``D`` learns to tell expert steps
(label 1) from the policy's (label 0), and PPO maximises the reward
``r = -log(1 - D(view_t, x_t))``, computed stably as ``softplus(logit)``. The env's own (latent)
reward is removed from every batch before the reward is written and never reaches an update.

Causal GAIL (Ruan, Zhang, Di & Bareinboim, ICLR 2023) is the same algorithm on the
π-backdoor view: the policy, the critic and the discriminator all see only the adjustment set
``Z_t`` of ``X_t`` (the :class:`~cil_torchrl.transforms.AdjustmentSetTransform` zeroes every
other slot), so it matches ``P(z_t, x_t)`` for every ``t``, which under the π-backdoor
criterion gives ``P(y | do(π)) = P(y)`` for any latent reward. Naive GAIL uses the
all-observed view. The two differ only by the env passed to :func:`train_gail`.

TorchRL's ``GAILLoss`` builds its discriminator batch from two keys only (its
``expert_observation`` and ``expert_action``) and expects the discriminator's output at
``discriminator_pred`` to be a probability (it applies ``BCELoss``, despite the default key name
``"d_logits"``); with a gradient penalty it interpolates actions and asks them for gradients,
which fails on ``int64`` categorical actions. :class:`GAILDiscriminatorInput` is the small adapter
that makes it fit: it folds the mask into the observation (``observation ⊕ mask``) and encodes
the action (one-hot for discrete actions, scaled to ``[-1, 1]`` for continuous ones), and the
loss is pointed at those keys with ``set_keys``.

References:
    * J. Ho and S. Ermon. "Generative Adversarial Imitation Learning". Advances in Neural
      Information Processing Systems 29 (NeurIPS), 2016.
    * K. Ruan, J. Zhang, X. Di and E. Bareinboim. "Causal Imitation Learning via Inverse
      Reinforcement Learning". International Conference on Learning Representations (ICLR), 2023.
    * J. Schulman, F. Wolski, P. Dhariwal, A. Radford and O. Klimov. "Proximal Policy Optimization
      Algorithms". arXiv:1707.06347, 2017.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import MLP
from torchrl.objectives import GAILLoss

from cil_torchrl.baselines.common import (
    BaselineResult,
    LearnerView,
    make_actor,
    make_critic,
    validate_expert_steps,
)
from cil_torchrl.baselines.ppo import PPOConfig, run_ppo
from cil_torchrl.policies.networks import ViewInput

__all__ = [
    "GAILConfig",
    "GAILDiscriminatorInput",
    "GAILDiscriminator",
    "make_gail_discriminator",
    "make_gail_loss",
    "train_gail",
    "DISCRIMINATOR_OBSERVATION_KEY",
    "DISCRIMINATOR_ACTION_KEY",
    "DISCRIMINATOR_PROB_KEY",
    "DISCRIMINATOR_LOGIT_KEY",
]

DISCRIMINATOR_OBSERVATION_KEY = "discriminator_observation"
DISCRIMINATOR_ACTION_KEY = "discriminator_action"
DISCRIMINATOR_PROB_KEY = "discriminator_prob"
DISCRIMINATOR_LOGIT_KEY = "discriminator_logit"
_POLICY_OBSERVATION_KEY = "policy_" + DISCRIMINATOR_OBSERVATION_KEY
_POLICY_ACTION_KEY = "policy_" + DISCRIMINATOR_ACTION_KEY


@dataclasses.dataclass(frozen=True)
class GAILConfig(PPOConfig):
    """:class:`~cil_torchrl.baselines.PPOConfig` plus the discriminator's settings.

    Args:
        discriminator_steps: discriminator gradient steps per iteration, each on ``minibatch``
            expert and ``minibatch`` policy steps (drawn with replacement).
        grad_penalty: weight of GAILLoss's gradient penalty (``0`` turns it off).

    Examples:
        >>> from cil_torchrl.baselines import GAILConfig
        >>> GAILConfig(frames=2000, frames_per_batch=500, discriminator_steps=2).iterations
        4
    """

    discriminator_steps: int = 20
    grad_penalty: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        steps = self.discriminator_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"discriminator_steps must be an integer >= 1, got {steps!r}")
        if not self.grad_penalty >= 0:
            raise ValueError(f"grad_penalty must be >= 0, got {self.grad_penalty!r}")


class GAILDiscriminatorInput(TensorDictModuleBase):
    """Encodes a learner's step for the discriminator: ``observation ⊕ mask`` and the action.

    Writes ``"discriminator_observation"`` (float ``[..., 2F]``) and ``"discriminator_action"``
    (one-hot float ``[..., n]`` for discrete actions, the action scaled from its bounds to
    ``[-1, 1]`` for continuous ones).

    Args:
        view: the learner's view (:meth:`~cil_torchrl.baselines.LearnerView.of`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.baselines import GAILDiscriminatorInput, LearnerView
        >>> view = LearnerView(features=2, horizon=1, discrete=True, num_actions=3)
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.tensor([[1.0, 0.0]]),
        ...         "observation_mask": torch.tensor([[True, False]]),
        ...         "action": torch.tensor([2]),
        ...     },
        ...     [1],
        ... )
        >>> out = GAILDiscriminatorInput(view)(td)
        >>> out["discriminator_observation"].tolist(), out["discriminator_action"].tolist()
        ([[1.0, 0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]])
    """

    out_keys = [DISCRIMINATOR_OBSERVATION_KEY, DISCRIMINATOR_ACTION_KEY]

    def __init__(self, view: LearnerView) -> None:
        super().__init__()
        self.view = view
        self.in_keys = [view.keys.observation, view.keys.mask, view.keys.action]
        self.encoder = ViewInput(view.features)

    @property
    def observation_features(self) -> int:
        """Width of ``"discriminator_observation"``."""
        return self.encoder.out_features

    @property
    def action_features(self) -> int:
        """Width of ``"discriminator_action"``."""
        return self.view.num_actions if self.view.discrete else self.view.action_dim

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.view.keys
        obs = tensordict.get(keys.observation)
        tensordict.set(DISCRIMINATOR_OBSERVATION_KEY, self.encoder(obs, tensordict.get(keys.mask)))
        action = tensordict.get(keys.action)
        if self.view.discrete:
            encoded = nn.functional.one_hot(action, self.view.num_actions).to(obs.dtype)
        else:
            low, high = self.view.action_low.to(action), self.view.action_high.to(action)
            encoded = 2 * (action - low) / (high - low) - 1
        tensordict.set(DISCRIMINATOR_ACTION_KEY, encoded)
        return tensordict


class GAILDiscriminator(nn.Module):
    """``D(observation ⊕ mask, action)``: an MLP logit and its sigmoid.

    Args:
        observation_features: width of the discriminator observation (``2F``).
        action_features: width of the encoded action.
        hidden: width of the hidden layers.
        depth: number of hidden layers.

    Examples:
        >>> import torch
        >>> from cil_torchrl.baselines import GAILDiscriminator
        >>> prob, logit = GAILDiscriminator(4, 3)(torch.zeros(5, 4), torch.zeros(5, 3))
        >>> prob.shape, bool(torch.allclose(prob, logit.sigmoid()))
        (torch.Size([5, 1]), True)
    """

    def __init__(
        self, observation_features: int, action_features: int, *, hidden: int = 64, depth: int = 2
    ) -> None:
        super().__init__()
        self.net = MLP(
            in_features=observation_features + action_features,
            out_features=1,
            depth=depth,
            num_cells=hidden,
        )

    def forward(
        self, observation: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        logit = self.net(torch.cat([observation, action], -1))
        return logit.sigmoid(), logit


def make_gail_discriminator(env: EnvBase, *, hidden: int = 64, depth: int = 2) -> TensorDictModule:
    """The GAIL discriminator for a learner's view, as a ``TensorDictModule``.

    It reads ``"discriminator_observation"`` and ``"discriminator_action"`` (written by
    :class:`GAILDiscriminatorInput`) and writes ``"discriminator_prob"`` (what ``GAILLoss`` reads)
    and ``"discriminator_logit"`` (what the reward uses). Its ``.module`` is a
    :class:`GAILDiscriminator`; a forward hook on it sees exactly the tensors the discriminator
    is trained and evaluated on.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.baselines import (
        ...     GAILDiscriminatorInput,
        ...     LearnerView,
        ...     make_gail_discriminator,
        ... )
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> base = HighwayEnv(horizon=4, batch_size=[2], backend="torch", seed=0)
        >>> env = TransformedEnv(base, AdjustmentSetTransform.naive(base))
        >>> disc = make_gail_discriminator(env)
        >>> td = GAILDiscriminatorInput(LearnerView.of(env))(env.rand_step(env.reset()))
        >>> disc(td)["discriminator_prob"].shape
        torch.Size([2, 1])
    """
    view = LearnerView.of(env)
    encoder = GAILDiscriminatorInput(view)
    net = GAILDiscriminator(
        encoder.observation_features, encoder.action_features, hidden=hidden, depth=depth
    )
    return TensorDictModule(
        net,
        in_keys=[DISCRIMINATOR_OBSERVATION_KEY, DISCRIMINATOR_ACTION_KEY],
        out_keys=[DISCRIMINATOR_PROB_KEY, DISCRIMINATOR_LOGIT_KEY],
    )


def make_gail_loss(discriminator: TensorDictModule, *, grad_penalty: float = 0.0) -> GAILLoss:
    """TorchRL's ``GAILLoss`` pointed at the discriminator's keys.

    Expert steps go under ``"discriminator_observation"`` / ``"discriminator_action"``,
    policy steps under ``"policy_discriminator_observation"`` / ``"policy_discriminator_action"``,
    in one TensorDict ``[B]``; the loss reads the probability ``"discriminator_prob"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from cil_torchrl.baselines import GAILDiscriminator, make_gail_loss
        >>> disc = TensorDictModule(
        ...     GAILDiscriminator(4, 2),
        ...     ["discriminator_observation", "discriminator_action"],
        ...     ["discriminator_prob", "discriminator_logit"],
        ... )
        >>> td = TensorDict(
        ...     {
        ...         k: torch.zeros(8, w)
        ...         for k, w in [
        ...             ("discriminator_observation", 4),
        ...             ("discriminator_action", 2),
        ...             ("policy_discriminator_observation", 4),
        ...             ("policy_discriminator_action", 2),
        ...         ]
        ...     },
        ...     [8],
        ... )
        >>> loss = make_gail_loss(disc)(td)["loss"]  # identical sides: at least 2 ln 2
        >>> bool(loss >= 2 * torch.log(torch.tensor(2.0)))
        True
    """
    loss = GAILLoss(discriminator, use_grad_penalty=grad_penalty > 0, gp_lambda=grad_penalty)
    loss.set_keys(
        expert_observation=DISCRIMINATOR_OBSERVATION_KEY,
        expert_action=DISCRIMINATOR_ACTION_KEY,
        collector_observation=_POLICY_OBSERVATION_KEY,
        collector_action=_POLICY_ACTION_KEY,
        discriminator_pred=DISCRIMINATOR_PROB_KEY,
    )
    return loss


class _GAILReward:
    """The reward hook of :func:`run_ppo`: discriminator steps, then ``r = softplus(logit)``."""

    def __init__(
        self,
        encoder: GAILDiscriminatorInput,
        discriminator: TensorDictModule,
        expert: TensorDictBase,
        config: GAILConfig,
    ) -> None:
        self.encoder = encoder
        self.discriminator = discriminator
        self.expert = expert
        self.config = config
        self.loss = make_gail_loss(discriminator, grad_penalty=config.grad_penalty)
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=config.lr)
        self.draws = torch.Generator().manual_seed(config.seed + 1)

    def __call__(self, batch: TensorDictBase) -> Mapping[str, torch.Tensor]:
        policy = self.encoder(batch.select(*self.encoder.in_keys).reshape(-1))
        losses = []
        n = min(self.config.minibatch, policy.shape[0])
        for _ in range(self.config.discriminator_steps):
            pi = policy[torch.randint(policy.shape[0], (n,), generator=self.draws)]
            ex = self.expert[torch.randint(self.expert.shape[0], (n,), generator=self.draws)]
            pair = TensorDict(
                {
                    DISCRIMINATOR_OBSERVATION_KEY: ex.get(DISCRIMINATOR_OBSERVATION_KEY),
                    DISCRIMINATOR_ACTION_KEY: ex.get(DISCRIMINATOR_ACTION_KEY),
                    _POLICY_OBSERVATION_KEY: pi.get(DISCRIMINATOR_OBSERVATION_KEY),
                    _POLICY_ACTION_KEY: pi.get(DISCRIMINATOR_ACTION_KEY),
                },
                [n],
            )
            loss = self.loss(pair)["loss"]
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            losses.append(loss.detach())
        with torch.no_grad():
            scored = self.discriminator(policy.select(*self.discriminator.in_keys))
            d_expert = self.discriminator(ex.select(*self.discriminator.in_keys)).get(
                DISCRIMINATOR_PROB_KEY
            )
        reward = nn.functional.softplus(scored.get(DISCRIMINATOR_LOGIT_KEY))  # = -log(1 - D)
        batch.set(("next", "reward"), reward.reshape(*batch.shape, 1))
        return {
            "loss_discriminator": torch.stack(losses).mean(),
            "discriminator_expert": d_expert.mean(),
            "discriminator_policy": scored.get(DISCRIMINATOR_PROB_KEY).mean(),
            "gail_reward": reward.mean(),
        }


def train_gail(
    env: EnvBase,
    expert_steps: TensorDictBase,
    *,
    name: str = "gail",
    discriminator: TensorDictModule | None = None,
    progress: bool | str = True,
    **config,
) -> BaselineResult:
    """GAIL with PPO in the learner's view ``env``; causal GAIL when the view is π-backdoor.

    Each iteration collects ``frames_per_batch`` steps of the current policy, takes
    ``discriminator_steps`` GAILLoss steps (expert vs policy minibatches), replaces the
    batch's reward with ``-log(1 - D)`` and runs PPO (:func:`~cil_torchrl.baselines.run_ppo`).

    Args:
        env: the learner's view (a batched ``TransformedEnv``): the π-backdoor
            ``AdjustmentSetTransform`` for causal GAIL, ``AdjustmentSetTransform.naive`` for
            naive GAIL.
        expert_steps: flat valid expert steps ``[N]`` in the same view, with
            ``"observation"``, ``"observation_mask"``, ``"step_count"`` and ``"action"`` (see
            :func:`~cil_torchrl.baselines.expert_steps_from_episodes`).
        name: the method's name recorded in the result (``"gail"`` or ``"causal-gail"``).
        discriminator: a discriminator from :func:`make_gail_discriminator` (e.g. with a forward
            hook attached); built with ``hidden`` from the config when omitted.
        progress: show a progress bar.
        **config: fields of :class:`GAILConfig` (``frames``, ``frames_per_batch``,
            ``ppo_epochs``, ``minibatch``, ``lr``, ``discriminator_steps``, ``gamma``,
            ``lmbda``, ``entropy_coef``, ``seed``, ...).

    Returns:
        A :class:`~cil_torchrl.baselines.BaselineResult` whose history adds
        ``loss_discriminator``, ``discriminator_expert`` / ``discriminator_policy`` (mean
        ``D`` on expert and policy steps) and ``gail_reward``; ``modules`` holds the critic
        and the discriminator.

    Raises:
        ValueError: an env without a learner's view, expert steps that do not match it, or
            a bad budget value.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.baselines import expert_steps_from_episodes, train_gail
        >>> from cil_torchrl.data import collect_episodes
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> base = HighwayEnv(horizon=4, batch_size=[4], backend="torch", seed=0)
        >>> view = AdjustmentSetTransform.naive(base)
        >>> steps = expert_steps_from_episodes(
        ...     collect_episodes(base, base.expert_policy(), 8, progress=False), view
        ... )
        >>> result = train_gail(
        ...     TransformedEnv(base, view.clone()),
        ...     steps,
        ...     frames=64,
        ...     frames_per_batch=32,
        ...     minibatch=16,
        ...     progress=False,
        ... )
        >>> result.history["loss_discriminator"].shape
        torch.Size([2])
    """
    settings = GAILConfig.from_options(config)
    view = LearnerView.of(env)
    validate_expert_steps(expert_steps, view)
    encoder = GAILDiscriminatorInput(view)
    expert = encoder(expert_steps.select(*encoder.in_keys).clone())
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(settings.seed)
        actor = make_actor(env, hidden=settings.hidden)
        critic = make_critic(env, hidden=settings.hidden)
        if discriminator is None:
            discriminator = make_gail_discriminator(env, hidden=settings.hidden)
        reward = _GAILReward(encoder, discriminator, expert, settings)
        history = run_ppo(
            env,
            actor,
            critic,
            settings,
            reward_hook=reward,
            progress=name if progress is True else progress,
        )
    budget = dataclasses.asdict(settings) | {"expert_steps": expert_steps.shape[0]}
    return BaselineResult(
        name, actor, history, budget, {"critic": critic, "discriminator": discriminator}
    )
