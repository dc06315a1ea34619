"""Pieces shared by the TorchRL baselines: the learner's view, networks, results, expert steps.

Every baseline sees the environment through a learner's view: a ``TransformedEnv`` whose
:class:`~cil_torchrl.transforms.AdjustmentSetTransform` writes ``"observation"`` (float
``[..., F]``, zeros outside the adjustment set ``Z_t``) and ``"observation_mask"`` (bool
``[..., F]``, True exactly on the slots of ``Z_t``). Policies and critics read those two keys and
``"step_count"``; nothing else of the env (latents, the latent reward) reaches a network.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded, Categorical
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType
from torchrl.modules import MLP, NormalParamExtractor, ProbabilisticActor, TanhNormal, ValueOperator

from cil_torchrl.policies.bc import ActionHead, probabilistic_actor
from cil_torchrl.policies.networks import ViewInput
from cil_torchrl.transforms import VIEW_KEYS, ViewKeys, learner_steps

__all__ = [
    "LearnerView",
    "BaselineResult",
    "make_actor",
    "make_critic",
    "expert_steps_from_episodes",
    "validate_expert_steps",
    "completed_episode_returns",
    "TrainingBudget",
]

#: the key the policy and critic networks read (observation ⊕ mask ⊕ normalised step)
POLICY_INPUT_KEY = "policy_input"


@dataclasses.dataclass(frozen=True)
class LearnerView:
    """What a baseline needs to know about a learner's view of an env.

    Attributes:
        features: ``F``, the width of ``"observation"`` and ``"observation_mask"``.
        horizon: steps per episode (``step_count`` is divided by it for the networks).
        discrete: whether actions are integer categories.
        num_actions: number of categories (discrete actions).
        action_low: lower bound of a continuous action (a scalar or ``[A]`` tensor).
        action_high: upper bound of a continuous action.
        action_dim: width ``A`` of a continuous action (``1`` for the steering envs).
        keys: the view's keys (those of the env's view transform, :meth:`ViewKeys.of`).

    Examples:
        >>> view = LearnerView(features=6, horizon=4, discrete=True, num_actions=5)
        >>> view.num_actions, view.action_dim is None
        (5, True)

        :meth:`of` reads the view off an env.
    """

    features: int
    horizon: int
    discrete: bool
    num_actions: int | None = None
    action_low: torch.Tensor | None = None
    action_high: torch.Tensor | None = None
    action_dim: int | None = None
    keys: ViewKeys = VIEW_KEYS

    @classmethod
    def of(cls, env: EnvBase) -> LearnerView:
        """Reads the view from a batched ``TransformedEnv`` holding an adjustment-set transform.

        Raises:
            ValueError: the env is not batched, lacks ``"observation"`` / ``"observation_mask"``
                / ``"step_count"``, or has an unbounded continuous action.

        Examples:
            >>> from torchrl.envs import TransformedEnv
            >>> from cil_torchrl.envs import HighwayEnv
            >>> from cil_torchrl.transforms import AdjustmentSetTransform
            >>> base = HighwayEnv(horizon=4, batch_size=[2], backend="torch", seed=0)
            >>> view = LearnerView.of(TransformedEnv(base, AdjustmentSetTransform.naive(base)))
            >>> view.discrete, view.horizon
            (True, 4)
        """
        if not isinstance(env, EnvBase):
            raise ValueError(
                "expected a TorchRL env (a TransformedEnv with the learner's view), got "
                f"{type(env).__name__}"
            )
        if len(env.batch_size) != 1:
            raise ValueError(
                "the baselines need a batched env (batch_size=[N]), got "
                f"batch_size={tuple(env.batch_size)}"
            )
        spec = env.observation_spec
        keys = ViewKeys.of(env)
        missing = [k for k in keys.network_inputs if k not in spec.keys(True)]
        if missing:
            raise ValueError(
                f"the env has no {missing} entries: pass a TransformedEnv whose "
                f"AdjustmentSetTransform writes the learner's view ({keys.observation!r}, "
                f"{keys.mask!r})"
            )
        features = spec[keys.observation].shape[-1]
        if spec[keys.mask].shape[-1] != features:
            raise ValueError(
                f"{keys.mask!r} has width {spec[keys.mask].shape[-1]}, {keys.observation!r} has "
                f"{features}"
            )
        base = getattr(env, "base_env", env)
        horizon = getattr(base, "horizon", None)
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"the env must expose an integer horizon >= 1, got {horizon!r}")
        action_spec = env.action_spec
        if isinstance(action_spec, Categorical):
            if action_spec.shape != env.batch_size:
                raise ValueError(
                    "discrete actions must be scalars per env, got action spec shape "
                    f"{tuple(action_spec.shape)}"
                )
            return cls(features, horizon, True, num_actions=int(action_spec.space.n), keys=keys)
        if not isinstance(action_spec, Bounded) or not action_spec.dtype.is_floating_point:
            raise ValueError(
                "continuous actions need a bounded float action spec, got "
                f"{type(action_spec).__name__}"
            )
        low, high = action_spec.space.low[0], action_spec.space.high[0]
        return cls(
            features,
            horizon,
            False,
            action_low=low.clone(),
            action_high=high.clone(),
            action_dim=low.shape[-1],
            keys=keys,
        )


def _policy_input(view: LearnerView) -> TensorDictModule:
    """observation ⊕ float(mask) ⊕ step_count / horizon  ->  ``"policy_input"``."""
    return TensorDictModule(
        ViewInput(view.features, view.horizon),
        in_keys=list(view.keys.network_inputs),
        out_keys=[POLICY_INPUT_KEY],
    )


def make_actor(env: EnvBase, *, hidden: int = 64, depth: int = 2) -> ProbabilisticActor:
    """The stochastic policy π(x_t | view_t) of a baseline, for the env's action space.

    Discrete actions: a ``Categorical`` over the action's categories. Continuous actions: a
    ``TanhNormal`` squashed into the action spec's bounds. The actor reads ``"observation"``,
    ``"observation_mask"`` and ``"step_count"`` and writes ``"action"`` and
    ``"action_log_prob"``. It samples unless told otherwise (the π-backdoor guarantee is for the
    conditional distribution, not its mode); under
    ``set_exploration_type(ExplorationType.DETERMINISTIC)`` it takes the mode.

    Args:
        env: the learner's view (see :meth:`LearnerView.of`).
        hidden: width of the hidden layers.
        depth: number of hidden layers.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> base = HighwayEnv(horizon=4, batch_size=[2], backend="torch", seed=0)
        >>> env = TransformedEnv(base, AdjustmentSetTransform.naive(base))
        >>> from cil_torchrl.baselines import make_actor
        >>> env.rollout(4, make_actor(env), break_when_any_done=False)["action"].shape
        torch.Size([2, 4])
    """
    view = LearnerView.of(env)
    encoder = _policy_input(view)
    in_features = encoder.module.out_features
    if view.discrete:
        net = MLP(
            in_features=in_features, out_features=view.num_actions, depth=depth, num_cells=hidden
        )
        head = ActionHead(
            view.num_actions, ["logits"], None, torch.distributions.Categorical, {}, False
        )
    else:
        net = nn.Sequential(
            MLP(
                in_features=in_features,
                out_features=2 * view.action_dim,
                depth=depth,
                num_cells=hidden,
            ),
            NormalParamExtractor(),
        )
        bounds = {"low": view.action_low, "high": view.action_high}
        head = ActionHead(2 * view.action_dim, ["loc", "scale"], None, TanhNormal, bounds, False)
    return probabilistic_actor(
        TensorDictSequential(encoder, TensorDictModule(net, [POLICY_INPUT_KEY], head.dist_keys)),
        None,
        head,
        action_key=view.keys.action,
        spec=env.action_spec,
        return_log_prob=True,
    )


def make_critic(env: EnvBase, *, hidden: int = 64, depth: int = 2) -> TensorDictSequential:
    """The state-value network V(view_t) (``"state_value"``) the PPO baselines train.

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> env = HighwayEnv(horizon=4, batch_size=[2], backend="torch", seed=0)
        >>> env = env.append_transform(AdjustmentSetTransform.naive(env))  # a TransformedEnv
        >>> from cil_torchrl.baselines import make_critic
        >>> make_critic(env)(env.reset())["state_value"].shape
        torch.Size([2, 1])
    """
    view = LearnerView.of(env)
    encoder = _policy_input(view)
    net = MLP(
        in_features=encoder.module.out_features, out_features=1, depth=depth, num_cells=hidden
    )
    return TensorDictSequential(encoder, ValueOperator(net, in_keys=[POLICY_INPUT_KEY]))


@dataclasses.dataclass
class BaselineResult:
    """What a baseline's training returns.

    Attributes:
        method: the method's name (a key of :data:`~cil_torchrl.baselines.BASELINE_METHODS`).
        policy: the trained ``ProbabilisticActor``; it samples by default (the π-backdoor
            guarantee is for the conditional distribution) and takes its mode under
            ``set_exploration_type(ExplorationType.DETERMINISTIC)``.
        history: a TensorDict ``[iterations]`` of per-iteration losses and statistics
            (``frames``, ``loss_objective``, ``loss_critic``, ``entropy``, ``episode_return``
            of the episodes completed in the iteration, ...).
        budget: the training budget and hyper-parameters, for the run's record.
        modules: the other trained networks (``"critic"``, and ``"discriminator"`` for GAIL).

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.baselines import train_ppo_reward
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> base = HighwayEnv(horizon=4, batch_size=[4], backend="torch", seed=1)
        >>> result = train_ppo_reward(
        ...     TransformedEnv(base, AdjustmentSetTransform.naive(base)),
        ...     frames=32,
        ...     frames_per_batch=32,
        ...     minibatch=16,
        ...     progress=False,
        ... )
        >>> result.method, sorted(result.modules)
        ('ppo-reward', ['critic'])
        >>> td = TransformedEnv(base, AdjustmentSetTransform.naive(base)).reset()
        >>> with set_exploration_type(ExplorationType.DETERMINISTIC):
        ...     first, second = (result.policy(td.clone())["action"] for _ in range(2))
        >>> torch.equal(first, second)  # its mode, not a sample
        True
    """

    method: str
    policy: ProbabilisticActor
    history: TensorDict
    budget: dict[str, Any]
    modules: dict[str, nn.Module]


class TrainingBudget:
    """Mixin of the baselines' frozen config dataclasses: an env-step budget split in batches.

    A subclass is a dataclass with ``frames``, ``frames_per_batch`` and ``seed`` fields; it
    calls :meth:`_check_budget` from ``__post_init__`` with the names of its positive-integer
    fields.

    Examples:
        >>> from cil_torchrl.baselines import PPOConfig
        >>> PPOConfig.from_options({"frames": 300, "frames_per_batch": 100}).iterations
        3
    """

    frames: int
    frames_per_batch: int
    seed: int

    def _check_budget(self, positive: tuple[str, ...]) -> None:
        """Positive integers where named, ``frames >= frames_per_batch``, an integer seed."""
        for name in positive:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.frames < self.frames_per_batch:
            raise ValueError(
                f"frames ({self.frames}) must be >= frames_per_batch ({self.frames_per_batch})"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")

    @classmethod
    def from_options(cls, options: Mapping[str, object]):
        """Builds the config from keyword options, naming any option that is not a field."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(options) - fields)
        if unknown:
            raise ValueError(f"unknown training options {unknown}; choose from {sorted(fields)}")
        return cls(**options)

    @property
    def iterations(self) -> int:
        """Number of collector batches (the last one may overshoot ``frames``)."""
        return math.ceil(self.frames / self.frames_per_batch)

    def collector(self, env: EnvBase, policy: nn.Module) -> Collector:
        """Seeds ``env`` with :attr:`seed` and returns a TorchRL collector of ``iterations``
        batches of ``policy``'s samples; shut it down with ``close_env=False`` (the env is the
        caller's)."""
        env.set_seed(self.seed)
        return Collector(
            env,
            policy,
            frames_per_batch=self.frames_per_batch,
            total_frames=self.iterations * self.frames_per_batch,
            exploration_type=ExplorationType.RANDOM,
            auto_register_policy_transforms=False,
        )


def validate_expert_steps(steps: TensorDictBase, view: LearnerView) -> None:
    """Checks flat expert steps against a learner's view.

    Raises:
        ValueError: naming the problem: not a 1-D TensorDict, empty, a missing key, a width
            that does not match the view, non-finite observations, values outside the
            mask, or actions of the wrong dtype, shape or range.
    """
    if not isinstance(steps, TensorDictBase):
        raise ValueError(f"expert_steps must be a TensorDict, got {type(steps).__name__}")
    if steps.batch_dims != 1:
        raise ValueError(
            f"expert_steps must be flat ([N] steps), got batch_size={tuple(steps.batch_size)}"
        )
    if steps.batch_size[0] == 0:  # TensorDict.numel() is 1 for an empty batch
        raise ValueError("expert_steps is empty")
    keys = view.keys
    missing = [k for k in keys.step_keys if k not in steps.keys(True)]
    if missing:
        raise ValueError(f"expert_steps lacks {missing}")
    obs, mask = steps.get(keys.observation), steps.get(keys.mask)
    if obs.shape[-1] != view.features or obs.ndim != 2:
        raise ValueError(
            f"expert 'observation' must be [N, {view.features}] (the env's view), got "
            f"{tuple(obs.shape)}"
        )
    if mask.shape != obs.shape or mask.dtype != torch.bool:
        raise ValueError(
            f"expert 'observation_mask' must be bool {tuple(obs.shape)}, got {mask.dtype} "
            f"{tuple(mask.shape)}"
        )
    if not torch.isfinite(obs).all():
        raise ValueError("expert 'observation' contains NaN or inf")
    if (obs[~mask] != 0).any():
        raise ValueError(
            "expert 'observation' is non-zero outside 'observation_mask' (not an adjustment-set "
            "view)"
        )
    action = steps.get(keys.action)
    if view.discrete:
        if (
            action.shape != steps.batch_size
            or action.is_floating_point()
            or action.dtype == torch.bool
        ):
            raise ValueError(
                f"expert discrete actions must be int64 [N], got {action.dtype} "
                f"{tuple(action.shape)}"
            )
        if ((action < 0) | (action >= view.num_actions)).any():
            raise ValueError(f"expert actions must lie in 0..{view.num_actions - 1}")
    else:
        if action.shape != (*steps.batch_size, view.action_dim) or not action.is_floating_point():
            raise ValueError(
                f"expert continuous actions must be float [N, {view.action_dim}], got "
                f"{action.dtype} {tuple(action.shape)}"
            )
        if not torch.isfinite(action).all():
            raise ValueError("expert actions contain NaN or inf")
        if ((action < view.action_low) | (action > view.action_high)).any():
            raise ValueError(
                f"expert actions must lie in the action spec's bounds [{view.action_low}, "
                f"{view.action_high}]"
            )


def expert_steps_from_episodes(
    episodes: TensorDictBase, transform=None, keys: ViewKeys = VIEW_KEYS
) -> TensorDict:
    """Flattens expert episodes ``[E, T]`` into the valid steps the baselines train on.

    Args:
        episodes: episodes as returned by :func:`~cil_torchrl.data.collect_episodes`
            (with ``("collector", "mask")``), already holding ``"observation"`` /
            ``"observation_mask"`` (collected through the learner's view) unless ``transform``
            is given.
        transform: an :class:`~cil_torchrl.transforms.AdjustmentSetTransform` applied offline
            (``transform(episodes)``) to compute the learner's view of raw episodes; its own
            ``keys`` are used then.
        keys: the keys of episodes already in the learner's view.

    Returns:
        A TensorDict ``[N]`` with ``"observation"``, ``"observation_mask"``, ``"step_count"``
        and ``"action"`` of every valid step.

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.baselines import expert_steps_from_episodes
        >>> from cil_torchrl.data import collect_episodes
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> env = HighwayEnv(horizon=4, batch_size=[2], backend="torch", seed=0)
        >>> episodes = collect_episodes(env, env.expert_policy(), 2, progress=False)
        >>> steps = expert_steps_from_episodes(episodes, AdjustmentSetTransform.naive(env))
        >>> steps.batch_size == torch.Size([int(episodes["collector", "mask"].sum())])
        True
    """
    if transform is not None:
        return learner_steps(transform, episodes)
    keys.check_episodes(episodes)
    missing = [k for k in keys.step_keys if k not in episodes.keys(True)]
    if missing:
        raise ValueError(f"episodes lack {missing}; pass the learner's transform")
    valid = episodes.get(keys.episode_mask)
    return episodes.select(*keys.step_keys)[valid].clone()


def completed_episode_returns(
    reward: torch.Tensor, done: torch.Tensor, carry: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Returns of the episodes that end inside a collector batch.

    Args:
        reward: ``[N, T]`` rewards of consecutive steps of ``N`` envs.
        done: ``[N, T]`` bool, True at each episode's last step.
        carry: ``[N]`` reward accumulated by each env's running episode before this batch.

    Returns:
        ``(returns, carry)``: the returns of the completed episodes (1-D, in no particular
        order) and the new carry for the next batch.
    """
    n, t = reward.shape
    total = carry[:, None] + reward.cumsum(-1)
    steps = torch.arange(t, device=reward.device).expand(n, t)
    last_done = torch.where(done, steps, torch.full_like(steps, -1)).cummax(-1).values
    before = torch.cat([torch.full_like(last_done[:, :1], -1), last_done[:, :-1]], -1)
    base = torch.where(before >= 0, total.gather(-1, before.clamp_min(0)), torch.zeros_like(total))
    returns = (total - base)[done]
    end = last_done[:, -1]
    new_carry = total[:, -1] - torch.where(
        end >= 0, total.gather(-1, end.clamp_min(0)[:, None])[:, 0], torch.zeros_like(carry)
    )
    return returns, new_carry
