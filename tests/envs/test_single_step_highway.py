"""Single-step highway env: specs, mechanisms (real tail light, W, Y), diagram, bad input."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from cil_torchrl.envs.single_step_highway import CLOSING_MARGIN, FRONT_RANGE, SingleStepHighwayEnv
from cil_torchrl.identify import find_pi_backdoor

SMALL = {"vehicles_count": 10}


def small_env(**kwargs) -> SingleStepHighwayEnv:
    return SingleStepHighwayEnv(**{"seed": 0, "traffic_config": SMALL, **kwargs})


@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_check_env_specs(batch_size):
    check_env_specs(small_env(batch_size=batch_size))


def test_one_decision_and_speed_response():
    env = small_env(batch_size=[3])
    td = env.reset()
    out = env.step(td.set("action", torch.tensor([0, 1, 2])))["next"]
    assert out["done"].all() and out["terminated"].all()
    assert out["latent", "speed"].tolist() == pytest.approx([20.8544, 25.0, 29.1456], abs=1e-3)


def test_mechanisms_on_highway_env_traffic():
    env = small_env(batch_size=[8])
    td = env.rollout(1, env.expert_policy(), break_when_any_done=False)
    for _ in range(5):
        td = torch.cat([td, env.rollout(1, env.expert_policy())], 0)
    z, w, light, u = td["observed", "Z"], td["observed", "W"], td["latent", "L"], td["latent", "U"]
    x, x_after, y = td["action"], td["next", "latent", "speed"], td["next", "reward"][..., 0]
    assert ((z <= FRONT_RANGE) & (z >= 0)).all()
    assert torch.equal(w, light & u)  # strength 1: the reference's W = U ∧ L
    assert ((light == 1) <= (x == 0)).all()  # the expert slows for a tail light
    assert torch.equal(y, (u.bool() ^ (x_after - z > -CLOSING_MARGIN)).float())
    # L is real braking, not a function of Z: both values of L occur among cars at the same speed
    # range
    assert light.sum() > 0 and (light == 0).any()
    assert not torch.equal(light.bool(), z < 25.4)


def test_warning_ignores_weather_at_zero_strength():
    env = SingleStepHighwayEnv(
        batch_size=[4096], seed=0, confounding_strength=0.0, backend=_random_backend(4096)
    )
    td = env.reset()
    w, light, u = td["observed", "W"], td["latent", "L"], td["latent", "U"]
    on = light == 1
    assert w[on & (u == 1)].float().mean().item() == pytest.approx(
        w[on & (u == 0)].float().mean().item(), abs=0.04
    )
    assert w[on].float().mean().item() == pytest.approx(0.62, abs=0.04) and not w[~on].any()


def _random_backend(n):
    from tests.envs.test_highway_scm import RandomTrafficBackend

    return RandomTrafficBackend(n)


def test_diagram_admits_z_and_rejects_z_w():
    g = small_env().causal_diagram()
    assert find_pi_backdoor(g, "X", "Y").z_sets["X"] == frozenset({"Z"})
    cut = g.mutilate(outgoing="X")
    assert cut.m_separated("X", "Y", ["Z"]) and not cut.m_separated("X", "Y", ["Z", "W"])
    assert not cut.m_separated("X", "Y", [])
    free = small_env(confounding_strength=0.0).causal_diagram().mutilate(outgoing="X")
    assert free.m_separated("X", "Y", ["Z", "W"])  # no fog → W is harmless


@pytest.mark.parametrize(
    "kwargs", [{"u_prob": -0.1}, {"backend": "nope"}, {"confounding_strength": float("nan")}]
)
def test_bad_construction(kwargs):
    with pytest.raises(ValueError):
        small_env(**kwargs)


def test_bad_action():
    env = small_env(batch_size=[2])
    td = env.reset()
    with pytest.raises(ValueError):
        env.step(td.set("action", torch.tensor([3, 0])))


def test_render_leaves_the_stream_alone():
    a, b = small_env(batch_size=[2]), small_env(batch_size=[2])
    ta = a.reset()
    b.reset()
    frame = b.render(0)
    assert frame.shape == (150, 600, 3)
    assert (a.rollout(1, a.expert_policy()) == b.rollout(1, b.expert_policy())).all()
    assert (ta["observed", "Z"] >= 0).all()
