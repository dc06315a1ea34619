"""One training seed of the π-backdoor experiment: expert data, every method trained, evaluated.

:func:`run_seed` is the unit the runner caches (:class:`~cil_torchrl.evaluation.aggregate.SeedRun`)
and :func:`prefetch_expert_data` the parallel collection of every pending seed's expert data; the
env seeds are fixed offsets of the training seed (:mod:`cil_torchrl.pipeline.config`).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from cil_torchrl._io import temporary_sibling
from cil_torchrl.bounds import known_reward_range
from cil_torchrl.data import ExpertDataset, collect_episodes, collect_expert_data, episode_returns
from cil_torchrl.evaluation.aggregate import ActionRecord, SeedRun
from cil_torchrl.pipeline.config import (
    EVAL_SEED_OFFSET,
    INTERACTION_SEED_OFFSET,
    ExperimentConfig,
    expert_key,
    seed_key,
)
from cil_torchrl.pipeline.methods import TrainContext, get_method
from cil_torchrl.pipeline.runs import Ledger, RunCache
from cil_torchrl.policies import sequence_env_transforms
from cil_torchrl.transforms import VIEW_KEYS, learner_episodes, learner_steps

__all__ = ["run_seed", "prefetch_expert_data"]


def _split_variable(env) -> str | None:
    """The binary observed variable whose influence Fig. 10 measures (``W``), if any."""
    for var in env.variables:
        if var.name == "W" and var.observed and var.kind == "discrete" and var.n == 2:
            return "W"
    return None


def _action_pairs(policy, data: TensorDictBase) -> torch.Tensor:
    """``[2, N]``: the expert's and the policy's deterministic actions on held-out expert data.

    ``data`` is flat steps (an MLP view) or whole episodes with their mask (a step view, run
    in recurrent mode).
    """
    with (
        torch.no_grad(),
        set_exploration_type(ExplorationType.DETERMINISTIC),
        set_recurrent_mode(True),
    ):
        actions = policy(data.exclude("action").clone()).get("action")
    expert = data.get("action")
    if VIEW_KEYS.episode_mask in data.keys(True):
        mask = data.get(VIEW_KEYS.episode_mask)
        expert, actions = expert[mask], actions[mask]
    return torch.stack([expert, actions])


def _rollout_record(
    episodes: TensorDictBase, split: str | None
) -> tuple[torch.Tensor, ActionRecord]:
    """The episodes' returns and actions (with ``W`` when the env has one)."""
    mask = episodes.get(VIEW_KEYS.episode_mask)
    w = episodes.get(("observed", split)) if split is not None else None
    return episode_returns(episodes), ActionRecord(episodes.get("action"), mask, w)


def _expert_episodes(
    config: ExperimentConfig,
    make_env: Callable[..., Any],
    env_seed: int,
    n: int,
    cache: RunCache,
    label: str,
) -> TensorDictBase:
    """``n`` expert episodes on ``env_seed``, from the cache when this data was collected before."""

    def collect() -> TensorDictBase:
        env = make_env(env_seed)
        try:
            return collect_episodes(env, env.expert_policy(), n, progress=config.progress and label)
        finally:
            env.close()

    metadata = {"env": config.env, "env_seed": env_seed}
    return cache.expert_data(expert_key(config, env_seed, n), collect, metadata)


def prefetch_expert_data(
    config: ExperimentConfig, make_env: Callable[..., Any], cache: RunCache
) -> None:
    """Collects, by ``config.workers`` processes, the expert data of every training seed still to
    run (its training and evaluation collections) into the cache, where :func:`run_seed` finds
    it: the same episodes as collecting them one seed at a time."""
    jobs = [
        (env_seed, n)
        for seed in config.seeds
        if not cache.has_seed_result(seed_key(config, seed))
        for env_seed, n in (
            (seed, config.episodes),
            (EVAL_SEED_OFFSET + seed, config.eval_episodes),
        )
        if not cache.has_expert_data(expert_key(config, env_seed, n))
    ]
    label = config.progress and f"expert data ({config.workers} workers)"
    data = collect_expert_data(make_env, jobs, workers=config.workers, progress=label)
    for (env_seed, n), episodes in zip(jobs, data, strict=True):
        metadata = {"env": config.env, "env_seed": env_seed}
        cache.expert_data(expert_key(config, env_seed, n), lambda e=episodes: e, metadata)


def _save_dataset(dataset: ExpertDataset, path: Path, ledger: Ledger) -> None:
    """``--save-data``: the dataset folder, renamed into place whole (kept when already there)
    and recorded in the run's ledger."""
    if path.is_dir():
        return  # written by an earlier, interrupted attempt at this same configuration
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    dataset.save(tmp)
    tmp.rename(path)
    ledger.record(path)


def _save_policy(policy: torch.nn.Module, path: Path, ledger: Ledger) -> None:
    """``--save-policies``: one trained policy, written whole, renamed into place and recorded
    in the run's ledger."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    torch.save(policy, tmp)
    tmp.rename(path)
    ledger.record(path)


def run_seed(
    config: ExperimentConfig, seed: int, make_env: Callable[..., Any], views, cache: RunCache, env
) -> SeedRun:
    """One training seed, start to finish (``env``: any instance of the env, for its sizes).

    The expert's data on env seed ``seed`` and its evaluation episodes on ``EVAL_SEED_OFFSET +
    seed`` (both through ``cache``); every method trained on the same data in its own view, with
    network initialisation and on-policy interaction seeded by ``seed``; each evaluated by
    interventional rollouts on the held-out seed, and its actions compared with the expert's on
    the held-out expert episodes.
    """
    run = SeedRun()
    progress = config.progress
    split = _split_variable(env)
    episodes = _expert_episodes(
        config, make_env, seed, config.episodes, cache, f"seed {seed}: expert data"
    )
    dataset = ExpertDataset(episodes, {"env": config.env, "seed": seed, "horizon": env.horizon})
    if config.save_data:
        _save_dataset(dataset, Path(config.out) / "data" / f"seed{seed}", Ledger(config.out))
    eval_seed = EVAL_SEED_OFFSET + seed
    expert_eval = _expert_episodes(
        config, make_env, eval_seed, config.eval_episodes, cache, f"seed {seed}: expert eval"
    )
    run.returns["expert"], run.actions["expert"] = _rollout_record(expert_eval, split)
    settings = config.train_settings()
    used = {get_method(name).view for name in config.methods}
    # each view of the expert data (for fitting) and of the held-out expert episodes (for the
    # confusion matrices) is computed once, however many methods share it
    prepare = learner_episodes if config.imitator != "mlp" else learner_steps
    train_steps = {v: prepare(views[v], dataset.episodes) for v in used}
    eval_steps = {v: prepare(views[v], expert_eval) for v in used}
    for name in config.methods:
        method = get_method(name)
        view = views[method.view]
        steps = train_steps[method.view]

        def make_view_env(env_seed: int, view=view):
            return TransformedEnv(make_env(env_seed), view.clone())

        with torch.random.fork_rng(devices=[]):  # network initialisation draws from torch's RNG
            torch.manual_seed(seed)
            context = TrainContext(
                view,
                env.action,
                env.horizon,
                partial(make_view_env, INTERACTION_SEED_OFFSET + seed),
                episodes=dataset.episodes,
                reward_range=known_reward_range(env),
            )
            trained = method.train(context, steps, settings, seed)
        run.history[name], run.budget[name] = trained.history, trained.budget
        if config.save_policies:
            _save_policy(
                trained.policy,
                Path(config.out) / "policies" / f"seed{seed}" / f"{name}.pt",
                Ledger(config.out),
            )
        eval_env = make_view_env(eval_seed)
        if config.imitator != "mlp":  # episode starts and the recurrent state, carried step to step
            eval_env.append_transform(sequence_env_transforms(trained.policy))
        with torch.random.fork_rng(devices=[]):  # the imitator samples its actions from torch's RNG
            torch.manual_seed(eval_seed)
            rollouts = collect_episodes(
                eval_env,
                trained.policy,
                config.eval_episodes,
                progress=progress and f"seed {seed}: {name} eval",
            )
        eval_env.close()
        run.returns[name], run.actions[name] = _rollout_record(rollouts, split)
        with torch.random.fork_rng(devices=[]):  # the random policy samples in any mode
            torch.manual_seed(eval_seed)
            run.confusion[name] = _action_pairs(trained.policy, eval_steps[method.view])
    return run
