"""Bad input gets a ValueError naming the problem; episode bookkeeping matches a plain loop."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from cil_torchrl.baselines import (
    BASELINE_METHODS,
    LearnerView,
    completed_episode_returns,
    train_gail,
    train_ppo_reward,
)
from tests._toy_env import ProxyToyEnv
from tests.baselines.conftest import HORIZON, make_view

TINY = dict(frames=64, frames_per_batch=32, minibatch=16)


def test_envs_without_a_learners_view_are_rejected(discrete_causal):
    _, steps = discrete_causal
    with pytest.raises(ValueError, match="'observation'"):
        train_ppo_reward(
            ProxyToyEnv(horizon=HORIZON, batch_size=[4], seed=0), progress=False, **TINY
        )
    with pytest.raises(ValueError, match="batched env"):
        LearnerView.of(make_view().base_env.__class__(horizon=HORIZON, seed=0))
    with pytest.raises(ValueError, match="TorchRL env"):
        train_gail("highway", steps, progress=False, **TINY)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"frames": 16, "frames_per_batch": 32}, "frames"),
        ({"gamma": 1.5}, "gamma"),
        ({"lr": float("nan")}, "lr"),
        ({"minibatch": 0}, "minibatch"),
        ({"ppo_epochs": 2.0}, "ppo_epochs"),
        ({"discriminator_steps": 0}, "discriminator_steps"),
        ({"grad_penalty": -1.0}, "grad_penalty"),
        ({"learning_rate": 1e-3}, "unknown training options"),
    ],
)
def test_bad_budgets_are_rejected(discrete_causal, options, match):
    env, steps = discrete_causal
    with pytest.raises(ValueError, match=match):
        train_gail(env, steps, progress=False, **{**TINY, **options})


def test_ppo_reward_rejects_gail_options():
    with pytest.raises(ValueError, match="discriminator_steps"):
        train_ppo_reward(make_view(), progress=False, discriminator_steps=3, **TINY)


def _bad(steps, change):
    steps = steps.clone()
    change(steps)
    return steps


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda s: s.del_("observation_mask"), "lacks"),
        (lambda s: s.set("observation", torch.full_like(s["observation"], float("nan"))), "NaN"),
        (
            lambda s: s.set("observation", torch.ones_like(s["observation"])),
            "outside 'observation_mask'",
        ),
        (lambda s: s.set("action", s["action"] + 3), "0..2"),
        (lambda s: s.set("action", s["action"].float()), "int64"),
    ],
)
def test_bad_expert_steps_are_rejected(discrete_causal, change, match):
    env, steps = discrete_causal
    with pytest.raises(ValueError, match=match):
        train_gail(env, _bad(steps, change), progress=False, **TINY)


def test_expert_steps_of_another_view_or_shape_are_rejected(discrete_causal):
    env, steps = discrete_causal
    naive = make_view(ProxyToyEnv, "naive")
    with pytest.raises(ValueError, match="the env's view"):
        train_gail(naive, steps, progress=False, **TINY)
    with pytest.raises(ValueError, match="flat"):
        train_gail(env, steps.reshape(16, -1), progress=False, **TINY)
    with pytest.raises(ValueError, match="empty"):
        train_gail(env, steps[:0], progress=False, **TINY)


def test_continuous_expert_actions_out_of_bounds_are_rejected(continuous_causal):
    env, steps = continuous_causal
    with pytest.raises(ValueError, match="bounds"):
        train_gail(
            env, _bad(steps, lambda s: s.set("action", s["action"] * 3)), progress=False, **TINY
        )


def test_registry_fit_checks_expert_steps(discrete_causal):
    env, steps = discrete_causal
    with pytest.raises(ValueError, match="pass expert_steps"):
        BASELINE_METHODS["causal-gail"].fit(env, progress=False, **TINY)
    with pytest.raises(ValueError, match="takes no expert_steps"):
        BASELINE_METHODS["ppo-reward"].fit(env, steps, progress=False, **TINY)


def _loop_returns(reward, done, carry):
    out, carry = [], carry.clone()
    for i in range(reward.shape[0]):
        for t in range(reward.shape[1]):
            carry[i] += reward[i, t]
            if done[i, t]:
                out.append(carry[i].item())
                carry[i] = 0.0
    return sorted(out), carry


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 4), st.integers(1, 7), st.integers(0, 2**31 - 1))
def test_completed_episode_returns_match_a_loop(n, t, seed):
    g = torch.Generator().manual_seed(seed)
    reward = torch.randn(n, t, generator=g, dtype=torch.float64)
    done = torch.rand(n, t, generator=g) < 0.3
    carry = torch.randn(n, generator=g, dtype=torch.float64)
    returns, new_carry = completed_episode_returns(reward, done, carry)
    expected, expected_carry = _loop_returns(reward, done, carry)
    torch.testing.assert_close(sorted(returns.tolist()), expected)
    torch.testing.assert_close(new_carry, expected_carry)
