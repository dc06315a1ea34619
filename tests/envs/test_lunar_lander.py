"""LunarLanderEnv / LunarLanderContinuousEnv: mechanisms, seeding, resets, specs, plumbing,
rendering."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from gymnasium.envs.box2d import lunar_lander as gym_lander
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

import cil_torchrl.envs.lunar_lander as module
from cil_torchrl.envs import ENVIRONMENTS, LunarLanderContinuousEnv, LunarLanderEnv, make_env
from cil_torchrl.envs.lunar_lander import (
    heuristic_action,
    hold_action,
    main_engine_power,
    require_box2d,
)
from cil_torchrl.identify import check_sequential_pi_backdoor, find_sequential_pi_backdoor

CLASSES = (LunarLanderEnv, LunarLanderContinuousEnv)


def random_states(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    obs = rng.normal(0.0, 0.5, size=(n, 8))
    obs[:, 6:] = rng.random((n, 2)) < 0.2
    return obs.astype(np.float32)


def first_episode(td) -> torch.Tensor:
    done = td["next", "done"][..., 0]
    return (done.long().cumsum(-1) - done.long()) == 0


@pytest.mark.parametrize("cls", CLASSES)
@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_check_env_specs(cls, batch_size):
    check_env_specs(cls(horizon=4, batch_size=batch_size, seed=0))


def test_registered_and_layout():
    assert ENVIRONMENTS["lunar-lander"] == "LunarLanderEnv"
    assert ENVIRONMENTS["lunar-lander-continuous"] == "LunarLanderContinuousEnv"
    env = make_env("lunar-lander", horizon=3, batch_size=[2], seed=0)
    td = env.rollout(3, env.expert_policy())
    assert td["observed", "O"].shape == (2, 3, 8) and td["observed", "W"].dtype == torch.int64
    assert set(td["observed"].keys()) == {"O", "W"} and set(td["latent"].keys()) == {"R", "U"}
    assert env.observed_variables() == ("O", "W", "X") and env.latent_variables() == ("R", "U", "Y")
    assert env.action_nodes() == ["X0", "X1", "X2"] and env.outcome_node() == "Y3"
    cont = make_env("lunar-lander-continuous", horizon=3, batch_size=[2], seed=0)
    assert (
        cont.action_spec.shape == (2, 2)
        and cont.rollout(3, cont.expert_policy())["action"].dtype == torch.float32
    )


@pytest.mark.parametrize("cls", CLASSES)
def test_same_seed_same_trajectory_and_different_seed_differs(cls):
    def run(seed):
        env = cls(horizon=30, batch_size=[3], seed=seed)
        return env.rollout(30, env.expert_policy(), break_when_any_done=False)

    a, b, c = run(5), run(5), run(6)
    assert (a == b).all()
    assert not torch.equal(a["observed", "O"], c["observed", "O"])


@pytest.mark.parametrize("cls", CLASSES)
def test_reseeding_a_used_env_replays_a_fresh_one(cls):
    """A seeded reset after gusty steps reproduces a fresh env's episode: gymnasium's reset
    ends with a no-op step that must not feel the last step's gust (gymnasium's check_env)."""
    used = cls(horizon=30, batch_size=[4], seed=0, u_prob=1.0)  # a gust on every step
    used.rollout(10, used.expert_policy(), break_when_any_done=False)
    used.set_seed(9)
    replay = used.rollout(30, used.expert_policy(), break_when_any_done=False)
    fresh = cls(horizon=30, batch_size=[4], seed=9, u_prob=1.0)
    assert (replay == fresh.rollout(30, fresh.expert_policy(), break_when_any_done=False)).all()


def test_seeding_is_exact_across_processes():
    code = (
        "import torch; from cil_torchrl.envs import LunarLanderEnv;env = "
        "LunarLanderEnv(horizon=20, batch_size=[2], seed=11);td = env.rollout(20, "
        "env.expert_policy(), break_when_any_done=False);print(repr(td['observed', "
        "'O'].sum().item()), td['observed', 'W'].sum().item(), td['latent', 'U'].sum().item())"
    )
    fresh = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    env = LunarLanderEnv(horizon=20, batch_size=[2], seed=11)
    td = env.rollout(20, env.expert_policy(), break_when_any_done=False)
    o, w, u = (
        td[key].sum().item() for key in (("observed", "O"), ("observed", "W"), ("latent", "U"))
    )
    here = f"{o!r} {w} {u}\n"
    assert fresh == here


@pytest.mark.parametrize("continuous", [False, True])
def test_heuristic_matches_gymnasium(continuous):
    sim = gym_lander.LunarLander(continuous=continuous)
    obs = random_states(500)
    ours = heuristic_action(obs, continuous)
    theirs = np.stack([np.asarray(gym_lander.heuristic(sim, s)) for s in obs])
    if continuous:
        np.testing.assert_allclose(ours, theirs, atol=1e-5)
    else:
        assert (ours == theirs).all()
        assert set(ours.tolist()) == {0, 1, 2, 3}


@pytest.mark.parametrize("continuous", [False, True])
def test_hold_rule_fires_main_only_while_airborne_and_descending(continuous):
    obs = random_states(400, seed=1)
    base = heuristic_action(obs, continuous)
    held = hold_action(obs, base, continuous)
    arrest = (obs[:, 6] == 0) & (obs[:, 7] == 0) & (obs[:, 3] < 0)
    assert arrest.any() and (~arrest).any()
    if continuous:
        assert (held[arrest, 0] == 1.0).all() and (held[~arrest] == base[~arrest]).all()
        assert (held[:, 1] == base[:, 1]).all()
    else:
        assert (held[arrest] == 2).all() and (held[~arrest] == base[~arrest]).all()


def test_main_engine_power_follows_gymnasium():
    assert main_engine_power(torch.tensor([0, 1, 2, 3]), False).tolist() == [0.0, 0.0, 1.0, 0.0]
    power = main_engine_power(
        torch.tensor([[-1.0, 0.0], [0.0, 1.0], [0.2, 0.0], [1.0, -1.0], [0.6, 0.0]]), True
    )
    assert torch.allclose(power, torch.tensor([0.0, 0.0, 0.6, 1.0, 0.8]))


@pytest.mark.parametrize("cls", CLASSES)
def test_expert_action_is_the_rule_of_the_published_nodes(cls):
    env = cls(horizon=60, batch_size=[4], seed=2)
    td = env.rollout(60, env.expert_policy(), break_when_any_done=False)
    obs = td["observed", "O"].reshape(-1, 8).numpy()
    call = td["latent", "R"].reshape(-1).numpy().astype(bool)
    base = heuristic_action(obs, cls.continuous)
    expected = np.where(
        call[:, None] if cls.continuous else call, hold_action(obs, base, cls.continuous), base
    )
    got = td["expert_action"].reshape(expected.shape).numpy()
    assert np.array_equal(got, expected)
    assert call.any() and (~call).any()


@pytest.mark.parametrize("cls", CLASSES)
def test_dynamics_and_reward_replay_gymnasium(cls):
    """Replaying the published gusts and actions in a raw gymnasium lander gives the same
    observations, and the env's reward is gymnasium's minus the gust cost of the main engine."""
    env = cls(horizon=80, batch_size=[2], seed=3, gust_cost=2.5)
    td = env.rollout(80, env.expert_policy(), break_when_any_done=False)
    seeds = torch.randint(
        0, 2**31 - 1, (2,), generator=torch.Generator().manual_seed(3)
    )  # the stream's first draw
    mask = first_episode(td)
    for i in range(2):
        sim = gym_lander.LunarLander(
            continuous=cls.continuous, enable_wind=True, wind_power=0.0, turbulence_power=0.0
        )
        obs, _ = sim.reset(seed=int(seeds[i]))
        assert np.array_equal(obs, td["observed", "O"][i, 0].numpy())
        for t in range(int(mask[i].sum())):
            gust = bool(td["latent", "U"][i, t])
            sim.wind_power, sim.turbulence_power = (
                (env.wind_power, env.turbulence_power) if gust else (0.0, 0.0)
            )
            action = td["action"][i, t].numpy() if cls.continuous else int(td["action"][i, t])
            obs, reward, terminated, _, _ = sim.step(action)
            assert np.array_equal(obs, td["next", "observed", "O"][i, t].numpy())
            power = main_engine_power(td["action"][i, t], cls.continuous)
            assert td["next", "reward"][i, t, 0].item() == pytest.approx(
                reward - 2.5 * float(power) * gust, abs=1e-4
            )
            assert bool(td["next", "terminated"][i, t]) == terminated


def test_mechanism_frequencies_match_their_definitions():
    env = LunarLanderEnv(horizon=50, batch_size=[32], seed=4, u_prob=0.3, call_prob=0.35)
    td = env.rollout(50, env.expert_policy(), break_when_any_done=False)
    r, u, w = (
        td[k].reshape(-1).float() for k in (("latent", "R"), ("latent", "U"), ("observed", "W"))
    )
    n = r.numel()
    for value, p in ((r.mean(), 0.35), (u.mean(), 0.3)):
        assert abs(value.item() - p) < 4 * (p * (1 - p) / n) ** 0.5
    expected = {(1, 1): 0.95, (1, 0): 0.95, (0, 1): 0.95, (0, 0): 0.05}
    for (ri, ui), p in expected.items():
        cell = (r == ri) & (u == ui)
        assert abs(w[cell].mean().item() - p) < 4 * (p * (1 - p) / cell.sum().item()) ** 0.5


@pytest.mark.parametrize("gust", ["episode", "markov"])
def test_gust_modes(gust):
    env = LunarLanderEnv(horizon=40, batch_size=[24], seed=5, gust=gust, gust_persistence=0.8)
    td = env.rollout(40, env.expert_policy(), break_when_any_done=False)
    u = td["latent", "U"]
    same_episode = ~td["next", "done"][..., 0][:, :-1]
    stay = (u[:, 1:] == u[:, :-1])[same_episode].float().mean().item()
    if gust == "episode":
        assert stay == 1.0
    else:  # kept w.p. 0.8, else redrawn (and equal again w.p. 0.7^2 + 0.3^2)
        assert abs(stay - (0.8 + 0.2 * 0.58)) < 0.03


def test_confounding_strength_zero_makes_the_light_blind_to_the_gust():
    env = LunarLanderEnv(horizon=50, batch_size=[32], seed=6, confounding_strength=0.0)
    td = env.rollout(50, env.expert_policy(), break_when_any_done=False)
    r, u, w = (td[k].reshape(-1) for k in (("latent", "R"), ("latent", "U"), ("observed", "W")))
    # w̄(R=1) = 0.95; w̄(R=0) = 0.3 * 0.95 + 0.7 * 0.05 = 0.32, whatever the gust
    for ri, p in ((1, 0.95), (0, 0.32)):
        for ui in (0, 1):
            cell = (r == ri) & (u == ui)
            assert (
                abs(w[cell].float().mean().item() - p)
                < 4 * (p * (1 - p) / cell.sum().item()) ** 0.5
            )
    edges = set(env.causal_diagram(3).directed)
    assert ("U1", "W1") not in edges and ("R1", "W1") in edges


@pytest.mark.parametrize("gust", ["per_step", "episode", "markov"])
def test_identification_excludes_the_comm_light(gust):
    env = LunarLanderEnv(horizon=5, seed=0, gust=gust)
    g, actions, y = env.causal_diagram(), env.action_nodes(), env.outcome_node()
    result = find_sequential_pi_backdoor(g, actions, y)
    assert result.imitable
    assert not any(g.variable_of(v) == "W" for z in result.z_sets.values() for v in z)
    current = {f"X{t}": [f"O{t}"] for t in range(5)}  # the one-step window the experiments use
    assert check_sequential_pi_backdoor(g, actions, y, current)
    with_light = {f"X{t}": [f"O{t}", f"W{t}"] for t in range(5)}  # opens R -> W <- U -> Y
    assert not check_sequential_pi_backdoor(g, actions, y, with_light)
    blind = LunarLanderEnv(horizon=5, seed=0, gust=gust, confounding_strength=0.0)
    assert check_sequential_pi_backdoor(blind.causal_diagram(), actions, y, with_light)


def test_diagram_edges_match_the_mechanisms():
    edges = set(LunarLanderEnv(horizon=3, seed=0, gust="markov").causal_diagram().directed)
    for edge in [("O1", "X1"), ("R1", "X1"), ("R1", "W1"), ("U1", "W1"), ("U1", "S2"), ("X1", "S2"),
                 ("S1", "O1"), ("U0", "U1"), ("U1", "Y3"), ("X1", "Y3"), ("S1", "Y3")]:  # fmt: skip
        assert edge in edges, edge
    assert ("U1", "X1") not in edges and ("W1", "X1") not in edges and ("U1", "O1") not in edges
    assert ("U0", "U1") not in set(LunarLanderEnv(horizon=3, seed=0).causal_diagram().directed)


def test_partial_reset_leaves_other_envs_untouched():
    env = LunarLanderEnv(horizon=30, batch_size=[3], seed=7)
    td = env.reset()
    for _ in range(5):
        td = env.step(env.expert_policy()(td))["next"].exclude(
            "reward", "done", "terminated", "truncated"
        )
    before = td.clone()
    reset = env.reset(td.set("_reset", torch.tensor([[False], [True], [False]])))
    for key in (
        ("observed", "O"),
        ("observed", "W"),
        ("latent", "U"),
        ("latent", "R"),
        "expert_action",
    ):
        assert torch.equal(reset[key][[0, 2]], before[key][[0, 2]])
    assert reset["step_count"].reshape(-1).tolist() == [5, 0, 5]
    assert not torch.equal(reset["observed", "O"][1], before["observed", "O"][1])


def test_stepping_an_ended_episode_without_reset_raises():
    env = LunarLanderEnv(horizon=200, batch_size=[1], seed=0)
    td = env.reset()
    for _ in range(200):
        td = env.step(td.set("action", torch.tensor([2])))  # full main engine: flies off the screen
        if td["next", "done"].any():
            break
        td = td["next"]
    assert td["next", "terminated"].all()
    with pytest.raises(RuntimeError, match="reset them"):
        env.step(td["next"].set("action", torch.tensor([0])))


@pytest.mark.parametrize(
    "cls, action, match",
    [
        (LunarLanderEnv, torch.tensor([4, 0]), "0..3"),
        (LunarLanderEnv, torch.tensor([0.5, 1.0]), "integer"),
        (LunarLanderEnv, torch.tensor([[0], [1]]), "shape"),
        (LunarLanderContinuousEnv, torch.tensor([[0.0, 1.5], [0.0, 0.0]]), r"\[-1.0, 1.0\]"),
        (LunarLanderContinuousEnv, torch.tensor([[0.0, float("nan")], [0.0, 0.0]]), "NaN"),
        (LunarLanderContinuousEnv, torch.tensor([[0, 1], [0, 0]]), "float"),
    ],
)
def test_bad_actions(cls, action, match):
    env = cls(horizon=5, batch_size=[2], seed=0)
    td = env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(td.set("action", action))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"u_prob": 1.5}, "u_prob"),
        ({"call_prob": -0.1}, "call_prob"),
        ({"w_probs": (0.5, 0.5)}, "w_probs"),
        ({"gust": "storm"}, "gust mode"),
        ({"gust_persistence": float("nan")}, "gust_persistence"),
        ({"wind_power": 25.0}, "wind_power"),
        ({"turbulence_power": -1.0}, "turbulence_power"),
        ({"gust_cost": -1.0}, "gust_cost"),
        ({"horizon": 0}, "horizon"),
        ({"confounding_strength": 2.0}, "confounding_strength"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LunarLanderEnv(**kwargs)


def test_missing_box2d_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "Box2D", None)  # makes `import Box2D` fail
    monkeypatch.delitem(sys.modules, "gymnasium.envs.box2d.lunar_lander")
    monkeypatch.delitem(sys.modules, "gymnasium.envs.box2d")
    with pytest.raises(ImportError, match=r"cil-torchrl\[box2d\]"):
        require_box2d()
    with pytest.raises(ImportError, match=r"cil-torchrl\[box2d\]"):
        LunarLanderEnv(horizon=3, seed=0)


@pytest.mark.parametrize("cls", CLASSES)
def test_render_views_and_stream_untouched(cls):
    def run(render: bool):
        env = cls(horizon=12, batch_size=[2], seed=8)
        td = env.reset()
        frames, out = [], []
        for _ in range(12):
            if render:
                frames.append({v: env.render(1, view=v) for v in ("truth", "expert", "imitator")})
            td = env.step(env.expert_policy()(td))
            out.append(td["next"].exclude("step_count").clone())
            td = td["next"]
        return torch.stack(out), frames

    plain, _ = run(False)
    rendered, frames = run(True)
    assert (plain == rendered).all()
    frame = frames[0]["truth"]
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    states = plain[:-1]  # frame k shows the nodes published before step k (frame 0: the reset)
    for k in range(1, 12):
        w, r, u = (
            int(states[k - 1][key][1])
            for key in (("observed", "W"), ("latent", "R"), ("latent", "U"))
        )

        def px(view, x, k=k):
            return frames[k][view][int(2.5 * module.MARK), int(x * module.MARK)].tolist()

        assert (px("imitator", 1.5) == list(module.LIGHT_COLOUR)) == bool(w)
        assert (px("expert", 3.0) == list(module.CALL_COLOUR)) == bool(r)
        assert px("imitator", 3.0) != list(module.CALL_COLOUR)
        assert (px("truth", 6.0) == list(module.GUST_COLOUR)) == bool(u)
        assert px("expert", 6.0) != list(module.GUST_COLOUR)
    with pytest.raises(ValueError, match="view"):
        cls(horizon=3, seed=0).render(view="drone")
    with pytest.raises(ValueError, match="index"):
        cls(horizon=3, batch_size=[2], seed=0).render(2)


def test_serial_parallel_env_and_collector():
    def make():
        return LunarLanderEnv(horizon=10, batch_size=[2], seed=9)

    serial = SerialEnv(2, make)
    check_env_specs(serial)
    serial.close()
    parallel = ParallelEnv(2, make, mp_start_method="spawn")
    try:
        td = parallel.rollout(10, break_when_any_done=False)  # random actions
        assert td["observed", "O"].shape == (2, 2, 10, 8)
    finally:
        parallel.close()
    env = make()
    collector = Collector(env, env.expert_policy(), frames_per_batch=20, total_frames=40)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and (batches[0]["action"] == batches[0]["expert_action"]).all()


@pytest.mark.parametrize("cls", CLASSES)
def test_certificate_hooks(cls):
    env = cls(horizon=40, batch_size=[8], seed=10)
    td = env.reset()
    for _ in range(40):
        given = env.expert_action_given_cue(td)
        assert given.shape == (8, 2, *env.action.shape)
        call = td["latent", "R"].bool().reshape(8, *([1] * len(env.action.shape)))
        assert torch.equal(torch.where(call, given[:, 1], given[:, 0]), td["expert_action"])
        cells = env.cue_cells(td)
        assert (cells["causal"] == 0).all() and torch.equal(cells["naive"], td["observed", "W"])
        assert torch.equal(cells["behaviour"], 2 * td["observed", "W"] + td["latent", "U"])
        td = env.step(env.expert_policy()(td))
        if td["next", "done"].any():
            break
        td = td["next"]


def test_experiment_command_runs(tmp_path, capsys):
    from cil_torchrl.cli import main

    out = tmp_path / "run"
    args = (
        "experiment lunar-lander --horizon 6 --episodes 8 --eval-episodes 8 --seeds 2 "
        "--num-envs 4 --epochs 2 --window 1 --fog markov --logger none --no-progress"
    )
    code = main([*args.split(), "--out", str(out)])
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    # the learner receives the minimal valid set (the current observation); the identification
    # result's own set is the whole history
    assert results["z_sets"]["X3"] == ["O3"]
    assert sorted(results["identified_z_sets"]["X3"]) == ["O0", "O1", "O2", "O3", "X0", "X1", "X2"]
    assert (
        results["config"]["env_kwargs"] == {"fog": "markov"}
        and len(results["causal"]["per_seed"]) == 2
    )
    from cil_torchrl.pipeline import ExperimentConfig

    arguments = ExperimentConfig(env="lunar-lander", env_kwargs={"fog": "markov"}).env_arguments()
    assert arguments["gust"] == "markov" and "fog" not in arguments  # --fog draws the landers' gust


def test_presets():
    assert LunarLanderEnv.experiment_preset == "confounded" and set(LunarLanderEnv.presets) == {
        "confounded",
        "gymnasium",
    }
    assert LunarLanderEnv(horizon=2, seed=0).preset == "confounded"
    env = LunarLanderEnv(horizon=2, seed=0, preset="gymnasium", gust_cost=1.0)
    assert (env.u_prob, env.call_prob, env.gust_cost) == (0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="unknown preset 'paper'"):
        LunarLanderEnv(horizon=2, seed=0, preset="paper")


def test_gymnasium_preset_is_the_plain_task_under_the_heuristic():
    env = LunarLanderEnv(horizon=120, batch_size=[2], seed=12, preset="gymnasium")
    td = env.rollout(120, env.expert_policy(), break_when_any_done=False)
    assert not td["latent", "U"].any() and not td["latent", "R"].any()
    seeds = torch.randint(0, 2**31 - 1, (2,), generator=torch.Generator().manual_seed(12))
    mask = first_episode(td)
    for i in range(2):
        # the env's simulators always have enable_wind (power 0 in calm air): the same task as
        # gymnasium's default, whose reset only skips drawing the wind phase
        sim = gym_lander.LunarLander(enable_wind=True, wind_power=0.0, turbulence_power=0.0)
        obs, _ = sim.reset(seed=int(seeds[i]))
        total = 0.0
        for _ in range(int(mask[i].sum())):
            obs, reward, terminated, _, _ = sim.step(gym_lander.heuristic(sim, obs))
            total += reward
        assert total == pytest.approx(
            float((td["next", "reward"][i, :, 0] * mask[i]).sum()), abs=1e-3
        )
