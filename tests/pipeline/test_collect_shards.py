"""Expert collection across worker processes equals the one-process collection bit for bit."""

from __future__ import annotations

from functools import partial

import pytest
import torch

from cil_torchrl.envs import HighwayEnv
from cil_torchrl.pipeline.collect import collect_episodes, collect_expert_data, collect_shards


def _highway(seed: int, backend: str = "highway-env"):
    return HighwayEnv(
        horizon=4, batch_size=[3], seed=seed, backend=backend, brake_light="exogenous"
    )


@pytest.mark.parametrize("backend", [pytest.param("highway-env", marks=pytest.mark.slow), "torch"])
def test_workers_collect_the_same_episodes_bit_for_bit(backend):
    make_env = partial(_highway, backend=backend)
    policy = make_env(0).expert_policy()
    serial = collect_shards(make_env, [3, 8], policy, 5)  # one process, shard after shard
    parallel = collect_shards(make_env, [3, 8], policy, 5, workers=2)  # a pool of 2 forked workers
    assert serial.batch_size == parallel.batch_size == torch.Size([10, 4])
    assert set(serial.keys(True, True)) == set(parallel.keys(True, True))
    for key in serial.keys(True, True):
        assert torch.equal(serial[key], parallel[key]), key
    # each shard is exactly what collect_episodes gives on that seed's env
    env = make_env(8)
    alone = collect_episodes(env, policy, 5, progress=False)
    for key in set(alone.keys(True, True)) - {
        ("collector", "traj_ids")
    }:  # ids: the collector's bookkeeping
        assert torch.equal(alone[key], serial[5:][key]), key
    assert not torch.equal(
        serial[:5]["observed", "W"], serial[5:]["observed", "W"]
    )  # the shards differ


def test_shards_are_checked():
    with pytest.raises(ValueError, match="distinct"):
        collect_shards(_highway, [1, 1], None, 2)
    with pytest.raises(ValueError, match="workers"):
        collect_shards(_highway, [1, 2], None, 2, workers=0)


def test_expert_data_jobs_equal_serial_collections():
    make_env = partial(_highway, backend="torch")
    jobs = [(3, 4), (1_000_003, 2), (8, 4)]
    parallel = collect_expert_data(make_env, jobs, workers=2)
    for (seed, n), got in zip(jobs, parallel, strict=True):
        env = make_env(seed)
        alone = collect_episodes(env, env.expert_policy(), n, progress=False)
        assert got.batch_size == alone.batch_size == torch.Size([n, 4])
        for key in alone.keys(True, True):
            assert torch.equal(alone[key], got[key]), (seed, key)


def test_workers_need_a_make_env_that_pickles():
    def closure(seed):  # a local function cannot be sent to a worker process
        return _highway(seed, backend="torch")

    with pytest.raises(ValueError, match="must pickle"):
        collect_expert_data(closure, [(0, 2), (1, 2)], workers=2)
    assert len(collect_expert_data(closure, [(0, 2), (1, 2)])) == 2  # one process: no pickling


def test_experiment_with_workers_computes_the_same_results(tmp_path, monkeypatch):
    """``workers`` changes who collects the expert data, not the data: same results, same
    hash, and the prefetch collects each seed's two collections once."""
    from cil_torchrl.pipeline import ExperimentConfig, run_experiment
    from cil_torchrl.pipeline import seed_run as seed_module

    def config(out, workers):
        return ExperimentConfig(
            env="highway",
            horizon=3,
            episodes=8,
            eval_episodes=8,
            seeds=(0, 1),
            num_envs=8,
            epochs=2,
            logger="none",
            out=out,
            progress=False,
            certificate=False,
            workers=workers,
        )

    jobs = []
    real = seed_module.collect_expert_data

    def counting(make_env, todo, **kwargs):
        jobs.extend(todo)
        return real(make_env, todo, **kwargs)

    monkeypatch.setattr(seed_module, "collect_expert_data", counting)
    serial = run_experiment(config(tmp_path / "serial", 1))
    assert jobs == []  # one worker: collected seed by seed, as before
    parallel = run_experiment(config(tmp_path / "parallel", 2))
    assert sorted(jobs) == [(0, 8), (1, 8), (1_000_003, 8), (1_000_004, 8)]
    assert parallel["config_hash"] == serial["config_hash"]
    for key in ("expert", "causal", "naive"):
        assert parallel[key]["per_seed"] == serial[key]["per_seed"], key
