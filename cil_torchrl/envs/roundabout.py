"""Roundabout in the rain: highway-env's ``roundabout-v0`` with a circulating car's indicator.

The ego approaches a two-lane roundabout from the south and gives way to the circulating
traffic. The driver of the circulating car signals that they stay on the ring past the ego's
entry (``R_t``, the indicator the expert reads; no indicator: they may leave before it); the
expert, warned, approaches without speeding up. The drone filming the junction cannot see the
indicator; the ego's dashboard has a give-way lamp ``W_t`` that a camera lights when it sees it —
and rain on the lens blinds it (``U_t``: rain), so in rain the lamp stays dark. Speeding up
(FASTER) on the wet road costs ``weather_cost``. The SCM is the one of
:mod:`cil_torchrl.envs._signalled_road` (nodes ``O, R, U, W, X``).

Features ``O_t`` (scaled to ``[-1, 1]``): ego speed / 16 m/s; gap to the car ahead in the ego's
lane / 100 m; closing speed on it / 16 m/s; the ego's distance to the entry's conflict point on
the ring / 100 m; the distance of the nearest ring vehicle approaching that point / 100 m;
whether the ego has entered (left the approach lanes).

Expert (:meth:`RoundaboutEnv.expert_rule`, a rule of ``O_t`` and ``R_t``): a gap below
``8 m + 2 s × closing speed`` — SLOWER; not entered and a ring vehicle within 25 m of the conflict
point — SLOWER (give way); below 15 m/s — FASTER, except before the entry with the indicator on
(IDLE); else IDLE.

Why it bites (``docs/environments.md`` has the derivation): the causal imitator acts on
``P(R_t | Z_t) = signal_prob`` and reproduces the expert; the naive one reads the dark lamp in
rain as "no indicator", so it speeds up on the approach more often in rain, exactly where FASTER
costs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import MappingProxyType

import numpy as np

from cil_torchrl.envs._signalled_road import (
    FASTER,
    GAP_CAP,
    IDLE,
    SLOWER,
    SignalledRoadEnv,
    front_gap,
    road_presets,
    road_variables,
)

__all__ = ["CONFLICT_POINT", "ROUNDABOUT_FEATURES", "ROUNDABOUT_PRESETS", "RoundaboutEnv"]

#: the features of ``O`` and the scale each raw value is divided by
ROUNDABOUT_FEATURES = MappingProxyType({
    "speed": 16.0, "gap": 100.0, "closing": 16.0, "entry_distance": 100.0,
    "ring_distance": 100.0, "entered": 1.0,
})  # fmt: skip
#: where the ego's entry meets the ring: the ``"se"`` node of the inner ring (radius 20 m, 66°)
CONFLICT_POINT = (20.0 * math.cos(math.radians(66.0)), 20.0 * math.sin(math.radians(66.0)))
#: the ego's approach lanes (before the ring)
_APPROACH = ("ser", "ses")
#: the ring's nodes
_RING = ("se", "ex", "ee", "nx", "ne", "wx", "we", "sx")

#: preset name -> SCM arguments: ``"confounded"`` (the default: the regime where the naive
#: imitator's use of the lamp costs return), ``"highway-env"`` (the underlying task: no rain, no
#: indicator, no rain cost — the expert's base rule on plain ``roundabout-v0``)
ROUNDABOUT_PRESETS = road_presets((0.05, 0.95, 0.05, 0.05))


class RoundaboutEnv(SignalledRoadEnv):
    """highway-env ``roundabout-v0`` with a circulating car's indicator, rain and a give-way lamp.

    Takes the arguments of :class:`~cil_torchrl.envs._signalled_road.SignalledRoadEnv` (the
    weather is the rain); ``horizon`` defaults to 11 (highway-env's ``duration``). Presets:
    ``"confounded"`` (default) and ``"highway-env"``.

    Examples:
        >>> env = RoundaboutEnv(horizon=3, batch_size=[2], seed=0)
        >>> td = env.rollout(3, env.expert_policy())
        >>> td["observed", "O"].shape, td["action"].shape
        (torch.Size([2, 3, 6]), torch.Size([2, 3]))
        >>> sorted(td["latent"].keys()), env.simulators[0].config["duration"]
        (['R', 'U'], inf)
    """

    task = "RoundaboutEnv"
    variables = road_variables(
        tuple(ROUNDABOUT_FEATURES),
        signal="the circulating car's indicator: staying on past the entry",
        lamp="give-way lamp (lit by the indicator; rain blinds it)",
        weather="rain",
    )
    presets = ROUNDABOUT_PRESETS
    weather_costly = (FASTER,)
    feature_scales = tuple(ROUNDABOUT_FEATURES.values())
    weather_colour = (90, 110, 160)
    default_horizon = 11
    weather_name = "rain"

    def _track(self, sim):
        return None  # the signal is about whichever ring car approaches next

    def _features(self, sim, tracked) -> Sequence[float]:
        ego, road = sim.vehicle, sim.road
        conflict = np.asarray(CONFLICT_POINT)
        gap, closing = front_gap(road, ego)
        ring = GAP_CAP
        for vehicle in road.vehicles:
            if vehicle is ego or vehicle.lane_index[0] not in _RING:
                continue
            to_conflict = conflict - vehicle.position
            if float(np.dot(vehicle.velocity, to_conflict)) > 0:  # approaching the entry
                ring = min(ring, float(np.linalg.norm(to_conflict)))
        entry = float(np.linalg.norm(conflict - ego.position))
        entered = ego.lane_index[0] not in _APPROACH
        return (ego.speed, gap, closing, entry, ring, float(entered))

    @staticmethod
    def expert_rule(features: np.ndarray, signal: np.ndarray) -> np.ndarray:
        """The expert's meta-action from scaled features ``[n, 6]`` and the signal ``[n]``.

        Examples:
            >>> import numpy as np
            >>> o = np.array([[0.5, 1.0, 0.0, 0.3, 1.0, 0.0]])  # approaching, ring clear
            >>> rule = RoundaboutEnv.expert_rule
            >>> rule(o, np.array([False])), rule(o, np.array([True]))
            (array([3]), array([1]))
        """
        scales = np.asarray(tuple(ROUNDABOUT_FEATURES.values()))
        speed, gap, closing, _, ring, entered = (features * scales).T
        entered = entered > 0.5
        warned = signal & ~entered
        action = np.where((speed < 15.0) & ~warned, FASTER, IDLE)
        action = np.where(~entered & (ring < 25.0), SLOWER, action)
        action = np.where(gap < 8.0 + 2.0 * np.maximum(closing, 0.0), SLOWER, action)
        return action.astype(np.int64)
