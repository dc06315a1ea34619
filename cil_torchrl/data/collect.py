"""Whole-episode collection with TorchRL collectors.

Observational data (the expert acting) and interventional rollouts (an imitator acting) are
collected the same way: a :class:`torchrl.collectors.Collector` over a batched env, reset at
each iteration, so each batch holds exactly one fresh episode per env. Steps after an episode
ends (a crash) belong to the next, unfinished episode and are masked out rather than kept, so
long episodes are never under-represented the way "first ``k`` finished trajectories" would.

:func:`collect_shards` spreads a collection over worker processes (one env per seed, each
collected by :func:`collect_episodes` in a forked worker) for slow simulators, with the same
episodes as one process collecting the seeds one after another; :func:`collect_expert_data` does
the same for the expert's own policy and a list of ``(env seed, episodes)`` jobs (an
experiment's training and evaluation collections).
"""

from __future__ import annotations

import math
import multiprocessing
import pickle
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from functools import partial

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType
from tqdm.auto import tqdm

from cil_torchrl.transforms import VIEW_KEYS

__all__ = [
    "collect_episodes",
    "collect_expert_data",
    "collect_shards",
    "episode_mask",
    "episode_returns",
]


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
        raise ValueError(
            "collect_episodes needs a batched env (batch_size=[N]), got "
            f"batch_size={tuple(env.batch_size)}"
        )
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
        with tqdm(
            total=num_episodes, desc=label, unit="ep", disable=not progress, leave=False
        ) as bar:
            for batch in collector:
                batch = batch.clone()
                batch.set(VIEW_KEYS.episode_mask, episode_mask(batch))
                batches.append(batch)
                bar.update(min(n_envs, num_episodes - bar.n))
    finally:
        collector.shutdown(close_env=False)
    return torch.cat(batches, 0)[:num_episodes]


def episode_returns(episodes: TensorDictBase) -> torch.Tensor:
    """``[E]`` sum of rewards over each episode's own steps."""
    reward = episodes.get(("next", "reward"))[..., 0]
    return (reward * episodes.get(VIEW_KEYS.episode_mask)).sum(-1)


def collect_shards(
    make_env: Callable[[int], EnvBase],
    seeds: Sequence[int],
    policy,
    episodes_per_shard: int,
    *,
    workers: int = 1,
    exploration_type: ExplorationType = ExplorationType.RANDOM,
) -> TensorDict:
    """Episodes from one env per seed (a *shard*), optionally collected by parallel workers.

    Shard ``k`` is ``collect_episodes(make_env(seeds[k]), policy, episodes_per_shard)``; the
    result is the shards concatenated in seed order, ``[len(seeds) * episodes_per_shard, T]``.
    With ``workers > 1`` the shards are collected by a pool of ``workers`` forked processes
    (``concurrent.futures`` on a ``"fork"`` context, so a worker starts in milliseconds, with
    the parent's imports), each running exactly the one-process code on its shards and sending
    each shard back once: no per-step synchronisation between workers. The episodes are the
    same bit for bit: each env draws only from its own generator, seeded by its shard's seed.
    That holds for policies that draw no random numbers of their own (the expert); a sampling
    imitator would draw from each worker's torch generator instead. (A
    :class:`torchrl.collectors.MultiSyncCollector` was slower than one process here: it spawns
    fresh interpreters that import torch, torchrl and the simulator, and synchronises the
    workers at every batch; measured in ``benchmarks/bench_collect.py``.) Linux and macOS only
    (``fork``).

    This is what makes slow simulators (the highway-env backend steps its vehicles in Python)
    scale with cores: the work per shard is fixed by the seeds, the parallelism is free.

    Args:
        make_env: ``seed -> batched env``; with ``workers > 1`` it is sent to the worker
            processes, so it must pickle: a :func:`functools.partial` of an importable class.
        seeds: one env seed per shard (distinct).
        policy: a TensorDict policy writing ``"action"`` (pickled to the workers).
        episodes_per_shard: episodes of each shard.
        workers: processes stepping shards side by side (1: this process, one shard after another).
        exploration_type: how probabilistic policies act.

    Returns:
        A TensorDict ``[len(seeds) * episodes_per_shard, T]`` as :func:`collect_episodes` returns,
        with ``("collector", "traj_ids")`` renumbered from 0 in order (the same whoever collected).

    Examples:
        >>> from functools import partial
        >>> from cil_torchrl.envs import HighwayEnv
        >>> make_env = partial(HighwayEnv, horizon=3, batch_size=[4], backend="torch")
        >>> policy = make_env(seed=0).expert_policy()
        >>> episodes = collect_shards(lambda s: make_env(seed=s), [0, 1], policy, 4)
        >>> episodes.batch_size
        torch.Size([8, 3])
    """
    seeds = list(seeds)
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct env seeds, one per shard, got {seeds!r}")
    collect = partial(
        _collect_shard,
        make_env,
        policy=policy,
        episodes=episodes_per_shard,
        exploration_type=exploration_type,
    )
    return _renumber_trajectories(_map_jobs(collect, seeds, workers))


def collect_expert_data(
    make_env: Callable[[int], EnvBase],
    jobs: Sequence[tuple[int, int]],
    *,
    workers: int = 1,
    progress: bool | str = False,
) -> list[TensorDict]:
    """The expert's episodes for each ``(env_seed, episodes)`` job, optionally by parallel workers.

    Job ``(s, n)`` is ``collect_episodes(env, env.expert_policy(), n)`` on ``env = make_env(s)``
    (closed afterwards): the same episodes bit for bit whichever process collects it and however
    many workers there are, since each env draws only from its own seeded generator and the
    expert draws nothing. With ``workers > 1`` the jobs run in a pool of forked processes, one
    transfer per job (see :func:`collect_shards`), which is what makes the slow highway-env
    backend scale with cores. This is how :func:`~cil_torchrl.pipeline.run_experiment` collects
    its seeds' expert data with ``ExperimentConfig(workers=...)``.

    Args:
        make_env: ``seed -> batched env``; with ``workers > 1`` it must pickle (a
            :func:`functools.partial` of an importable class, not a closure).
        jobs: ``(env_seed, episodes)`` pairs, collected in this order.
        workers: processes collecting jobs side by side (1: this process, one after another).
        progress: a progress bar over finished jobs (a string is its label).

    Returns:
        One TensorDict ``[episodes, T]`` per job, in the order of ``jobs``.

    Raises:
        ValueError: ``workers`` is not an integer >= 1, or ``make_env`` does not pickle while
            ``workers > 1``.

    Examples:
        >>> from functools import partial
        >>> from cil_torchrl.envs import HighwayEnv
        >>> make_env = partial(HighwayEnv, horizon=3, batch_size=[4], backend="torch")
        >>> data = collect_expert_data(lambda s: make_env(seed=s), [(0, 4), (7, 2)])
        >>> [d.batch_size for d in data]
        [torch.Size([4, 3]), torch.Size([2, 3])]
    """
    work = partial(_collect_expert_job, make_env)
    return _map_jobs(work, list(jobs), workers, progress=progress)


def _collect_expert_job(make_env: Callable[[int], EnvBase], job: tuple[int, int]) -> TensorDict:
    seed, episodes = job
    env = make_env(seed)
    try:
        return collect_episodes(env, env.expert_policy(), episodes, progress=False)
    finally:
        env.close()


def _map_jobs(
    work: Callable, items: Sequence, workers: int, *, progress: bool | str = False
) -> list[TensorDict]:
    """``[work(i) for i in items]``, by a pool of ``workers`` forked processes when ``> 1``."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    label = progress if isinstance(progress, str) else "collection jobs"
    bar = partial(tqdm, total=len(items), desc=label, disable=not progress)
    if workers == 1 or len(items) < 2:
        return list(bar(work(i) for i in items))
    try:
        pickle.dumps(work)
    except (pickle.PicklingError, AttributeError, TypeError) as err:
        raise ValueError(
            "with workers > 1, make_env and the policy are sent to worker processes and must "
            f"pickle (a functools.partial of an importable class, not a closure): {err}"
        ) from None
    # forked workers: no interpreter start-up or imports to pay, and one transfer per job (no
    # per-step synchronisation); each worker runs exactly the serial code on its items
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(
        min(workers, len(items)), mp_context=context, initializer=_one_thread
    ) as pool:
        return list(bar(pool.map(work, items)))


def _renumber_trajectories(shards: list[TensorDict]) -> TensorDict:
    """The shards concatenated, ``("collector", "traj_ids")`` renumbered ``0, 1, ...`` in order.

    A collector numbers trajectories by its own bookkeeping (a multi-process one offsets each
    worker's); renumbering makes the ids a function of the episodes alone.
    """
    offset, out = 0, []
    for shard in shards:
        _, ids = torch.unique(shard.get(("collector", "traj_ids")), return_inverse=True)
        shard.set(("collector", "traj_ids"), ids + offset)
        offset += int(ids.max()) + 1
        out.append(shard)
    return torch.cat(out, 0)


def _one_thread() -> None:
    """A forked worker's torch runs on one thread (the shards already use the cores)."""
    torch.set_num_threads(1)


def _collect_shard(
    make_env: Callable[[int], EnvBase],
    seed: int,
    *,
    policy,
    episodes: int,
    exploration_type: ExplorationType,
) -> TensorDict:
    """One shard: ``episodes`` episodes of ``make_env(seed)``, the env closed afterwards."""
    env = make_env(seed)
    try:
        return collect_episodes(
            env, policy, episodes, exploration_type=exploration_type, progress=False
        )
    finally:
        env.close()
