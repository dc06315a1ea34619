"""The faithful traffic backend: ``N`` highway-env ``highway-v0`` simulations.

Each batch entry is one ``highway-v0`` simulation (IDM + MOBIL traffic, a ``DiscreteMetaAction``
ego). The backend drives them with the ego's meta-actions and reads every
:data:`~cil_torchrl.envs.backends.base.TRAFFIC_STATE_KEYS` quantity straight from the road
objects:

* the front vehicle is highway-env's ``road.neighbour_vehicles(ego, ego.lane_index)[0]``: the
  nearest vehicle ahead in the ego's *true* lane, with no range limit;
* ``front_accel`` is the longitudinal acceleration the front vehicle commands at this instant:
  its own IDM command against *its* leader (and, while it changes lanes, the minimum with the
  target lane's command, clipped to ``ACC_MAX``), exactly what ``IDMVehicle.act`` applies at the
  next tick; a crashed vehicle brakes at ``-speed``. (The reference implementation called the
  IDM without a leader, which returns only the free-road term, so its "braking" almost never
  fired.)

highway-env's ``duration`` is set far beyond any episode, so the simulator never truncates;
the confounded environment owns the horizon. Cost: highway-env is pure Python with an
O(vehicles²) collision check per tick, a few decisions per second with 50 vehicles.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from cil_torchrl.envs.backends.base import META_ACTIONS, TrafficBackend, TrafficConfig

__all__ = ["HighwayEnvBackend", "highway_env_config"]

#: highway-env's straight road is 10 km long; at the 30 m/s top target speed the traffic
#: spawned ahead of the ego leaves it after a little over 290 s, so longer episodes are refused.
_ROAD_SECONDS = 250.0
#: no episode gets near this, so highway-env never truncates (the env owns the horizon).
_NEVER_TRUNCATE_S = 10**9

#: TrafficConfig fields that highway-v0 hard-codes, with the only value it supports.
_HARD_CODED = {
    "ego_initial_speed": 25.0,
    "other_speed_range": (21.0, 24.0),
    "speed_limit": 30.0,
    "lane_width": 4.0,
    "vehicle_length": 5.0,
    "vehicle_width": 2.0,
}


def highway_env_config(config: TrafficConfig) -> dict:
    """The ``highway-v0`` configuration dict that realises ``config``.

    Raises:
        ValueError: if ``config`` changes a quantity that ``highway-v0`` hard-codes (ego spawn
            speed, other vehicles' speed range, speed limit, lane width, vehicle size).

    Examples:
        >>> from cil_torchrl.envs.backends import TrafficConfig
        >>> cfg = highway_env_config(TrafficConfig(vehicles_count=10))
        >>> cfg["vehicles_count"], cfg["action"]["target_speeds"]
        (10, [20.0, 25.0, 30.0])
    """
    for name, supported in _HARD_CODED.items():
        value = getattr(config, name)
        if tuple(np.atleast_1d(value)) != tuple(np.atleast_1d(supported)):
            raise ValueError(
                f"the highway-env backend cannot change TrafficConfig.{name} (highway-v0 "
                f"hard-codes {supported!r}, got {value!r}); use backend='torch' for other values"
            )
    return {
        "lanes_count": config.lanes_count,
        "vehicles_count": config.vehicles_count,
        "vehicles_density": config.vehicles_density,
        "ego_spacing": config.ego_spacing,
        "initial_lane_id": config.initial_lane_id,
        "simulation_frequency": config.simulation_frequency,
        "policy_frequency": config.policy_frequency,
        "duration": _NEVER_TRUNCATE_S,
        "action": {
            "type": "DiscreteMetaAction",
            "target_speeds": [float(s) for s in config.target_speeds],
        },
        "offscreen_rendering": True,
    }


def _commanded_acceleration(road, vehicle) -> float:
    """The acceleration ``vehicle`` commands now: ``IDMVehicle.act``'s longitudinal part."""
    if vehicle.crashed:
        return -float(vehicle.speed)  # what ``Vehicle.clip_actions`` applies to a crashed car
    if not hasattr(vehicle, "acceleration"):  # not an IDM vehicle: its stored command
        return float(vehicle.action["acceleration"])
    front, rear = road.neighbour_vehicles(vehicle, vehicle.lane_index)
    accel = vehicle.acceleration(ego_vehicle=vehicle, front_vehicle=front, rear_vehicle=rear)
    if vehicle.lane_index != vehicle.target_lane_index:
        front, rear = road.neighbour_vehicles(vehicle, vehicle.target_lane_index)
        accel = min(
            accel, vehicle.acceleration(ego_vehicle=vehicle, front_vehicle=front, rear_vehicle=rear)
        )
    return float(np.clip(accel, -vehicle.ACC_MAX, vehicle.ACC_MAX))


class HighwayEnvBackend(TrafficBackend):
    """``N`` highway-env ``highway-v0`` simulations behind the :class:`TrafficBackend` contract.

    Args:
        batch_size: number of simulations ``N``.
        config: road and traffic settings (see :func:`highway_env_config` for the supported ones).
        device: where the state tensors live.

    Examples:
        >>> import torch
        >>> from cil_torchrl.envs.backends import TrafficConfig
        >>> backend = HighwayEnvBackend(2, TrafficConfig(vehicles_count=5))
        >>> backend.reset(torch.ones(2, dtype=torch.bool), torch.tensor([0, 1]))
        >>> backend.step(torch.tensor([3, 4]))  # FASTER, SLOWER
        >>> [round(v, 2) for v in backend.state()["ego_speed"].tolist()]
        [29.15, 20.85]
    """

    max_episode_seconds = _ROAD_SECONDS

    def __init__(
        self, batch_size: int, config: TrafficConfig, device: torch.device | str = "cpu"
    ) -> None:
        super().__init__(batch_size, config, device)
        import gymnasium as gym
        import highway_env  # noqa: F401  (registers highway-v0 with gymnasium)

        gym_config = highway_env_config(config)
        self._sims = [
            gym.make("highway-v0", config=gym_config, render_mode="rgb_array").unwrapped
            for _ in range(self.batch_size)
        ]
        lanes = config.lanes_count
        n = self.batch_size
        self._arrays = {
            "ego_x": np.zeros(n, np.float32),
            "ego_y": np.zeros(n, np.float32),
            "ego_speed": np.zeros(n, np.float32),
            "ego_heading": np.zeros(n, np.float32),
            "ego_lane": np.zeros(n, np.int64),
            "crashed": np.zeros(n, bool),
            "front_exists": np.zeros(n, bool),
            "front_gap": np.full(n, np.inf, np.float32),
            "front_speed": np.full(n, np.nan, np.float32),
            "front_accel": np.zeros(n, np.float32),
            "lane_front_gap": np.full((n, lanes), np.inf, np.float32),
            "lane_rear_gap": np.full((n, lanes), np.inf, np.float32),
        }
        self._started = np.zeros(n, bool)

    @property
    def simulations(self) -> tuple:
        """The underlying (unwrapped) highway-env environments, for inspection."""
        return tuple(self._sims)

    # ------------------------------------------------------------------ contract
    def reset(self, mask: torch.Tensor, seeds: torch.Tensor) -> None:
        mask, seeds = mask.reshape(-1).cpu().numpy(), seeds.reshape(-1).cpu().numpy()
        for i in np.flatnonzero(mask):
            self._sims[i].reset(seed=int(seeds[i]))
            self._started[i] = True
            self._read(i)

    def step(self, action: torch.Tensor) -> None:
        if not self._started.all():
            raise RuntimeError("HighwayEnvBackend.step called before every simulation was reset")
        action = action.reshape(-1).cpu().numpy()
        if (
            action.shape != (self.batch_size,)
            or ((action < 0) | (action >= len(META_ACTIONS))).any()
        ):
            raise ValueError(
                f"action must be {self.batch_size} meta-action indices in "
                f"0..{len(META_ACTIONS) - 1}, got {action}"
            )
        for i, sim in enumerate(self._sims):
            sim.step(int(action[i]))
            self._read(i)

    def state(self) -> TensorDict:
        if not self._started.all():
            raise RuntimeError("HighwayEnvBackend.state called before every simulation was reset")
        return TensorDict(
            {k: torch.from_numpy(v.copy()) for k, v in self._arrays.items()},
            batch_size=[self.batch_size],
        ).to(self.device)

    def render(self, index: int) -> tuple[np.ndarray, dict[str, tuple[float, float]]]:
        if not 0 <= index < self.batch_size or not self._started[index]:
            raise ValueError(
                f"cannot render simulation {index}: batch size {self.batch_size}, reset it first"
            )
        sim = self._sims[index]
        if sim.viewer is None:
            from highway_env.envs.common.graphics import EnvViewer

            sim.viewer = EnvViewer(sim)
            # highway-env disables drawing under SDL_VIDEODRIVER=dummy; offscreen drawing works
            # headless.
            sim.viewer.enabled = True
        frame = sim.render()
        # render() switches on highway-env's per-tick auto-rendering, which would slow stepping
        sim.enable_auto_render = False
        surface = sim.viewer.sim_surface
        ego = sim.vehicle
        pixels = {"ego": tuple(float(p) for p in surface.pos2pix(*ego.position))}
        front, _ = sim.road.neighbour_vehicles(ego, ego.lane_index)
        if front is not None:
            pixels["front"] = tuple(float(p) for p in surface.pos2pix(*front.position))
        _from, _to, _ = ego.lane_index
        for k in range(self.config.lanes_count):
            centre = sim.road.network.get_lane((_from, _to, k)).position(ego.position[0], 0.0)
            pixels[f"lane{k}"] = tuple(float(p) for p in surface.pos2pix(*centre))
        return frame, pixels

    def close(self) -> None:
        for sim in self._sims:
            sim.close()

    # ------------------------------------------------------------------ reading the road
    def _read(self, i: int) -> None:
        """Writes simulation ``i``'s physical quantities into row ``i`` of the state arrays."""
        sim, a = self._sims[i], self._arrays
        road, ego = sim.road, sim.vehicle
        length = self.config.vehicle_length
        a["ego_x"][i], a["ego_y"][i] = ego.position
        a["ego_speed"][i] = ego.speed
        a["ego_heading"][i] = ego.heading
        a["ego_lane"][i] = ego.lane_index[2]
        a["crashed"][i] = ego.crashed
        _from, _to, own = ego.lane_index
        for k in range(self.config.lanes_count):
            lane_index = (_from, _to, k)
            lane = road.network.get_lane(lane_index)
            s_ego = lane.local_coordinates(ego.position)[0]
            front, rear = road.neighbour_vehicles(ego, lane_index)
            a["lane_front_gap"][i, k] = (
                np.inf
                if front is None
                else lane.local_coordinates(front.position)[0] - s_ego - length
            )
            a["lane_rear_gap"][i, k] = (
                np.inf
                if rear is None
                else s_ego - lane.local_coordinates(rear.position)[0] - length
            )
            if k == own:
                a["front_exists"][i] = front is not None
                a["front_gap"][i] = a["lane_front_gap"][i, k]
                a["front_speed"][i] = np.nan if front is None else front.speed
                a["front_accel"][i] = 0.0 if front is None else _commanded_acceleration(road, front)
