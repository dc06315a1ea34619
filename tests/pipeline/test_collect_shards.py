"""Expert collection across worker processes equals the one-process collection bit for bit."""

from __future__ import annotations

from functools import partial

import pytest
import torch

from cil_torchrl.envs import HighwayEnv
from cil_torchrl.pipeline.collect import collect_episodes, collect_shards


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
