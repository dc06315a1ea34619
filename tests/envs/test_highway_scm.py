"""The shared highway SCM layer: each mechanism on synthetic states, and on a random backend."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from cil_torchrl.envs import _highway_scm as scm
from cil_torchrl.envs.backends import TrafficBackend, TrafficConfig

_DEFAULT_CONFIG = TrafficConfig()


class RandomTrafficBackend(TrafficBackend):
    """A stand-in simulator: independent random physical states each step (own generator), so
    SCM statistics can be measured on thousands of envs in milliseconds."""

    def __init__(
        self, batch_size: int, config: TrafficConfig = _DEFAULT_CONFIG, device="cpu"
    ) -> None:
        super().__init__(batch_size, config, device)
        self._rng = torch.Generator().manual_seed(0)
        self._state = None

    def _draw(self) -> TensorDict:
        n, lanes, g = self.batch_size, self.config.lanes_count, self._rng
        exists = torch.rand(n, generator=g) < 0.8
        gap = torch.where(exists, torch.rand(n, generator=g) * 60, torch.full((n,), math.inf))
        lane_front = torch.rand(n, lanes, generator=g) * 30
        lane_rear = torch.rand(n, lanes, generator=g) * 20
        ego_lane = torch.randint(0, lanes, (n,), generator=g)
        lane_front[torch.arange(n), ego_lane] = gap
        return TensorDict(
            {
                "ego_x": torch.zeros(n),
                "ego_y": ego_lane * 4.0,
                "ego_speed": 20 + 10 * torch.rand(n, generator=g),
                "ego_heading": torch.zeros(n),
                "ego_lane": ego_lane,
                "crashed": torch.zeros(n, dtype=torch.bool),
                "front_exists": exists,
                "front_gap": gap,
                "front_speed": torch.where(exists, 22.0, math.nan) * torch.ones(n),
                "front_accel": torch.where(
                    exists, torch.randn(n, generator=g) * 1.5, torch.zeros(n)
                ),
                "lane_front_gap": lane_front,
                "lane_rear_gap": lane_rear,
            },
            batch_size=[n],
        )

    def reset(self, mask, seeds) -> None:
        fresh = self._draw()
        self._state = fresh if self._state is None else torch.where(mask, fresh, self._state)

    def step(self, action) -> None:
        self._state = self._draw()

    def state(self) -> TensorDict:
        return self._state.clone()

    def render(self, index):
        return np.zeros((8, 8, 3), dtype=np.uint8), {}


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_perceive_lane_follows_l_dist_and_falls_back_off_road():
    n = 40_000
    true = torch.full((n,), 1)
    fog = torch.ones(n, dtype=torch.bool)
    reading = scm.perceive_lane(true, fog, (0.2, 0.6, 0.2), 4, _gen())
    freq = [(reading == k).float().mean().item() for k in (0, 1, 2)]
    assert freq == pytest.approx([0.2, 0.6, 0.2], abs=0.01)
    edge = scm.perceive_lane(torch.zeros(n, dtype=torch.long), fog, (0.2, 0.6, 0.2), 4, _gen())
    assert (edge == 0).float().mean().item() == pytest.approx(0.8, abs=0.01)
    clear = scm.perceive_lane(true, ~fog, (0.2, 0.6, 0.2), 4, _gen())
    assert torch.equal(clear, true)


def test_brake_light_reflects_real_braking():
    n = 40_000
    accel = torch.where(torch.arange(n) % 2 == 0, -3.0, 0.5)
    exists = torch.arange(n) % 4 != 3
    state = {"front_exists": exists, "front_accel": torch.where(exists, accel, 0.0)}
    light = scm.brake_light(state, 0.9, "physical", _gen())
    braking = scm.front_braking(state)
    assert light[braking].float().mean().item() == pytest.approx(0.9, abs=0.01)
    assert light[exists & ~braking].float().mean().item() == pytest.approx(0.1, abs=0.01)
    assert not light[~exists].any()
    noise = scm.brake_light(state, 0.9, "exogenous", _gen())
    assert noise[braking].float().mean().item() == pytest.approx(0.1, abs=0.01)
    assert noise[~exists].float().mean().item() == pytest.approx(0.1, abs=0.02)


def test_lanes_open_checks_the_lanes_beside_the_reading():
    inf = math.inf
    state = {
        "lane_front_gap": torch.tensor(
            [[inf, 9.9, inf, inf], [10.0, inf, inf, inf], [inf, inf, inf, inf]]
        ),
        "lane_rear_gap": torch.tensor(
            [[inf, inf, 4.9, inf], [5.0, inf, inf, inf], [inf, inf, inf, inf]]
        ),
    }
    left, right = scm.lanes_open(state, torch.tensor([2, 1, 3]), 4)
    assert left.tolist() == [
        False,
        True,
        True,
    ]  # lane 1 front gap 9.9 < 10; lane 0 exactly 10 / 5; lane 2 free
    assert right.tolist() == [True, True, False]  # lane 3 free; lane 2 free; no lane right of 3
    left, _ = scm.lanes_open(state, torch.tensor([0, 0, 0]), 4)
    assert not left.any()


def test_warning_table_interpolates_from_fog_free_to_reference():
    w = (0.9, 0.6, 0.4, 0.1)
    ref = scm.warning_table(w, 0.2, 1.0)
    assert ref.flatten().tolist() == pytest.approx([0.1, 0.4, 0.6, 0.9])
    free = scm.warning_table(w, 0.2, 0.0)
    assert free[:, 0].tolist() == pytest.approx(free[:, 1].tolist())  # W ignores U
    assert free[1, 0].item() == pytest.approx(0.2 * 0.9 + 0.8 * 0.6)  # P(W | I) preserved
    half = scm.warning_table(w, 0.2, 0.5)
    assert half.flatten().tolist() == pytest.approx(((ref + free) / 2).flatten().tolist())


@pytest.mark.parametrize(
    "prev_action, prev_lane, has_prev, lane, brake, tail, left, right, expected",
    [
        (0, 0, False, 2, False, False, False, False, scm.FASTER),  # free road
        (1, 1, True, 2, False, False, False, False, scm.IDLE),  # IDLE but the reading moved: fog
        (2, 1, True, 2, False, False, False, False, scm.FASTER),  # moved right as expected
        (0, 0, True, 0, False, False, False, False, scm.FASTER),  # LEFT at lane 0: stays (clamped)
        (3, 2, True, 2, True, True, True, True, scm.SLOWER),  # brake light while tailgating
        (3, 2, True, 2, False, True, True, True, scm.LANE_LEFT),
        (3, 2, True, 2, False, True, False, True, scm.LANE_RIGHT),
        (3, 2, True, 2, False, True, False, False, scm.SLOWER),
        (1, 1, True, 2, False, True, True, True, scm.SLOWER),  # careful: no lane change
        (3, 2, True, 2, True, False, True, True, scm.FASTER),  # brake light without tailgating
    ],
)
def test_expert_rule(prev_action, prev_lane, has_prev, lane, brake, tail, left, right, expected):
    t = lambda v: torch.tensor([v])  # noqa: E731
    action = scm.expert_action(
        prev_action=t(prev_action),
        prev_lane=t(prev_lane),
        has_prev=t(has_prev),
        lane=t(lane),
        brake=t(brake),
        tailgate=t(tail),
        left_open=t(left),
        right_open=t(right),
        lanes=4,
    )
    assert action.item() == expected


def test_step_reward_cases():
    x = torch.tensor([scm.LANE_LEFT, scm.LANE_RIGHT, scm.FASTER, scm.FASTER, scm.FASTER, scm.IDLE])
    d = torch.tensor([False, False, True, True, False, True])
    a = torch.tensor([False, True, True, True, True, True])
    b = torch.tensor([True, False, True, True, True, True])
    u = torch.tensor([False, False, False, True, True, True])
    r = scm.step_reward(x, d, a, b, u, torch.full((6,), 28.0))
    assert r.tolist() == [-10.0, -10.0, -10.0, -20.0, 14.0, 28.0]


def test_fog_modes():
    n = 20_000
    for mode, same in (
        ("episode", 1.0),
        ("per_step", 0.2**2 + 0.8**2),
        ("markov", 0.9 + 0.1 * (0.2**2 + 0.8**2)),
    ):
        fog = scm.FogProcess(mode, 0.2, 0.9, n, _gen())
        u0 = fog.reset(torch.ones(n, dtype=torch.bool)).clone()
        u1 = fog.step()
        assert u0.float().mean().item() == pytest.approx(0.2, abs=0.01)
        assert u1.float().mean().item() == pytest.approx(0.2, abs=0.01)
        assert (u0 == u1).float().mean().item() == pytest.approx(same, abs=0.01), mode
    fog = scm.FogProcess("per_step", 0.5, 0.9, 4, _gen())
    before = fog.reset(torch.ones(4, dtype=torch.bool)).clone()
    after = fog.reset(torch.tensor([True, False, False, False]))
    assert torch.equal(after[1:], before[1:])


@pytest.mark.parametrize(
    "call",
    [
        lambda: scm.check_probability("p", 1.5),
        lambda: scm.check_probability("p", float("nan")),
        lambda: scm.check_probability("p", "high"),
        lambda: scm.check_distribution("l_dist", (0.5, 0.6, 0.2), 3, normalised=True),
        lambda: scm.check_distribution("l_dist", (0.5, 0.5), 3, normalised=True),
        lambda: scm.check_distribution("w", (0.1, 0.2, 0.3, float("nan")), 4, normalised=False),
        lambda: scm.check_choice("fog mode", "daily", scm.FOG_MODES),
        lambda: scm.resolve_traffic_config({"lanes": 3}),
        lambda: scm.resolve_traffic_config(3),
        lambda: scm.build_backend("carla", 1, None, "cpu", 5),
        lambda: scm.build_backend(RandomTrafficBackend(2), 3, None, "cpu", 5),
    ],
)
def test_bad_input_raises_value_error(call):
    with pytest.raises(ValueError):
        call()
