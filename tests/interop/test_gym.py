"""The gymnasium view: registration, gymnasium's checker, and observations equal to the TorchRL
view."""

from __future__ import annotations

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
from cil_torchrl.interop.registration import _ENTRY_POINT

from .conftest import FAST_KWARGS

ALL_IDS = sorted(GYM_IDS)


def test_every_environment_has_a_registered_id():
    assert sorted(GYM_IDS.values()) == sorted(ENVIRONMENTS)
    for env_id, name in GYM_IDS.items():
        spec = gymnasium.spec(env_id)
        assert spec.entry_point == _ENTRY_POINT and spec.kwargs == {"env": name}
        assert gym_id(name) == env_id
    with pytest.raises(ValueError, match="no gymnasium id"):
        gym_id("cartpole")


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
    if env_id == "cil_torchrl/MNISTDigits-v0" and view == "causal":
        with pytest.raises(ValueError, match="no π-backdoor view.*surrogate"):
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


def test_default_highway_has_no_causal_view():
    with pytest.raises(ValueError, match="brake_light='exogenous'"):
        gymnasium.make("cil_torchrl/Highway-v0", view="causal", horizon=2, backend="torch")


@pytest.mark.parametrize("env_id", sorted(FAST_KWARGS))
@pytest.mark.parametrize("view", ["causal", "naive"])
def test_observations_are_the_torchrl_view(env_id, view):
    """The expert's episode through gymnasium equals TorchRL's rollout in the same view, bit for
    bit."""
    name, kwargs = GYM_IDS[env_id], FAST_KWARGS[env_id]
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


def test_make_vec_steps_batches_and_autoresets():
    kwargs = FAST_KWARGS["cil_torchrl/Highway-v0"]
    venv = gymnasium.make_vec("cil_torchrl/Highway-v0", num_envs=3, view="causal", **kwargs)
    single = gymnasium.make("cil_torchrl/Highway-v0", view="causal", **kwargs)
    obs, _ = venv.reset(seed=10)
    assert obs.shape == (3, *single.observation_space.shape)
    ends = 0
    for _ in range(2 * kwargs["horizon"] + 1):  # two full episodes plus the autoreset steps
        obs, reward, terminated, truncated, _ = venv.step(np.full(3, 1))
        assert reward.dtype == np.float64 and obs in venv.observation_space
        ends += int((terminated | truncated).sum())
    assert ends >= 3
    # sub-env i is seeded 10 + i: it repeats the single env reset with that seed
    first, _ = single.reset(seed=11)
    obs, _ = venv.reset(seed=10)
    np.testing.assert_array_equal(obs[1], first)
    venv.close()
