"""Guard rails of the envs: the lazy module lists its classes, devices, stepping past the
horizon."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import step_mdp

import cil_torchrl.envs as envs
from cil_torchrl.envs import HighwayEnv, check_device


def test_dir_lists_the_lazy_env_classes():
    listed = dir(envs)
    for name in (
        "HighwayEnv",
        "HighwayMDPEnv",
        "MNISTDigitsEnv",
        "RacetrackEnv",
        "SingleStepHighwayEnv",
        "make_env",
    ):
        assert name in listed
    assert set(envs.__all__) <= set(listed)


@pytest.mark.skipif(
    torch.cuda.is_available(), reason="checks the message on a machine without CUDA"
)
@pytest.mark.parametrize("device", ["cuda", "cuda:0", torch.device("cuda")])
def test_cuda_without_cuda_is_a_clear_error(device):
    with pytest.raises(ValueError, match=r"CUDA is not available here.*use device='cpu'"):
        HighwayEnv(horizon=3, backend="torch", device=device)
    with pytest.raises(ValueError, match="CUDA is not available"):
        check_device(device)


def test_cpu_devices_pass():
    assert check_device("cpu") == torch.device("cpu") and check_device(None) is None


def test_stepping_past_the_horizon_without_reset_raises():
    env = HighwayEnv(horizon=2, batch_size=[3], backend="torch", seed=0)
    td = env.reset()
    for _ in range(2):
        td["action"] = td["expert_action"]
        td = step_mdp(env.step(td))
    assert (td["step_count"] == 2).all() and td["truncated"].all()
    td["action"] = td["expert_action"]
    with pytest.raises(
        RuntimeError, match=r"stepping past the horizon \(2 steps\) without a reset"
    ):
        env.step(td)
    # a partial reset of the truncated envs makes stepping legal again
    td = env.reset()
    td["action"] = td["expert_action"]
    assert (env.step(td)["next", "step_count"] == 1).all()


def test_rollouts_and_step_and_maybe_reset_reset_for_you():
    env = HighwayEnv(horizon=2, batch_size=[3], backend="torch", seed=0)
    rollout = env.rollout(7, env.expert_policy(), break_when_any_done=False)
    assert rollout["next", "step_count"][0, :, 0].tolist() == [1, 2, 1, 2, 1, 2, 1]
    assert env.observation_spec["step_count"].is_in(rollout["next", "step_count"][:, 5])
    td = env.reset()
    for _ in range(5):
        td["action"] = td["expert_action"]
        _, td = env.step_and_maybe_reset(td)
    assert (td["step_count"] <= 2).all()


@pytest.mark.parametrize("batch_size", [[-1], -1, [0], [2.5], [2, 2], "4", [True]])
def test_a_bad_batch_size_is_a_clear_value_error(batch_size):
    with pytest.raises(
        ValueError, match=r"batch_size must be \(\) or \(N,\) with an integer N >= 1"
    ):
        HighwayEnv(horizon=2, batch_size=batch_size, backend="torch", seed=0)


def test_numpy_and_torch_sizes_still_work():
    import numpy as np
    import torch

    for batch_size in ([np.int64(3)], torch.Size([3]), (3,)):
        assert HighwayEnv(horizon=2, batch_size=batch_size, seed=0).batch_size == (3,)
