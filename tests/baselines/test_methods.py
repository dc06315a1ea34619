"""End-to-end runs of every registered baseline on the toy envs, and seeded reproducibility."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type

from cil_torchrl.baselines import (
    BASELINE_METHODS,
    BaselineResult,
    make_actor,
    train_dagger,
    train_gail,
    train_ppo_reward,
)
from cil_torchrl.transforms import AdjustmentSetTransform
from tests._toy_env import ProxyToyEnv, SteerToyEnv
from tests.baselines.conftest import HORIZON, N_ENVS, expert_steps, make_view

TINY = dict(frames=640, frames_per_batch=320, ppo_epochs=2, minibatch=80, discriminator_steps=2)


def _act(result: BaselineResult, env) -> torch.Tensor:
    """Rolls the trained policy out in ``env`` (the env validates every action) and returns the
    actions."""
    with torch.no_grad():
        rollout = env.rollout(HORIZON, result.policy, break_when_any_done=False)
    return rollout["action"]


def test_registry_names_views_and_functions():
    assert list(BASELINE_METHODS) == [
        "causal-gail",
        "gail",
        "ppo-reward",
        "causal-dagger",
        "naive-dagger",
    ]
    assert {n: m.view for n, m in BASELINE_METHODS.items()} == {
        "causal-gail": "causal",
        "gail": "naive",
        "ppo-reward": "naive",
        "causal-dagger": "causal",
        "naive-dagger": "naive",
    }
    assert BASELINE_METHODS["causal-dagger"].train is train_dagger
    assert BASELINE_METHODS["naive-dagger"].train is train_dagger
    assert BASELINE_METHODS["causal-gail"].train is train_gail is BASELINE_METHODS["gail"].train
    assert BASELINE_METHODS["ppo-reward"].train is train_ppo_reward
    base = ProxyToyEnv(horizon=HORIZON, batch_size=[2], seed=0)
    causal = BASELINE_METHODS["causal-gail"].transform(base, ProxyToyEnv.causal_z_sets(HORIZON))
    naive = BASELINE_METHODS["gail"].transform(base)
    assert causal.observation_size == 2 * HORIZON  # one-hot Z_t for t < 4
    assert naive.observation_size > causal.observation_size  # adds W and past actions
    with pytest.raises(ValueError, match="z_sets"):
        BASELINE_METHODS["causal-gail"].transform(base)


@pytest.mark.parametrize("name", ["causal-gail", "gail"])
@pytest.mark.parametrize("env_cls", [ProxyToyEnv, SteerToyEnv])
def test_gail_methods_run_end_to_end_and_act(name, env_cls):
    method = BASELINE_METHODS[name]
    env = make_view(env_cls, method.view)
    result = method.fit(env, expert_steps(env, 16), progress=False, **TINY)
    assert result.method == name
    assert result.history.batch_size == torch.Size([2])
    assert result.history["frames"].tolist() == [320.0, 640.0]
    for key in (
        "loss_discriminator",
        "loss_objective",
        "loss_critic",
        "entropy",
        "gail_reward",
        "episode_return",
    ):
        assert torch.isfinite(result.history[key]).all(), key
    assert result.budget["frames"] == 640 and result.budget["discriminator_steps"] == 2
    assert result.budget["expert_steps"] == 16 * HORIZON
    actions = _act(result, env)
    if env_cls is ProxyToyEnv:
        assert actions.dtype == torch.int64 and actions.shape == (N_ENVS, HORIZON)
    else:
        assert actions.shape == (N_ENVS, HORIZON, 1) and ((actions >= -1) & (actions <= 1)).all()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        _act(result, env)


@pytest.mark.parametrize("env_cls", [ProxyToyEnv, SteerToyEnv])
def test_ppo_reward_runs_end_to_end_and_acts(env_cls):
    env = make_view(env_cls, "naive")
    result = BASELINE_METHODS["ppo-reward"].fit(
        env, progress=False, frames=640, frames_per_batch=320, minibatch=80
    )
    assert result.method == "ppo-reward" and set(result.modules) == {"critic"}
    assert result.budget["frames"] == 640 and result.budget["ppo_epochs"] == 4
    assert "loss_discriminator" not in result.history
    _act(result, env)


def test_ppo_reward_learns_on_the_toy_env():
    """Random play scores 4/3 per episode (3 actions, one right); the optimum is 4."""
    env = make_view(ProxyToyEnv, "naive")
    result = train_ppo_reward(env, frames=3200, frames_per_batch=320, minibatch=80, progress=False)
    returns = result.history["episode_return"]
    assert returns[0] < 2.0
    assert returns[-2:].mean() > 3.0
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(HORIZON, result.policy, break_when_any_done=False)
    assert rollout["next", "reward"].sum(-2).mean() > 3.5


def test_causal_gail_imitates_the_expert_on_the_toy_env(discrete_causal):
    """The expert plays Z and scores 4; GAIL never sees that reward but climbs towards it."""
    env, steps = discrete_causal
    result = train_gail(
        env,
        steps,
        frames=3200,
        frames_per_batch=320,
        minibatch=80,
        discriminator_steps=40,
        progress=False,
    )
    returns = result.history["episode_return"]
    assert returns[0] < 2.0
    assert returns[-3:].mean() > 2.8


@pytest.mark.parametrize("train", ["gail", "ppo"])
def test_same_seed_same_losses_other_seed_other_losses(train, discrete_causal):
    env, steps = discrete_causal

    def run(seed):
        if train == "gail":
            return train_gail(env, steps, seed=seed, progress=False, **TINY).history
        return train_ppo_reward(
            env, seed=seed, progress=False, frames=640, frames_per_batch=320, minibatch=80
        ).history

    first, again, other = run(3), run(3), run(4)
    for key in first.keys():  # noqa: SIM118 (iterating a TensorDict yields its rows)
        torch.testing.assert_close(first[key], again[key], rtol=0, atol=0, equal_nan=True, msg=key)
    assert not torch.equal(first["loss_objective"], other["loss_objective"])


def test_gail_never_uses_the_env_reward(discrete_causal):
    """Scaling the latent reward changes only the monitoring entries of the history."""
    env, steps = discrete_causal
    scaled = make_view(ProxyToyEnv, "causal", reward_scale=7.0)
    plain = train_gail(env, steps, progress=False, **TINY).history
    other = train_gail(scaled, steps, progress=False, **TINY).history
    for key in plain.keys():  # noqa: SIM118 (iterating a TensorDict yields its rows)
        if key in ("env_reward", "episode_return"):
            torch.testing.assert_close(other[key], 7.0 * plain[key])
        else:
            torch.testing.assert_close(plain[key], other[key], rtol=0, atol=0, msg=key)


def test_ppo_reward_is_driven_by_the_env_reward():
    plain = train_ppo_reward(
        make_view(ProxyToyEnv, "naive"),
        progress=False,
        frames=640,
        frames_per_batch=320,
        minibatch=80,
    )
    scaled = train_ppo_reward(
        make_view(ProxyToyEnv, "naive", reward_scale=-1.0),
        progress=False,
        frames=640,
        frames_per_batch=320,
        minibatch=80,
    )
    assert not torch.equal(plain.history["loss_objective"], scaled.history["loss_objective"])


def test_gail_discriminator_learns_in_the_first_iteration(discrete_causal):
    """Iteration 0 trains D against the untrained policy before PPO moves it: its mean loss over
    40 steps falls well below the chance level 2 ln 2, and it scores expert steps higher."""
    env, steps = discrete_causal
    history = train_gail(env, steps, progress=False, **dict(TINY, discriminator_steps=40)).history
    assert history["loss_discriminator"][0] < 2 * math.log(2) - 0.1
    assert history["discriminator_expert"][0] > history["discriminator_policy"][0] + 0.05


@pytest.mark.parametrize("env_cls", [ProxyToyEnv, SteerToyEnv])
def test_policies_sample_by_default_and_take_the_mode_when_deterministic(env_cls):
    env = make_view(env_cls, "causal")
    torch.manual_seed(0)
    actor = make_actor(env)
    td = env.reset()
    with torch.no_grad():
        sampled = torch.stack([actor(td.clone())["action"] for _ in range(20)])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            modes = torch.stack([actor(td.clone())["action"] for _ in range(5)])
    assert (sampled != sampled[0]).any()
    assert (modes == modes[0]).all()


@pytest.mark.parametrize("env_cls", [ProxyToyEnv, SteerToyEnv])
@pytest.mark.parametrize("view", ["causal", "naive"])
def test_toy_views_pass_torchrl_spec_checks(env_cls, view):
    check_env_specs(make_view(env_cls, view))


def test_gail_runs_on_an_empty_adjustment_set():
    """A problem with no π-backdoor set gives empty Z sets (F = 0): the networks see only the
    step."""
    base = ProxyToyEnv(horizon=HORIZON, batch_size=[N_ENVS], seed=0)
    variables = (*ProxyToyEnv.variables, ProxyToyEnv.action)
    empty = {f"X{t}": set() for t in range(HORIZON)}
    env = TransformedEnv(
        base, AdjustmentSetTransform(empty, ProxyToyEnv.node_index(HORIZON), variables, HORIZON)
    )
    result = train_gail(env, expert_steps(env, 8), progress=False, **TINY)
    assert result.history["loss_discriminator"].isfinite().all()
    assert _act(result, env).shape == (N_ENVS, HORIZON)
