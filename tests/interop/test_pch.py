"""CausalGym's see / do / ctf_do on the TorchRL envs: the same trajectories as TorchRL rollouts."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv

from cil_torchrl.envs import make_env
from cil_torchrl.interop import LEARNING_REGIMES, PCH, make_view
from cil_torchrl.pipeline.mnist import ConstantPolicy

KWARGS = {"horizon": 4, "backend": "torch", "brake_light": "exogenous"}


def _episode(pch: PCH, call: str, policy=None, seed: int = 3):
    obs, _ = pch.reset(seed=seed)
    steps, done = [], False
    while not done:
        args = () if policy is None else (policy,)
        obs, reward, terminated, truncated, info = getattr(pch, call)(*args, show_reward=True)
        steps.append((obs, reward, info))
        done = terminated or truncated
    return steps


def _torchrl_rollout(policy, seed: int = 3):
    base = make_env("highway", seed=seed, **KWARGS)
    env = TransformedEnv(base, make_view(base, "causal"))
    return env.rollout(base.horizon, policy if policy is not None else base.expert_policy())


def test_see_is_the_expert_rollout():
    steps = _episode(PCH("highway", **KWARGS), "see")
    td = _torchrl_rollout(None)
    assert [s[2]["natural_action"] for s in steps] == td["action"].tolist()
    np.testing.assert_array_equal([s[1] for s in steps], td["next", "reward"][:, 0].numpy())
    features = torch.cat([td["next", "observation"], td["next", "observation_mask"].float()], -1)
    np.testing.assert_array_equal(np.stack([s[0] for s in steps]), features.numpy())


def test_do_applies_the_policy_to_the_learner_view():
    pch = PCH("highway", **KWARGS)
    received = []

    def slower(obs):
        received.append(obs)
        return 4

    steps = _episode(pch, "do", slower)
    td = _torchrl_rollout(ConstantPolicy([0, 0, 0, 0, 1.0]))
    assert [s[2] for s in steps] == [{"action": 4}] * len(steps)
    np.testing.assert_array_equal([s[1] for s in steps], td["next", "reward"][:, 0].numpy())
    # the policy received the learner observation the previous call returned, nothing latent
    for before, (after, _, _) in zip(received[1:], steps[:-1], strict=True):
        np.testing.assert_array_equal(before, after)
    assert all(obs.shape == pch.observation_space.shape for obs in received)


def test_ctf_do_reveals_the_natural_action_of_the_same_step():
    pch = PCH("highway", **KWARGS)
    # following the intuition reproduces see(): the natural action is the expert's, same draws
    follow = _episode(pch, "ctf_do", lambda obs, natural: natural)
    see = _episode(PCH("highway", **KWARGS), "see")
    assert [s[2]["action"] for s in follow] == [s[2]["natural_action"] for s in see]
    assert [s[1] for s in follow] == [s[1] for s in see]
    # overriding it: the natural action reported is what the expert would have done in that state
    pch.reset(seed=3)
    expert_first = pch.env.expert_action()
    _, _, _, _, info = pch.ctf_do(lambda obs, natural: 1)
    assert info == {"natural_action": expert_first, "action": 1}


def test_see_with_a_behavioural_policy_gets_the_privileged_step():
    pch = PCH("highway", **KWARGS)
    pch.reset(seed=0)
    seen = []

    def behaviour(step):
        seen.append(step)
        return int(step["expert_action"])

    _, reward, _, _, info = pch.see(behaviour)
    assert reward is None and set(seen[0]) == {"observed", "latent", "expert_action", "step_count"}
    assert "U" in seen[0]["latent"] and info == {"natural_action": int(seen[0]["expert_action"])}


@pytest.mark.parametrize("regime", LEARNING_REGIMES)
def test_learning_regime_permissions(regime):
    pch = PCH("highway", learning_regime=regime, **KWARGS)
    pch.reset(seed=0)
    allowed = {
        "see": regime in {"see", "cool", "ctf_do", "see_do"},
        "do": regime in {"do", "cool", "ctf_do", "see_do"},
        "ctf_do": regime == "ctf_do",
    }
    calls = {
        "see": lambda: pch.see(),
        "do": lambda: pch.do(lambda o: 1),
        "ctf_do": lambda: pch.ctf_do(lambda o, n: n),
    }
    for name, call in calls.items():
        if allowed[name]:
            call()
        else:
            with pytest.raises(PermissionError, match=f"{name}\\(\\) is not allowed"):
                call()
    with pytest.raises(ValueError, match="learning_regime"):
        PCH("highway", learning_regime="counterfactual", **KWARGS)


def test_graph_and_spaces():
    pch = PCH("highway", view="naive", **KWARGS)
    assert "X3" in pch.get_graph.nodes and pch.get_graph.latent >= {"I0"}
    assert pch.action_space.n == 5
