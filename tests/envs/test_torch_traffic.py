"""Physical invariants, seeding and highway-env agreement of the torch traffic backend."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cil_torchrl.envs.backends import TRAFFIC_STATE_KEYS, TrafficConfig, make_backend
from cil_torchrl.envs.backends._torch_rng import counter_uniform, seed_key
from cil_torchrl.envs.backends._torch_road import MAX_VEHICLES, LaneIndex
from cil_torchrl.envs.backends.torch_traffic import DriverParams, TorchTrafficBackend

LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)
STATE_NAMES = (
    "x",
    "y",
    "speed",
    "heading",
    "lane",
    "target_lane",
    "target_speed",
    "delta",
    "timer",
    "crashed",
    "speed_index",
)


def _sim(n: int, seeds=None, **config) -> TorchTrafficBackend:
    sim = TorchTrafficBackend(n, TrafficConfig(**config))
    seeds = torch.arange(n) if seeds is None else torch.as_tensor(seeds)
    sim.reset(torch.ones(n, dtype=torch.bool), seeds)
    return sim


def _set(sim: TorchTrafficBackend, **columns) -> None:
    """Overwrites state columns of simulation 0 (``name=[values per vehicle]``)."""
    for name, values in columns.items():
        t = getattr(sim, name).clone()
        t[0] = torch.as_tensor(values, dtype=t.dtype)
        setattr(sim, name, t)
    sim._index_road()


def _snapshot(sim: TorchTrafficBackend) -> dict[str, torch.Tensor]:
    return {name: getattr(sim, name).clone() for name in STATE_NAMES}


# ---------------------------------------------------------------- randomness and seeding
def test_counter_uniform_is_batch_independent_and_uniform():
    key = seed_key(torch.arange(2000))
    u = counter_uniform(key, torch.full((2000,), 3), 16)
    assert u.min() >= 0 and u.max() < 1
    assert abs(float(u.mean()) - 0.5) < 0.01 and abs(float(u.var()) - 1 / 12) < 0.003
    alone = counter_uniform(key[1234:1235], torch.full((1,), 3), 16)
    assert torch.equal(alone[0], u[1234])
    assert not torch.equal(u[0], counter_uniform(key[:1], torch.full((1,), 4), 16)[0])


def test_episode_depends_only_on_its_seed_and_actions():
    big = _sim(3, seeds=[11, 42, 7])
    small = _sim(1, seeds=[42])
    gen = torch.Generator().manual_seed(0)
    for _ in range(4):
        shared = torch.randint(0, 5, (1,), generator=gen)
        others = torch.randint(0, 5, (2,), generator=gen)
        big.step(torch.cat([others[:1], shared, others[1:]]))
        small.step(shared)
    for name in STATE_NAMES:
        assert torch.equal(getattr(big, name)[1], getattr(small, name)[0]), name


def test_sync_free_path_of_accelerators_gives_the_same_episodes(monkeypatch):
    """The ``nonzero_static`` compaction used off the CPU, run on the CPU: same states bit for
    bit."""
    from cil_torchrl.envs.backends import _torch_road

    gen = torch.Generator().manual_seed(3)
    actions = [torch.randint(0, 5, (8,), generator=gen) for _ in range(6)]
    runs = []
    for static in (False, True):
        monkeypatch.setattr(_torch_road, "static_shapes", lambda t, static=static: static)
        sim = _sim(
            8, vehicles_count=30, vehicles_density=2.0
        )  # dense traffic: lane changes and crashes
        spawn_lane = sim.lane.clone()
        for a in actions:
            sim.step(a)
        runs.append(_snapshot(sim))
    assert bool(runs[0]["crashed"].any()) and bool(
        (runs[0]["lane"][:, 1:] != spawn_lane[:, 1:]).any()
    )
    for name in STATE_NAMES:
        assert torch.equal(runs[0][name], runs[1][name]), name


def test_same_seed_same_episode_different_seed_different_traffic():
    a, b = _sim(2, seeds=[5, 5]), _sim(1, seeds=[6])
    assert torch.equal(a.x[0], a.x[1]) and not torch.equal(a.x[0], b.x[0])


def test_partial_reset_leaves_other_simulations_untouched():
    sim = _sim(3)
    sim.step(torch.tensor([FASTER, IDLE, SLOWER]))
    before = _snapshot(sim)
    sim.reset(torch.tensor([False, True, False]), torch.tensor([0, 99, 0]))
    fresh = _sim(1, seeds=[99])
    for name in STATE_NAMES:
        assert torch.equal(getattr(sim, name)[[0, 2]], before[name][[0, 2]]), name
        assert torch.equal(getattr(sim, name)[1], getattr(fresh, name)[0]), name


# ---------------------------------------------------------------- spawning
def test_spawn_matches_highway_env_layout():
    sim = _sim(64)
    cfg = sim.config
    others = slice(1, None)
    assert torch.all(sim.x[:, :1] < sim.x[:, others])  # the ego spawns behind all traffic
    assert torch.all(sim.x.diff(dim=1) > 0)  # each vehicle ahead of the previous one
    assert torch.equal(sim.y, sim.lane.float() * cfg.lane_width)
    assert torch.all((sim.speed[:, others] >= 21) & (sim.speed[:, others] <= 24))
    assert torch.all((sim.delta[:, others] >= 3.5) & (sim.delta[:, others] <= 4.5))
    assert torch.all(sim.speed[:, 0] == 25) and torch.all(sim.target_speed[:, 0] == 25)
    assert torch.all(sim.speed_index == 1)
    # create_random: spacing (12 + v) * exp(-5 / 40 * lanes) * U[0.9, 1.1] to the foremost vehicle
    factor = math.exp(-5 / 40 * cfg.lanes_count)
    ratio = sim.x.diff(dim=1) / ((12 + sim.speed[:, others]) * factor)
    assert ratio.min() >= 0.9 - 1e-4 and ratio.max() <= 1.1 + 1e-4
    ego_offset = 2 * 37 * factor
    assert torch.all(
        (sim.x[:, 0] >= 3.9 * ego_offset - 1e-3) & (sim.x[:, 0] <= 4.1 * ego_offset + 1e-3)
    )
    # every lane is used, uniformly
    counts = torch.bincount(sim.lane.flatten(), minlength=cfg.lanes_count).float()
    assert counts.min() / counts.max() > 0.85
    assert torch.all(sim.timer[:, others] >= 0) and torch.all(sim.timer[:, others] < 1)


def test_initial_lane_id_places_the_ego():
    sim = _sim(8, initial_lane_id=2)
    assert torch.all(sim.lane[:, 0] == 2) and torch.all(sim.y[:, 0] == 8.0)


# ---------------------------------------------------------------- ego meta-actions
def test_speed_meta_actions_match_mdp_vehicle():
    sim = _sim(3)
    sim.step(torch.tensor([FASTER, IDLE, SLOWER]))
    speed = sim.state()["ego_speed"]
    # highway-env 1.12.1 MDPVehicle after one decision from 25 m/s: 29.1456 / 25.0 / 20.8544
    assert torch.allclose(speed, torch.tensor([29.1456, 25.0, 20.8544]), atol=1e-4)
    assert sim.speed_index.tolist() == [2, 1, 0]
    sim.step(torch.tensor([FASTER, FASTER, FASTER]))  # clipped at the top speed; from 20.85 -> 25
    assert sim.target_speed[:, 0].tolist() == [30.0, 30.0, 25.0]


def test_lane_meta_actions_change_lane_within_one_decision():
    sim = _sim(3, initial_lane_id=1)
    sim.step(torch.tensor([LEFT, IDLE, RIGHT]))
    assert sim.target_lane[:, 0].tolist() == [0, 1, 2]
    sim.step(torch.tensor([IDLE, IDLE, IDLE]))
    s = sim.state()
    assert s["ego_lane"].tolist() == [0, 1, 2]
    assert torch.allclose(s["ego_y"], torch.tensor([0.0, 4.0, 8.0]), atol=0.15)
    edge = _sim(2, initial_lane_id=0)
    edge.step(torch.tensor([LEFT, LEFT]))
    assert edge.target_lane[:, 0].tolist() == [0, 0]


# ---------------------------------------------------------------- physics
def test_rear_end_collision_is_detected_and_crashed_vehicles_stop():
    sim = TorchTrafficBackend(1, TrafficConfig(vehicles_count=1, lanes_count=2))
    sim.reset(torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.int64))
    _set(
        sim,
        x=[0.0, 12.0],
        y=[0.0, 0.0],
        lane=[0, 0],
        target_lane=[0, 0],
        speed=[25.0, 0.0],
        target_speed=[25.0, 0.0],
    )
    sim.step(torch.tensor([IDLE]))
    s = sim.state()
    assert bool(s["crashed"]) and bool(sim.crashed[0, 1])
    # it hit at ~6.5 m/s^-1 closing before 0.4 s had passed: speed decays like exp(-t) since then
    assert 25.0 * math.exp(-1.0) < float(s["ego_speed"]) < 25.0 * math.exp(-0.5)
    for _ in range(3):
        sim.step(torch.tensor([FASTER]))
    assert bool(sim.state()["crashed"]) and float(sim.speed[0, 0]) < 25.0 * math.exp(-3.0)


def test_side_by_side_vehicles_do_not_collide():
    sim = TorchTrafficBackend(1, TrafficConfig(vehicles_count=1, lanes_count=2))
    sim.reset(torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.int64))
    _set(
        sim,
        x=[0.0, 1.0],
        y=[0.0, 4.0],
        lane=[0, 1],
        target_lane=[0, 1],
        speed=[25.0, 25.0],
        target_speed=[25.0, 25.0],
    )
    sim.step(torch.tensor([IDLE]))
    assert not bool(sim.crashed.any())


def test_idm_follower_converges_to_leader_speed_and_equilibrium_gap():
    sim = TorchTrafficBackend(
        1, TrafficConfig(vehicles_count=2, lanes_count=1), recycle_behind=1e9, recycle_ahead=1e9
    )
    sim.reset(torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.int64))
    # the ego runs far ahead; vehicle 1 (target 24 m/s) follows vehicle 2 (target 20 m/s)
    _set(
        sim,
        x=[5000.0, 0.0, 60.0],
        speed=[25.0, 24.0, 20.0],
        target_speed=[25.0, 24.0, 20.0],
        delta=[4.0, 4.0, 4.0],
    )
    for _ in range(60):
        sim.step(torch.tensor([IDLE]))
    v, gap = float(sim.speed[0, 1]), float(sim.x[0, 2] - sim.x[0, 1])
    d_star = 10.0 + 20.0 * 1.5
    equilibrium = d_star / math.sqrt(1 - (20.0 / 24.0) ** 4)
    assert abs(v - 20.0) < 0.02
    assert abs(gap - equilibrium) / equilibrium < 0.01


@pytest.mark.parametrize("politeness, changes", [(0.0, True), (1.0, False)])
def test_mobil_politeness_weighs_the_new_followers_loss(politeness, changes):
    # vehicle 1 (lane 0) follows a slightly slower car 70 m ahead; lane 1 is free ahead of it but
    # a fast car 80 m behind would have to brake by ~1.85 m/s^2 (safe: above -2) if it merged
    sim = TorchTrafficBackend(
        1,
        TrafficConfig(vehicles_count=3, lanes_count=2),
        driver=DriverParams(politeness=politeness),
        recycle_behind=1e9,
        recycle_ahead=1e9,
    )
    sim.reset(torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.int64))
    _set(
        sim,
        x=[5000.0, 100.0, 170.0, 20.0],
        y=[0.0, 0.0, 0.0, 4.0],
        lane=[0, 0, 0, 1],
        target_lane=[0, 0, 0, 1],
        speed=[25.0, 25.0, 24.0, 28.0],
        target_speed=[25.0, 25.0, 24.0, 28.0],
        delta=[4.0] * 4,
        timer=[0.0, 1.5, 0.0, 0.0],
    )
    sim._tick()
    assert int(sim.target_lane[0, 1]) == (1 if changes else 0)


def test_invariants_over_random_driving():
    n, cfg = 16, TrafficConfig()
    sim = _sim(n)
    gen = torch.Generator().manual_seed(1)
    lanes_w = cfg.lane_width
    # ticks since each vehicle's target lane last changed, tracked inside every physics tick
    quiet = torch.zeros(n, sim.n_vehicles, dtype=torch.int64)
    last = sim.target_lane.clone()
    tick = sim._tick

    def tracked_tick() -> None:
        nonlocal quiet, last
        before = sim.target_lane.clone()
        tick()
        changed = (before != last) | (sim.target_lane != before)
        quiet = torch.where(changed, 0, quiet + 1)
        last = sim.target_lane.clone()

    sim._tick = tracked_tick
    violations = 0
    for _ in range(12):
        x0, lane0, tl0, crashed0 = (
            sim.x.clone(),
            sim.lane.clone(),
            sim.target_lane.clone(),
            sim.crashed.clone(),
        )
        sim.step(torch.randint(0, 5, (n,), generator=gen))
        moved = (sim.x - x0).abs() > 100  # recycled this step
        quiet = torch.where(moved, 0, quiet)
        ok = ~sim.crashed & ~moved
        # speeds stay within [0, speed limit] (IDM and the ego's targets never exceed 30 m/s)
        assert torch.all(sim.speed[ok] >= -1e-3) and torch.all(sim.speed <= cfg.speed_limit + 1e-3)
        # vehicles stay on the road; 3 s after their last lane decision they sit on the lane centre
        on_road = (sim.y >= -lanes_w / 2) & (sim.y <= (cfg.lanes_count - 0.5) * lanes_w)
        assert torch.all(on_road[ok])
        centred = (sim.y - sim.target_lane.float() * lanes_w).abs() < 0.1
        assert torch.all(centred[(quiet >= 3 * cfg.simulation_frequency) & ~sim.crashed])
        # no overtaking inside a lane: same lane, neither changing nor crashed, before and after
        keep = (
            (sim.lane == lane0)
            & (sim.lane == sim.target_lane)
            & (lane0 == tl0)
            & ~sim.crashed
            & ~crashed0
            & ~moved
        )
        same = (sim.lane[:, :, None] == sim.lane[:, None, :]) & keep[:, :, None] & keep[:, None, :]
        before = x0[:, :, None] < x0[:, None, :]
        after = sim.x[:, :, None] > sim.x[:, None, :]
        violations += int((same & before & after).sum())
    assert violations == 0
    assert int((quiet >= 3 * cfg.simulation_frequency).sum()) > n * sim.n_vehicles // 2


def _neighbours_by_loop(x, y, i, lane, lane_width=4.0, margin=1.0):
    """highway-env's ``Road.neighbour_vehicles`` for vehicle ``i`` on ``lane``: one loop over
    all."""
    front = rear = None
    for j in range(len(x)):
        if j == i or abs(y[j] - lane * lane_width) > lane_width / 2 + margin:
            continue
        if x[j] >= x[i] and (front is None or x[j] <= x[front]):
            front = j
        if x[j] < x[i] and (rear is None or x[j] > x[rear]):
            rear = j
    return front, rear


@pytest.mark.parametrize("v", [2, 17, MAX_VEHICLES])
def test_lane_index_matches_a_loop_over_all_vehicles(v):
    gen = torch.Generator().manual_seed(v)
    n, lanes = 6, 4
    x = torch.rand(n, v, generator=gen) * 200
    # lane centres, lane boundaries, margins and off-road positions all occur
    y = torch.rand(n, v, generator=gen) * 22 - 5
    y[:, ::3] = (torch.randint(0, lanes, (n, (v + 2) // 3), generator=gen) * 4).float()
    y[:, 1::5] = torch.tensor([-3.0, 1.0, 2.0, 3.0, 15.0, -3.5, 15.5])[
        torch.randint(0, 7, (n, (v + 3) // 5), generator=gen)
    ]
    road = LaneIndex(x, y, lanes=lanes, lane_width=4.0, margin=1.0)
    env = torch.arange(n)[:, None]
    for lane in range(lanes):
        query = road.query(env, road.rank)
        lane_t = torch.full((n, v), lane)
        front, rear = query.ahead(lane_t), query.behind(lane_t)
        for e in range(n):
            for i in range(v):
                want = _neighbours_by_loop(x[e].tolist(), y[e].tolist(), i, lane)
                got = tuple(None if int(t[e, i]) == v else int(t[e, i]) for t in (front, rear))
                assert got == want, (e, i, lane)
    # flat queries of a subset give the same answers
    pick = torch.tensor([0, v - 1, (v // 2)])
    flat = road.query(env[:, 0].repeat_interleave(3), road.rank[:, pick].reshape(-1)).ahead(
        torch.ones(3 * n, dtype=torch.int64)
    )
    full = road.query(env, road.rank).ahead(torch.ones(n, v, dtype=torch.int64))
    assert torch.equal(flat.view(n, 3), full[:, pick])


def test_lane_index_from_an_earlier_order_equals_a_fresh_sort():
    gen = torch.Generator().manual_seed(0)
    x, y = torch.rand(32, 20, generator=gen) * 100, torch.rand(32, 20, generator=gen) * 12
    earlier = x.argsort(1)
    x = (
        x + torch.rand(32, 20, generator=gen) * torch.tensor([0.0, 30.0]).repeat(16)[:, None]
    )  # half the rows reorder
    fresh = LaneIndex(x, y, lanes=4, lane_width=4.0, margin=1.0)
    reused = LaneIndex(x, y, lanes=4, lane_width=4.0, margin=1.0, order=earlier)
    assert not torch.equal(earlier, fresh.order)
    for name in ("xs", "order", "rank"):
        assert torch.equal(getattr(fresh, name), getattr(reused, name)), name


def test_lane_index_rejects_what_it_cannot_hold():
    with pytest.raises(ValueError, match="at most"):
        LaneIndex(
            torch.zeros(1, MAX_VEHICLES + 1),
            torch.zeros(1, MAX_VEHICLES + 1),
            lanes=2,
            lane_width=4.0,
            margin=1.0,
        )
    with pytest.raises(ValueError, match="lane_width"):
        LaneIndex(torch.zeros(1, 3), torch.zeros(1, 3), lanes=2, lane_width=2.0, margin=1.0)


def test_recycling_keeps_traffic_around_a_fast_ego():
    sim = TorchTrafficBackend(4, TrafficConfig(vehicles_count=20), recycle_behind=60.0)
    sim.reset(torch.ones(4, dtype=torch.bool), torch.arange(4))
    head_before = sim.x.amax(1)
    for _ in range(25):
        sim.step(torch.full((4,), FASTER))
    rel = sim.x[:, 1:] - sim.x[:, :1]
    alive = ~sim.crashed[:, 0]
    assert torch.all(rel[alive] >= -60.0)
    assert torch.all(sim.x.amax(1)[alive] > head_before[alive])  # re-spawned at the head
    assert torch.all((rel > 0).sum(1)[alive] >= 10)


# ---------------------------------------------------------------- state and rendering
def test_state_has_the_contract_keys_and_consistent_values():
    sim = make_backend("torch", 8, TrafficConfig())
    assert isinstance(sim, TorchTrafficBackend)
    sim.reset(torch.ones(8, dtype=torch.bool), torch.arange(8))
    sim.step(torch.full((8,), FASTER))
    s = sim.state()
    assert set(s.keys()) == set(TRAFFIC_STATE_KEYS)
    assert s.batch_size == torch.Size([8])
    assert s["lane_front_gap"].shape == (8, 4) and s["lane_rear_gap"].shape == (8, 4)
    assert s["ego_lane"].dtype == torch.int64 and s["crashed"].dtype == torch.bool
    own = s["lane_front_gap"].gather(1, s["ego_lane"][:, None])[:, 0]
    assert torch.equal(own, s["front_gap"])
    assert torch.all(s["front_exists"] == torch.isfinite(s["front_gap"]))
    assert torch.all(torch.isnan(s["front_speed"]) == ~s["front_exists"])
    # the ego spawns behind all traffic: nobody behind it at first
    fresh = _sim(8).state()
    assert torch.all(torch.isinf(fresh["lane_rear_gap"]))


def test_front_accel_is_the_front_vehicles_idm_braking():
    sim = TorchTrafficBackend(1, TrafficConfig(vehicles_count=2, lanes_count=1))
    sim.reset(torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.int64))
    _set(
        sim,
        x=[0.0, 50.0, 65.0],
        speed=[25.0, 22.0, 15.0],
        target_speed=[25.0, 22.0, 15.0],
        delta=[4.0, 4.0, 4.0],
    )
    s = sim.state()
    d_star = 10.0 + 22.0 * 1.5 + 22.0 * 7.0 / (2 * math.sqrt(15.0))
    expected = max(3.0 * (1 - 1.0) - 3.0 * (d_star / 15.0) ** 2, -6.0)
    assert bool(s["front_exists"]) and float(s["front_gap"]) == pytest.approx(45.0)
    assert float(s["front_accel"]) == pytest.approx(expected, abs=1e-4)
    assert float(s["front_speed"]) == pytest.approx(22.0)


def test_render_frame_and_positions_without_side_effects():
    sim = _sim(2)
    sim.step(torch.tensor([IDLE, FASTER]))
    before = _snapshot(sim)
    frame, pos = sim.render(1)
    assert frame.shape == (150, 600, 3) and frame.dtype == np.uint8
    assert pos["ego"] == pytest.approx((180.0, 75.0))
    assert tuple(frame[75, 180]) == (50, 200, 0)
    s = sim.state()[1]
    if bool(s["front_exists"]):
        assert pos["front"][0] == pytest.approx(180.0 + float(s["front_gap"] + 5.0) * 5.5, abs=1e-2)
    for name in STATE_NAMES:
        assert torch.equal(getattr(sim, name), before[name])


# ---------------------------------------------------------------- input validation
def test_bad_input_raises_value_error():
    sim = TorchTrafficBackend(2, TrafficConfig())
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(torch.zeros(2, dtype=torch.int64))
    with pytest.raises(ValueError, match="mask"):
        sim.reset(torch.ones(3, dtype=torch.bool), torch.arange(3))
    with pytest.raises(ValueError, match="mask"):
        sim.reset(torch.ones(2), torch.arange(2))
    with pytest.raises(ValueError, match="seeds"):
        sim.reset(torch.ones(2, dtype=torch.bool), torch.ones(2))
    sim.reset(torch.ones(2, dtype=torch.bool), torch.arange(2))
    with pytest.raises(ValueError, match="action"):
        sim.step(torch.tensor([0, 5]))
    with pytest.raises(ValueError, match="at most 61 other vehicles"):
        TorchTrafficBackend(2, TrafficConfig(vehicles_count=62))
    with pytest.raises(ValueError, match="lane_width"):
        TorchTrafficBackend(2, TrafficConfig(lane_width=1.5))
    with pytest.raises(ValueError, match="index"):
        sim.render(2)


# ---------------------------------------------------------------- agreement with highway-env
def _load_highway_env_state(sim: TorchTrafficBackend, env) -> None:
    vehicles = env.unwrapped.road.vehicles
    _set(
        sim,
        x=[v.position[0] for v in vehicles],
        y=[v.position[1] for v in vehicles],
        speed=[v.speed for v in vehicles],
        heading=[v.heading for v in vehicles],
        lane=[v.lane_index[2] for v in vehicles],
        target_lane=[v.target_lane_index[2] for v in vehicles],
        target_speed=[v.target_speed for v in vehicles],
        delta=[getattr(v, "DELTA", 4.0) for v in vehicles],
        timer=[getattr(v, "timer", 0.0) for v in vehicles],
        crashed=[v.crashed for v in vehicles],
        speed_index=int(vehicles[0].speed_index),
    )


@pytest.mark.parametrize("seed", [0, 3])
def test_trajectories_match_highway_env_from_the_same_state(seed):
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("highway_env")
    env = gym.make("highway-v0")
    env.reset(seed=seed)
    sim = TorchTrafficBackend(1, TrafficConfig(), recycle_behind=1e9, recycle_ahead=1e9)
    sim.reset(torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.int64))
    _load_highway_env_state(sim, env)
    changes = 0
    for action in (FASTER, IDLE, LEFT, IDLE, SLOWER, RIGHT, IDLE, FASTER):
        targets = [v.target_lane_index[2] for v in env.unwrapped.road.vehicles]
        env.step(action)
        sim.step(torch.tensor([action]))
        vehicles = env.unwrapped.road.vehicles
        changes += sum(v.target_lane_index[2] != t for v, t in zip(vehicles, targets, strict=True))
        np.testing.assert_allclose(sim.x[0].numpy(), [v.position[0] for v in vehicles], atol=0.02)
        np.testing.assert_allclose(sim.y[0].numpy(), [v.position[1] for v in vehicles], atol=0.01)
        np.testing.assert_allclose(sim.speed[0].numpy(), [v.speed for v in vehicles], atol=1e-3)
        assert sim.target_lane[0].tolist() == [v.target_lane_index[2] for v in vehicles]
        assert sim.crashed[0].tolist() == [bool(v.crashed) for v in vehicles]
    env.close()
    assert changes > 0  # MOBIL lane changes were exercised
