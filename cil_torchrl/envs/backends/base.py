"""The contract between the highway SCM layer and a traffic simulator.

The highway environments (single-step, sequential, MDP) compute their SCM nodes — tailgating
D, lane readings L, open lanes A/B, the brake light I, rewards — from a small set of physical
quantities of a batch of traffic simulations. A :class:`TrafficBackend` provides exactly those
quantities as batched tensors, so the SCM layer is written once and runs on either
simulator:

* ``"highway-env"``: the faithful highway-env ``highway-v0`` simulator, one Python
  simulation per batch entry (slow: a few steps per second);
* ``"torch"``: a vectorised pure-torch re-implementation (IDM + MOBIL on a straight
  multi-lane road) that steps thousands of environments at once.
"""

from __future__ import annotations

import abc
import dataclasses
import math

import numpy as np
import torch
from tensordict import TensorDict

__all__ = ["TrafficConfig", "TrafficBackend", "TRAFFIC_STATE_KEYS", "META_ACTIONS"]

#: highway-env's ``DiscreteMetaAction`` with lateral and longitudinal actions.
META_ACTIONS = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")

#: keys of :meth:`TrafficBackend.state`, each a tensor with leading batch dimension ``N``.
TRAFFIC_STATE_KEYS = {
    "ego_x": "float32 [N]: longitudinal position of the ego (m)",
    "ego_y": "float32 [N]: lateral position of the ego (m; lane k is centred at k * lane_width)",
    "ego_speed": "float32 [N]: ego speed (m/s)",
    "ego_heading": "float32 [N]: ego heading (rad)",
    "ego_lane": "int64 [N]: index of the lane the ego is on now (highway-env's lane_index[2])",
    "crashed": "bool [N]: the ego has collided with a vehicle",
    "front_exists": "bool [N]: there is a vehicle ahead of the ego in its lane",
    "front_gap": "float32 [N]: front.x - ego.x - vehicle length (m), inf if none",
    "front_speed": "float32 [N]: speed of the front vehicle (m/s), nan if none",
    "front_accel": "float32 [N]: the front vehicle's current longitudinal acceleration (m/s^2), 0 "
    "if none",
    "lane_front_gap": "float32 [N, lanes]: per lane, (x of nearest vehicle ahead of the ego) - "
    "ego.x - length, inf if none",
    "lane_rear_gap": "float32 [N, lanes]: per lane, ego.x - (x of nearest vehicle behind) - "
    "length, inf if none",
}


@dataclasses.dataclass(frozen=True)
class TrafficConfig:
    """Road and traffic settings; the defaults are highway-env's ``highway-v0`` defaults.

    Attributes:
        lanes_count: number of lanes.
        vehicles_count: number of other vehicles.
        vehicles_density: spacing factor of the spawned traffic.
        ego_spacing: spacing factor in front of the ego at spawn.
        initial_lane_id: the ego's starting lane (``None``: uniformly random).
        simulation_frequency: physics ticks per second.
        policy_frequency: decisions per second.
        target_speeds: speeds the ego's FASTER / SLOWER meta-actions step through (m/s).
        ego_initial_speed: ego speed at spawn (m/s).
        other_speed_range: initial (= target) speeds of the other vehicles (m/s).
        speed_limit: road speed limit (m/s).
        lane_width: lane width (m).
        vehicle_length: vehicle length (m).
        vehicle_width: vehicle width (m).

    Examples:
        >>> from cil_torchrl.envs.backends import TrafficConfig
        >>> TrafficConfig().lanes_count
        4
    """

    lanes_count: int = 4
    vehicles_count: int = 50
    vehicles_density: float = 1.0
    ego_spacing: float = 2.0
    initial_lane_id: int | None = None
    simulation_frequency: int = 15
    policy_frequency: int = 1
    target_speeds: tuple[float, ...] = (20.0, 25.0, 30.0)
    ego_initial_speed: float = 25.0
    other_speed_range: tuple[float, float] = (21.0, 24.0)
    speed_limit: float = 30.0
    lane_width: float = 4.0
    vehicle_length: float = 5.0
    vehicle_width: float = 2.0

    def __post_init__(self) -> None:
        if self.lanes_count < 1:
            raise ValueError(f"lanes_count must be >= 1, got {self.lanes_count}")
        if self.vehicles_count < 0:
            raise ValueError(f"vehicles_count must be >= 0, got {self.vehicles_count}")
        if self.simulation_frequency < self.policy_frequency or self.policy_frequency < 1:
            raise ValueError("need simulation_frequency >= policy_frequency >= 1")
        if self.initial_lane_id is not None and not 0 <= self.initial_lane_id < self.lanes_count:
            raise ValueError(
                f"initial_lane_id must be in 0..{self.lanes_count - 1}, got {self.initial_lane_id}"
            )


class TrafficBackend(abc.ABC):
    """A batch of ``N`` traffic simulations around one controlled ego vehicle each.

    Args:
        batch_size: number of independent simulations ``N``.
        config: road and traffic settings.
        device: where the state tensors live.

    A backend owns its own randomness: every simulation ``i`` is re-seeded from
    ``seeds[i]`` at each :meth:`reset`, so an episode is a pure function of its seed and the
    actions taken.

    Examples:
        >>> import torch
        >>> from cil_torchrl.envs.backends import TRAFFIC_STATE_KEYS, TrafficConfig, make_backend
        >>> sim = make_backend("torch", 2, TrafficConfig(vehicles_count=5))
        >>> sim.reset(torch.ones(2, dtype=torch.bool), torch.tensor([0, 1]))
        >>> sim.step(torch.tensor([1, 1]))  # IDLE
        >>> state = sim.state()
        >>> state.batch_size, set(state.keys()) == set(TRAFFIC_STATE_KEYS)
        (torch.Size([2]), True)
    """

    #: longest episode (simulated seconds) the backend can run faithfully (e.g. a finite road).
    max_episode_seconds: float = math.inf

    def __init__(
        self, batch_size: int, config: TrafficConfig, device: torch.device | str = "cpu"
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = int(batch_size)
        self.config = config
        self.device = torch.device(device)

    @abc.abstractmethod
    def reset(self, mask: torch.Tensor, seeds: torch.Tensor) -> None:
        """Start new episodes for simulations where ``mask`` (bool ``[N]``) is True.

        ``seeds`` (int64 ``[N]``) seeds those simulations; other entries are ignored.
        """

    @abc.abstractmethod
    def step(self, action: torch.Tensor) -> None:
        """Advance every simulation by one decision (``simulation_frequency /
        policy_frequency`` ticks) with the ego's meta-actions ``action`` (int64 ``[N]``,
        indices into :data:`META_ACTIONS`). A crashed ego stays crashed until reset."""

    @abc.abstractmethod
    def state(self) -> TensorDict:
        """The current physical quantities, keys :data:`TRAFFIC_STATE_KEYS`, batch ``[N]``."""

    @abc.abstractmethod
    def render(self, index: int) -> tuple[np.ndarray, dict[str, tuple[float, float]]]:
        """An RGB frame (``H x W x 3`` uint8) of simulation ``index`` and the pixel positions
        of the ``"ego"`` and (if any) ``"front"`` vehicles, plus ``"lane{k}"`` for every lane
        ``k``: the pixel position of lane ``k``'s centre line level with the ego (overlays use
        it to draw a lane reading and to size their marks). Must not touch any random stream."""

    def close(self) -> None:  # noqa: B027 (a hook: a backend without resources keeps the no-op)
        """Release simulator resources (the default has none to release)."""
