"""Merge in the glare: highway-env's ``merge-v0`` with a merging driver's signal and sun glare.

The ego drives a two-lane highway past an on-ramp. The driver on the ramp signals "let me in"
(``R_t``); the expert sees it and, courteous, moves over to the left lane while the merging car
is still on the ramp beside or ahead of it. The drone filming the road cannot see the signal;
the ego's dashboard has a merge-assist lamp ``W_t`` that a camera lights when it sees the
signal — and that low sun glare floods too (``U_t``: glare). In glare the side mirror is
blinded, so a lane change is a near-miss that costs ``weather_cost``. The SCM is the one of
:mod:`cil_torchrl.envs._signalled_road` (nodes ``O, R, U, W, X``).

Features ``O_t`` (scaled to ``[-1, 1]``): ego speed / 30 m/s; gap to the car ahead in the ego's
lane / 100 m (the merging car counts as ahead once it is on the ramp in front of an ego in the
right lane); closing speed on it / 30 m/s; the merging car's longitudinal offset / 100 m; whether
it is still on the ramp; the ego's lane / 2 (0 left, 0.5 right, 1 the merge lane); whether the
neighbouring lane (left of the right lane, right of the left lane) is open (15 m front and rear).

Expert (:meth:`MergeEnv.expert_rule`, a rule of ``O_t`` and ``R_t``): blocked (gap below
``10 m + 2 s × closing speed + 0.5 s × speed``) — change to the open neighbouring lane, else
SLOWER; signalled, in the right lane, the merging car on the ramp and not 10 m behind, the left
lane open — LANE_LEFT (yield); in the left lane with the merging car done and the right lane
open — LANE_RIGHT; a gap over 50 m below 29 m/s — FASTER; else IDLE.

Why it bites (``docs/environments.md`` has the derivation): the causal imitator yields with
``P(R_t | Z_t) = signal_prob`` and reproduces the expert; the naive one reads the lamp, which in
glare is lit whatever the merging driver did, so it yields — changes lanes — more often in
glare, exactly where a lane change costs.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import MappingProxyType

import numpy as np

from cil_torchrl.envs._signalled_road import (
    FASTER,
    GAP_CAP,
    IDLE,
    LANE_LEFT,
    LANE_RIGHT,
    SLOWER,
    SignalledRoadEnv,
    front_gap,
    road_presets,
    road_variables,
)

__all__ = ["MERGE_PRESETS", "MERGE_FEATURES", "MergeEnv"]

#: the features of ``O`` and the scale each raw value is divided by
MERGE_FEATURES = MappingProxyType({
    "speed": 30.0, "gap": 100.0, "closing": 30.0, "merger_offset": 100.0, "merger_on_ramp": 1.0,
    "lane": 2.0, "side_open": 1.0,
})  # fmt: skip
#: free room (m) in front of and behind the ego on a lane it may change to
SIDE_ROOM = 15.0
#: the merging car's ramp lanes
_RAMP = (("j", "k", 0), ("k", "b", 0), ("b", "c", 2))

#: preset name -> SCM arguments: ``"confounded"`` (the default: the regime where the naive
#: imitator's use of the lamp costs return), ``"highway-env"`` (the underlying task: no glare, no
#: signal, no glare cost — the expert's base rule on plain ``merge-v0``)
MERGE_PRESETS = road_presets((0.95, 0.95, 0.95, 0.05))


def _side_room(road, ego, lane: int) -> float:
    """The smaller of the front and rear gaps (m) on lane ``lane`` of the ego's road segment
    (``0`` when the segment has no such lane)."""
    start, end, _ = ego.lane_index
    if not 0 <= lane < len(road.network.graph[start][end]):
        return 0.0
    front, rear = road.neighbour_vehicles(ego, (start, end, lane))
    ahead = GAP_CAP if front is None else front.position[0] - ego.position[0] - ego.LENGTH
    behind = GAP_CAP if rear is None else ego.position[0] - rear.position[0] - ego.LENGTH
    return min(ahead, behind)


class MergeEnv(SignalledRoadEnv):
    """highway-env ``merge-v0`` with a merging driver's signal, sun glare and a merge-assist lamp.

    Takes the arguments of :class:`~cil_torchrl.envs._signalled_road.SignalledRoadEnv` (the
    weather is the glare); ``horizon`` defaults to 20 (the ego passes the ramp, which ends the
    episode, in about 13 decisions). Presets: ``"confounded"`` (default) and ``"highway-env"``.

    Examples:
        >>> env = MergeEnv(horizon=3, batch_size=[2], seed=0)
        >>> td = env.rollout(3, env.expert_policy())
        >>> td["observed", "O"].shape, td["action"].shape, td["next", "reward"].shape
        (torch.Size([2, 3, 7]), torch.Size([2, 3]), torch.Size([2, 3, 1]))
        >>> sorted(td["observed"].keys()), sorted(td["latent"].keys())
        (['O', 'W'], ['R', 'U'])
    """

    task = "MergeEnv"
    variables = road_variables(
        tuple(MERGE_FEATURES),
        signal="the merging driver's signal to be let in",
        lamp="merge-assist lamp (lit by the signal; glare floods it)",
        weather="sun glare",
    )
    presets = MERGE_PRESETS
    weather_costly = (LANE_LEFT, LANE_RIGHT)
    feature_scales = tuple(MERGE_FEATURES.values())
    weather_colour = (255, 250, 205)
    default_horizon = 20
    weather_name = "glare"

    def _track(self, sim):
        return next(v for v in sim.road.vehicles if v.lane_index == _RAMP[0])

    def _features(self, sim, merger) -> Sequence[float]:
        ego, road = sim.vehicle, sim.road
        lane = ego.lane_index[2]
        gap, closing = front_gap(road, ego)
        on_ramp = merger.lane_index in _RAMP
        offset = float(merger.position[0] - ego.position[0])
        if on_ramp and lane == 1 and offset > 0:  # it will cut in ahead
            merger_gap = offset - ego.LENGTH
            if merger_gap < gap:
                gap, closing = merger_gap, float(ego.speed - merger.speed)
        side = _side_room(road, ego, lane - 1 if lane >= 1 else 1)
        return (ego.speed, gap, closing, offset, float(on_ramp), lane, float(side > SIDE_ROOM))

    @staticmethod
    def expert_rule(features: np.ndarray, signal: np.ndarray) -> np.ndarray:
        """The expert's meta-action from scaled features ``[n, 7]`` and the signal ``[n]``.

        Examples:
            >>> import numpy as np
            >>> o = np.array([[1.0, 1.0, 0.0, 0.2, 1.0, 0.5, 1.0]])  # merger ahead on the ramp
            >>> rule = MergeEnv.expert_rule
            >>> rule(o, np.array([False])), rule(o, np.array([True]))
            (array([1]), array([0]))
        """
        scales = np.asarray(tuple(MERGE_FEATURES.values()))
        speed, gap, closing, offset, ramp, lane, side = (features * scales).T
        ramp, side, right = ramp > 0.5, side > 0.5, lane > 0.5
        blocked = gap < 10.0 + 2.0 * np.maximum(closing, 0.0) + 0.5 * speed
        merging = ramp & (offset > -10.0)
        action = np.where((gap > 50.0) & (speed < 29.0), FASTER, IDLE)
        action = np.where(~right & side & ~merging, LANE_RIGHT, action)
        action = np.where(signal & merging & right & side, LANE_LEFT, action)
        dodge = np.where(right, LANE_LEFT, LANE_RIGHT)
        action = np.where(blocked, np.where(side, dodge, SLOWER), action)
        return action.astype(np.int64)
