"""PPO with TorchRL's pieces, and the "what if we had rewards" baseline built on it.

:func:`run_ppo` is the on-policy loop every baseline shares: a
:class:`torchrl.collectors.Collector` gathers rollouts of the current policy in the learner's
view, an optional reward hook replaces the env's reward (GAIL),
:class:`torchrl.objectives.value.GAE` computes advantages and value targets, and
:class:`torchrl.objectives.ClipPPOLoss` updates the actor and the critic over shuffled minibatches.

The horizon of a confounded env is part of its task, so reaching it (``truncated``) ends the
return exactly like a crash (``terminated``): GAE reads ``"done"`` as its terminal flag and
never bootstraps past the last step. A batch that stops mid-episode still bootstraps with
``V(next)``.

:func:`train_ppo_reward` trains on the env's own (latent) reward while seeing only the
learner's view: the reference of what reward-based RL reaches with the imitator's inputs.

References:
    * J. Schulman, F. Wolski, P. Dhariwal, A. Radford and O. Klimov. "Proximal Policy Optimization
      Algorithms". arXiv:1707.06347, 2017.
    * J. Schulman, P. Moritz, S. Levine, M. Jordan and P. Abbeel. "High-Dimensional Continuous
      Control Using Generalized Advantage Estimation". International Conference on Learning
      Representations (ICLR), 2016.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm.auto import tqdm

from cil_torchrl.baselines.common import (
    BaselineResult,
    LearnerView,
    TrainingBudget,
    completed_episode_returns,
    make_actor,
    make_critic,
)

__all__ = ["PPOConfig", "run_ppo", "train_ppo_reward"]

#: a reward hook: writes ``("next", "reward")`` into a collected batch and returns its statistics
RewardHook = Callable[[TensorDictBase], Mapping[str, torch.Tensor]]


@dataclasses.dataclass(frozen=True)
class PPOConfig(TrainingBudget):
    """The budget and hyper-parameters of a PPO run (all recorded in the result).

    Args:
        frames: total env steps collected.
        frames_per_batch: env steps per iteration (rounded up to a multiple of the env's
            batch size by the collector).
        ppo_epochs: passes over each batch.
        minibatch: steps per gradient step.
        lr: Adam learning rate of the actor and critic (and of a GAIL discriminator).
        gamma: discount.
        lmbda: GAE's λ.
        entropy_coef: weight of the entropy bonus.
        clip_epsilon: PPO's ratio clip.
        max_grad_norm: gradient-norm clip.
        hidden: width of the hidden layers of every network.
        seed: seeds the networks, the env and the minibatch order.

    Examples:
        >>> from cil_torchrl.baselines import PPOConfig
        >>> PPOConfig(frames=2000, frames_per_batch=200).iterations
        10
    """

    frames: int = 20_000
    frames_per_batch: int = 1_000
    ppo_epochs: int = 4
    minibatch: int = 250
    lr: float = 3e-3
    gamma: float = 0.99
    lmbda: float = 0.95
    entropy_coef: float = 1e-2
    clip_epsilon: float = 0.2
    max_grad_norm: float = 0.5
    hidden: int = 64
    seed: int = 0

    def __post_init__(self) -> None:
        self._check_budget(("frames", "frames_per_batch", "ppo_epochs", "minibatch", "hidden"))
        checks = {
            "lr": self.lr > 0,
            "gamma": 0 < self.gamma <= 1,
            "lmbda": 0 <= self.lmbda <= 1,
            "entropy_coef": self.entropy_coef >= 0,
            "clip_epsilon": self.clip_epsilon > 0,
            "max_grad_norm": self.max_grad_norm > 0,
        }
        for name, ok in checks.items():  # `not ok` also catches NaN
            if not ok:
                raise ValueError(f"{name} is out of range: {getattr(self, name)!r}")


def run_ppo(
    env: EnvBase,
    actor: torch.nn.Module,
    critic: torch.nn.Module,
    config: PPOConfig,
    *,
    reward_hook: RewardHook | None = None,
    progress: bool | str = True,
) -> TensorDict:
    """Trains ``actor`` and ``critic`` with clipped PPO on rollouts in ``env``.

    The caller seeds torch; this function seeds ``env`` with ``config.seed``.

    Args:
        env: the learner's view (a batched ``TransformedEnv``).
        actor: a ``ProbabilisticActor`` writing ``"action"`` and ``"action_log_prob"``.
        critic: a value network writing ``"state_value"``.
        config: budget and hyper-parameters.
        reward_hook: replaces the reward: called on each collected batch ``[N, T]`` from
            which ``("next", "reward")`` was removed, it must write a new one and returns
            statistics to record. ``None`` trains on the env's reward.
        progress: show a progress bar (a string is used as its label).

    Returns:
        The history, a TensorDict ``[iterations]``: ``frames``, ``env_reward`` (mean latent
        reward per step, recorded for monitoring only), ``episode_return`` (mean latent return
        of the episodes completed in the iteration, NaN if none), ``episodes``, PPO's
        ``loss_objective`` / ``loss_critic`` / ``loss_entropy`` / ``entropy`` /
        ``kl_approx`` / ``clip_fraction`` (means over the iteration's gradient steps), and
        whatever the reward hook returns.
    """
    gae = GAE(gamma=config.gamma, lmbda=config.lmbda, value_network=critic, average_gae=False)
    gae.set_keys(terminated="done")
    loss_module = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=config.clip_epsilon,
        entropy_coeff=config.entropy_coef,
        normalize_advantage=True,
        loss_critic_type="smooth_l1",
    )
    loss_module.set_keys(terminated="done")
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=config.lr)
    order = torch.Generator().manual_seed(config.seed)
    collector = config.collector(env, actor)
    carry = torch.zeros(env.batch_size, device=env.device)
    history, frames = [], 0
    label = progress if isinstance(progress, str) else "ppo"
    try:
        with tqdm(
            total=config.iterations, desc=label, unit="it", disable=not progress, leave=False
        ) as bar:
            for batch in collector:
                frames += batch.numel()
                env_reward = batch.get(("next", "reward"))[..., 0]
                returns, carry = completed_episode_returns(
                    env_reward, batch.get(("next", "done"))[..., 0], carry
                )
                record = {
                    "frames": torch.tensor(frames),
                    "env_reward": env_reward.mean(),
                    "episode_return": returns.mean()
                    if returns.numel()
                    else torch.tensor(float("nan")),
                    "episodes": torch.tensor(returns.numel()),
                }
                if reward_hook is not None:
                    batch = batch.exclude(("next", "reward"))
                    record.update(reward_hook(batch))
                with torch.no_grad():
                    gae(batch)
                record.update(_update(loss_module, optimizer, batch.reshape(-1), config, order))
                history.append(
                    TensorDict({k: torch.as_tensor(v).detach().float() for k, v in record.items()})
                )
                collector.update_policy_weights_()
                bar.update()
    finally:
        collector.shutdown(close_env=False)  # the env belongs to the caller
    return torch.stack(history)


_PPO_STATS = (
    "loss_objective",
    "loss_critic",
    "loss_entropy",
    "entropy",
    "kl_approx",
    "clip_fraction",
)


def _update(
    loss_module: ClipPPOLoss,
    optimizer: torch.optim.Optimizer,
    flat: TensorDictBase,
    config: PPOConfig,
    order: torch.Generator,
) -> dict[str, torch.Tensor]:
    """``ppo_epochs`` passes of shuffled minibatch steps; returns the mean of each statistic."""
    sums = dict.fromkeys(_PPO_STATS, 0.0)
    steps = 0
    for _ in range(config.ppo_epochs):
        for idx in torch.randperm(flat.shape[0], generator=order).split(config.minibatch):
            out = loss_module(flat[idx])
            loss = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(loss_module.parameters(), config.max_grad_norm)
            optimizer.step()
            for k in _PPO_STATS:
                sums[k] += out[k].detach()
            steps += 1
    return {k: v / steps for k, v in sums.items()}


def train_ppo_reward(env: EnvBase, *, progress: bool | str = True, **config) -> BaselineResult:
    """PPO on the env's (latent) reward, seeing only the learner's view.

    The "what if we had rewards" reference: the policy and critic read the same
    ``"observation"`` / ``"observation_mask"`` / ``"step_count"`` as the imitators, and the
    env's reward, which imitators never see, drives the update.

    Args:
        env: the learner's view (a batched ``TransformedEnv``).
        progress: show a progress bar.
        **config: fields of :class:`PPOConfig` (``frames``, ``frames_per_batch``,
            ``ppo_epochs``, ``minibatch``, ``lr``, ``gamma``, ``lmbda``, ``entropy_coef``,
            ``clip_epsilon``, ``max_grad_norm``, ``hidden``, ``seed``).

    Returns:
        A :class:`~cil_torchrl.baselines.BaselineResult` (``method="ppo-reward"``).

    Raises:
        ValueError: an env without a learner's view, or a bad budget value.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.baselines import train_ppo_reward
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> base = HighwayEnv(horizon=4, batch_size=[4], backend="torch", seed=0)
        >>> env = TransformedEnv(base, AdjustmentSetTransform.naive(base))
        >>> result = train_ppo_reward(
        ...     env, frames=64, frames_per_batch=32, minibatch=16, progress=False
        ... )
        >>> result.history.batch_size
        torch.Size([2])
    """
    settings = PPOConfig.from_options(config)
    LearnerView.of(env)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(settings.seed)
        actor = make_actor(env, hidden=settings.hidden)
        critic = make_critic(env, hidden=settings.hidden)
        history = run_ppo(
            env, actor, critic, settings, progress="ppo-reward" if progress is True else progress
        )
    return BaselineResult(
        "ppo-reward", actor, history, dataclasses.asdict(settings), {"critic": critic}
    )
