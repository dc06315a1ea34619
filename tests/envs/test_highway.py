"""Sequential highway env: specs, seeding, resets, bad input, rendering, mechanisms, diagram,
collectors."""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from cil_torchrl.envs import _highway_scm as scm
from cil_torchrl.envs.highway import HighwayEnv
from cil_torchrl.identify import find_sequential_pi_backdoor
from tests.envs.test_highway_scm import RandomTrafficBackend

SMALL = {"vehicles_count": 10}


def small_env(**kwargs) -> HighwayEnv:
    kwargs = {"horizon": 4, "seed": 0, "traffic_config": SMALL, **kwargs}
    return HighwayEnv(**kwargs)


def expert_rollout(env: HighwayEnv, steps: int):
    return env.rollout(steps, env.expert_policy(), break_when_any_done=False)


@pytest.mark.parametrize("batch_size", [(), (2,)])
def test_check_env_specs(batch_size):
    check_env_specs(small_env(horizon=3, batch_size=batch_size))


def test_same_seed_same_trajectory_and_different_seed_differs():
    a, b = (
        expert_rollout(small_env(batch_size=[2]), 4),
        expert_rollout(small_env(batch_size=[2]), 4),
    )
    assert (a == b).all()
    c = expert_rollout(small_env(batch_size=[2], seed=1), 4)
    assert not torch.equal(a["next", "reward"], c["next", "reward"])


_CHILD = """
import torch
from cil_torchrl.envs.highway import HighwayEnv
env = HighwayEnv(horizon=4, batch_size=[2], seed=0, traffic_config={"vehicles_count": 10})
td = env.rollout(4, env.expert_policy(), break_when_any_done=False)
keys = (("next", "reward"), ("observed", "L"), ("latent", "U"))
print(json.dumps([td[k].flatten().tolist() for k in keys]))
"""


@pytest.mark.slow
def test_seeding_is_exact_across_processes():
    here = expert_rollout(small_env(batch_size=[2]), 4)
    child = "import json\n" + _CHILD
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    out = subprocess.run(
        [sys.executable, "-c", child], capture_output=True, text=True, check=True, env=env
    ).stdout
    theirs = json.loads(out.strip().splitlines()[-1])
    assert theirs == [
        here[k].flatten().tolist() for k in (("next", "reward"), ("observed", "L"), ("latent", "U"))
    ]


def test_partial_reset_leaves_other_envs_untouched():
    env = small_env(batch_size=[2])
    td = env.reset()
    td = env.step(td.set("action", td["expert_action"]))["next"]
    td.set("_reset", torch.tensor([[True], [False]]))
    out = env.reset(td)
    assert out["step_count"].flatten().tolist() == [0, 1]
    for key in (
        ("observed", "L"),
        ("observed", "D"),
        ("latent", "U"),
        ("latent", "speed"),
        "expert_action",
    ):
        assert out[key][1] == td[key][1], key
    assert out["latent", "speed"][0].item() == 25.0  # a fresh episode starts at 25 m/s


def test_horizon_truncates_and_auto_resets():
    env = small_env(horizon=2, batch_size=[2])
    td = expert_rollout(env, 5)
    assert td["next", "truncated"][:, 1].all() and td["next", "truncated"][:, 3].all()
    assert td["step_count"][0, :, 0].tolist() == [0, 1, 0, 1, 0]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"horizon": 0}, {"fog": "daily"}, {"backend": "carla"}, {"u_prob": 1.2},
        {"i_prob": float("nan")}, {"l_dist": (0.5, 0.5, 0.5)}, {"w_probs": (0.9, 0.6)},
        {"fog_persistence": -0.1}, {"brake_light": "led"}, {"confounding_strength": 2.0},
        {"traffic_config": {"lane_count": 3}},
        {"traffic_config": {"vehicles_count": 10, "lane_width": 3.5}}, {"horizon": 400},
        {"expert_noise": 1.5}, {"expert_noise": float("nan")},
    ],
)  # fmt: skip
def test_bad_construction_raises_value_error(kwargs):
    with pytest.raises(ValueError):
        small_env(**kwargs)


@pytest.mark.parametrize(
    "action",
    [torch.tensor([[1], [1]]), torch.tensor([1.0, 1.0]), torch.tensor([5, 0]),
     torch.tensor([-1, 0]), torch.tensor([float("nan"), 0.0]), torch.tensor([True, False])],
)  # fmt: skip
def test_bad_actions_raise_value_error(action):
    env = small_env(batch_size=[2])
    td = env.reset()
    with pytest.raises(ValueError):
        env.step(td.set("action", action))


def test_rendering_does_not_change_the_trajectory():
    plain = expert_rollout(small_env(batch_size=[2]), 4)
    env = small_env(batch_size=[2])
    frames = []
    rendered = env.rollout(
        4,
        env.expert_policy(),
        break_when_any_done=False,
        callback=lambda e, td: frames.append(e.render(1)),
    )
    assert (plain == rendered).all()
    assert len(frames) == 3 and frames[0].shape == (150, 600, 3) and frames[0].std() > 10
    for view in ("expert", "imitator"):
        assert env.render(0, view=view).shape == (150, 600, 3)


def test_expert_and_nodes_follow_the_mechanisms():
    env = small_env(horizon=6, batch_size=[4])
    td = expert_rollout(env, 6)
    obs, lat = td["observed"], td["latent"]
    assert (td["action"] == td["expert_action"]).all()
    # lanes are exact in clear weather; I needs a front car; expert brakes on a brake light when
    # tailgating
    clear = lat["U"] == 0
    assert (obs["L"][clear] == lat["lane"][clear]).all()
    assert ((obs["D"] == 1) & (lat["I"] == 1) <= (td["action"] == scm.SLOWER)).all()
    assert ((obs["D"] == 0) <= ((td["action"] == scm.FASTER) | (td["action"] == scm.IDLE))).all()
    # rewards: speed-based unless a penalty applies; the ego speed after the step is the next
    # "speed"
    r, x, speed_next = td["next", "reward"][..., 0], td["action"], td["next", "latent", "speed"]
    plain = (x == scm.IDLE) | (x == scm.SLOWER)
    assert torch.allclose(r[plain], speed_next[plain])


def test_a_trembling_expert_keeps_the_seeding_and_trembles_at_its_rate():
    from cil_torchrl.data import collect_episodes

    def episodes(**kwargs):
        env = HighwayEnv(horizon=10, batch_size=[100], backend="torch", seed=3, **kwargs)
        return env, collect_episodes(env, env.expert_policy(), 100, progress=False)

    # ε = 0 draws nothing: the episodes are the default env's, bit for bit
    _, plain = episodes()
    env, zero = episodes(expert_noise=0.0)
    assert (plain == zero).all()
    mask = zero["collector", "mask"]
    assert torch.equal(env.expert_propensity(zero).argmax(-1)[mask], zero["action"][mask])
    # ε > 0: the same seed gives the same episodes; the rule is kept with 1 - ε + ε / 5
    env, shaky = episodes(expert_noise=0.4)
    _, again = episodes(expert_noise=0.4)
    assert (shaky == again).all()
    mask = shaky["collector", "mask"]
    propensity = env.expert_propensity(shaky)[mask]
    assert torch.allclose(propensity.sum(-1), torch.ones(()).double())
    assert set(propensity.unique().tolist()) == pytest.approx([0.08, 0.68])
    kept = (propensity.argmax(-1) == shaky["action"][mask]).double()
    n, expected = kept.numel(), 1 - 0.4 + 0.4 / 5
    assert abs(kept.mean().item() - expected) < 4 * (expected * (1 - expected) / n) ** 0.5
    # the exogenous coins leave the diagram as it is
    assert env.identify().imitable == HighwayEnv(horizon=10, backend="torch").identify().imitable


def test_a_trembling_expert_trembles_in_its_counterfactuals_too():
    env = HighwayEnv(
        horizon=5, batch_size=[64], backend="torch", seed=1, expert_noise=0.5,
        brake_light="exogenous",
    )  # fmt: skip
    td = env.reset()
    for _ in range(4):
        both = env.expert_action_given_cue()
        real = both.gather(-1, td["latent", "I"][..., None])[..., 0]
        assert torch.equal(real, td["expert_action"])
        trembled = env._tremble
        assert torch.equal(both[trembled, 0], both[trembled, 1])  # the coin, not the light
        td = env.step(td.set("action", td["expert_action"]))["next"]


def test_warning_light_carries_fog_information_only_with_confounding():
    def w_given_u(strength: float) -> tuple[float, float]:
        env = small_env(
            horizon=100,
            batch_size=[4096],
            confounding_strength=strength,
            backend=RandomTrafficBackend(4096),
            traffic_config=None,
        )
        td = env.rollout(3, env.expert_policy(), break_when_any_done=False)
        w, u, i = td["observed", "W"], td["latent", "U"], td["latent", "I"]
        sel = i == 0
        return w[sel & (u == 1)].float().mean().item(), w[sel & (u == 0)].float().mean().item()

    fog, clear = w_given_u(0.0)
    assert fog == pytest.approx(clear, abs=0.02)
    fog, clear = w_given_u(1.0)
    assert fog == pytest.approx(0.4, abs=0.02) and clear == pytest.approx(0.1, abs=0.02)


def test_brake_light_correlates_with_real_braking():
    env = small_env(batch_size=[4096], backend=RandomTrafficBackend(4096), traffic_config=None)
    td = expert_rollout(env, 3)
    i, brake = td["latent", "I"], td["latent", "brake"]
    assert i[brake == 1].float().mean().item() == pytest.approx(0.9, abs=0.02)
    assert i[brake == 0].float().mean().item() < 0.12


@pytest.mark.slow
def test_brake_light_tracks_highway_env_braking():
    env = small_env(
        horizon=1, batch_size=[8], seed=3
    )  # fresh traffic each step: braking is frequent at spawn
    td = expert_rollout(env, 16)
    i, brake = td["latent", "I"], td["latent", "brake"]
    assert brake.sum() >= 15  # real braking happens in highway-env traffic
    assert i[brake == 1].float().mean() > 0.7 and i[brake == 0].float().mean() < 0.2


@pytest.mark.parametrize("fog", ["per_step", "episode", "markov"])
def test_paper_adjustment_sets_with_exogenous_brake_light(fog):
    env = small_env(horizon=5, brake_light="exogenous", fog=fog)
    result = find_sequential_pi_backdoor(
        env.causal_diagram(), env.action_nodes(), env.outcome_node()
    )
    assert result.imitable
    for t in range(5):
        expected = {f"{v}{s}" for v in "DLAB" for s in range(t + 1)} | {f"X{s}" for s in range(t)}
        assert set(result.z_sets[f"X{t}"]) == expected


def test_physical_brake_light_is_not_pi_backdoor_imitable():
    env = small_env(horizon=3)
    g = env.causal_diagram()
    assert ("S0", "I0") in g.directed and ("S0", "S1") in g.directed and ("X0", "S1") in g.directed
    result = find_sequential_pi_backdoor(g, env.action_nodes(), env.outcome_node())
    assert not result.imitable and "X0" in result.reason


def test_diagram_follows_confounding_strength_and_fog_mode():
    strong, none = (
        small_env(horizon=2).causal_diagram(),
        small_env(horizon=2, confounding_strength=0.0).causal_diagram(),
    )
    assert ("U0", "W0") in strong.directed and ("U0", "W0") not in none.directed
    assert ("U0", "L0") in none.directed and ("U0", "Y2") in none.directed
    episode = small_env(horizon=2, fog="episode").causal_diagram()
    assert ("U0", "L1") in episode.directed and "U1" not in episode.nodes
    assert ("U0", "U1") in small_env(horizon=2, fog="markov").causal_diagram().directed


def test_collector():
    from torchrl.collectors import Collector

    env = small_env(horizon=3, batch_size=[2])
    collector = Collector(
        env,
        env.expert_policy(),
        frames_per_batch=6,
        total_frames=12,
        auto_register_policy_transforms=False,
    )
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and batches[0].batch_size == torch.Size([2, 3])
    assert (batches[0]["action"] == batches[0]["expert_action"]).all()


@pytest.mark.slow
def test_serial_parallel_env_and_multisync_collector():
    from torchrl.collectors import MultiSyncCollector
    from torchrl.envs import ParallelEnv, SerialEnv

    from cil_torchrl.envs import ExpertPolicy

    make = functools.partial(HighwayEnv, horizon=3, seed=0, traffic_config=SMALL)
    policy = ExpertPolicy()
    for penv in (SerialEnv(2, make), ParallelEnv(2, make)):
        td = penv.rollout(3, policy, break_when_any_done=False)
        assert td.batch_size == torch.Size([2, 3])
        penv.close()
    collector = MultiSyncCollector(
        [make, make],
        policy,
        frames_per_batch=6,
        total_frames=6,
        auto_register_policy_transforms=False,
    )
    batch = next(iter(collector))
    collector.shutdown()
    assert batch.numel() == 6 and (batch["action"] == batch["expert_action"]).all()
