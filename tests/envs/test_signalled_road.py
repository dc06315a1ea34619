"""MergeEnv / RoundaboutEnv: mechanisms, seeding, resets, specs, identification, rendering."""

from __future__ import annotations

import doctest
import json
import math
import subprocess
import sys

import gymnasium
import highway_env  # noqa: F401  (registers merge-v0 and roundabout-v0)
import numpy as np
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

import cil_torchrl.envs._signalled_road as road_module
import cil_torchrl.envs.merge as merge_module
import cil_torchrl.envs.roundabout as roundabout_module
from cil_torchrl.cli import main
from cil_torchrl.envs import ENVIRONMENTS, MergeEnv, RoundaboutEnv, make_env
from cil_torchrl.envs._highway_scm import warning_table
from cil_torchrl.envs._signalled_road import FASTER, LANE_LEFT, LANE_RIGHT
from cil_torchrl.identify import check_sequential_pi_backdoor, find_sequential_pi_backdoor

CLASSES = (MergeEnv, RoundaboutEnv)
#: highway-env's own task of each env
TASKS = {MergeEnv: "merge-v0", RoundaboutEnv: "roundabout-v0"}


def first_episode(td) -> torch.Tensor:
    done = td["next", "done"][..., 0]
    return (done.long().cumsum(-1) - done.long()) == 0


def cycling_policy(td):
    """Every meta-action in turn (the same sequence whatever the env's state)."""
    step = td["step_count"].reshape(-1)
    td["action"] = (step % 5).reshape(td.batch_size)
    return td


def test_registered_and_layout():
    assert ENVIRONMENTS["merge"] == "MergeEnv" and ENVIRONMENTS["roundabout"] == "RoundaboutEnv"
    for name, k in (("merge", 7), ("roundabout", 6)):
        env = make_env(name, horizon=3, batch_size=[2], seed=0)
        td = env.rollout(3, env.expert_policy(), break_when_any_done=False)
        assert td["observed", "O"].shape == (2, 3, k) and td["observed", "W"].dtype == torch.int64
        assert set(td["observed"].keys()) == {"O", "W"} and set(td["latent"].keys()) == {"R", "U"}
        assert env.observed_variables() == ("O", "W", "X")
        assert env.latent_variables() == ("R", "U", "Y")
        assert env.action_nodes() == ["X0", "X1", "X2"] and env.outcome_node() == "Y3"
        assert (td["observed", "O"].abs() <= 1).all()
    assert MergeEnv(seed=0).horizon == 20 and RoundaboutEnv(seed=0).horizon == 11


@pytest.mark.parametrize("cls", CLASSES)
@pytest.mark.parametrize("batch_size", [(), (2,)])
def test_check_env_specs(cls, batch_size):
    check_env_specs(cls(horizon=3, batch_size=batch_size, seed=0))


@pytest.mark.parametrize("cls", CLASSES)
def test_same_seed_same_trajectory_and_different_seed_differs(cls):
    def run(seed):
        env = cls(horizon=6, batch_size=[2], seed=seed)
        return env.rollout(6, env.expert_policy(), break_when_any_done=False)

    a, b, c = run(5), run(5), run(6)
    assert (a == b).all()
    assert not torch.equal(a["observed", "O"], c["observed", "O"])


def test_seeding_is_exact_across_processes():
    code = (
        "from cil_torchrl.envs import MergeEnv, RoundaboutEnv\n"
        "for cls in (MergeEnv, RoundaboutEnv):\n"
        "    env = cls(horizon=5, batch_size=[2], seed=11)\n"
        "    td = env.rollout(5, env.expert_policy(), break_when_any_done=False)\n"
        "    print(repr(td['observed', 'O'].sum().item()), td['observed', 'W'].sum().item(),"
        " td['latent', 'U'].sum().item(), td['action'].tolist())\n"
    )
    fresh = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    here = ""
    for cls in CLASSES:
        env = cls(horizon=5, batch_size=[2], seed=11)
        td = env.rollout(5, env.expert_policy(), break_when_any_done=False)
        here += (
            f"{td['observed', 'O'].sum().item()!r} {td['observed', 'W'].sum().item()} "
            f"{td['latent', 'U'].sum().item()} {td['action'].tolist()}\n"
        )
    assert fresh == here


@pytest.mark.parametrize("cls", CLASSES)
def test_dynamics_and_reward_replay_highway_env(cls):
    """At ``weather_cost = 0`` the reward is highway-env's own, on its own task, step for step;
    with a cost, exactly ``cost`` less where the action is weather-costly in bad weather."""
    horizon = 5
    free = cls(horizon=horizon, batch_size=[2], seed=3, weather_cost=0.0)
    costly = cls(horizon=horizon, batch_size=[2], seed=3, weather_cost=2.5)
    a = free.rollout(horizon, cycling_policy, break_when_any_done=False)
    b = costly.rollout(horizon, cycling_policy, break_when_any_done=False)
    assert torch.equal(a["observed", "O"], b["observed", "O"])
    charged = torch.isin(a["action"], torch.tensor(cls.weather_costly)) & a["latent", "U"].bool()
    assert charged.any()
    assert torch.allclose(b["next", "reward"][..., 0], a["next", "reward"][..., 0] - 2.5 * charged)
    seeds = torch.randint(0, 2**31 - 1, (2,), generator=torch.Generator().manual_seed(3))
    mask = first_episode(a)
    for i in range(2):
        sim = gymnasium.make(TASKS[cls]).unwrapped
        sim.reset(seed=int(seeds[i]))
        for t in range(int(mask[i].sum())):
            _, reward, _, _, _ = sim.step(int(a["action"][i, t]))
            assert reward == pytest.approx(float(a["next", "reward"][i, t, 0]), abs=1e-6)


@pytest.mark.parametrize("cls", CLASSES)
def test_expert_action_is_the_rule_of_the_published_nodes(cls):
    env = cls(horizon=8, batch_size=[3], seed=2)
    td = env.rollout(8, env.expert_policy(), break_when_any_done=False)
    obs = td["observed", "O"].reshape(-1, len(cls.feature_scales)).numpy()
    signal = td["latent", "R"].reshape(-1).numpy().astype(bool)
    expected = cls.expert_rule(obs, signal)
    assert np.array_equal(td["expert_action"].reshape(-1).numpy(), expected)
    # the signal changes the expert's action somewhere along these trajectories
    assert (cls.expert_rule(obs, ~signal) != expected).any()


def test_expert_rules_on_constructed_states():
    # merge: [speed/30, gap/100, closing/30, merger offset/100, on ramp, lane/2, side open]
    o = np.array([
        [1.0, 1.0, 0.0, 0.2, 1.0, 0.5, 1.0],  # right lane, merger ahead on the ramp, left open
        [1.0, 1.0, 0.0, 0.2, 1.0, 0.5, 0.0],  # the same, left lane taken
        [1.0, 0.2, 0.1, 0.2, 1.0, 0.5, 0.0],  # blocked, nowhere to go
        [1.0, 0.2, 0.1, 0.2, 1.0, 0.5, 1.0],  # blocked, left open
        [1.0, 1.0, 0.0, -0.5, 0.0, 0.0, 1.0],  # left lane, merge done, right open
        [0.8, 0.6, 0.0, -0.5, 0.0, 0.5, 0.0],  # right lane, free road at 24 m/s
    ])  # fmt: skip
    off, on = MergeEnv.expert_rule(o, np.zeros(6, bool)), MergeEnv.expert_rule(o, np.ones(6, bool))
    assert off.tolist() == [1, 1, 4, 0, 2, 3] and on.tolist() == [0, 1, 4, 0, 2, 3]
    # roundabout: [speed/16, gap/100, closing/16, entry distance/100, ring distance/100, entered]
    o = np.array([
        [0.5, 1.0, 0.0, 0.3, 1.0, 0.0],  # approaching, ring clear
        [0.5, 1.0, 0.0, 0.3, 0.2, 0.0],  # approaching, ring car 20 m from the entry
        [0.5, 0.05, 0.1, 0.3, 1.0, 1.0],  # in the ring, tailgating
        [0.5, 1.0, 0.0, 0.3, 0.2, 1.0],  # in the ring: the entry's traffic no longer matters
        [1.0, 1.0, 0.0, 0.3, 1.0, 0.0],  # at 16 m/s
    ])  # fmt: skip
    off = RoundaboutEnv.expert_rule(o, np.zeros(5, bool))
    on = RoundaboutEnv.expert_rule(o, np.ones(5, bool))
    assert off.tolist() == [3, 4, 4, 3, 1] and on.tolist() == [1, 4, 4, 3, 1]


@pytest.mark.parametrize("cls", CLASSES)
@pytest.mark.parametrize("strength", [1.0, 0.0])
def test_mechanism_frequencies_match_their_definitions(cls, strength):
    env = cls(horizon=2, seed=4, confounding_strength=strength)
    env.reset()
    draws = 3000
    rows = []
    for _ in range(draws):
        env._draw_cues(env._weather.step())
        rows.append([int(env._nodes[k]) for k in ("R", "U", "W")])
    r, u, w = torch.tensor(rows).T
    tolerance = 4.5 * math.sqrt(0.25 / draws)
    assert abs(r.float().mean() - env.signal_prob) < tolerance
    assert abs(u.float().mean() - env.u_prob) < tolerance
    table = warning_table(env.w_probs, env.u_prob, strength)
    for ri in (0, 1):
        for ui in (0, 1):
            cell = (r == ri) & (u == ui)
            n = int(cell.sum())
            assert abs(w[cell].float().mean() - table[ri, ui]) < 4.5 * math.sqrt(0.25 / n)
    if strength == 0:  # the lamp ignores the weather
        assert torch.equal(table[:, 0], table[:, 1])


def test_weather_modes():
    for mode in ("episode", "markov"):
        env = MergeEnv(horizon=2, seed=5, weather=mode)
        env.reset()
        values = []
        for _ in range(400):
            values.append(int(env._weather.step()))
        changes = sum(a != b for a, b in zip(values, values[1:], strict=False))
        if mode == "episode":
            assert changes == 0
        else:  # kept with probability 0.9, else redrawn: changes at rate 0.1 * 2 u (1 - u)
            assert 0 < changes < 0.2 * 399
    with pytest.raises(ValueError, match="weather mode"):
        MergeEnv(horizon=2, seed=0, weather="drizzle")


@pytest.mark.parametrize("cls", CLASSES)
@pytest.mark.parametrize("weather", ["per_step", "episode", "markov"])
def test_identification_excludes_the_lamp(cls, weather):
    env = cls(horizon=3, seed=0, weather=weather)
    g, actions, y = env.causal_diagram(), env.action_nodes(), env.outcome_node()
    result = find_sequential_pi_backdoor(g, actions, y)
    assert result.imitable
    assert not any(g.variable_of(v) == "W" for z in result.z_sets.values() for v in z)
    # the lamp is a collider on R -> W <- U -> Y: adding it opens a backdoor
    with_lamp = {a: {*z, f"W{t}"} for t, (a, z) in enumerate(result.z_sets.items())}
    assert not check_sequential_pi_backdoor(g, actions, y, with_lamp)


@pytest.mark.parametrize("cls", CLASSES)
def test_diagram_edges_match_the_mechanisms(cls):
    g = cls(horizon=2, seed=0).causal_diagram()
    edges = set(g.directed)
    for t in (0, 1):
        assert {
            (f"R{t}", f"X{t}"),
            (f"R{t}", f"W{t}"),
            (f"U{t}", f"W{t}"),
            (f"O{t}", f"X{t}"),
        } <= edges
        assert (f"U{t}", "Y2") in edges and (f"X{t}", "Y2") in edges and (f"S{t}", "Y2") in edges
        # the expert reads O and R, never the weather or the lamp; the signal moves no car
        assert (f"U{t}", f"X{t}") not in edges and (f"W{t}", f"X{t}") not in edges
        assert (f"R{t}", f"S{t + 1}") not in edges and (f"U{t}", f"S{t + 1}") not in edges
    assert ("X0", "S1") in edges and ("S0", "S1") in edges
    blind = cls(horizon=2, seed=0, confounding_strength=0.0).causal_diagram()
    assert ("U0", "W0") not in set(blind.directed) and ("R0", "W0") in set(blind.directed)
    assert ("U0", "U1") in set(cls(horizon=2, seed=0, weather="markov").causal_diagram().directed)


@pytest.mark.parametrize("cls", CLASSES)
def test_partial_reset_leaves_other_envs_untouched(cls):
    env = cls(horizon=4, batch_size=[3], seed=6)
    td = env.reset()
    td = env.step(env.expert_policy()(td))["next"].exclude(
        "reward", "done", "terminated", "truncated"
    )
    before = td.clone()
    mask = torch.tensor([False, True, False])
    out = env.reset(td.set("_reset", mask.reshape(3, 1)))
    keys = (("observed", "O"), ("observed", "W"), ("latent", "R"), ("latent", "U"), "expert_action")
    for key in keys:
        assert torch.equal(out[key][~mask], before[key][~mask])
    assert out["step_count"].reshape(-1).tolist() == [1, 0, 1]
    assert not torch.equal(out["observed", "O"][1], before["observed", "O"][1])


@pytest.mark.parametrize("cls", CLASSES)
def test_stepping_an_ended_episode_without_reset_raises(cls):
    env = cls(horizon=20, seed=7)
    td = env.reset()
    for _ in range(20):  # highway-env ends the episode (a crash, or the ramp passed) before 20
        td = env.step(td.set("action", torch.tensor(FASTER)))
        if td["next", "terminated"].item():
            break
        td = td["next"]
    assert td["next", "terminated"].item()
    with pytest.raises(RuntimeError, match="ended; reset them"):
        env.step(td["next"].set("action", torch.tensor(1)))


@pytest.mark.parametrize(
    "action, match",
    [
        (torch.tensor([5, 0]), "must lie in 0..4"),
        (torch.tensor([1.0, 0.0]), "integer tensor"),
        (torch.tensor([[1], [0]]), "must have shape"),
    ],
)
def test_bad_actions(action, match):
    env = MergeEnv(horizon=3, batch_size=[2], seed=0)
    td = env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(td.set("action", action))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"u_prob": 1.5}, "u_prob"),
        ({"signal_prob": -0.1}, "signal_prob"),
        ({"w_probs": (0.5, 0.5)}, "w_probs"),
        ({"weather_cost": -1.0}, "weather_cost"),
        ({"weather_cost": "high"}, "weather_cost"),
        ({"weather_persistence": float("nan")}, "weather_persistence"),
        ({"preset": "paper"}, "unknown preset 'paper'"),
        ({"confounding_strength": 2.0}, "confounding_strength"),
        ({"sim_config": 3}, "sim_config must be a mapping"),
        ({"horizon": 0}, "horizon"),
    ],
)
@pytest.mark.parametrize("cls", CLASSES)
def test_bad_arguments(cls, kwargs, match):
    with pytest.raises(ValueError, match=match):
        cls(seed=0, **kwargs)


def test_presets():
    for cls in CLASSES:
        assert cls.experiment_preset == "confounded"
        assert set(cls.presets) == {"confounded", "highway-env"}
        assert cls(horizon=2, seed=0).preset == "confounded"
        plain = cls(horizon=2, seed=0, preset="highway-env", weather_cost=0.5)
        assert (plain.u_prob, plain.signal_prob, plain.weather_cost) == (0.0, 0.0, 0.5)
    # glare floods the merge lamp; rain blinds the roundabout lamp
    assert MergeEnv.presets["confounded"]["w_probs"][2] > 0.5
    assert RoundaboutEnv.presets["confounded"]["w_probs"][0] < 0.5
    assert MergeEnv.weather_costly == (LANE_LEFT, LANE_RIGHT)
    assert RoundaboutEnv.weather_costly == (FASTER,)


@pytest.mark.parametrize("cls", CLASSES)
def test_render_views_and_stream_untouched(cls):
    def run(render: bool):
        env = cls(horizon=4, batch_size=[2], seed=8)
        td = env.reset()
        frames = []
        for _ in range(4):
            if render:
                frames.append({v: env.render(1, view=v) for v in ("truth", "expert", "imitator")})
            td = env.step_and_maybe_reset(env.expert_policy()(td))[1]
        return td, frames, env

    plain, _, _ = run(False)
    shown, frames, env = run(True)
    assert (plain == shown).all()
    frame = frames[0]["truth"]
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert any((f["truth"] != f["imitator"]).any() for f in frames)
    with pytest.raises(ValueError, match="unknown view"):
        env.render(0, view="drone")
    with pytest.raises(ValueError, match="index"):
        env.render(2)


def test_serial_parallel_env_and_collector():
    def make():
        return MergeEnv(horizon=3, batch_size=[2], seed=9)

    serial = SerialEnv(2, make)
    check_env_specs(serial)
    serial.close()
    parallel = ParallelEnv(2, make, mp_start_method="spawn")
    try:
        td = parallel.rollout(3, break_when_any_done=False)  # random actions
        assert td["observed", "O"].shape == (2, 2, 3, 7)
    finally:
        parallel.close()
    env = RoundaboutEnv(horizon=3, batch_size=[2], seed=9)
    collector = Collector(env, env.expert_policy(), frames_per_batch=6, total_frames=12)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and (batches[0]["action"] == batches[0]["expert_action"]).all()


@pytest.mark.parametrize("cls", CLASSES)
def test_certificate_hooks(cls):
    env = cls(horizon=6, batch_size=[4], seed=10)
    td = env.reset()
    for _ in range(6):
        given = env.expert_action_given_cue(td)
        assert given.shape == (4, 2)
        signal = td["latent", "R"].bool()
        assert torch.equal(torch.where(signal, given[:, 1], given[:, 0]), td["expert_action"])
        cells = env.cue_cells(td)
        assert (cells["causal"] == 0).all() and torch.equal(cells["naive"], td["observed", "W"])
        assert torch.equal(cells["behaviour"], 2 * td["observed", "W"] + td["latent", "U"])
        td = env.step_and_maybe_reset(env.expert_policy()(td))[1]


def test_experiment_settings_map_fog_to_the_weather():
    from cil_torchrl.pipeline import ExperimentConfig

    arguments = ExperimentConfig(env="merge", env_kwargs={"fog": "markov"}).env_arguments()
    assert arguments["weather"] == "markov" and "fog" not in arguments
    assert ExperimentConfig(env="roundabout").preset == "confounded"


@pytest.mark.parametrize("module", [road_module, merge_module, roundabout_module])
def test_doctests(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted >= 2


@pytest.mark.parametrize("name", ["merge", "roundabout"])
def test_experiment_and_certify_commands_run(name, tmp_path):
    out = tmp_path / "run"
    code = main(["experiment", name, "--horizon", "3", "--episodes", "4", "--eval-episodes", "4",
                 "--seeds", "1", "--num-envs", "2", "--epochs", "1", "--window", "1",
                 "--fog", "markov", "--logger", "none", "--out", str(out),
                 "--no-progress"])  # fmt: skip
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    assert results["z_sets"]["X2"] == ["O2"] and results["preset"] == "confounded"
    assert results["config"]["env_kwargs"] == {"fog": "markov"}
    cert = tmp_path / "cert"
    code = main(["certify", name, "--horizon", "3", "--episodes", "4", "--eval-episodes", "4",
                 "--num-envs", "2", "--out", str(cert), "--no-progress"])  # fmt: skip
    assert code == 0
    certificate = json.loads((cert / "certificate.json").read_text())["certificate"]
    assert set(certificate) >= {"first_order", "oracle_causal", "oracle_naive", "oracle_gap"}
    assert certificate["cue"] == "R" and certificate["episodes"] == 4
