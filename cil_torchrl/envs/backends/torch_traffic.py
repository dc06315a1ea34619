"""A vectorised pure-torch re-implementation of highway-env's ``highway-v0`` traffic.

``N`` simulations of a straight road with ``lanes_count`` lanes (lane ``k`` centred at
``y = k * lane_width``), one ego ``MDPVehicle`` (column 0) and ``vehicles_count``
``IDMVehicle``\\ s each, stepped together as ``[N, V]`` tensors. Per physics tick (15 per
decision), in highway-env's order:

1. *act* — the ego applies its meta-action on the first tick of a decision (target lane
   ``±1``; FASTER / SLOWER move the speed index of its *current* speed through
   ``target_speeds``), then tracks its targets with the proportional speed controller
   ``(v* - v) / tau_acc`` and the lateral steering controller. Each non-crashed IDM vehicle
   runs MOBIL (once per ``lane_change_delay`` when on its target lane; aborting an ongoing
   change when a vehicle ahead is merging into the same lane inside its desired gap), steers
   to its target lane and accelerates by IDM towards its leader (and the leader on the
   target lane while changing), clipped to ``±acc_max``;
2. *step* — kinematic bicycle model; a crashed vehicle has steering 0 and acceleration
   ``-v`` (stops exponentially); a pending impact is applied and marks the vehicle crashed;
3. *collisions* — separating-axis test of rotated rectangles with one tick of look-ahead.

Neighbour queries (nearest vehicle ahead / behind on each lane, with highway-env's 1 m lane
margin) use one ``argsort`` by ``x`` per tick and cumulative min / max scans; nothing loops
over vehicles or simulations.

Deviations from highway-env, all deliberate:

* **Recycling.** highway-env spawns its 50 vehicles once, all ahead of the ego, and never
  recycles them: after ~1-2 minutes a fast ego has overtaken the whole platoon and drives on an
  empty road, so 100-step episodes (the paper's horizon) would end in traffic-free
  statistics. Here, after each decision, a vehicle more than ``recycle_behind`` metres behind
  the ego is re-spawned at the head of the traffic exactly as ``Vehicle.create_random`` places
  a new vehicle (random lane and speed, spacing ahead of the foremost vehicle), and one more
  than ``recycle_ahead`` ahead re-enters behind the rearmost, so the traffic around the ego is
  stationary. The defaults are beyond interaction range for highway-v0's 40 s episodes, so
  short episodes are unaffected.
* **Sequential effects within a tick** are simultaneous here: highway-env's vehicles act one
  after another (a lane-change decision of vehicle ``i`` is visible to vehicle ``i+1`` in the
  same tick); here all decide from the same state. Impacts of several simultaneous collisions
  are summed instead of overwritten; exact ties in ``x`` are broken by sort order.
* **The road is unbounded** (highway-env's lanes are 10 km long, never reached in practice).
* **Randomness** is counter-based per simulation (:mod:`._torch_rng`), so episodes do not
  reproduce highway-env's numpy streams, only their distributions.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDict

from cil_torchrl.envs.backends._torch_idm import (
    DriverParams,
    bicycle_step,
    desired_gap,
    idm_acceleration,
    mobil_gain,
    steering_control,
)
from cil_torchrl.envs.backends._torch_rng import counter_uniform, seed_key
from cil_torchrl.envs.backends._torch_road import (
    collisions,
    compact,
    gather_rows,
    inverse_permutation,
    neighbours_dense,
    neighbours_sorted,
)
from cil_torchrl.envs.backends.base import META_ACTIONS, TrafficBackend, TrafficConfig

__all__ = ["TorchTrafficBackend", "DriverParams"]

LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(len(META_ACTIONS))
#: highway-env's ``on_lane(margin=1)`` in neighbour searches (m beyond half a lane width).
_LANE_MARGIN = 1.0
#: columns of the per-tick kinematic table used for IDM queries.
_X, _SPEED, _COS, _SIN, _TARGET_SPEED, _EXISTS = range(6)
#: uniforms drawn per vehicle at each spawn: lane, speed, spacing, delta.
_DRAWS = 4

# Pixel layout of :meth:`TorchTrafficBackend.render`: highway-env's default viewer.
_SCREEN_W, _SCREEN_H, _SCALING, _CENTERING = 600, 150, 5.5, (0.3, 0.5)
_GRASS, _ROAD, _LINE = (100, 100, 100), (150, 150, 150), (255, 255, 255)
_EGO, _OTHER, _CRASHED = (50, 200, 0), (100, 200, 255), (255, 100, 100)
_STRIPE_LENGTH, _STRIPE_SPACING = 3.0, 5.0


class TorchTrafficBackend(TrafficBackend):
    """``N`` highway-v0 traffic simulations as batched tensors.

    Args:
        batch_size: number of simulations ``N``.
        config: road and traffic settings (highway-v0 defaults).
        device: where the state lives; the step path never synchronises with the host.
        driver: IDM / MOBIL / controller constants (highway-env's by default).
        recycle_behind: distance behind the ego beyond which a vehicle is re-spawned at the
            head of the traffic (m).
        recycle_ahead: distance ahead of the ego beyond which a vehicle re-enters behind the
            rearmost vehicle (m); ``None``: the expected length of the spawned traffic plus
            ``recycle_behind``.
        neighbour_search: ``"sorted"`` (argsort + scans, ``O(V log V)`` per simulation) or
            ``"dense"`` (masked pairwise minima, ``O(V^2)``); identical results.

    The state tensors (``[N, V]``, ``V = vehicles_count + 1``, ego in column 0) are public
    attributes: ``x``, ``y``, ``speed``, ``heading``, ``lane``, ``target_lane``,
    ``target_speed``, ``delta``, ``timer``, ``crashed``, and ``speed_index`` (``[N]``).

    Examples:
        >>> import torch
        >>> from cil_torchrl.envs.backends import TrafficConfig, make_backend
        >>> sim = make_backend("torch", 4, TrafficConfig())
        >>> sim.reset(torch.ones(4, dtype=torch.bool), torch.arange(4))
        >>> sim.step(torch.full((4,), 3))  # FASTER
        >>> s = sim.state()
        >>> s["ego_speed"]
        tensor([29.1456, 29.1456, 29.1456, 29.1456])
        >>> sorted(s.keys())[:4]
        ['crashed', 'ego_heading', 'ego_lane', 'ego_speed']
    """

    def __init__(
        self,
        batch_size: int,
        config: TrafficConfig,
        device: torch.device | str = "cpu",
        *,
        driver: DriverParams | None = None,
        recycle_behind: float = 200.0,
        recycle_ahead: float | None = None,
        neighbour_search: str = "sorted",
    ) -> None:
        super().__init__(batch_size, config, device)
        if neighbour_search not in ("sorted", "dense"):
            raise ValueError(f"neighbour_search must be 'sorted' or 'dense', got {neighbour_search!r}")
        if len(config.target_speeds) < 1 or list(config.target_speeds) != sorted(config.target_speeds):
            raise ValueError(f"target_speeds must be a non-empty increasing sequence, got {config.target_speeds}")
        if recycle_behind <= 0:
            raise ValueError(f"recycle_behind must be positive, got {recycle_behind}")
        self.driver = driver or DriverParams()
        self.neighbour_search = neighbour_search
        self.dt = 1.0 / config.simulation_frequency
        self.ticks_per_step = config.simulation_frequency // config.policy_frequency
        self.n_vehicles = config.vehicles_count + 1
        self._spawn_factor = math.exp(-5.0 / 40.0 * config.lanes_count)
        mean_speed = sum(config.other_speed_range) / 2
        expected_length = config.vehicles_count * (12.0 + mean_speed) * self._spawn_factor / config.vehicles_density
        self.recycle_behind = float(recycle_behind)
        self.recycle_ahead = float(expected_length + recycle_behind if recycle_ahead is None else recycle_ahead)
        if self.recycle_ahead <= 0:
            raise ValueError(f"recycle_ahead must be positive, got {self.recycle_ahead}")
        self._target_speeds = torch.tensor(config.target_speeds, dtype=torch.float32, device=self.device)
        self._is_ego = torch.zeros(self.n_vehicles, dtype=torch.bool, device=self.device)
        self._is_ego[0] = True
        self._lane_centres = torch.arange(config.lanes_count, device=self.device, dtype=torch.float32) * config.lane_width

        n, v = self.batch_size, self.n_vehicles
        f32 = dict(dtype=torch.float32, device=self.device)
        self.x = torch.zeros(n, v, **f32)
        self.y = torch.zeros(n, v, **f32)
        self.speed = torch.zeros(n, v, **f32)
        self.heading = torch.zeros(n, v, **f32)
        self.target_speed = torch.zeros(n, v, **f32)
        self.delta = torch.zeros(n, v, **f32)
        self.impact_x = torch.zeros(n, v, **f32)
        self.impact_y = torch.zeros(n, v, **f32)
        self.timer = torch.zeros(n, v, dtype=torch.float64, device=self.device)
        self.lane = torch.zeros(n, v, dtype=torch.int64, device=self.device)
        self.target_lane = torch.zeros(n, v, dtype=torch.int64, device=self.device)
        self.crashed = torch.zeros(n, v, dtype=torch.bool, device=self.device)
        self.impact_pending = torch.zeros(n, v, dtype=torch.bool, device=self.device)
        self.speed_index = torch.zeros(n, dtype=torch.int64, device=self.device)
        self._key = torch.zeros(n, dtype=torch.int64, device=self.device)
        self._counter = torch.zeros(n, dtype=torch.int64, device=self.device)
        self._order = torch.arange(v, device=self.device).expand(n, v).clone()
        self._rank = self._order.clone()
        self._has_reset = False

    # ------------------------------------------------------------------ public API
    def reset(self, mask: torch.Tensor, seeds: torch.Tensor) -> None:
        """Re-seeds and re-spawns the simulations where ``mask`` is True (others untouched)."""
        mask, seeds = self._check_batch(mask, torch.bool, "mask"), self._check_batch(seeds, torch.int64, "seeds")
        cfg = self.config
        key = seed_key(seeds)
        counter = torch.zeros_like(key)
        u = counter_uniform(key, counter, self.n_vehicles * _DRAWS).view(self.batch_size, self.n_vehicles, _DRAWS)
        lane, speed, offset, delta = self._spawn_draws(u)
        # The ego: ``Vehicle.create_random(speed=ego_initial_speed, spacing=ego_spacing)`` on an
        # empty road, then an ``MDPVehicle`` whose target speed is the nearest allowed speed.
        if cfg.initial_lane_id is not None:
            lane[:, 0] = cfg.initial_lane_id
        speed[:, 0] = cfg.ego_initial_speed
        ego_offset = cfg.ego_spacing * (12.0 + cfg.ego_initial_speed) * self._spawn_factor
        offset[:, 0] = 3.0 * ego_offset + ego_offset * (0.9 + 0.2 * u[:, 0, 2])
        x = offset.cumsum(1)
        speed_index = self._speed_to_index(speed[:, 0])
        target_speed = speed.clone()
        target_speed[:, 0] = self._target_speeds[speed_index]
        self._place(mask[:, None].expand_as(x), x, lane, speed, target_speed, delta)
        self.speed_index = torch.where(mask, speed_index, self.speed_index)
        self._key = torch.where(mask, key, self._key)
        self._counter = torch.where(mask, counter, self._counter)
        self._has_reset = True
        self._sort()

    def step(self, action: torch.Tensor) -> None:
        """Advances every simulation by one decision (``ticks_per_step`` physics ticks)."""
        action = self._check_batch(action, torch.int64, "action")
        if not self._has_reset:
            raise RuntimeError("call reset before step")
        if self.device.type == "cpu" and bool(((action < 0) | (action >= len(META_ACTIONS))).any()):
            raise ValueError(f"action must index META_ACTIONS (0..{len(META_ACTIONS) - 1})")
        self._apply_meta_action(action)
        for _ in range(self.ticks_per_step):
            self._tick()
        self._counter = self._counter + 1
        self._recycle()

    def state(self) -> TensorDict:
        """The SCM quantities of :data:`~cil_torchrl.envs.backends.base.TRAFFIC_STATE_KEYS`."""
        cfg = self.config
        n, v, lanes = self.batch_size, self.n_vehicles, cfg.lanes_count
        front, rear = self._lane_neighbours()
        ego_lane = self.lane[:, 0]
        table = self._kinematics()
        ego_front = front[:, 0].gather(1, ego_lane[:, None])[:, 0]
        exists = ego_front < v
        ego_x = self.x[:, 0]
        x_pad = table[..., _X]
        front_x = x_pad.gather(1, ego_front[:, None])[:, 0]
        inf = torch.full_like(ego_x, float("inf"))
        accel = self._accelerations(front, table)
        accel_pad = torch.cat([accel, torch.zeros(n, 1, device=self.device)], 1)
        lane_front_x = x_pad.gather(1, front[:, 0])
        lane_rear_x = x_pad.gather(1, rear[:, 0])
        length = cfg.vehicle_length
        return TensorDict(
            {
                "ego_x": ego_x.clone(),
                "ego_y": self.y[:, 0].clone(),
                "ego_speed": self.speed[:, 0].clone(),
                "ego_heading": self.heading[:, 0].clone(),
                "ego_lane": ego_lane.clone(),
                "crashed": self.crashed[:, 0].clone(),
                "front_exists": exists,
                "front_gap": torch.where(exists, front_x - ego_x - length, inf),
                "front_speed": torch.where(exists, table[..., _SPEED].gather(1, ego_front[:, None])[:, 0],
                                           torch.full_like(ego_x, float("nan"))),
                "front_accel": accel_pad.gather(1, ego_front[:, None])[:, 0],
                "lane_front_gap": torch.where(front[:, 0] < v, lane_front_x - ego_x[:, None] - length,
                                              inf[:, None].expand(n, lanes)),
                "lane_rear_gap": torch.where(rear[:, 0] < v, ego_x[:, None] - lane_rear_x - length,
                                             inf[:, None].expand(n, lanes)),
            },
            batch_size=[n],
            device=self.device,
        )

    def render(self, index: int) -> tuple[np.ndarray, dict[str, tuple[float, float]]]:
        """A top-down frame of simulation ``index`` centred on its ego, highway-env style
        (600 x 150 px, 5.5 px/m, ego at 30 % of the width), and the pixel centres of the ego and
        its front vehicle."""
        if not 0 <= index < self.batch_size:
            raise ValueError(f"index must be in 0..{self.batch_size - 1}, got {index}")
        cfg = self.config
        x, y = self.x[index].cpu().numpy(), self.y[index].cpu().numpy()
        crashed = self.crashed[index].cpu().numpy()
        state = self.state()[index]
        front_idx = int(self._lane_neighbours()[0][index, 0, int(state["ego_lane"])])
        origin_x = x[0] - _CENTERING[0] * _SCREEN_W / _SCALING
        origin_y = y[0] - _CENTERING[1] * _SCREEN_H / _SCALING

        def pix(px: float, py: float) -> tuple[float, float]:
            return (px - origin_x) * _SCALING, (py - origin_y) * _SCALING

        frame = np.empty((_SCREEN_H, _SCREEN_W, 3), dtype=np.uint8)
        frame[:] = _GRASS
        half = cfg.lane_width / 2
        _fill(frame, 0, pix(0, -half)[1], _SCREEN_W, pix(0, (cfg.lanes_count - 1) * cfg.lane_width + half)[1], _ROAD)
        for k in range(cfg.lanes_count + 1):
            line_y = pix(0, k * cfg.lane_width - half)[1]
            if k in (0, cfg.lanes_count):
                _fill(frame, 0, line_y - 1, _SCREEN_W, line_y + 1, _LINE)
                continue
            first = math.floor(origin_x / _STRIPE_SPACING) * _STRIPE_SPACING
            for s in np.arange(first, origin_x + _SCREEN_W / _SCALING + _STRIPE_SPACING, _STRIPE_SPACING):
                x0, _ = pix(s, 0)
                _fill(frame, x0, line_y - 1, x0 + _STRIPE_LENGTH * _SCALING, line_y + 1, _LINE)
        hl, hw = cfg.vehicle_length / 2 * _SCALING, cfg.vehicle_width / 2 * _SCALING
        for j in list(range(1, self.n_vehicles)) + [0]:
            cx, cy = pix(float(x[j]), float(y[j]))
            colour = _CRASHED if crashed[j] else (_EGO if j == 0 else _OTHER)
            _fill(frame, cx - hl, cy - hw, cx + hl, cy + hw, colour)
        positions = {"ego": pix(float(x[0]), float(y[0]))}
        if front_idx < self.n_vehicles:
            positions["front"] = pix(float(x[front_idx]), float(y[front_idx]))
        return frame, positions

    # ------------------------------------------------------------------ dynamics
    def _tick(self) -> None:
        p, cfg = self.driver, self.config
        lanes = cfg.lanes_count
        front, rear = self._lane_neighbours()
        table = self._kinematics()
        idm = ~self._is_ego & ~self.crashed
        self._lane_change_policy(front, rear, table, idm)
        steering = steering_control(p, self.y - self.target_lane.to(torch.float32) * cfg.lane_width,
                                    self.heading, self.speed, cfg.vehicle_length)
        accel = self._accelerations(front, table)
        # ``Vehicle.clip_actions``: a crashed vehicle brakes to a stop without steering.
        steering = steering.masked_fill(self.crashed, 0.0)
        accel = torch.where(self.speed > p.max_speed, torch.minimum(accel, p.max_speed - self.speed), accel)
        accel = torch.where(self.speed < -p.max_speed, torch.maximum(accel, -p.max_speed - self.speed), accel)
        x, y, heading, speed = bicycle_step(self.x, self.y, self.heading, self.speed, steering, accel,
                                            self.dt, cfg.vehicle_length)
        self.x = x + self.impact_x * self.impact_pending
        self.y = y + self.impact_y * self.impact_pending
        self.crashed = self.crashed | self.impact_pending
        self.heading, self.speed = heading, speed
        self.timer = self.timer + self.dt
        self.lane = self._closest_lane(self.y)
        self._sort()
        hit, will, impact_x, impact_y = collisions(
            self.x, self.y, self.heading, self.speed, self._order, cfg.vehicle_length, cfg.vehicle_width,
            self.dt, window=2 * lanes,
        )
        self.crashed = self.crashed | hit
        self.impact_pending, self.impact_x, self.impact_y = will, impact_x, impact_y

    def _apply_meta_action(self, action: torch.Tensor) -> None:
        """``MDPVehicle.act(meta_action)`` for the ego (column 0)."""
        cfg = self.config
        n_speeds = self._target_speeds.numel()
        current = self._speed_to_index(self.speed[:, 0])
        index = torch.where(action == FASTER, current + 1, torch.where(action == SLOWER, current - 1, self.speed_index))
        self.speed_index = index.clamp(0, n_speeds - 1)
        target_speed = self.target_speed.clone()
        target_speed[:, 0] = torch.where((action == FASTER) | (action == SLOWER),
                                         self._target_speeds[self.speed_index], self.target_speed[:, 0])
        self.target_speed = target_speed
        shift = torch.where(action == LANE_LEFT, -1, torch.where(action == LANE_RIGHT, 1, 0))
        candidate = (self.target_lane[:, 0] + shift).clamp(0, cfg.lanes_count - 1)
        reachable = (self.y[:, 0] - candidate.to(torch.float32) * cfg.lane_width).abs() <= 2 * cfg.lane_width
        target_lane = self.target_lane.clone()
        target_lane[:, 0] = torch.where(reachable, candidate, self.target_lane[:, 0])
        self.target_lane = target_lane

    def _lane_change_policy(self, front, rear, table, idm) -> None:
        """``IDMVehicle.change_lane_policy`` for the active IDM vehicles that need it this
        tick, gathered into flat index sets (most vehicles need nothing most ticks)."""
        p, cfg = self.driver, self.config
        v, lanes = self.n_vehicles, cfg.lanes_count
        changing = self.lane != self.target_lane
        decide = idm & ~changing & (self.timer > p.lane_change_delay)
        rows = table.view(-1, table.shape[-1])
        lane_flat, target = self.lane.view(-1), self.target_lane.reshape(-1).clone()

        # An ongoing change is aborted when some vehicle ahead, not yet on the target lane but
        # merging into it, is within the desired gap.
        f, used = compact((idm & changing).view(-1))
        env = f // v
        speed = self.speed.view(-1)[f, None]
        gap = self.x[env] - self.x.view(-1)[f, None]
        dv = speed - self.speed[env] * torch.cos(self.heading[env] - self.heading.view(-1)[f, None])
        merging = (self.target_lane[env] == target[f, None]) & changing[env]
        abort = used & (merging & (gap > 0) & (gap < desired_gap(p, speed, dv))).any(1)
        target[f] = torch.where(abort, lane_flat[f], target[f])

        # Otherwise, once per ``lane_change_delay``: MOBIL on the left, then the right lane.
        f, used = compact(decide.view(-1))
        base, me = (f // v) * (v + 1), rows[(f // v) * (v + 1) + f % v]
        lane, delta, y = lane_flat[f], self.delta.view(-1)[f], self.y.view(-1)[f]
        front_f, rear_f = front.view(-1, lanes)[f], rear.view(-1, lanes)[f]
        old_pre = rows[base + front_f.gather(1, lane[:, None])[:, 0]]
        old_fol = rows[base + rear_f.gather(1, lane[:, None])[:, 0]]
        self_a = self._idm(me, old_pre, delta)
        old_following_a = self._idm(old_fol, me, delta)
        old_following_pred_a = self._idm(old_fol, old_pre, delta)
        new_target = target[f]
        for side in (-1, 1):
            candidate = lane + side
            lane_c = candidate.clamp(0, lanes - 1)
            new_pre = rows[base + front_f.gather(1, lane_c[:, None])[:, 0]]
            new_fol = rows[base + rear_f.gather(1, lane_c[:, None])[:, 0]]
            ok = mobil_gain(
                p,
                self_pred_a=self._idm(me, new_pre, delta),
                self_a=self_a,
                new_following_pred_a=self._idm(new_fol, me, delta),
                new_following_a=self._idm(new_fol, new_pre, delta),
                old_following_pred_a=old_following_pred_a,
                old_following_a=old_following_a,
            )
            reachable = (y - lane_c.to(torch.float32) * cfg.lane_width).abs() <= 2 * cfg.lane_width
            on_road = (candidate >= 0) & (candidate < lanes)
            new_target = torch.where(on_road & reachable & (me[:, _SPEED].abs() >= 1.0) & ok, lane_c, new_target)
        target[f] = torch.where(used, new_target, target[f])
        timer = self.timer.reshape(-1).clone()
        timer[f] = torch.where(used, 0.0, timer[f].double())
        self.timer = timer.view_as(self.timer)
        self.target_lane = target.view_as(self.target_lane)

    def _accelerations(self, front: torch.Tensor, table: torch.Tensor) -> torch.Tensor:
        """The longitudinal command of every vehicle now: the ego's speed controller, IDM
        towards the leader (and the target-lane leader while changing lanes) for the others,
        ``-v`` for crashed vehicles."""
        p, v = self.driver, self.n_vehicles
        self_row = table[:, :v]
        lead = gather_rows(table, front.gather(2, self.lane[..., None])[..., 0])
        accel = self._idm(self_row, lead, self.delta)
        target_lead = gather_rows(table, front.gather(2, self.target_lane[..., None])[..., 0])
        accel = torch.where(self.lane != self.target_lane,
                            torch.minimum(accel, self._idm(self_row, target_lead, self.delta)), accel)
        accel = accel.clamp(-p.acc_max, p.acc_max)
        ego = (self.target_speed - self.speed) / p.tau_acc
        accel = torch.where(self._is_ego, ego, accel)
        return torch.where(self.crashed, -self.speed, accel)

    def _idm(self, follower: torch.Tensor, leader: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        """IDM acceleration of ``follower`` rows behind ``leader`` rows (0 without follower)."""
        dv = follower[..., _SPEED] - leader[..., _SPEED] * (
            leader[..., _COS] * follower[..., _COS] + leader[..., _SIN] * follower[..., _SIN])
        a = idm_acceleration(self.driver, follower[..., _SPEED], follower[..., _TARGET_SPEED], delta,
                             leader[..., _X] - follower[..., _X], dv, leader[..., _EXISTS] > 0,
                             self.config.speed_limit)
        return torch.where(follower[..., _EXISTS] > 0, a, 0.0)

    def _recycle(self) -> None:
        """Re-spawns vehicles far behind the ego at the head of the traffic and vehicles far
        ahead behind its tail, as ``Vehicle.create_random`` places new vehicles."""
        rel = self.x - self.x[:, :1]
        behind = ~self._is_ego & (rel < -self.recycle_behind)
        ahead = ~self._is_ego & (rel > self.recycle_ahead)
        moved = behind | ahead
        u = counter_uniform(self._key, self._counter, self.n_vehicles * _DRAWS).view(
            self.batch_size, self.n_vehicles, _DRAWS)
        lane, speed, offset, delta = self._spawn_draws(u)
        inf = torch.tensor(float("inf"), device=self.device)
        head = torch.where(moved, -inf, self.x).amax(1, keepdim=True)
        tail = torch.where(moved, inf, self.x).amin(1, keepdim=True)
        x = torch.where(behind, head + torch.where(behind, offset, 0.0).cumsum(1),
                        tail - torch.where(ahead, offset, 0.0).cumsum(1))
        self._place(moved, x, lane, speed, speed, delta)
        self._sort()

    def _place(self, where: torch.Tensor, x, lane, speed, target_speed, delta) -> None:
        """Puts fresh vehicles (heading 0 on their lane centre, not crashed, the IDM timer of a
        new ``IDMVehicle``) into the slots where ``where`` (bool ``[N, V]``) is True."""
        y = lane.to(torch.float32) * self.config.lane_width
        new = {
            "x": x, "y": y, "speed": speed, "heading": torch.zeros_like(x), "target_speed": target_speed,
            "delta": delta, "timer": self._initial_timer(x, y), "lane": lane, "target_lane": lane,
            "crashed": torch.zeros_like(where), "impact_pending": torch.zeros_like(where),
            "impact_x": torch.zeros_like(x), "impact_y": torch.zeros_like(x),
        }
        for name, value in new.items():
            setattr(self, name, torch.where(where, value, getattr(self, name)))

    # ------------------------------------------------------------------ helpers
    def _spawn_draws(self, u: torch.Tensor):
        """``create_random`` + ``randomize_behavior`` from uniforms ``[N, V, 4]``: lane, speed,
        spacing to the foremost vehicle, IDM delta."""
        cfg, p = self.config, self.driver
        lane = (u[..., 0] * cfg.lanes_count).to(torch.int64).clamp(max=cfg.lanes_count - 1)
        lo, hi = cfg.other_speed_range
        speed = lo + (hi - lo) * u[..., 1]
        offset = (12.0 + speed) * self._spawn_factor / cfg.vehicles_density * (0.9 + 0.2 * u[..., 2])
        delta = p.delta_range[0] + (p.delta_range[1] - p.delta_range[0]) * u[..., 3]
        return lane, speed, offset, delta

    def _initial_timer(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """``IDMVehicle``'s initial lane-change timer ``(x + y) * pi mod delay``."""
        return torch.remainder((x.double() + y.double()) * math.pi, self.driver.lane_change_delay)

    def _speed_to_index(self, speed: torch.Tensor) -> torch.Tensor:
        """``MDPVehicle.speed_to_index``: the nearest allowed speed on a uniform grid."""
        ts = self._target_speeds
        if ts.numel() == 1:
            return torch.zeros_like(speed, dtype=torch.int64)
        span = float(self.config.target_speeds[-1] - self.config.target_speeds[0])
        index = torch.round((speed - ts[0]) / span * (ts.numel() - 1))
        return index.clamp(0, ts.numel() - 1).to(torch.int64)

    def _closest_lane(self, y: torch.Tensor) -> torch.Tensor:
        """The lane with the nearest centre (ties to the lower index, like ``argmin``)."""
        return torch.ceil(y / self.config.lane_width - 0.5).clamp(0, self.config.lanes_count - 1).to(torch.int64)

    def _sort(self) -> None:
        self._order = self.x.argsort(1)
        self._rank = inverse_permutation(self._order)

    def _neighbours(self, member: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.neighbour_search == "dense":
            return neighbours_dense(self.x, member)
        return neighbours_sorted(self._order, self._rank, member)

    def _on_lane(self) -> torch.Tensor:
        """bool ``[N, V, lanes]``: within highway-env's neighbour-search margin of lane ``k``."""
        return (self.y[..., None] - self._lane_centres).abs() <= self.config.lane_width / 2 + _LANE_MARGIN

    def _lane_neighbours(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Nearest vehicle ahead / behind on every lane, ``[N, V, lanes]`` (``V``: none)."""
        return self._neighbours(self._on_lane())

    def _kinematics(self) -> torch.Tensor:
        """``[N, V + 1, 6]``: x, speed, cos / sin heading, target speed, exists; row ``V`` is
        the "no vehicle" sentinel."""
        rows = torch.stack([self.x, self.speed, torch.cos(self.heading), torch.sin(self.heading),
                            self.target_speed, torch.ones_like(self.x)], -1)
        return torch.cat([rows, torch.zeros_like(rows[:, :1])], 1)

    def _check_batch(self, t: torch.Tensor, dtype: torch.dtype, name: str) -> torch.Tensor:
        t = torch.as_tensor(t, device=self.device)
        if t.shape != (self.batch_size,):
            raise ValueError(f"{name} must have shape ({self.batch_size},), got {tuple(t.shape)}")
        if dtype == torch.bool and t.dtype != torch.bool:
            raise ValueError(f"{name} must be a bool tensor, got {t.dtype}")
        if dtype == torch.int64:
            if t.is_floating_point() or t.dtype == torch.bool:
                raise ValueError(f"{name} must be an integer tensor, got {t.dtype}")
            t = t.to(torch.int64)
        return t


def _fill(frame: np.ndarray, x0: float, y0: float, x1: float, y1: float, colour: tuple[int, int, int]) -> None:
    """Paints the pixel rectangle ``[x0, x1) x [y0, y1)``, clipped to the frame."""
    h, w = frame.shape[:2]
    c0, c1 = max(int(round(x0)), 0), min(int(round(x1)), w)
    r0, r1 = max(int(round(y0)), 0), min(int(round(y1)), h)
    if c0 < c1 and r0 < r1:
        frame[r0:r1, c0:c1] = colour
