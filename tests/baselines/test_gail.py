"""GAIL's pieces: the discriminator adapter, TorchRL's GAILLoss on it, the reward, the view it
sees."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from cil_torchrl.baselines import (
    DISCRIMINATOR_ACTION_KEY,
    DISCRIMINATOR_OBSERVATION_KEY,
    GAILDiscriminatorInput,
    LearnerView,
    make_gail_discriminator,
    make_gail_loss,
    train_gail,
)
from cil_torchrl.baselines.gail import GAILConfig, _GAILReward
from tests._toy_env import ProxyToyEnv, SteerToyEnv
from tests.baselines.conftest import HORIZON, expert_steps, make_view

TINY = dict(frames=640, frames_per_batch=320, ppo_epochs=2, minibatch=80, discriminator_steps=4)


def test_discriminator_input_one_hot_and_scaled_actions():
    discrete = LearnerView(features=2, horizon=1, discrete=True, num_actions=3)
    td = TensorDict(
        {
            "observation": torch.tensor([[0.0, 1.0]]),
            "observation_mask": torch.tensor([[False, True]]),
            "action": torch.tensor([1]),
        },
        [1],
    )
    out = GAILDiscriminatorInput(discrete)(td)
    assert out[DISCRIMINATOR_OBSERVATION_KEY].tolist() == [[0.0, 1.0, 0.0, 1.0]]
    assert out[DISCRIMINATOR_ACTION_KEY].tolist() == [[0.0, 1.0, 0.0]]
    continuous = LearnerView(
        2, 1, False, action_low=torch.tensor([0.0]), action_high=torch.tensor([4.0]), action_dim=1
    )
    td.set("action", torch.tensor([[0.0], [1.0], [4.0]])[:1])
    assert GAILDiscriminatorInput(continuous)(td)[DISCRIMINATOR_ACTION_KEY].tolist() == [[-1.0]]
    td.set("action", torch.tensor([[3.0]]))
    assert GAILDiscriminatorInput(continuous)(td)[DISCRIMINATOR_ACTION_KEY].tolist() == [[0.5]]


@pytest.mark.parametrize("env_cls", [ProxyToyEnv, SteerToyEnv])
@pytest.mark.parametrize("grad_penalty", [0.0, 10.0])
def test_torchrl_gail_loss_trains_the_discriminator(env_cls, grad_penalty):
    """TorchRL's GAILLoss through the adapter: the loss starts at 2 ln 2 and falls on expert vs
    random-policy steps (with and without its gradient penalty, which needs float actions)."""
    torch.manual_seed(0)
    env = make_view(env_cls, "causal")
    encoder = GAILDiscriminatorInput(LearnerView.of(env))
    expert = encoder(expert_steps(env, 32).select(*encoder.in_keys))
    random = encoder(
        env.rollout(HORIZON, break_when_any_done=False).reshape(-1).select(*encoder.in_keys)
    )
    disc = make_gail_discriminator(env)
    loss_module = make_gail_loss(disc, grad_penalty=grad_penalty)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=3e-3)
    n = random.numel()
    batch = TensorDict(
        {
            DISCRIMINATOR_OBSERVATION_KEY: expert[:n][DISCRIMINATOR_OBSERVATION_KEY],
            DISCRIMINATOR_ACTION_KEY: expert[:n][DISCRIMINATOR_ACTION_KEY],
            "policy_" + DISCRIMINATOR_OBSERVATION_KEY: random[DISCRIMINATOR_OBSERVATION_KEY],
            "policy_" + DISCRIMINATOR_ACTION_KEY: random[DISCRIMINATOR_ACTION_KEY],
        },
        [n],
    )
    losses = []
    for _ in range(150):
        out = loss_module(batch)
        optimizer.zero_grad()
        out["loss"].backward()
        optimizer.step()
        losses.append(out["loss"].item() - (out["gp_loss"].item() if grad_penalty else 0.0))
    assert abs(losses[0] - 2 * math.log(2)) < 0.05
    # the 1-centred penalty keeps |grad D| near 1, which slows the classifier down
    assert losses[-1] < losses[0] - (0.2 if grad_penalty == 0 else 0.02)


def test_gail_reward_is_minus_log_one_minus_d_and_replaces_the_env_reward(discrete_causal):
    env, steps = discrete_causal
    view = LearnerView.of(env)
    encoder = GAILDiscriminatorInput(view)
    disc = make_gail_discriminator(env)
    hook = _GAILReward(
        encoder,
        disc,
        encoder(steps.select(*encoder.in_keys)),
        GAILConfig(minibatch=16, discriminator_steps=1),
    )
    batch = env.rollout(HORIZON, break_when_any_done=False).exclude(("next", "reward"))
    stats = hook(batch)
    with torch.no_grad():
        d = disc(encoder(batch.select(*encoder.in_keys)))["discriminator_prob"]
    torch.testing.assert_close(batch["next", "reward"], -torch.log1p(-d), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(stats["gail_reward"], batch["next", "reward"].mean())


def _captured_inputs(env, steps, **config):
    """Trains GAIL with a forward hook on the discriminator; returns every input it saw."""
    torch.manual_seed(0)  # a discriminator passed in is initialised by the caller
    disc = make_gail_discriminator(env)
    seen = []
    disc.module.register_forward_hook(
        lambda module, args, out: seen.append(torch.cat([a.detach() for a in args], -1))
    )
    history = train_gail(env, steps, discriminator=disc, progress=False, **config).history
    return torch.cat(seen), history


def test_causal_gail_discriminator_sees_only_the_adjustment_set():
    """Every discriminator input is observation ⊕ mask ⊕ action with the observation zero outside
    the mask, the mask exactly the Z_t features of some step t, and W absent: flipping W in the
    env leaves every input and every loss bit-identical (and does change naive GAIL)."""
    env = make_view(ProxyToyEnv, "causal")
    transform = env.transform
    f = transform.observation_size
    seen, history = _captured_inputs(env, expert_steps(env, 32), **TINY)
    assert seen.shape[-1] == 2 * f + 3 and seen.shape[0] > 1000
    observation, mask = seen[:, :f], seen[:, f : 2 * f].bool()
    assert (observation[~mask] == 0).all()
    assert mask.any(-1).all()
    z_masks = transform.feature_mask(torch.arange(HORIZON))  # [T, F]
    assert ((mask[:, None, :] == z_masks[None]).all(-1).sum(-1) == 1).all()
    # each Z_t = {Z_t} is the one-hot of Z at step t: exactly one feature set inside the mask
    assert (observation.sum(-1) == 1).all()

    flipped_env = make_view(ProxyToyEnv, "causal", flip_w=True)
    flipped, flipped_history = _captured_inputs(flipped_env, expert_steps(flipped_env, 32), **TINY)
    assert torch.equal(seen, flipped)
    for key in history.keys():  # noqa: SIM118 (iterating a TensorDict yields its rows)
        torch.testing.assert_close(history[key], flipped_history[key], rtol=0, atol=0, msg=key)

    naive_env = make_view(ProxyToyEnv, "naive")
    naive_flipped = make_view(ProxyToyEnv, "naive", flip_w=True)
    naive, _ = _captured_inputs(naive_env, expert_steps(naive_env, 32), **TINY)
    naive_w, _ = _captured_inputs(naive_flipped, expert_steps(naive_flipped, 32), **TINY)
    assert not torch.equal(naive, naive_w)
