"""RacetrackEnv: mechanisms, seeding, partial resets, specs, TorchRL plumbing, rendering."""

from __future__ import annotations

import functools
from itertools import pairwise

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
    assert set(td["observed"].keys()) == {"W", "C", "H"} and set(td["latent"].keys()) == {
        "D",
        "U",
        "P",
    }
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
    assert (
        float(
            expert_steering(
                torch.tensor([1.0]), torch.tensor([-5.0]), torch.tensor([0]), torch.zeros(1)
            )
        )
        == 1.0
    )


@pytest.mark.parametrize("drunk", [0.0, 1.0])
def test_expert_in_the_env(drunk):
    env = RacetrackEnv(horizon=60, batch_size=(2,), seed=1, d_prob=drunk)
    td = env.rollout(60, env.expert_policy())
    x = td["expert_action"].squeeze(-1)
    rule = expert_steering(
        td["observed", "C"], td["observed", "H"], td["latent", "D"], torch.zeros_like(x)
    )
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
    for (dd, uu), p in zip(((1, 1), (1, 0), (0, 1), (0, 0)), w_probs, strict=True):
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
    env = RacetrackEnv(
        horizon=100, batch_size=(4,), seed=5, u_prob=0.5, fog=fog, fog_persistence=0.9
    )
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
    collector = Collector(
        env,
        env.expert_policy(),
        frames_per_batch=16,
        total_frames=32,
        auto_register_policy_transforms=False,
    )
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
        for src, dst in [
            ("D0", f"X{t}"),
            ("D0", f"W{t}"),
            (fog_node(t), f"W{t}"),
            (fog_node(t), "Y3"),
            (f"P{t}", f"C{t}"),
            (f"P{t}", f"H{t}"),
            (f"C{t}", f"X{t}"),
            (f"H{t}", f"X{t}"),
            (f"C{t}", "Y3"),
            (f"H{t}", "Y3"),
            (f"X{t}", "Y3"),
        ]:
            assert src in g.parents(dst), (src, dst)
        assert g.children(f"W{t}") == frozenset()  # the expert never reads the warning light
        assert g.parents(f"X{t}") == {"D0", f"C{t}", f"H{t}"}
    assert g.parents("P1") == {"P0", "X0"} and g.parents("P2") == {"P1", "X1"}
    assert sorted(g.latent) == sorted(
        ["D0", "Y3", "P0", "P1", "P2", *({fog_node(t) for t in range(3)})]
    )
    if fog == "episode":
        assert "U1" not in g
    else:
        assert g.parents("U1") == ({"U0"} if fog == "markov" else frozenset())
    projected = g.latent_projection()  # the paper's Fig. 6 edges X_t -> C_{t+1}, X_t -> H_{t+1}
    assert "X0" in projected.parents("C1") and "X0" in projected.parents("H1")

    actions = env.action_nodes()
    result = find_sequential_pi_backdoor(g, actions, env.outcome_node())
    assert result.imitable and result.verify()
    history = {
        "X0": {"C0", "H0"},
        "X1": {"C0", "H0", "X0", "C1", "H1"},
        "X2": {"C0", "H0", "X0", "C1", "H1", "X1", "C2", "H2"},
    }
    assert {k: set(v) for k, v in result.z_sets.items()} == history
    assert check_sequential_pi_backdoor(g, actions, "Y3", history)
    # the naive sets (every observed node so far) add the warning lights and fail
    naive = {k: v | {f"W{s}" for s in range(int(k[1:]) + 1)} for k, v in history.items()}
    assert not check_sequential_pi_backdoor(g, actions, "Y3", naive)


# ---------------------------------------------------------------------------- presets
def test_presets_and_overrides():
    from cil_torchrl.envs.racetrack import RACETRACK_PRESETS

    assert (
        set(RacetrackEnv.presets) == {"paper", "confounded"}
        and RacetrackEnv.presets is RACETRACK_PRESETS
    )
    assert RacetrackEnv.experiment_preset == "confounded" and RacetrackEnv.cue == "D"
    paper = RacetrackEnv(horizon=2, seed=0)  # the env's default is the reference's parameterisation
    assert paper.preset == "paper" and paper.impairment == "episode"
    assert (paper.d_prob, paper.u_prob, paper.w_probs, paper.fog) == (
        0.5,
        0.2,
        (0.5, 0.4, 0.3, 0.2),
        "per_step",
    )
    assert (paper.drunk_noise, paper.impaired_clip) == (0.1, 0.6)
    assert dict(paper.reward_weights) == {
        "clear": (1.0, 0.2, 0.05, 0.0),
        "fog": (0.5, 0.1, 0.1, 0.0),
    }
    bite = RacetrackEnv(
        horizon=2, seed=0, preset="confounded", u_prob=0.4
    )  # explicit arguments win
    assert (
        bite.impairment == "per_step"
        and bite.u_prob == 0.4
        and bite.w_probs == (1.0, 1.0, 1.0, 0.0)
    )
    assert (bite.drunk_noise, bite.impaired_clip) == (0.3, 1.0) and bite.reward_weights["fog"][
        3
    ] == 10.0


def test_paper_preset_is_the_old_parameterisation_bit_for_bit():
    """The values of a seeded rollout, pinned from main before presets existed."""
    env = RacetrackEnv(horizon=4, batch_size=(2,), seed=5, preset="paper")
    td = env.rollout(4, env.expert_policy())
    explicit = RacetrackEnv(
        horizon=4,
        batch_size=(2,),
        seed=5,
        d_prob=0.5,
        u_prob=0.2,
        w_probs=(0.5, 0.4, 0.3, 0.2),
        fog="per_step",
        drunk_noise=0.1,
        impairment="episode",
        impaired_clip=0.6,
        reward_weights={"clear": (1.0, 0.2, 0.05, 0.0), "fog": (0.5, 0.1, 0.1, 0.0)},
    )
    assert (explicit.rollout(4, explicit.expert_policy()) == td).all()
    fog = td["latent", "U"]
    weights = torch.tensor([REWARD_WEIGHTS["clear"], REWARD_WEIGHTS["fog"]])[fog]
    x = td["action"].squeeze(-1)
    expected = (
        weights[..., 0] * td["observed", "C"].abs()
        - weights[..., 1] * x.abs()
        - weights[..., 2] * td["observed", "H"].abs()
    )
    assert torch.equal(td["next", "reward"].squeeze(-1), expected)  # no slide term, same float ops


def test_confounded_mechanisms():
    env = RacetrackEnv(horizon=100, batch_size=(4,), seed=3, preset="confounded")
    td = env.rollout(100, env.expert_policy())
    d, u, w = td["latent", "D"], td["latent", "U"], td["observed", "W"]
    assert abs(float(d.float().mean()) - 0.5) < 0.06 and abs(float(u.float().mean()) - 0.2) < 0.05
    assert (
        0.3 < float((d[:, 1:] != d[:, :-1]).float().mean()) < 0.7
    )  # a fresh lapse draw every step
    assert torch.equal(
        w, torch.maximum(d, u)
    )  # the lamp: lit on a lapse or in fog, never otherwise
    x = td["action"].squeeze(-1)
    sober = expert_steering(
        td["observed", "C"], td["observed", "H"], torch.zeros_like(d), torch.zeros_like(x)
    )
    assert torch.equal(x[d == 0], sober[d == 0])
    lapse = (x - sober)[(d == 1) & (x.abs() < 1 - 1e-6)]
    assert 0.25 < float(lapse.std()) < 0.35 and abs(float(lapse.mean())) < 0.05
    assert float(x.abs().max()) > 0.6  # no reduced clip for a lapse
    weights = torch.tensor([env.reward_weights["clear"], env.reward_weights["fog"]])[u]
    expected = (
        weights[..., 0] * td["observed", "C"].abs()
        - weights[..., 1] * x.abs()
        - weights[..., 2] * td["observed", "H"].abs()
        - weights[..., 3] * x.square()
    )
    assert torch.allclose(td["next", "reward"].squeeze(-1), expected)
    assert not bool(
        td["next", "terminated"].any()
    )  # the lapses do not take the expert off the road


def test_confounded_strength_mapping():
    """s blends the lamp towards its marginal P(W=1) = 1 - (1 - d)(1 - u) = 0.6; at 0 W is noise."""
    for s in (0.0, 0.5, 1.0):
        env = RacetrackEnv(horizon=2, seed=0, preset="confounded", confounding_strength=s)
        table = torch.tensor([[0.0, 1.0], [1.0, 1.0]])
        assert torch.allclose(env.warning_probabilities(), s * table + (1 - s) * 0.6)


def naive_lapse_in_fog(env) -> float:
    """Exact P(the naive oracle lapses | fog) = Σ_w P(w | fog) P(D=1 | w), from the env's table.

    Per-step lapses: ``D_t`` and ``U_t`` are independent, so ``P(D=1 | W=w)`` is Bayes' rule on
    the ``[d, u]`` table ``T`` with ``P(W=1 | D=1) = (1 - u) T[1, 0] + u T[1, 1]``.
    """
    t, p, u = env.warning_probabilities().double(), env.d_prob, env.u_prob
    lit_if_lapse = (1 - u) * t[1, 0] + u * t[1, 1]
    lit = p * lit_if_lapse + (1 - p) * ((1 - u) * t[0, 0] + u * t[0, 1])
    lapse_given = {1: p * lit_if_lapse / lit, 0: p * (1 - lit_if_lapse) / (1 - lit)}
    lit_in_fog = p * t[1, 1] + (1 - p) * t[0, 1]
    return float(lit_in_fog * lapse_given[1] + (1 - lit_in_fog) * lapse_given[0])


def test_naive_skew_towards_fog_is_zero_at_s0_and_grows_with_s():
    """confounding.md §1 condition 2: the naive oracle lapses more in fog, by p (1 - m) s² / m."""
    p, m = 0.5, 0.6
    skews = []
    for s in (0.0, 0.25, 0.5, 0.75, 1.0):
        env = RacetrackEnv(horizon=2, seed=0, preset="confounded", confounding_strength=s)
        skews.append(naive_lapse_in_fog(env) - p)
        assert skews[-1] == pytest.approx(p * (1 - m) * s**2 / m, abs=1e-6)
    assert skews[0] == pytest.approx(0.0, abs=1e-9) and all(a < b for a, b in pairwise(skews))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"preset": "sunny"}, "unknown preset 'sunny'"),
        ({"preset": "confounded", "confounding_strength": -0.1}, "confounding_strength"),
        ({"impairment": "weekly"}, "impairment must be one of"),
        ({"impaired_clip": 0.0}, "impaired_clip"),
        ({"reward_weights": {"clear": (1, 0, 0, 0)}}, "reward_weights must map"),
        (
            {"reward_weights": {"clear": (1, 0, 0), "fog": (1, 0, 0, 0)}},
            r"reward_weights\['clear'\]",
        ),
    ],
)
def test_bad_preset_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RacetrackEnv(**{"seed": 0, **kwargs})


# ------------------------------------------------------------------ identification per preset
def windows(horizon: int, k: int, extra: str = "") -> dict[str, set[str]]:
    """``k``-step windows of ``C, H`` (and ``extra`` variables) with the past actions inside
    them."""
    return {
        f"X{t}": {f"{v}{s}" for s in range(max(0, t - k + 1), t + 1) for v in "CH" + extra}
        | {f"X{s}" for s in range(max(0, t - k + 1), t)}
        for t in range(horizon)
    }


@pytest.mark.parametrize("fog", ["per_step", "episode", "markov"])
def test_paper_preset_windows_are_not_valid_sets(fog):
    """Issue 12: the drunk driver reaches every action, so windows of 1, 2, 3 steps all fail."""
    from cil_torchrl.identify import (
        check_sequential_pi_backdoor,
        find_sequential_pi_backdoor,
        shrink_z_sets,
    )

    env = RacetrackEnv(horizon=6, seed=0, fog=fog)
    g, actions, y = env.causal_diagram(), env.action_nodes(), env.outcome_node()
    for k in (1, 2, 3):
        assert not check_sequential_pi_backdoor(g, actions, y, windows(6, k))
    result = find_sequential_pi_backdoor(g, actions, y)
    assert shrink_z_sets(g, actions, y, result.z_sets) == {
        a: frozenset(z) for a, z in windows(6, 6).items()
    }


@pytest.mark.parametrize("fog", ["per_step", "episode", "markov"])
def test_confounded_preset_diagram_and_current_step_sets(fog):
    from cil_torchrl.identify import (
        check_sequential_pi_backdoor,
        find_sequential_pi_backdoor,
        shrink_z_sets,
    )

    env = RacetrackEnv(horizon=4, seed=0, preset="confounded", fog=fog)
    g, actions, y = env.causal_diagram(), env.action_nodes(), env.outcome_node()
    fog_node = (lambda t: "U0") if fog == "episode" else (lambda t: f"U{t}")
    for t in range(4):
        assert g.parents(f"X{t}") == {f"D{t}", f"C{t}", f"H{t}"}  # a fresh lapse node per step
        assert g.parents(f"W{t}") == {f"D{t}", fog_node(t)} and g.children(f"W{t}") == frozenset()
        assert g.children(f"D{t}") == {f"X{t}", f"W{t}"}
    assert "D0" in g.latent and "D3" in g.latent
    result = find_sequential_pi_backdoor(g, actions, y)
    assert result.imitable and not any(n.startswith("W") for z in result.z_sets.values() for n in z)
    current = windows(4, 1)
    assert check_sequential_pi_backdoor(g, actions, y, current)
    assert shrink_z_sets(g, actions, y, result.z_sets) == {
        a: frozenset(z) for a, z in current.items()
    }
    assert not check_sequential_pi_backdoor(
        g, actions, y, windows(4, 1, extra="W")
    )  # the naive view
    assert not check_sequential_pi_backdoor(g, actions, y, {a: set() for a in actions})


@pytest.mark.parametrize("preset", ["paper", "confounded"])
def test_strength_zero_drops_the_warning_edges(preset):
    from cil_torchrl.identify import check_sequential_pi_backdoor

    env = RacetrackEnv(horizon=3, seed=0, preset=preset, confounding_strength=0.0)
    g = env.causal_diagram()
    assert all(g.parents(f"W{t}") == frozenset() for t in range(3))
    if preset == "confounded":  # W is then noise: the naive current-step view is valid as well
        assert check_sequential_pi_backdoor(
            g, env.action_nodes(), env.outcome_node(), windows(3, 1, extra="W")
        )


# ---------------------------------------------------------------------------- certificate hooks
@pytest.mark.parametrize("preset", ["paper", "confounded"])
def test_expert_action_given_the_true_cue_is_the_expert(preset):
    env = RacetrackEnv(horizon=30, batch_size=(4,), seed=2, preset=preset)

    def true_cue(td):
        both = env.expert_action_given_cue(td)
        assert both.shape == (4, 2, 1) and torch.equal(
            both[:, 0],
            expert_steering(
                td["observed", "C"], td["observed", "H"], torch.zeros(4), torch.zeros(4)
            ).unsqueeze(-1),
        )
        td["action"] = both.gather(1, td["latent", "D"].view(4, 1, 1)).squeeze(1)
        return td

    td = env.rollout(30, true_cue)
    assert torch.equal(td["action"], td["expert_action"])
    reference = RacetrackEnv(horizon=30, batch_size=(4,), seed=2, preset=preset)
    assert torch.equal(
        reference.rollout(30, reference.expert_policy())["next", "reward"], td["next", "reward"]
    )


def test_cue_cells_per_step_lapses():
    env = RacetrackEnv(horizon=40, batch_size=(8,), seed=4, preset="confounded")
    cells = []

    def record(td):
        cells.append(env.cue_cells(td))
        td["action"] = td["expert_action"].clone()
        return td

    td = env.rollout(40, record)
    cells = {k: torch.stack([c[k] for c in cells], 1) for k in cells[0]}
    w, u, d = td["observed", "W"], td["latent", "U"], td["latent", "D"]
    assert bool((cells["causal"] == 0).all()) and torch.equal(cells["naive"], w)
    assert torch.equal(cells["behaviour"], 2 * w + u)
    assert bool((d[w == 0] == 0).all())  # the lamp off: certainly no lapse (at full strength)


def test_cue_cells_drunk_driver_reveal_the_episode_cue():
    env = RacetrackEnv(horizon=6, batch_size=(16,), seed=6)
    cells = []

    def record(td):
        cells.append(env.cue_cells(td))
        td["action"] = td["expert_action"].clone()
        return td

    td = env.rollout(6, record)
    cells = {k: torch.stack([c[k] for c in cells], 1) for k in cells[0]}
    d, w, u = td["latent", "D"], td["observed", "W"], td["latent", "U"]
    assert bool((cells["causal"][:, 0] == 0).all()) and torch.equal(
        cells["causal"][:, 1:], 1 + d[:, 1:]
    )
    assert torch.equal(cells["naive"][:, 0], w[:, 0]) and torch.equal(
        cells["naive"][:, 1:], 2 + d[:, 1:]
    )
    assert torch.equal(cells["behaviour"][:, 0], 2 * w[:, 0] + u[:, 0])
    assert torch.equal(cells["behaviour"][:, 1:], 4 + d[:, 1:])
    assert 0 < int(d[:, 0].sum()) < 16
