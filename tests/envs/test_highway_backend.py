"""HighwayEnvBackend: seeding, the state read off the road objects, partial resets, rendering."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cil_torchrl.envs.backends import TRAFFIC_STATE_KEYS, TrafficConfig, make_backend
from cil_torchrl.envs.backends.highway_env import HighwayEnvBackend

CONFIG = TrafficConfig(vehicles_count=10)
ALL = torch.ones(3, dtype=torch.bool)


@pytest.fixture(scope="module")
def backend():
    b = make_backend("highway-env", 3, CONFIG)
    b.reset(ALL, torch.tensor([0, 1, 2]))
    yield b
    b.close()


def test_state_keys_and_seeding():
    a, b = HighwayEnvBackend(3, CONFIG), HighwayEnvBackend(3, CONFIG)
    for sim in (a, b):
        sim.reset(ALL, torch.tensor([7, 7, 8]))
        sim.step(torch.tensor([3, 3, 3]))
    sa, sb = a.state(), b.state()
    assert set(sa.keys()) == set(TRAFFIC_STATE_KEYS)
    assert sa["lane_front_gap"].shape == (3, 4)
    assert (sa == sb).all()
    assert torch.equal(sa["ego_x"][0], sa["ego_x"][1]) and not torch.equal(
        sa["ego_x"][0], sa["ego_x"][2]
    )


def test_ego_speed_response():
    b = HighwayEnvBackend(3, CONFIG)
    b.reset(ALL, torch.tensor([0, 0, 0]))
    b.step(torch.tensor([3, 1, 4]))
    assert b.state()["ego_speed"].tolist() == pytest.approx([29.1456, 25.0, 20.8544], abs=1e-3)


def _brute_force_front(sim):
    ego = sim.vehicle
    lane = sim.road.network.get_lane(ego.lane_index)
    s_ego = lane.local_coordinates(ego.position)[0]
    ahead = []
    for v in sim.road.vehicles:
        if v is ego:
            continue
        s, lat = lane.local_coordinates(v.position)
        if abs(lat) <= lane.width_at(s) / 2 + 1 and s >= s_ego:
            ahead.append((s, v))
    return min(ahead, key=lambda p: p[0])[1] if ahead else None


def test_front_vehicle_is_nearest_ahead_in_true_lane(backend):
    state = backend.state()
    for i, sim in enumerate(backend._sims):
        front = _brute_force_front(sim)
        assert bool(state["front_exists"][i]) == (front is not None)
        if front is not None:
            gap = front.position[0] - sim.vehicle.position[0] - 5.0
            assert state["front_gap"][i].item() == pytest.approx(gap, abs=1e-4)
            assert state["front_speed"][i].item() == pytest.approx(front.speed, abs=1e-5)
            assert state["lane_front_gap"][i, state["ego_lane"][i]].item() == pytest.approx(
                gap, abs=1e-4
            )


def test_front_accel_is_the_command_applied_at_the_next_tick():
    b = HighwayEnvBackend(4, CONFIG)
    b.reset(torch.ones(4, dtype=torch.bool), torch.arange(4))
    free_road_differs = False
    for i, sim in enumerate(b._sims):
        state = b.state()
        front, _ = sim.road.neighbour_vehicles(sim.vehicle, sim.vehicle.lane_index)
        if front is None:
            continue
        free_road = front.acceleration(front)  # the reference's call: no leader
        free_road_differs |= abs(free_road - state["front_accel"][i].item()) > 0.5
        v0, dt = front.speed, 1 / CONFIG.simulation_frequency
        sim.road.act()
        sim.road.step(dt)
        assert (front.speed - v0) / dt == pytest.approx(state["front_accel"][i].item(), abs=1e-3)
    assert free_road_differs


def test_partial_reset_and_bad_input(backend):
    before = backend.state()
    backend.reset(torch.tensor([False, True, False]), torch.tensor([0, 99, 0]))
    after = backend.state()
    assert (after[0] == before[0]).all() and (after[2] == before[2]).all()
    assert not torch.equal(after["ego_x"][1], before["ego_x"][1]) or not torch.equal(
        after["ego_lane"][1], before["ego_lane"][1]
    )
    with pytest.raises(ValueError):
        backend.step(torch.tensor([0, 5, 1]))
    with pytest.raises(ValueError):
        HighwayEnvBackend(1, TrafficConfig(speed_limit=35.0))
    with pytest.raises(RuntimeError):
        HighwayEnvBackend(1, CONFIG).state()


def test_render_returns_frame_and_pixels(backend):
    frame, px = backend.render(0)
    assert frame.shape == (150, 600, 3) and frame.dtype == np.uint8 and frame.std() > 10
    assert {"ego", "lane0", "lane3"} <= set(px)
    assert 0 <= px["ego"][0] < 600 and 0 <= px["ego"][1] < 150
    assert px["lane1"][1] - px["lane0"][1] == pytest.approx(4.0 * 5.5, abs=1)
    assert not backend._sims[0].enable_auto_render
    with pytest.raises(ValueError):
        backend.render(5)
