"""stable-baselines3 accepts the gymnasium view: PPO learns on it, and its policy fits expert demos
(BC)."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
import torch

import cil_torchrl  # noqa: F401  (registers the ids)
from cil_torchrl.envs import HighwayEnv
from cil_torchrl.interop import make_view
from cil_torchrl.interop.gym import view_features
from cil_torchrl.pipeline import collect_episodes

from .conftest import FAST_KWARGS, NOT_IMITABLE

sb3 = pytest.importorskip("stable_baselines3")

#: a light highway (5 cars, 5 physics ticks per decision) so each gymnasium step is cheap
KWARGS = {
    "horizon": 3,
    "backend": "torch",
    "preset": "paper",
    "brake_light": "exogenous",
    "traffic_config": {"vehicles_count": 5, "simulation_frequency": 5},
}


@pytest.mark.parametrize("env_id", sorted(set(FAST_KWARGS) - set(NOT_IMITABLE)))
def test_sb3_check_env_and_ppo_on_every_causal_view(env_id):
    """SB3's own checker accepts the causal view of every id that has one, and PPO runs on it."""
    from stable_baselines3.common.env_checker import check_env

    env = gymnasium.make(env_id, view="causal", **FAST_KWARGS[env_id])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []
    model = sb3.PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=32)
    assert model.num_timesteps == 32
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert action in env.action_space
    env.close()


def _expert_demos(episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Expert steps in the causal view, collected batched through TorchRL (equal to the gym
    env's)."""
    env = HighwayEnv(batch_size=[episodes], seed=seed, **KWARGS)
    data = collect_episodes(env, env.expert_policy(), episodes, progress=False)
    view = make_view(env, "causal")
    features = view_features(view, view(data))
    mask = data["collector", "mask"]
    return features[mask].numpy(), data["action"][mask].numpy()


def test_demos_match_the_gym_env():
    obs, actions = _expert_demos(2, seed=5)
    env = gymnasium.make("cil_torchrl/Highway-v0", view="causal", **KWARGS)
    assert obs.shape[1:] == env.observation_space.shape
    assert all(o in env.observation_space for o in obs) and all(
        env.action_space.contains(int(a)) for a in actions
    )


def test_sb3_policy_fits_expert_demos_by_behavioural_cloning():
    """SB3 has no BC: fit its PPO policy's action distribution to the expert's actions (NLL)."""
    torch.manual_seed(0)
    env = gymnasium.make("cil_torchrl/Highway-v0", view="causal", **KWARGS)
    policy = sb3.PPO("MlpPolicy", env, seed=0, device="cpu").policy
    train_obs, train_act = _expert_demos(64, seed=0)
    test_obs, test_act = _expert_demos(32, seed=1000)

    def nll(obs, act) -> torch.Tensor:
        _, log_prob, _ = policy.evaluate_actions(torch.as_tensor(obs), torch.as_tensor(act))
        return -log_prob.mean()

    before = nll(test_obs, test_act).item()
    optimiser = torch.optim.Adam(policy.parameters(), lr=3e-3)
    for _ in range(150):
        optimiser.zero_grad()
        loss = nll(train_obs, train_act)
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        after = nll(test_obs, test_act).item()
    # an untrained policy is ~uniform over the 5 actions; the fitted one explains held-out expert
    # steps
    assert before == pytest.approx(np.log(5), abs=0.1)
    assert after < 0.6 * before
