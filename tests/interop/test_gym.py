"""The gymnasium view: registration, gymnasium's checker, and observations equal to the TorchRL
view."""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs import TransformedEnv

import cil_torchrl  # noqa: F401  (registers the ids)
from cil_torchrl.envs import ENVIRONMENTS, make_env
from cil_torchrl.interop import GYM_IDS, ConfoundedGymEnv, gym_id, make_view
from cil_torchrl.interop.registration import (
    _ENTRY_POINT,
    _VECTOR_ENTRY_POINT,
    GYM_REGIMES,
    regime_arguments,
)
from cil_torchrl.interop.vector import ConfoundedVectorEnv
from cil_torchrl.pipeline import ExperimentConfig

from .conftest import FAST_KWARGS, NOT_IMITABLE

ALL_IDS = sorted(GYM_IDS)


def test_every_environment_has_a_registered_id():
    assert set(GYM_IDS.values()) == set(ENVIRONMENTS)
    for env_id, name in GYM_IDS.items():
        spec = gymnasium.spec(env_id)
        assert spec.entry_point == _ENTRY_POINT and spec.vector_entry_point == _VECTOR_ENTRY_POINT
        assert spec.kwargs == {"env": name, **regime_arguments(env_id)}
        regime = "paper" if env_id.endswith("-paper-v0") else "benchmark"
        assert gym_id(name, regime) == env_id
    with pytest.raises(ValueError, match="no benchmark gymnasium id"):
        gym_id("cartpole")
    with pytest.raises(ValueError, match="no paper gymnasium id"):
        gym_id("merge", "paper")


@pytest.mark.parametrize("name", sorted(ENVIRONMENTS))
def test_one_default_regime_at_every_door(name):
    """The -v0 id is what ExperimentConfig and `cil-torchrl collect` build; a -paper-v0 id exists
    exactly where the class defaults differ from it, and is those defaults."""
    from cil_torchrl import envs
    from cil_torchrl.cli import build_parser
    from cil_torchrl.cli.collect import env_arguments

    cls = getattr(envs, ENVIRONMENTS[name])
    params = inspect.signature(cls.__init__).parameters
    benchmark = regime_arguments(gym_id(name))
    assert benchmark["preset"] == cls.experiment_preset
    assert benchmark.get("backend") == ("torch" if "backend" in params else None)
    collected = env_arguments(build_parser().parse_args(["collect", name, "--out", "x"]))
    assert {k: collected[k] for k in benchmark} == benchmark
    if name != "mnist":  # the MNIST experiment has its own entry point
        config = ExperimentConfig(env=name).env_arguments()
        assert {k: config[k] for k in benchmark} == benchmark
    defaults = {k: params[k].default for k in benchmark}
    if defaults == benchmark:
        assert name not in GYM_REGIMES["paper"]
    else:
        assert regime_arguments(gym_id(name, "paper")) == defaults


def test_import_registers_without_torch(tmp_path):
    code = (
        "import sys, gymnasium, cil_torchrl\n"
        "assert 'torch' not in sys.modules, 'import cil_torchrl pulled in torch'\n"
        "assert 'cil_torchrl/Highway-v0' in gymnasium.registry\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path, env=dict(os.environ))


def _check(env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    return [str(w.message) for w in caught]


@pytest.mark.parametrize("env_id", ALL_IDS)
@pytest.mark.parametrize("view", ["causal", "naive", "expert"])
def test_check_env(env_id, view, env_kwargs):
    if env_id in NOT_IMITABLE and view == "causal":
        with pytest.raises(ValueError, match="no π-backdoor set.*cil-torchrl bounds"):
            gymnasium.make(env_id, view=view, **env_kwargs[env_id])
        return
    env = gymnasium.make(env_id, view=view, **env_kwargs[env_id])
    messages = _check(env)
    if (
        view == "expert"
    ):  # unbounded latents (speed, pose) are Box(-inf, inf), as their TorchRL specs
        assert all("infinity" in m for m in messages), messages
    else:
        assert messages == []
    env.close()


@pytest.mark.parametrize("env_id", NOT_IMITABLE)
def test_a_non_imitable_id_says_why_and_the_fix_first(env_id, env_kwargs):
    with pytest.raises(ValueError) as caught:
        gymnasium.make(env_id, view="causal", **env_kwargs[env_id])
    first, *rest = str(caught.value).splitlines()
    name = GYM_IDS[env_id]
    assert len(first) < 200 and f"`cil-torchrl bounds {name}`" in first, first
    if "Highway" in env_id:  # the fix is one argument, and the benchmark id has it
        assert "brake_light='exogenous'" in first and gym_id(name) in first
    assert rest[0].startswith("why: ") and len(rest[0]) > 20  # the open path after the first line
    assert "view='naive'" in rest[1]


def test_views_are_compact_whatever_the_horizon():
    """A view valid on a window of w steps has at most w x (one step's features) features."""
    sizes = {}
    for horizon in (4, 40):
        env = gymnasium.make("cil_torchrl/LunarLander-v0", view="causal", horizon=horizon)
        padded = make_view(env.unwrapped.base_env, "causal", window=None)
        sizes[horizon] = env.observation_space.shape[0], padded.observation_size
        one_step = make_view(env.unwrapped.base_env, "naive", window=1).observation_size
    (compact, padded_4), (compact_40, padded_40) = sizes[4], sizes[40]
    assert compact == compact_40 and compact <= 2 * one_step
    assert padded_40 > 9 * padded_4  # window=None pads to the horizon: the TorchRL layout
    highway = gymnasium.make("cil_torchrl/Highway-v0", view="causal", horizon=100).unwrapped
    assert highway.view.window == 2 and highway.observation_space.shape == (38,)
    naive = gymnasium.make("cil_torchrl/Highway-v0", view="naive", horizon=100).unwrapped
    assert naive.view.window == 2  # the fair naive view: the causal one's history length


@pytest.mark.parametrize("env_id", sorted(FAST_KWARGS))
@pytest.mark.parametrize("view", ["causal", "naive"])
def test_observations_are_the_torchrl_view(env_id, view):
    """The expert's episode through gymnasium equals TorchRL's rollout in the same view, bit for
    bit."""
    if env_id in NOT_IMITABLE and view == "causal":
        pytest.skip("no causal view")
    name, kwargs = GYM_IDS[env_id], {**regime_arguments(env_id), **FAST_KWARGS[env_id]}
    env = gymnasium.make(env_id, view=view, info_keys=("expert_action", "latent"), **kwargs)
    obs, info = env.reset(seed=7)
    gym_obs, gym_rewards, latents = [obs], [], [info["latent"]]
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(info["expert_action"])
        assert type(reward) is float and obs in env.observation_space
        gym_obs.append(obs)
        gym_rewards.append(reward)
        latents.append(info["latent"])
        done = terminated or truncated

    base = make_env(name, seed=7, **kwargs)
    transform = make_view(base, view)
    td = TransformedEnv(base, transform).rollout(base.horizon, base.expert_policy())
    expected = torch.cat([td["observation"], td["observation_mask"].float()], -1).numpy()
    T = td.batch_size[0]
    assert len(gym_rewards) == T
    np.testing.assert_array_equal(np.stack(gym_obs[:T]), expected)
    np.testing.assert_array_equal(
        np.array(gym_rewards, dtype=np.float32), td["next", "reward"][:, 0].numpy()
    )
    for t in range(T):
        for key, value in latents[t].items():
            np.testing.assert_array_equal(value, td["latent", key][t].numpy())
    # only observed variables feed the view
    assert {slot.variable for slot in transform.slots} <= set(base.observed_variables())
    env.close()


def test_info_is_empty_unless_asked_and_mask_optional():
    kwargs = FAST_KWARGS["cil_torchrl/Highway-v0"]
    env = gymnasium.make("cil_torchrl/Highway-v0", view="causal", include_mask=False, **kwargs)
    obs, info = env.reset(seed=0)
    assert info == {}
    view = env.unwrapped.view
    assert obs.shape == (view.observation_size,)
    _, _, _, _, info = env.step(1)
    assert info == {}
    with pytest.raises(ValueError, match="unknown info_keys"):
        gymnasium.make("cil_torchrl/Highway-v0", view="causal", info_keys=("reward",), **kwargs)


def test_expert_view_holds_every_node():
    kwargs = FAST_KWARGS["cil_torchrl/Highway-v0"]
    env = gymnasium.make("cil_torchrl/Highway-v0", view="expert", **kwargs)
    obs, _ = env.reset(seed=3)
    td = env.unwrapped.current
    assert set(obs) == {"observed", "latent", "expert_action", "step_count"}
    assert set(obs["latent"]) == {"I", "U", "lane", "brake", "speed"}
    assert set(obs["observed"]) == {"D", "L", "A", "B", "W"}
    assert (
        obs["latent"]["U"] == td["latent", "U"].item()
        and obs["expert_action"] == td["expert_action"].item()
    )
    assert obs["step_count"] == 0


def test_errors_are_specific():
    kwargs = FAST_KWARGS["cil_torchrl/Highway-v0"]
    env = gymnasium.make("cil_torchrl/Highway-v0", view="naive", **kwargs).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="0..4"):
        env.step(5)
    with pytest.raises(ValueError, match="one integer"):
        env.step(1.5)
    for _ in range(3):
        env.step(1)
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(1)
    with pytest.raises(ValueError, match="view must be one of"):
        ConfoundedGymEnv("highway", view="oracle", **kwargs)
    with pytest.raises(ValueError, match="unbatched"):
        ConfoundedGymEnv("highway", view="naive", batch_size=[2], **kwargs)
    base = make_env("highway", **kwargs)
    with pytest.raises(ValueError, match="horizon 5"):
        ConfoundedGymEnv(
            make_env("highway", **{**kwargs, "horizon": 5}), view=make_view(base, "naive")
        )


def test_continuous_actions_round_trip():
    env = gymnasium.make(
        "cil_torchrl/Racetrack-v0", view="naive", info_keys=("expert_action",), horizon=2
    )
    _, info = env.reset(seed=1)
    assert env.action_space.shape == (1,) and info["expert_action"].dtype == np.float32
    _, reward, _, _, _ = env.step(info["expert_action"])
    assert np.isfinite(reward)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2, dtype=np.float32))


def test_sync_make_vec_steps_single_envs():
    kwargs = FAST_KWARGS["cil_torchrl/Highway-v0"]
    venv = gymnasium.make_vec(
        "cil_torchrl/Highway-v0", num_envs=3, vectorization_mode="sync", view="causal", **kwargs
    )
    single = gymnasium.make("cil_torchrl/Highway-v0", view="causal", **kwargs)
    obs, _ = venv.reset(seed=10)
    assert obs.shape == (3, *single.observation_space.shape)
    # sub-env i is seeded 10 + i: it repeats the single env reset with that seed
    first, _ = single.reset(seed=11)
    np.testing.assert_array_equal(obs[1], first)
    venv.close()


def test_vector_entry_is_the_batched_torchrl_env():
    """make_vec's default is one batched TorchRL env: its episodes are the batched rollout's."""
    kwargs = {**regime_arguments("cil_torchrl/Highway-v0"), "horizon": 4}
    venv = gymnasium.make_vec(
        "cil_torchrl/Highway-v0", num_envs=6, view="causal", info_keys=("expert_action",), **kwargs
    )
    assert isinstance(venv.unwrapped, ConfoundedVectorEnv)
    assert (
        venv.single_observation_space
        == gymnasium.make("cil_torchrl/Highway-v0", view="causal", **kwargs).observation_space
    )
    obs, info = venv.reset(seed=3)
    gym_obs, rewards, final = [obs], [], None
    for t in range(4):
        obs, reward, terminated, truncated, info = venv.step(info["expert_action"])
        assert obs in venv.observation_space and reward.shape == (6,)
        rewards.append(reward)
        if t < 3:
            gym_obs.append(obs)
        else:  # every sub-env ends at the horizon and starts over in the same step
            assert truncated.all() and info["_final_obs"].all()
            final = info["final_obs"]
    base = make_env("highway", batch_size=[6], seed=3, **kwargs)
    view = make_view(base, "causal")
    td = TransformedEnv(base, view).rollout(4, base.expert_policy(), break_when_any_done=False)
    expected = torch.cat([td["observation"], td["observation_mask"].float()], -1)
    crashed = td["next", "terminated"][..., 0].any(1)
    keep = ~crashed  # a crashed sub-env restarts early in the vector env, not in the rollout
    assert keep.sum() >= 3
    np.testing.assert_array_equal(np.stack(gym_obs, 1)[keep.numpy()], expected[keep].numpy())
    np.testing.assert_allclose(
        np.stack(rewards, 1)[keep.numpy()], td["next", "reward"][keep][..., 0].numpy(), rtol=1e-6
    )
    next_expected = torch.cat(
        [td["next", "observation"][:, -1], td["next", "observation_mask"][:, -1].float()], -1
    )
    np.testing.assert_array_equal(final[keep.numpy()], next_expected[keep].numpy())
    venv.close()


def test_vector_entry_errors():
    kwargs = {**regime_arguments("cil_torchrl/Highway-v0"), "horizon": 3}
    with pytest.raises(ValueError, match="num_envs"):
        ConfoundedVectorEnv("highway", 0, **kwargs)
    with pytest.raises(ValueError, match="'causal' or 'naive'"):
        ConfoundedVectorEnv("highway", 2, view="expert", **kwargs)
    with pytest.raises(ValueError, match="num_envs, not batch_size"):
        ConfoundedVectorEnv("highway", 2, batch_size=[2], **kwargs)
    venv = ConfoundedVectorEnv("highway", 2, **kwargs)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros(2, dtype=np.int64))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="2 integers"):
        venv.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="0..4"):
        venv.step(np.array([0, 5]))
    venv.close()
