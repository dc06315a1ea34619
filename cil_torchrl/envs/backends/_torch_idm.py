"""Vehicle models of highway-env 1.12.1 as batched tensor functions.

* :func:`idm_free_acceleration` and :func:`idm_interaction` — the Intelligent Driver Model of
  ``IDMVehicle.acceleration``: the free-road term ``a (1 - (v / v0)^delta)`` minus, behind a
  leader, the interaction term ``a (d* / d)^2`` with ``d* = d0 + v T + v dv / (2 sqrt(a b))``
  and ``d`` the centre distance (split, so that one follower's free-road term serves several
  candidate leaders);
* :func:`mobil_gain` — the MOBIL incentive and safety criteria of ``IDMVehicle.mobil``;
* :func:`steering_control` — ``ControlledVehicle.steering_control``: lateral position
  → lateral speed → heading → heading rate → steering angle, proportional gains;
* :func:`bicycle_step` — ``Vehicle.step``: the kinematic bicycle model, Euler-integrated;
* :func:`advance` — a physics tick's elementwise tail (steering, ``clip_actions``, the bicycle
  step, pending impacts, the lane-change timer, the closest lane): one pure function of
  ``[N, V]`` tensors, so that ``torch.compile`` can fuse it into one loop.

All functions are elementwise over arbitrary batch shapes; none allocates state.
"""

from __future__ import annotations

import dataclasses
import math

import torch

__all__ = [
    "DriverParams",
    "not_zero",
    "idm_free_acceleration",
    "idm_interaction",
    "desired_gap",
    "mobil_gain",
    "steering_control",
    "bicycle_step",
    "advance",
]

#: highway-env's ``utils.not_zero`` threshold.
_EPS = 1e-2


@dataclasses.dataclass(frozen=True)
class DriverParams:
    """Constants of highway-env's ``IDMVehicle`` / ``ControlledVehicle`` (1.12.1 defaults).

    Attributes:
        comfort_acc_max: IDM maximal comfortable acceleration ``a`` (m/s^2).
        comfort_acc_min: IDM comfortable deceleration ``-b`` (m/s^2).
        acc_max: hard clip of IDM accelerations (m/s^2).
        distance_wanted: IDM jam distance ``d0`` between centres (m): 5 m + a vehicle length.
        time_wanted: IDM time headway ``T`` (s).
        delta_range: range of the randomised IDM exponent ``delta``.
        politeness: MOBIL politeness factor.
        lane_change_min_acc_gain: MOBIL incentive threshold (m/s^2).
        lane_change_max_braking_imposed: MOBIL safety threshold (m/s^2).
        lane_change_delay: seconds between two MOBIL decisions.
        tau_acc: speed-controller time constant (s): ``KP_A = 1 / tau_acc``.
        tau_heading: heading-controller time constant (s).
        tau_lateral: lateral-position-controller time constant (s).
        max_steering_angle: steering clip (rad).
        max_speed: kinematic speed clip (m/s), ``Vehicle.MAX_SPEED``.

    Examples:
        >>> DriverParams().distance_wanted
        10.0
    """

    comfort_acc_max: float = 3.0
    comfort_acc_min: float = -5.0
    acc_max: float = 6.0
    distance_wanted: float = 10.0
    time_wanted: float = 1.5
    delta_range: tuple[float, float] = (3.5, 4.5)
    politeness: float = 0.0
    lane_change_min_acc_gain: float = 0.2
    lane_change_max_braking_imposed: float = 2.0
    lane_change_delay: float = 1.0
    tau_acc: float = 0.6
    tau_heading: float = 0.2
    tau_lateral: float = 0.6
    max_steering_angle: float = math.pi / 3
    max_speed: float = 40.0

    def __post_init__(self) -> None:
        if self.comfort_acc_max <= 0 or self.comfort_acc_min >= 0:
            raise ValueError("need comfort_acc_max > 0 > comfort_acc_min")
        if not 0 < self.delta_range[0] <= self.delta_range[1]:
            raise ValueError(
                f"delta_range must be an increasing positive pair, got {self.delta_range}"
            )
        if min(self.tau_acc, self.tau_heading, self.tau_lateral, self.lane_change_delay) <= 0:
            raise ValueError("time constants and lane_change_delay must be positive")


def not_zero(x: torch.Tensor, eps: float = _EPS) -> torch.Tensor:
    """highway-env's ``utils.not_zero``: values within ``eps`` of 0 become ``±eps``."""
    return torch.where(x.abs() > eps, x, torch.where(x >= 0, eps, -eps))


def desired_gap(p: DriverParams, speed: torch.Tensor, dv: torch.Tensor) -> torch.Tensor:
    """IDM desired centre distance ``d0 + v T + v dv / (2 sqrt(a b))``; ``dv`` is the
    projected closing speed (follower minus leader)."""
    ab = -p.comfort_acc_max * p.comfort_acc_min
    return p.distance_wanted + speed * p.time_wanted + speed * dv / (2.0 * math.sqrt(ab))


def idm_free_acceleration(
    p: DriverParams,
    speed: torch.Tensor,
    target_speed: torch.Tensor,
    delta: torch.Tensor,
    speed_limit: float,
) -> torch.Tensor:
    """The free-road term ``a (1 - (v / v0)^delta)`` of ``IDMVehicle.acceleration``.

    Args:
        p: driver constants.
        speed: follower speed.
        target_speed: follower target speed ``v0`` (clipped to ``[0, speed_limit]`` as on a
            lane with a speed limit, and away from 0 by ``not_zero``).
        delta: the velocity exponent (highway-env uses the *deciding* vehicle's ``DELTA``).
        speed_limit: the lane speed limit.

    Examples:
        >>> import torch
        >>> t = torch.tensor
        >>> float(idm_free_acceleration(DriverParams(), t([25.0]), t([25.0]), t([4.0]), 30.0))
        0.0
    """
    v0 = target_speed.clamp(min=_EPS, max=speed_limit)
    # (v / v0)^delta as exp(delta log(v / v0)) in float64: float32 transcendentals differ in
    # the last bit between vectorised and scalar kernels (so between batch sizes); rounded to
    # float32 from float64 they do not.
    ratio = (speed.clamp(min=0.0) / v0).double()
    ratio_pow = torch.exp(delta.double() * torch.log(ratio)).to(speed.dtype)
    return p.comfort_acc_max * (1.0 - ratio_pow)


def idm_interaction(
    p: DriverParams, speed: torch.Tensor, gap: torch.Tensor, dv: torch.Tensor
) -> torch.Tensor:
    """The braking term ``a (d* / d)^2`` of ``IDMVehicle.acceleration`` behind a leader.

    Args:
        p: driver constants.
        speed: follower speed.
        gap: leader minus follower longitudinal centre position ``d >= 0`` (kept away from 0
            as by ``not_zero``).
        dv: projected closing speed ``(v_f - v_l) . dir_f``.

    Returns:
        The non-negative braking term; the IDM acceleration is the free-road term minus it.

    Examples:
        >>> import torch
        >>> t = torch.tensor
        >>> float(idm_interaction(DriverParams(), t([0.0]), t([20.0]), t([0.0])))  # d* = 10 m
        0.75
    """
    return p.comfort_acc_max * torch.square(desired_gap(p, speed, dv) / gap.clamp(min=_EPS))


def mobil_gain(
    p: DriverParams,
    self_gain: torch.Tensor,
    new_following_pred_a: torch.Tensor,
    courtesy: torch.Tensor | float,
) -> torch.Tensor:
    """Whether MOBIL recommends the lane change (``IDMVehicle.mobil`` without a route).

    Args:
        p: driver constants.
        self_gain: the deciding vehicle's acceleration on the new lane minus on its lane.
        new_following_pred_a: the new follower's acceleration behind the deciding vehicle.
        courtesy: the followers' gains, ``new_following_pred_a - new_following_a +
            old_following_pred_a - old_following_a`` (may be 0 when ``politeness`` is 0).

    Safe if the new follower brakes less than ``lane_change_max_braking_imposed``; worth it if
    ``self_gain + politeness * courtesy`` reaches ``lane_change_min_acc_gain``.
    """
    safe = new_following_pred_a >= -p.lane_change_max_braking_imposed
    return safe & (self_gain + p.politeness * courtesy >= p.lane_change_min_acc_gain)


def steering_control(
    p: DriverParams,
    lateral: torch.Tensor,
    heading: torch.Tensor,
    speed: torch.Tensor,
    length: float,
) -> torch.Tensor:
    """Steering angle that brings a vehicle onto its target lane centre.

    Args:
        p: driver constants.
        lateral: lateral offset from the target lane centre (m).
        heading: vehicle heading (rad); straight lanes have heading 0.
        speed: vehicle speed (m/s).
        length: vehicle length (m).

    Returns:
        The steering angle, clipped to ``±max_steering_angle``.
    """
    speed_nz = not_zero(speed)
    lateral_speed_command = -lateral / p.tau_lateral
    heading_command = torch.asin((lateral_speed_command / speed_nz).clamp(-1.0, 1.0))
    heading_ref = heading_command.clamp(-math.pi / 4, math.pi / 4)
    heading_error = torch.remainder(heading_ref - heading + math.pi, 2 * math.pi) - math.pi
    heading_rate_command = heading_error / p.tau_heading
    slip_angle = torch.asin((length / 2 / speed_nz * heading_rate_command).clamp(-1.0, 1.0))
    # atan(2 tan(slip)), written so that slip = ±pi/2 in float32 keeps its sign; float64 for
    # the same batch-size independence as in :func:`idm_free_acceleration`.
    slip = slip_angle.double()
    steering = torch.atan2(2 * torch.sin(slip), torch.cos(slip).abs()).to(slip_angle.dtype)
    return steering.clamp(-p.max_steering_angle, p.max_steering_angle)


def bicycle_step(
    x: torch.Tensor,
    y: torch.Tensor,
    heading: torch.Tensor,
    speed: torch.Tensor,
    steering: torch.Tensor,
    acceleration: torch.Tensor,
    dt: float,
    length: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """One Euler step of the kinematic bicycle model (``Vehicle.step``).

    Returns:
        The new ``(x, y, heading, speed)``.

    Examples:
        >>> import torch
        >>> z = torch.zeros(1)
        >>> x, y, h, v = bicycle_step(z, z, z, torch.full((1,), 10.0), z, torch.ones(1), 0.1, 5.0)
        >>> float(x), float(v)
        (1.0, 10.100000381469727)
    """
    beta = torch.atan(0.5 * torch.tan(steering))
    x = x + speed * torch.cos(heading + beta) * dt
    y = y + speed * torch.sin(heading + beta) * dt
    heading = heading + speed * torch.sin(beta) / (length / 2) * dt
    speed = speed + acceleration * dt
    return x, y, heading, speed


def advance(
    p: DriverParams,
    x: torch.Tensor,
    y: torch.Tensor,
    heading: torch.Tensor,
    speed: torch.Tensor,
    acceleration: torch.Tensor,
    target_lane: torch.Tensor,
    crashed: torch.Tensor,
    impact_x: torch.Tensor,
    impact_y: torch.Tensor,
    impact_pending: torch.Tensor,
    timer: torch.Tensor,
    *,
    dt: float,
    length: float,
    lane_width: float,
    lanes: int,
) -> tuple[torch.Tensor, ...]:
    """A physics tick's elementwise tail, from the commands to the moved vehicles.

    :func:`steering_control` towards the centre of ``target_lane``,
    ``Vehicle.clip_actions`` (a crashed vehicle steers 0; the speed stays within
    ``±max_speed``), :func:`bicycle_step`, then the pending impacts (added to the position,
    the vehicle marked crashed), the lane-change timer advanced by ``dt`` and the lane with
    the nearest centre (ties to the lower index, like ``argmin``).

    Args:
        p: driver constants.
        x, y, heading, speed: float32 vehicle states.
        acceleration: the longitudinal command (already ``-v`` for crashed vehicles).
        target_lane: int64 target lane index.
        crashed, impact_pending: bool; impact_x, impact_y: the pending impact (0 elsewhere).
        timer: float64 lane-change timer.
        dt, length: tick (s) and vehicle length (m).
        lane_width, lanes: the road.

    Returns:
        The new ``(x, y, heading, speed, crashed, timer, lane)``.

    Examples:
        >>> import torch
        >>> z, f = torch.zeros(1), torch.zeros(1, dtype=torch.bool)
        >>> lane = torch.zeros(1, dtype=torch.int64)
        >>> out = advance(
        ...     DriverParams(),
        ...     z,
        ...     z,
        ...     z,
        ...     torch.full((1,), 10.0),
        ...     z,
        ...     lane,
        ...     f,
        ...     z,
        ...     z,
        ...     f,
        ...     z.double(),
        ...     dt=0.1,
        ...     length=5.0,
        ...     lane_width=4.0,
        ...     lanes=3,
        ... )
        >>> float(out[0]), out[4].item(), float(out[5]), int(out[6])
        (1.0, False, 0.1, 0)
    """
    lateral = y - target_lane.to(y.dtype) * lane_width
    steering = steering_control(p, lateral, heading, speed, length)
    steering = steering.masked_fill(crashed, 0.0)
    acceleration = torch.where(
        speed > p.max_speed, torch.minimum(acceleration, p.max_speed - speed), acceleration
    )
    acceleration = torch.where(
        speed < -p.max_speed, torch.maximum(acceleration, -p.max_speed - speed), acceleration
    )
    x, y, heading, speed = bicycle_step(x, y, heading, speed, steering, acceleration, dt, length)
    y = y + impact_y  # impacts are 0 but where pending
    lane = torch.ceil(y / lane_width - 0.5).clamp(0, lanes - 1).to(torch.int64)
    return x + impact_x, y, heading, speed, crashed | impact_pending, timer + dt, lane
