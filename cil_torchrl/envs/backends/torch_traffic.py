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

Neighbour queries (nearest vehicle ahead / behind on a lane, with highway-env's 1 m lane
margin) use one sort by ``x`` per tick and per-lane bitmasks over the sorted positions
(:class:`~cil_torchrl.envs.backends._torch_road.LaneIndex`); only the queries the models
make are answered (every vehicle's own and target lane; left, own and right lane for the few
vehicles taking a MOBIL decision this tick). Nothing loops over vehicles or simulations.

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
* **At most 61 other vehicles** per simulation (``MAX_VEHICLES``: a lane's membership is one
  int64 bitmask); highway-v0 uses 50.
* **Randomness** is counter-based per simulation (:mod:`._torch_rng`), so episodes do not
  reproduce highway-env's numpy streams, only their distributions.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
import torch
from tensordict import TensorDict

from cil_torchrl.envs.backends._torch_idm import (
    DriverParams,
    advance,
    desired_gap,
    idm_free_acceleration,
    idm_interaction,
    mobil_gain,
)
from cil_torchrl.envs.backends._torch_rng import counter_uniform, seed_key
from cil_torchrl.envs.backends._torch_road import MAX_VEHICLES, LaneIndex, collisions, compact, take
from cil_torchrl.envs.backends.base import META_ACTIONS, TrafficBackend, TrafficConfig

__all__ = ["TorchTrafficBackend", "DriverParams"]

LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(len(META_ACTIONS))
#: highway-env's ``on_lane(margin=1)`` in neighbour searches (m beyond half a lane width).
_LANE_MARGIN = 1.0
#: uniforms drawn per vehicle at each spawn: lane, speed, spacing, delta.
_DRAWS = 4

# Pixel layout of :meth:`TorchTrafficBackend.render`: highway-env's default viewer.
_SCREEN_W, _SCREEN_H, _SCALING, _CENTERING = 600, 150, 5.5, (0.3, 0.5)
_GRASS, _ROAD, _LINE = (100, 100, 100), (150, 150, 150), (255, 255, 255)
_EGO, _OTHER, _CRASHED = (50, 200, 0), (100, 200, 255), (255, 100, 100)
_STRIPE_LENGTH, _STRIPE_SPACING = 3.0, 5.0


@functools.cache
def _compiled(function):
    """``function`` compiled once per process by inductor (one graph per input shape)."""
    return torch.compile(function, dynamic=False, fullgraph=True)


class _Kinematics(NamedTuple):
    """Vehicle kinematics used by the IDM / MOBIL queries (any common shape): views of the
    rows of a ``[5, ...]`` table, so that one ``index_select`` looks up all five."""

    x: torch.Tensor
    speed: torch.Tensor
    cos: torch.Tensor
    sin: torch.Tensor
    target_speed: torch.Tensor

    @classmethod
    def of(cls, table: torch.Tensor) -> _Kinematics:
        return cls(*table.unbind(0))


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
        fused: run a tick's two whole-batch elementwise chains (:func:`._torch_idm.advance`
            and the IDM free-road term) as kernels compiled by ``torch.compile`` (inductor)
            instead of eager operations. The first
            step of a new ``N`` in a process compiles it (cached on disk for later processes);
            episodes agree with the eager path to float32 rounding (``docs/torch_backend.md``).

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
        fused: bool = False,
    ) -> None:
        super().__init__(batch_size, config, device)
        if config.vehicles_count + 1 > MAX_VEHICLES:
            raise ValueError(
                f"the torch backend simulates at most {MAX_VEHICLES - 1} other vehicles, "
                f"got vehicles_count={config.vehicles_count}"
            )
        if config.lane_width <= 2 * _LANE_MARGIN:
            raise ValueError(
                f"lane_width must exceed {2 * _LANE_MARGIN} m (twice the lane margin), got "
                f"{config.lane_width}"
            )
        if len(config.target_speeds) < 1 or list(config.target_speeds) != sorted(
            config.target_speeds
        ):
            raise ValueError(
                f"target_speeds must be a non-empty increasing sequence, got {config.target_speeds}"
            )
        if recycle_behind <= 0:
            raise ValueError(f"recycle_behind must be positive, got {recycle_behind}")
        self.driver = driver or DriverParams()
        # the two whole-batch elementwise chains of a tick; the rest gathers data-dependent sets
        self._advance, self._free_acceleration = (
            (_compiled(advance), _compiled(idm_free_acceleration))
            if fused
            else (advance, idm_free_acceleration)
        )
        self.dt = 1.0 / config.simulation_frequency
        self.ticks_per_step = config.simulation_frequency // config.policy_frequency
        self.n_vehicles = config.vehicles_count + 1
        self._spawn_factor = math.exp(-5.0 / 40.0 * config.lanes_count)
        mean_speed = sum(config.other_speed_range) / 2
        expected_length = (
            config.vehicles_count
            * (12.0 + mean_speed)
            * self._spawn_factor
            / config.vehicles_density
        )
        self.recycle_behind = float(recycle_behind)
        self.recycle_ahead = float(
            expected_length + recycle_behind if recycle_ahead is None else recycle_ahead
        )
        if self.recycle_ahead <= 0:
            raise ValueError(f"recycle_ahead must be positive, got {self.recycle_ahead}")
        self._target_speeds = torch.tensor(
            config.target_speeds, dtype=torch.float32, device=self.device
        )
        self._is_ego = torch.zeros(self.n_vehicles, dtype=torch.bool, device=self.device)
        self._is_ego[0] = True
        self._lanes = torch.arange(config.lanes_count, device=self.device)[None, :]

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
        self._road: LaneIndex | None = None
        self._batch = torch.arange(n, device=self.device)[:, None]
        self._sides = torch.tensor([[-1], [1]], device=self.device)
        self._index_road()
        self._has_reset = False

    # ------------------------------------------------------------------ public API
    def reset(self, mask: torch.Tensor, seeds: torch.Tensor) -> None:
        """Re-seeds and re-spawns the simulations where ``mask`` is True (others untouched)."""
        mask, seeds = (
            self._check_batch(mask, torch.bool, "mask"),
            self._check_batch(seeds, torch.int64, "seeds"),
        )
        cfg = self.config
        rows = mask.nonzero()[:, 0]  # only the simulations that restart draw and place traffic
        key = seed_key(seeds[rows])
        counter = torch.zeros_like(key)
        u = counter_uniform(key, counter, self.n_vehicles * _DRAWS).view(
            -1, self.n_vehicles, _DRAWS
        )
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
        self._place(rows, x, lane, speed, target_speed, delta)
        self.speed_index[rows], self._key[rows], self._counter[rows] = speed_index, key, counter
        self._has_reset = True
        self._index_road()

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
        n, v = self.batch_size, self.n_vehicles
        road, table = self._road, self._kinematics()
        kin = _Kinematics.of(table)  # flat [N * (V + 1)] rows
        ego = road.query(self._batch, road.rank[:, :1])
        front, rear = ego.ahead(self._lanes), ego.behind(self._lanes)  # [N, lanes]
        ego_lane = self.lane[:, 0]
        ego_front = front.gather(1, ego_lane[:, None])
        exists = ego_front[:, 0] < v
        ego_x = self.x[:, 0]
        x_pad, speed_pad = kin.x.view(n, v + 1), kin.speed.view(n, v + 1)
        front_x = x_pad.gather(1, ego_front)[:, 0]
        inf = torch.full_like(ego_x, float("inf"))
        accel_pad = torch.cat(
            [self._accelerations(table), torch.zeros(n, 1, device=self.device)], 1
        )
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
                "front_speed": torch.where(
                    exists,
                    speed_pad.gather(1, ego_front)[:, 0],
                    torch.full_like(ego_x, float("nan")),
                ),
                "front_accel": accel_pad.gather(1, ego_front)[:, 0],
                "lane_front_gap": torch.where(
                    front < v, x_pad.gather(1, front) - ego_x[:, None] - length, inf[:, None]
                ),
                "lane_rear_gap": torch.where(
                    rear < v, ego_x[:, None] - x_pad.gather(1, rear) - length, inf[:, None]
                ),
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
        one = torch.tensor([index], device=self.device)
        front_idx = int(
            self._road.query(one, self._road.rank[index, :1]).ahead(self.lane[index, :1])
        )
        origin_x = x[0] - _CENTERING[0] * _SCREEN_W / _SCALING
        origin_y = y[0] - _CENTERING[1] * _SCREEN_H / _SCALING

        def pix(px: float, py: float) -> tuple[float, float]:
            return (px - origin_x) * _SCALING, (py - origin_y) * _SCALING

        frame = np.empty((_SCREEN_H, _SCREEN_W, 3), dtype=np.uint8)
        frame[:] = _GRASS
        half = cfg.lane_width / 2
        _fill(
            frame,
            0,
            pix(0, -half)[1],
            _SCREEN_W,
            pix(0, (cfg.lanes_count - 1) * cfg.lane_width + half)[1],
            _ROAD,
        )
        for k in range(cfg.lanes_count + 1):
            line_y = pix(0, k * cfg.lane_width - half)[1]
            if k in (0, cfg.lanes_count):
                _fill(frame, 0, line_y - 1, _SCREEN_W, line_y + 1, _LINE)
                continue
            first = math.floor(origin_x / _STRIPE_SPACING) * _STRIPE_SPACING
            for s in np.arange(
                first, origin_x + _SCREEN_W / _SCALING + _STRIPE_SPACING, _STRIPE_SPACING
            ):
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
        table = self._kinematics()
        idm = ~self._is_ego & ~self.crashed
        self._lane_change_policy(table, idm)
        self.x, self.y, self.heading, self.speed, self.crashed, self.timer, self.lane = (
            self._advance(
                p,
                self.x,
                self.y,
                self.heading,
                self.speed,
                self._accelerations(table),
                self.target_lane,
                self.crashed,
                self.impact_x,
                self.impact_y,
                self.impact_pending,
                self.timer,
                dt=self.dt,
                length=cfg.vehicle_length,
                lane_width=cfg.lane_width,
                lanes=cfg.lanes_count,
            )
        )
        self._index_road()
        hit, will, impact_x, impact_y = collisions(
            self._road,
            self.x,
            self.y,
            self.heading,
            self.speed,
            cfg.vehicle_length,
            cfg.vehicle_width,
            self.dt,
            window=2 * cfg.lanes_count,
        )
        self.crashed = self.crashed | hit
        self.impact_pending, self.impact_x, self.impact_y = will, impact_x, impact_y

    def _apply_meta_action(self, action: torch.Tensor) -> None:
        """``MDPVehicle.act(meta_action)`` for the ego (column 0)."""
        cfg = self.config
        n_speeds = self._target_speeds.numel()
        current = self._speed_to_index(self.speed[:, 0])
        index = torch.where(
            action == FASTER,
            current + 1,
            torch.where(action == SLOWER, current - 1, self.speed_index),
        )
        self.speed_index = index.clamp(0, n_speeds - 1)
        target_speed = self.target_speed.clone()
        target_speed[:, 0] = torch.where(
            (action == FASTER) | (action == SLOWER),
            self._target_speeds[self.speed_index],
            self.target_speed[:, 0],
        )
        self.target_speed = target_speed
        shift = torch.where(action == LANE_LEFT, -1, torch.where(action == LANE_RIGHT, 1, 0))
        candidate = (self.target_lane[:, 0] + shift).clamp(0, cfg.lanes_count - 1)
        reachable = (
            self.y[:, 0] - candidate.to(torch.float32) * cfg.lane_width
        ).abs() <= 2 * cfg.lane_width
        target_lane = self.target_lane.clone()
        target_lane[:, 0] = torch.where(reachable, candidate, self.target_lane[:, 0])
        self.target_lane = target_lane

    def _lane_change_policy(self, table: torch.Tensor, idm: torch.Tensor) -> None:
        """``IDMVehicle.change_lane_policy`` for the active IDM vehicles that need it this
        tick, gathered into flat index sets (most vehicles need nothing most ticks)."""
        p, cfg, road = self.driver, self.config, self._road
        v, lanes = self.n_vehicles, cfg.lanes_count
        changing = self.lane != self.target_lane
        decide = idm & ~changing & (self.timer > p.lane_change_delay)
        lane_flat, target = self.lane.view(-1), self.target_lane.reshape(-1).clone()

        # An ongoing change is aborted when some vehicle ahead, not yet on the target lane but
        # merging into it, is within the desired gap.
        f, used = compact((idm & changing).view(-1))
        env = f // v

        def mine(t: torch.Tensor) -> torch.Tensor:  # [M, 1]: the changing vehicles' values
            return take(t.view(-1), f)[:, None]

        def theirs(t: torch.Tensor) -> torch.Tensor:  # [M, V]: every vehicle of their simulation
            return t.index_select(0, env)

        speed, my_target = mine(self.speed), take(target, f)
        gap = theirs(self.x) - mine(self.x)
        dv = speed - theirs(self.speed) * torch.cos(theirs(self.heading) - mine(self.heading))
        merging = (theirs(self.target_lane) == my_target[:, None]) & theirs(changing)
        abort = used & (merging & (gap > 0) & (gap < desired_gap(p, speed, dv))).any(1)
        target[f] = torch.where(abort, take(lane_flat, f), my_target)

        # Otherwise, once per ``lane_change_delay``: MOBIL on the left, then the right lane
        # (evaluated together, rows 0 and 1; the right one wins if both are worth it). Every
        # IDM evaluation of ``IDMVehicle.mobil`` uses the deciding vehicle's ``DELTA``.
        f, used = compact(decide.view(-1))
        env, me_id = f // v, f % v
        lane, delta, y = take(lane_flat, f), take(self.delta.view(-1), f), take(self.y.view(-1), f)
        me = self._vehicles(table, env, me_id)
        near = road.query(env, take(road.rank.view(-1), f))

        def acceleration(
            follower_ids: torch.Tensor, follower: _Kinematics, leader: _Kinematics
        ) -> torch.Tensor:
            a = idm_free_acceleration(
                p, follower.speed, follower.target_speed, delta, cfg.speed_limit
            )
            return torch.where(follower_ids < v, a - self._braking_behind(follower, leader), 0.0)

        free_me = idm_free_acceleration(p, me.speed, me.target_speed, delta, cfg.speed_limit)
        old_pre_ids = near.ahead(lane)
        self_a = free_me - self._braking(table, me, env, old_pre_ids)
        candidate = lane + self._sides  # [2, M]
        lane_c = candidate.clamp(0, lanes - 1)
        new_pre_ids, new_fol_ids = near.ahead(lane_c), near.behind(lane_c)
        new_fol = self._vehicles(table, env, new_fol_ids)
        new_following_pred_a = acceleration(new_fol_ids, new_fol, me)
        courtesy = 0.0
        if p.politeness != 0.0:  # otherwise the followers' gains do not count
            old_fol_ids = near.behind(lane)
            old_fol = self._vehicles(table, env, old_fol_ids)
            new_pre, old_pre = (
                self._vehicles(table, env, new_pre_ids),
                self._vehicles(table, env, old_pre_ids),
            )
            courtesy = (
                new_following_pred_a
                - acceleration(new_fol_ids, new_fol, new_pre)
                + acceleration(old_fol_ids, old_fol, old_pre)
                - acceleration(old_fol_ids, old_fol, me)
            )
        self_pred_a = free_me - self._braking(table, me, env, new_pre_ids)
        ok = mobil_gain(p, self_pred_a - self_a, new_following_pred_a, courtesy)
        reachable = (y - lane_c.to(torch.float32) * cfg.lane_width).abs() <= 2 * cfg.lane_width
        ok = ok & reachable & (candidate >= 0) & (candidate < lanes) & (me.speed.abs() >= 1.0)
        current = take(target, f)
        new_target = torch.where(ok[1], lane_c[1], torch.where(ok[0], lane_c[0], current))
        target[f] = torch.where(used, new_target, current)
        timer = self.timer.reshape(-1).clone()
        timer[f] = torch.where(used, 0.0, take(timer, f))
        self.timer = timer.view_as(self.timer)
        self.target_lane = target.view_as(self.target_lane)

    def _accelerations(self, table: torch.Tensor) -> torch.Tensor:
        """The longitudinal command of every vehicle now: the ego's speed controller, IDM
        towards the leader (and the target-lane leader while changing lanes) for the others,
        ``-v`` for crashed vehicles."""
        p, v, road = self.driver, self.n_vehicles, self._road
        me = _Kinematics.of(table.view(len(_Kinematics._fields), self.batch_size, v + 1)[..., :v])
        free = self._free_acceleration(
            p, self.speed, self.target_speed, self.delta, self.config.speed_limit
        )
        braking = self._braking(
            table, me, self._batch, road.query(self._batch, road.rank).ahead(self.lane)
        ).view(-1)
        # While changing lanes: the min of the IDM accelerations behind both leaders, i.e. the
        # free-road term minus the larger braking term.
        f, used = compact((self.lane != self.target_lane).view(-1), budget=braking.numel())
        env, before = f // v, take(braking, f)
        target_leader = road.query(env, take(road.rank.view(-1), f)).ahead(
            take(self.target_lane.view(-1), f)
        )
        target_braking = self._braking(table, self._vehicles(table, env, f % v), env, target_leader)
        braking = braking.index_put(
            (f,), torch.where(used, torch.maximum(before, target_braking), before)
        )
        braking = braking.view_as(free)
        accel = (free - braking).clamp(-p.acc_max, p.acc_max)
        ego = (self.target_speed - self.speed) / p.tau_acc
        accel = torch.where(self._is_ego, ego, accel)
        return torch.where(self.crashed, -self.speed, accel)

    def _braking(
        self,
        table: torch.Tensor,
        follower: _Kinematics,
        env: torch.Tensor,
        leader_ids: torch.Tensor,
    ) -> torch.Tensor:
        """IDM braking term of ``follower`` behind the vehicles ``leader_ids`` of simulations
        ``env`` (0 behind the sentinel ``V``, which is infinitely far ahead)."""
        return self._braking_behind(follower, self._vehicles(table, env, leader_ids))

    def _braking_behind(self, follower: _Kinematics, leader: _Kinematics) -> torch.Tensor:
        """IDM braking term of ``follower`` behind ``leader`` (closing speed projected on the
        follower's heading, as ``IDMVehicle.desired_gap``)."""
        dv = follower.speed - leader.speed * (leader.cos * follower.cos + leader.sin * follower.sin)
        return idm_interaction(self.driver, follower.speed, leader.x - follower.x, dv)

    def _vehicles(self, table: torch.Tensor, env: torch.Tensor, ids: torch.Tensor) -> _Kinematics:
        """The kinematics of vehicles ``ids`` of simulations ``env`` (the sentinel ``V``: at
        ``x = inf``, zeros otherwise) from this tick's table."""
        flat = env * (self.n_vehicles + 1) + ids
        return _Kinematics.of(
            table.index_select(1, flat.reshape(-1)).view(len(_Kinematics._fields), *flat.shape)
        )

    def _recycle(self) -> None:
        """Re-spawns vehicles far behind the ego at the head of the traffic and vehicles far
        ahead behind its tail, as ``Vehicle.create_random`` places new vehicles."""
        rel = self.x - self.x[:, :1]
        behind = ~self._is_ego & (rel < -self.recycle_behind)
        ahead = ~self._is_ego & (rel > self.recycle_ahead)
        moved = behind | ahead
        # Draws of the moved vehicles only (the same numbers as drawing every slot).
        n, v = self.batch_size, self.n_vehicles
        f, used = compact(moved.view(-1), budget=moved.numel())  # the ego (index 0) never moves
        env, slot = f // v, (f % v)[:, None] * _DRAWS + torch.arange(_DRAWS, device=self.device)
        draws = self._spawn_draws(counter_uniform(self._key[env], self._counter[env], slot))
        lane, speed, offset, delta = (
            torch.zeros(n * v, dtype=d.dtype, device=self.device)
            .index_put_((f,), torch.where(used, d, 0))
            .view(n, v)
            for d in draws
        )
        inf = torch.tensor(float("inf"), device=self.device)
        head = torch.where(moved, -inf, self.x).amax(1, keepdim=True)
        tail = torch.where(moved, inf, self.x).amin(1, keepdim=True)
        x = torch.where(
            behind,
            head + torch.where(behind, offset, 0.0).cumsum(1),
            tail - torch.where(ahead, offset, 0.0).cumsum(1),
        )
        self._place(moved, x, lane, speed, speed, delta)
        self._index_road()

    def _place(self, where: torch.Tensor, x, lane, speed, target_speed, delta) -> None:
        """Puts fresh vehicles (heading 0 on their lane centre, not crashed, the IDM timer of a
        new ``IDMVehicle``) into the slots ``where``: a bool ``[N, V]`` mask with ``[N, V]``
        values, or int64 simulation indices whose rows are replaced by ``[R, V]`` values."""
        y = lane.to(torch.float32) * self.config.lane_width
        no, zero = torch.zeros_like(x, dtype=torch.bool), torch.zeros_like(x)
        new = {
            "x": x,
            "y": y,
            "speed": speed,
            "heading": zero,
            "target_speed": target_speed,
            "delta": delta,
            "timer": self._initial_timer(x, y),
            "lane": lane,
            "target_lane": lane,
            "crashed": no,
            "impact_pending": no,
            "impact_x": zero,
            "impact_y": zero,
        }
        for name, value in new.items():
            if where.dtype == torch.bool:
                setattr(self, name, torch.where(where, value, getattr(self, name)))
            else:
                getattr(self, name)[where] = value

    # ------------------------------------------------------------------ helpers
    def _spawn_draws(self, u: torch.Tensor):
        """``create_random`` + ``randomize_behavior`` from uniforms ``[N, V, 4]``: lane, speed,
        spacing to the foremost vehicle, IDM delta."""
        cfg, p = self.config, self.driver
        lane = (u[..., 0] * cfg.lanes_count).to(torch.int64).clamp(max=cfg.lanes_count - 1)
        lo, hi = cfg.other_speed_range
        speed = lo + (hi - lo) * u[..., 1]
        offset = (
            (12.0 + speed) * self._spawn_factor / cfg.vehicles_density * (0.9 + 0.2 * u[..., 2])
        )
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

    def _index_road(self) -> None:
        """Re-sorts the vehicles and rebuilds the lane index after positions changed."""
        previous = None if self._road is None else self._road.order
        self._road = LaneIndex(
            self.x,
            self.y,
            lanes=self.config.lanes_count,
            lane_width=self.config.lane_width,
            margin=_LANE_MARGIN,
            order=previous,
        )

    def _kinematics(self) -> torch.Tensor:
        """This tick's kinematics table ``[5, N * (V + 1)]`` (rows: the fields of
        :class:`_Kinematics`), with a "no vehicle" entry ``V`` per simulation at ``x = inf`` (no
        IDM braking behind it) and zero otherwise."""
        n, v = self.batch_size, self.n_vehicles
        table = torch.empty(len(_Kinematics._fields), n, v + 1, device=self.device)
        for row, column in zip(
            table,
            (
                self.x,
                self.speed,
                torch.cos(self.heading),
                torch.sin(self.heading),
                self.target_speed,
            ),
            strict=True,
        ):
            row[:, :v] = column
        table[:, :, v] = 0.0
        table[0, :, v] = float("inf")
        return table.view(len(_Kinematics._fields), -1)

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


def _fill(
    frame: np.ndarray, x0: float, y0: float, x1: float, y1: float, colour: tuple[int, int, int]
) -> None:
    """Paints the pixel rectangle ``[x0, x1) x [y0, y1)``, clipped to the frame."""
    h, w = frame.shape[:2]
    c0, c1 = max(int(round(x0)), 0), min(int(round(x1)), w)
    r0, r1 = max(int(round(y0)), 0), min(int(round(y1)), h)
    if c0 < c1 and r0 < r1:
        frame[r0:r1, c0:c1] = colour
