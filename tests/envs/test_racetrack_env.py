"""RacetrackEnv: mechanisms, seeding, partial resets, specs, TorchRL plumbing, rendering."""
from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import SerialEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from cil_torchrl.envs import RacetrackEnv, make_env
from cil_torchrl.envs.racetrack import REWARD_WEIGHTS, WARNING_COLOUR, expert_steering


def constant_policy(value: float):
    def policy(td):
        td["action"] = torch.full_like(td["expert_action"], value)
        return td

    return policy


@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_check_env_specs(batch_size):
    check_env_specs(RacetrackEnv(horizon=4, batch_size=batch_size, seed=0))


def test_layout_and_metadata():
    env = RacetrackEnv(horizon=3, batch_size=(2,), seed=0)
    td = env.rollout(3, env.expert_policy())
    assert td["action"].shape == (2, 3, 1) and td["expert_action"].dtype == torch.float32
    assert td["observed", "W"].dtype == torch.int64 and td["observed", "C"].shape == (2, 3)
    assert td["latent", "P"].shape == (2, 3, 3)
    assert set(td["observed"].keys()) == {"W", "C", "H"} and set(td["latent"].keys()) == {"D", "U", "P"}
    assert env.observed_variables() == ("W", "C", "H", "X")
    assert env.latent_variables() == ("D", "U", "P", "Y")
    assert env.action_nodes() == ["X0", "X1", "X2"] and env.outcome_node() == "Y3"
    assert env.action_spec.shape == (2, 1)
    assert torch.allclose(env.observation_spec["observed", "H"].space.high, torch.full((2,), np.pi))
    assert make_env("racetrack", horizon=2, seed=0).horizon == 2


def test_seeding_is_exact():
    def run(seed, steps=12):
        env = RacetrackEnv(horizon=steps, batch_size=(2,), seed=seed, u_prob=0.5)
        return env.rollout(steps, env.expert_policy())

    a, b, c = run(3), run(3), run(4)
    assert (a == b).all()
    assert not torch.equal(a["observed", "C"], c["observed", "C"])
    env = RacetrackEnv(horizon=12, batch_size=(2,), seed=0, u_prob=0.5)
    env.set_seed(3)
    assert (env.rollout(12, env.expert_policy()) == a).all()


def test_expert_rule():
    c = torch.tensor([1.0, 0.95, -0.95, 0.5, -0.5, 0.2])
    h = torch.tensor([0.3, -0.2, 0.1, 0.4, 0.4, 2.0])
    sober = expert_steering(c, h, torch.zeros(6), torch.randn(6))
    assert torch.allclose(sober, torch.tensor([-0.3, 0.2, -0.1, -0.5, 0.5, -0.8]))
    drunk = expert_steering(c, h, torch.ones(6), torch.full((6,), 3.0))
    assert torch.allclose(drunk, torch.tensor([0.0, 0.5, 0.2, -0.2, 0.6, -0.5]))
    assert float(expert_steering(torch.tensor([1.0]), torch.tensor([-5.0]), torch.tensor([0]), torch.zeros(1))) == 1.0


@pytest.mark.parametrize("drunk", [0.0, 1.0])
def test_expert_in_the_env(drunk):
    env = RacetrackEnv(horizon=60, batch_size=(2,), seed=1, d_prob=drunk)
    td = env.rollout(60, env.expert_policy())
    x = td["expert_action"].squeeze(-1)
    rule = expert_steering(td["observed", "C"], td["observed", "H"], td["latent", "D"], torch.zeros_like(x))
    assert bool((td["latent", "D"] == int(drunk)).all())
    if drunk:
        assert float(x.abs().max()) <= 0.6 + 1e-6
        unclipped = (x.abs() < 0.6 - 1e-6) & (rule.abs() < 0.6)
        noise = (x - rule)[unclipped]
        assert 0.07 < float(noise.std()) < 0.13 and abs(float(noise.mean())) < 0.05
    else:
        assert torch.allclose(x, rule)


def test_expert_stays_on_the_track_and_reward_formula():
    env = RacetrackEnv(horizon=200, batch_size=(2,), seed=0, u_prob=0.5)
    td = env.rollout(200, env.expert_policy())
    assert td.shape == (2, 200) and not bool(td["next", "terminated"].any())
    assert bool(td["next", "truncated"][:, -1].all()) and not bool(td["next", "done"][:, :-1].any())
    fog = td["latent", "U"]
    weights = torch.tensor([REWARD_WEIGHTS["clear"], REWARD_WEIGHTS["fog"]])[fog]
    expected = (
        weights[..., 0] * td["observed", "C"].abs()
        - weights[..., 1] * td["action"].squeeze(-1).abs()
        - weights[..., 2] * td["observed", "H"].abs()
    )
    assert torch.allclose(td["next", "reward"].squeeze(-1), expected)
    returns = td["next", "reward"].sum((1, 2))
    assert bool((returns > 100).all()) and bool((returns < 200).all())
    # centring is scored in clear weather too (the reference paid a constant 1.0 there)
    clear = fog == 0
    assert float(expected[clear].std()) > 0.01


def test_off_road_terminates():
    env = RacetrackEnv(horizon=100, seed=0)
    td = env.rollout(100, constant_policy(1.0))
    assert td.shape[0] < 100
    assert bool(td["next", "terminated"][-1]) and not bool(td["next", "truncated"][-1])


def test_highway_env_clock_never_truncates():
    config = {"duration": 1, "lane_centering_cost": 4}
    env = RacetrackEnv(horizon=10, seed=0, sim_config=config)
    assert config == {"duration": 1, "lane_centering_cost": 4}  # the user's dict is not mutated
    td = env.rollout(10, env.expert_policy())  # 10 steps = 2 s of simulated time > duration
    assert td.shape == (10,) and not bool(td["next", "done"][:-1].any())


def test_warning_light_table_and_frequencies():
    w_probs = (0.95, 0.65, 0.35, 0.05)
    env = RacetrackEnv(horizon=100, batch_size=(6,), seed=2, u_prob=0.5, w_probs=w_probs)
    assert torch.allclose(env.warning_probabilities(), torch.tensor([[0.05, 0.35], [0.65, 0.95]]))
    td = env.rollout(100, env.expert_policy())
    d = td["latent", "D"]
    u, w = td["latent", "U"], td["observed", "W"].float()
    for (dd, uu), p in zip(((1, 1), (1, 0), (0, 1), (0, 0)), w_probs):
        sel = (d == dd) & (u == uu)
        n = int(sel.sum())
        assert n >= 50, (dd, uu, n)
        assert abs(float(w[sel].mean()) - p) < 5 * (p * (1 - p) / n) ** 0.5, (dd, uu, n)
    assert abs(float(u.float().mean()) - 0.5) < 0.07


def test_confounding_strength_mapping():
    w_probs = (0.5, 0.4, 0.3, 0.2)
    marginal = 0.5 * 0.2 * 0.5 + 0.5 * 0.8 * 0.4 + 0.5 * 0.2 * 0.3 + 0.5 * 0.8 * 0.2
    none = RacetrackEnv(horizon=2, seed=0, confounding_strength=0.0, w_probs=w_probs)
    assert torch.allclose(none.warning_probabilities(), torch.full((2, 2), marginal))
    half = RacetrackEnv(horizon=2, seed=0, confounding_strength=0.5, w_probs=w_probs)
    table = torch.tensor([[0.2, 0.3], [0.4, 0.5]])
    assert torch.allclose(half.warning_probabilities(), 0.5 * table + 0.5 * marginal)
    weights = torch.tensor([[0.5 * 0.8, 0.5 * 0.2], [0.5 * 0.8, 0.5 * 0.2]])
    assert float((weights * half.warning_probabilities()).sum()) == pytest.approx(marginal)


@pytest.mark.parametrize("fog", ["per_step", "episode", "markov"])
def test_fog_modes(fog):
    env = RacetrackEnv(horizon=100, batch_size=(4,), seed=5, u_prob=0.5, fog=fog, fog_persistence=0.9)
    u = env.rollout(100, env.expert_policy())["latent", "U"]
    same = (u[:, 1:] == u[:, :-1]).float().mean()
    if fog == "episode":
        assert bool((u == u[:, :1]).all())
    elif fog == "markov":
        assert abs(float(same) - 0.95) < 0.04  # P(keep) = 0.9 + 0.1 * P(redraw equal) = 0.95
    else:
        assert abs(float(same) - 0.5) < 0.1
    assert 0.2 < float(u.float().mean()) < 0.8


def test_partial_reset():
    a = RacetrackEnv(horizon=50, batch_size=(3,), seed=9)
    b = RacetrackEnv(horizon=50, batch_size=(3,), seed=9)
    act = torch.full((3, 1), 0.05)
    ta, tb = a.reset(), b.reset()
    for _ in range(3):
        ta["action"], tb["action"] = act, act
        ta, tb = step_mdp(a.step(ta)), step_mdp(b.step(tb))
    mask = torch.tensor([False, True, False])
    ta["_reset"] = mask.unsqueeze(-1)
    ta = a.reset(ta)
    assert ta["step_count"].squeeze(-1).tolist() == [3, 0, 3]
    assert torch.equal(ta["latent", "P"][~mask], tb["latent", "P"][~mask])
    assert not torch.equal(ta["latent", "P"][mask], tb["latent", "P"][mask])
    for _ in range(2):
        ta["action"], tb["action"] = act, act
        ta, tb = step_mdp(a.step(ta)), step_mdp(b.step(tb))
    # untouched simulators continue exactly; the reset one restarted
    assert torch.equal(ta["latent", "P"][~mask], tb["latent", "P"][~mask])
    assert torch.equal(ta["latent", "D"][~mask], tb["latent", "D"][~mask])
    assert ta["step_count"].squeeze(-1).tolist() == [5, 2, 5]


def test_serial_env_and_collector():
    make = functools.partial(RacetrackEnv, horizon=3, batch_size=(2,), seed=0)
    serial = SerialEnv(2, make)
    check_env_specs(serial)
    serial.close()
    env = RacetrackEnv(horizon=4, batch_size=(2,), seed=0)
    collector = Collector(env, env.expert_policy(), frames_per_batch=16, total_frames=32,
                          auto_register_policy_transforms=False)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and batches[0].shape == (2, 8)
    assert bool((batches[0]["action"] == batches[0]["expert_action"]).all())
    assert int(batches[0]["next", "done"].sum()) == 4  # horizon 4: two episodes per env per batch


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (torch.tensor([[float("nan")], [0.0]]), "NaN"),
        (torch.tensor([[1.5], [0.0]]), r"\[-1.0, 1.0\]"),
        (torch.tensor([0.1, 0.0]), "shape"),
        (torch.tensor([[1], [0]]), "float tensor"),
    ],
)
def test_bad_actions(action, match):
    env = RacetrackEnv(horizon=3, batch_size=(2,), seed=0)
    td = env.reset()
    td["action"] = action
    with pytest.raises(ValueError, match=match):
        env.step(td)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fog": "daily"}, "fog must be one of"),
        ({"w_probs": (0.5, 0.4, 0.3)}, "w_probs must hold 4"),
        ({"w_probs": (0.5, 0.4, 1.3, 0.2)}, r"w_probs\[2\]"),
        ({"d_prob": -0.1}, "d_prob"),
        ({"u_prob": float("nan")}, "u_prob"),
        ({"drunk_noise": -1.0}, "drunk_noise"),
        ({"horizon": 0}, "horizon"),
        ({"confounding_strength": 1.5}, "confounding_strength"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RacetrackEnv(**{"seed": 0, **kwargs})


def test_render_overlays_and_stream_untouched():
    a = RacetrackEnv(horizon=6, seed=4, u_prob=1.0, d_prob=1.0, w_probs=(1.0, 1.0, 1.0, 1.0))
    b = RacetrackEnv(horizon=6, seed=4, u_prob=1.0, d_prob=1.0, w_probs=(1.0, 1.0, 1.0, 1.0))
    frames = []

    def rendering_expert(td):
        frames.append(a.render())
        td["action"] = td["expert_action"].clone()
        return td

    ra = a.rollout(6, rendering_expert)
    rb = b.rollout(6, b.expert_policy())
    assert (ra == rb).all()
    frame = frames[0]
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8
    assert bool((frame == np.array(WARNING_COLOUR, np.uint8)).all(-1).any())  # warning light
    assert frame[2:12, 3:80].max() > 200 and frame[0, 0].tolist() == [20, 20, 20]  # caption band
    clear = RacetrackEnv(horizon=2, seed=4, u_prob=0.0, d_prob=0.0, w_probs=(0.0, 0.0, 0.0, 0.0))
    clear.reset()
    plain = clear.render()
    assert not (plain == np.array(WARNING_COLOUR, np.uint8)).all(-1).any()
    assert float(frame.mean()) - float(plain.mean()) > 20  # the fog haze brightens the frame
    with pytest.raises(ValueError, match="index"):
        a.render(1)


@pytest.mark.parametrize("fog", ["per_step", "episode", "markov"])
def test_causal_diagram_matches_mechanisms_and_identifies(fog):
    from cil_torchrl.identify import check_sequential_pi_backdoor, find_sequential_pi_backdoor

    env = RacetrackEnv(horizon=3, seed=0, fog=fog)
    g = env.causal_diagram()
    fog_node = (lambda t: "U0") if fog == "episode" else (lambda t: f"U{t}")
    for t in range(3):
        for src, dst in [("D0", f"X{t}"), ("D0", f"W{t}"), (fog_node(t), f"W{t}"), (fog_node(t), "Y3"),
                         (f"P{t}", f"C{t}"), (f"P{t}", f"H{t}"), (f"C{t}", f"X{t}"), (f"H{t}", f"X{t}"),
                         (f"C{t}", "Y3"), (f"H{t}", "Y3"), (f"X{t}", "Y3")]:
            assert src in g.parents(dst), (src, dst)
        assert g.children(f"W{t}") == frozenset()  # the expert never reads the warning light
        assert g.parents(f"X{t}") == {"D0", f"C{t}", f"H{t}"}
    assert g.parents("P1") == {"P0", "X0"} and g.parents("P2") == {"P1", "X1"}
    assert sorted(g.latent) == sorted(["D0", "Y3", "P0", "P1", "P2", *({fog_node(t) for t in range(3)})])
    if fog == "episode":
        assert "U1" not in g
    else:
        assert g.parents("U1") == ({"U0"} if fog == "markov" else frozenset())
    projected = g.latent_projection()  # the paper's Fig. 6 edges X_t -> C_{t+1}, X_t -> H_{t+1}
    assert "X0" in projected.parents("C1") and "X0" in projected.parents("H1")

    actions = env.action_nodes()
    result = find_sequential_pi_backdoor(g, actions, env.outcome_node())
    assert result.imitable and result.verify()
    history = {"X0": {"C0", "H0"}, "X1": {"C0", "H0", "X0", "C1", "H1"},
               "X2": {"C0", "H0", "X0", "C1", "H1", "X1", "C2", "H2"}}
    assert {k: set(v) for k, v in result.z_sets.items()} == history
    assert check_sequential_pi_backdoor(g, actions, "Y3", history)
    # the naive sets (every observed node so far) add the warning lights and fail
    naive = {k: v | {f"W{s}" for s in range(int(k[1:]) + 1)} for k, v in history.items()}
    assert not check_sequential_pi_backdoor(g, actions, "Y3", naive)
