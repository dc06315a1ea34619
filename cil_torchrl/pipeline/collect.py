"""Whole-episode collection with TorchRL collectors.

Observational data (the expert acting) and interventional rollouts (an imitator acting) are
collected the same way: a :class:`torchrl.collectors.Collector` over a batched env, reset at
each iteration, so each batch holds exactly one fresh episode per env. Steps after an episode
ends (a crash) belong to the next, unfinished episode and are masked out rather than kept, so
long episodes are never under-represented the way "first ``k`` finished trajectories" would.
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType
from tqdm.auto import tqdm

__all__ = ["collect_episodes", "episode_mask", "episode_returns"]

MASK_KEY = ("collector", "mask")


def episode_mask(batch: TensorDictBase) -> torch.Tensor:
    """``[N, T]`` bool: the steps of each row's first episode (rows start at a reset)."""
    ids = batch.get(("collector", "traj_ids"))
    return ids == ids[..., :1]


def collect_episodes(
    env: EnvBase,
    policy,
    num_episodes: int,
    *,
    horizon: int | None = None,
    exploration_type: ExplorationType = ExplorationType.RANDOM,
    progress: bool | str = True,
) -> TensorDict:
    """Collects ``num_episodes`` complete episodes of ``policy`` in ``env``.

    Args:
        env: a batched env (``batch_size=[N]``; N episodes run side by side), optionally a
            ``TransformedEnv`` holding a learner's view.
        policy: a TensorDict policy writing ``"action"``.
        num_episodes: number of episodes to return.
        horizon: steps per episode (default: ``env.horizon`` of the base env).
        exploration_type: how probabilistic policies act (``RANDOM`` samples from the fitted
            conditional, as the π-backdoor guarantee requires).
        progress: show a progress bar (a string is used as its label).

    Returns:
        A TensorDict ``[num_episodes, T]`` in TorchRL's layout (root and ``"next"``), with
        ``("collector", "mask")`` marking each episode's steps.

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> env = HighwayEnv(horizon=5, batch_size=[8], backend="torch", seed=0)
        >>> episodes = collect_episodes(env, env.expert_policy(), 10, progress=False)
        >>> episodes.batch_size
        torch.Size([10, 5])
    """
    if isinstance(num_episodes, bool) or not isinstance(num_episodes, int) or num_episodes < 1:
        raise ValueError(f"num_episodes must be an integer >= 1, got {num_episodes!r}")
    if len(env.batch_size) != 1:
        raise ValueError(f"collect_episodes needs a batched env (batch_size=[N]), got batch_size={tuple(env.batch_size)}")
    if horizon is None:
        horizon = getattr(env, "base_env", env).horizon
    n_envs = env.batch_size[0]
    rounds = math.ceil(num_episodes / n_envs)
    collector = Collector(
        env,
        policy,
        frames_per_batch=n_envs * horizon,
        total_frames=rounds * n_envs * horizon,
        reset_at_each_iter=True,
        exploration_type=exploration_type,
        auto_register_policy_transforms=False,
    )
    label = progress if isinstance(progress, str) else "collecting episodes"
    batches = []
    try:
        with tqdm(total=num_episodes, desc=label, unit="ep", disable=not progress, leave=False) as bar:
            for batch in collector:
                batch = batch.clone()
                batch.set(MASK_KEY, episode_mask(batch))
                batches.append(batch)
                bar.update(min(n_envs, num_episodes - bar.n))
    finally:
        collector.shutdown(close_env=False)
    return torch.cat(batches, 0)[:num_episodes]


def episode_returns(episodes: TensorDictBase) -> torch.Tensor:
    """``[E]`` sum of rewards over each episode's own steps."""
    reward = episodes.get(("next", "reward"))[..., 0]
    return (reward * episodes.get(MASK_KEY)).sum(-1)
