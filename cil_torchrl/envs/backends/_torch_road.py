"""Batched road queries on a straight multi-lane road: lane neighbours and collisions.

Vehicles are columns ``0 .. V-1`` of ``[N, V]`` tensors; index ``V`` is the sentinel "no
vehicle" throughout.

* :class:`LaneIndex` — for any vehicle and any lane, the nearest vehicle on that lane ahead
  and behind along the road, as highway-env's ``Road.neighbour_vehicles`` finds with one
  Python loop over all vehicles per query. Each simulation's vehicles are sorted by ``x``
  once; each lane of each simulation becomes one int64 bitmask over the sorted positions (bit
  ``p``: the ``p``-th vehicle from the back is on the lane), so a query is a few integer
  operations — clear the bits at or behind the querying vehicle, isolate the lowest remaining
  bit (``m & -m``), read its index from the float32 exponent. Building the masks is
  ``O(N V)``; a query is ``O(1)``; nothing loops over vehicles or simulations.
* :func:`collisions` — highway-env's separating-axis test (``utils.are_polygons_intersecting``)
  between rotated rectangles, with the one-tick look-ahead that produces an impact, on the
  ``window`` nearest vehicles in ``x`` order of each vehicle (a collision needs overlapping
  ``x`` extents, so only neighbours in sorted order can collide).
"""

from __future__ import annotations

import functools

import torch

__all__ = [
    "MAX_VEHICLES",
    "LaneIndex",
    "LaneQuery",
    "static_shapes",
    "take",
    "compact",
    "collisions",
]

#: Most vehicles per simulation a :class:`LaneIndex` supports: bits ``0 .. V-1`` of an int64
#: hold the vehicles, bit ``V`` a sentinel, bit 63 is the sign.
MAX_VEHICLES = 62
#: float32 exponent field: ``float(2**k)`` has the bits of ``(k + 127) << 23``.
_MANTISSA_BITS, _EXPONENT_BIAS = 23, 127


def static_shapes(t: torch.Tensor) -> bool:
    """Whether work on tensors like ``t`` keeps data-independent shapes (``nonzero_static``),
    so that it never waits for the device: everywhere but on the CPU."""
    return t.device.type != "cpu"


def compact(mask: torch.Tensor, budget: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat indices of the True entries of a 1-D mask, in increasing order.

    On CPU this is ``mask.nonzero()``. Off the CPU (:func:`static_shapes`) it is
    ``nonzero_static`` with ``budget`` slots (default ``len(mask) // 4 + 1``), which avoids a
    host synchronisation; unused slots hold index 0 and are flagged False in ``used``, and
    entries beyond the budget are left out (``budget=len(mask)`` keeps them all).

    Returns:
        ``(index, used)``: int64 and bool ``[M]``.
    """
    if static_shapes(mask):
        size = budget if budget is not None else mask.numel() // 4 + 1
        index = torch.nonzero_static(mask, size=size, fill_value=0)[:, 0]
        return index, torch.arange(size, device=mask.device) < mask.sum()
    index = mask.nonzero()[:, 0]
    return index, torch.ones_like(index, dtype=torch.bool)


def _sort(x: torch.Tensor, order: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """``x.sort(1)``, re-using ``order`` where it still sorts ``x`` (CPU only: it syncs)."""
    if order is None or static_shapes(x):
        return x.sort(1)
    xs = x.gather(1, order)
    stale = (xs[:, 1:] < xs[:, :-1]).any(1).nonzero()[:, 0]
    if stale.numel() == 0:
        return xs, order
    xs_stale, moved = xs[stale].sort(1)
    order = order.clone()
    order[stale] = order[stale].gather(1, moved)
    xs[stale] = xs_stale
    return xs, order


def take(flat: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``flat[index]`` for a 1-D ``flat`` and an int64 ``index`` of any shape (``index_select``,
    the fastest CPU gather of these)."""
    return flat.index_select(0, index.reshape(-1)).view(index.shape)


def _exponent_bits(mask: torch.Tensor) -> torch.Tensor:
    """``k + 127`` (int32) for the lowest set bit ``k`` of each nonzero int64 in ``[0, 2**62]``
    (exact: a power of two is a float32 with an all-zero mantissa)."""
    return (mask & -mask).to(torch.float32).view(torch.int32) >> _MANTISSA_BITS


class LaneIndex:
    """Nearest vehicle ahead / behind on a lane, for batches of queries.

    A vehicle is *on* lane ``k`` when its centre is within ``lane_width / 2 + margin`` of the
    lane centre ``k * lane_width`` (highway-env's ``on_lane(margin=1)`` in neighbour
    searches), so it can be on two lanes while changing. "Ahead" and "behind" follow the
    order by ``x``; exact ties in ``x`` break by that order. A vehicle is never its own
    neighbour.

    Args:
        x, y: float ``[N, V]`` vehicle positions, ``V <= MAX_VEHICLES``.
        lanes: number of lanes.
        lane_width: lane width (m), more than ``2 * margin``.
        margin: lateral margin beyond half a lane width (m).
        order: an earlier ``x`` order (e.g. of the previous physics tick): on the CPU only the
            simulations it no longer sorts are sorted again (a few per tick).

    Attributes:
        order: int64 ``[N, V]``, vehicle ids by increasing ``x``.
        xs: float ``[N, V]``, the sorted ``x``.
        rank: int64 ``[N, V]``, the sorted position of each vehicle (inverse of ``order``).

    Examples:
        >>> import torch
        >>> x = torch.tensor([[0.0, 10.0, 5.0, 20.0]])
        >>> y = torch.tensor([[0.0, 0.0, 4.0, 0.0]])  # vehicle 2 is on lane 1
        >>> road = LaneIndex(x, y, lanes=2, lane_width=4.0, margin=1.0)
        >>> every = road.query(torch.zeros(1, 1, dtype=torch.int64), road.rank)
        >>> lane0 = torch.zeros(1, 4, dtype=torch.int64)
        >>> every.ahead(lane0).tolist()  # on lane 0: 0 -> 1 -> 3; 4 = none
        [[1, 3, 1, 4]]
        >>> every.behind(lane0).tolist()
        [[4, 0, 0, 1]]
    """

    def __init__(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        *,
        lanes: int,
        lane_width: float,
        margin: float,
        order: torch.Tensor | None = None,
    ) -> None:
        n, v = x.shape
        if v > MAX_VEHICLES:
            raise ValueError(
                f"a LaneIndex holds at most {MAX_VEHICLES} vehicles per simulation, got {v}"
            )
        if lane_width <= 2 * margin:
            raise ValueError(f"lane_width must exceed 2 * margin = {2 * margin}, got {lane_width}")
        self.n_vehicles, self.lanes = v, lanes
        self.xs, self.order = _sort(x, order)
        positions = torch.arange(v, device=x.device).expand(n, v)
        self.rank = torch.empty_like(self.order).scatter_(1, self.order, positions)
        sentinel = torch.full((n, 1), v, dtype=torch.int64, device=x.device)
        self._order_pad = torch.cat([sentinel, self.order, sentinel], 1).view(-1)
        # A vehicle is on the lanes k in [lo, hi], hi - lo in {0, 1} as lane_width > 2 margin.
        # Mask column k + 1 holds lane k; columns 0 and lanes + 1 collect off-road memberships.
        reach = lane_width / 2 + margin
        first = (
            torch.ceil((y + (lane_width - reach)) / lane_width).clamp(0, lanes + 1).to(torch.int64)
        )  # lo + 1
        second = (
            torch.floor((y + (lane_width + reach)) / lane_width).clamp(0, lanes + 1).to(torch.int64)
        )  # hi + 1
        two = second - first  # 1 where the vehicle is on a second lane: add its bit there too
        self._one = torch.ones((), dtype=torch.int64, device=x.device)
        masks = []
        for bit in (
            self._one << self.rank,
            self._one << (v - 1 - self.rank),
        ):  # forward, reversed positions
            m = torch.full(
                (n, lanes + 2), 1 << v, dtype=torch.int64, device=x.device
            )  # sentinel bit v
            m.scatter_add_(1, first, bit).scatter_add_(1, second, bit * two)
            masks.append(m.view(-1))
        self._ahead_masks, self._behind_masks = masks

    def query(self, env: torch.Tensor, pos: torch.Tensor) -> LaneQuery:
        """Queries from the vehicles at sorted positions ``pos`` of simulations ``env``
        (broadcastable int64 tensors), to be asked about any lanes."""
        return LaneQuery(self, env, pos)


class LaneQuery:
    """Nearest vehicles on given lanes ahead of / behind fixed querying vehicles
    (:meth:`LaneIndex.query`); the per-vehicle work is done once for all lanes asked."""

    def __init__(self, index: LaneIndex, env: torch.Tensor, pos: torch.Tensor) -> None:
        self._index, self._env, self._pos = index, env, pos
        self._word = env * (index.lanes + 2) + 1  # + lane: the lane's mask

    @functools.cached_property
    def _ahead_keep_and_base(self) -> tuple[torch.Tensor, torch.Tensor]:
        keep = -(self._index._one << (self._pos + 1))  # bits (sorted positions) beyond pos
        return keep, self._env * (self._index.n_vehicles + 2) + (
            1 - _EXPONENT_BIAS
        )  # + k + 127 -> row + 1 + k

    @functools.cached_property
    def _behind_keep_and_base(self) -> tuple[torch.Tensor, torch.Tensor]:
        v = self._index.n_vehicles
        keep = -(self._index._one << (v - self._pos))  # reversed bits beyond pos
        return keep, self._env * (v + 2) + (v + _EXPONENT_BIAS)  # - (k + 127) -> row + v - k

    def ahead(self, lane: torch.Tensor) -> torch.Tensor:
        """The nearest vehicle on ``lane`` (in ``[0, lanes)``) ahead of each querying vehicle;
        ``V`` where there is none (the sentinel bit ``V`` is then the lowest one kept)."""
        keep, base = self._ahead_keep_and_base
        word = take(self._index._ahead_masks, self._word + lane)
        return take(self._index._order_pad, base + _exponent_bits(word & keep))

    def behind(self, lane: torch.Tensor) -> torch.Tensor:
        """The nearest vehicle on ``lane`` behind each querying vehicle; ``V`` where none."""
        keep, base = self._behind_keep_and_base
        word = take(self._index._behind_masks, self._word + lane)
        return take(self._index._order_pad, base - _exponent_bits(word & keep))


def _interval_distance(min_a, max_a, min_b, max_b):
    return torch.where(min_a < min_b, min_b - max_a, min_a - max_b)


def _separating_axis_test(a: torch.Tensor, b: torch.Tensor, length: float, width: float, dt: float):
    """highway-env's ``are_polygons_intersecting`` for rectangle pairs ``[M, 5]`` rows
    ``(x, y, cos h, sin h, speed)``: ``(intersecting, will_intersect, translation [M, 2])``.

    The axes are the four distinct edge normals, oriented as the first occurrence in
    highway-env's edge loop (``-dir_a, +perp_a, -dir_b, +perp_b``); coordinates are centred on
    ``a`` (interval distances are translation invariant).
    """
    hl, hw = length / 2, width / 2

    def frame(r):
        d = r[:, 2:4]
        return d, torch.stack([-d[:, 1], d[:, 0]], -1)

    (da, pa), (db, pb) = frame(a), frame(b)
    axes = torch.stack([-da, pa, -db, pb], 1)  # [M, 4, 2]

    def dot(u, w):
        return (u[:, None, :] * w).sum(-1)

    radius_a = hl * dot(da, axes).abs() + hw * dot(pa, axes).abs()
    radius_b = hl * dot(db, axes).abs() + hw * dot(pb, axes).abs()
    centre = dot(b[:, :2] - a[:, :2], axes)
    min_b, max_b = centre - radius_b, centre + radius_b
    intersecting = (_interval_distance(-radius_a, radius_a, min_b, max_b) <= 0).all(-1)
    vp = dot((a[:, 4:5] * da - b[:, 4:5] * db) * dt, axes)
    distance = _interval_distance(
        -radius_a + vp.clamp(max=0.0), radius_a + vp.clamp(min=0.0), min_b, max_b
    )
    will = (distance <= 0).all(-1)
    best = distance.abs().argmin(-1, keepdim=True)
    magnitude = distance.abs().gather(-1, best)
    axis = axes.gather(1, best[..., None].expand(-1, 1, 2))[:, 0]
    # Oriented so that it pushes ``a`` away from ``b``: (centre_a - centre_b) . axis > 0.
    sign = torch.where(centre.gather(-1, best) < 0, 1.0, -1.0)
    translation = torch.where(will[:, None], magnitude * sign * axis, torch.zeros_like(axis))
    return intersecting, will, translation


def collisions(
    road: LaneIndex,
    x: torch.Tensor,
    y: torch.Tensor,
    heading: torch.Tensor,
    speed: torch.Tensor,
    length: float,
    width: float,
    dt: float,
    window: int,
    margin: float = 0.5,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Separating-axis collision test of every vehicle against its ``window`` successors in
    ``x`` order.

    A cheap bounding-box test (boxes grown by their tick's displacement and ``margin``) selects
    the candidate pairs; the exact test runs on those only. For a pair ``(a, b)`` (``a`` the
    lower vehicle index, as in highway-env's loop) it reports whether the rectangles intersect
    now and whether they will within ``dt`` at constant velocity; in the latter case ``a``
    receives half the minimal separating translation and ``b`` the opposite (summed over pairs).

    Args:
        road: the :class:`LaneIndex` of the current positions (its ``x`` order).
        x, y, heading, speed: float ``[N, V]`` vehicle states.
        length, width: rectangle size (m).
        dt: look-ahead (s).
        window: how many successors in ``x`` order are tested.
        margin: inflation of the candidate boxes (m).

    Returns:
        ``(intersecting, will_intersect, impact_x, impact_y)``: bool ``[N, V]`` (vehicle is in
        an intersecting / will-intersect pair) and float ``[N, V]`` impact translations.

    Off the CPU the candidates are compacted with ``nonzero_static`` (no host
    synchronisation), keeping at most ``N * V`` of them — far more than physically possible.
    """
    n, v = x.shape
    window = min(window, v - 1)
    if window < 1:
        zeros_b = torch.zeros(n, v, dtype=torch.bool, device=x.device)
        return zeros_b, zeros_b, torch.zeros_like(x), torch.zeros_like(x)
    hl, hw = length / 2, width / 2
    c, s = torch.cos(heading), torch.sin(heading)
    ac, as_ = c.abs(), s.abs()
    reach_x = hl * ac + hw * as_ + (speed * dt * ac).abs() + margin / 2
    reach_y = hl * as_ + hw * ac + (speed * dt * as_).abs() + margin / 2
    order = road.order
    # [V, N] layout (sorted position first): the shifted slices below are contiguous.
    ys, rx, ry = (t.gather(1, order).t().contiguous() for t in (y, reach_x, reach_y))
    xs = road.xs.t().contiguous()
    x_lo, x_hi, y_lo, y_hi = xs - rx, xs + rx, ys - ry, ys + ry
    # Sorted neighbours p, p + 1 first; partners further up the order need three vehicles
    # within twice the largest reach, so only those (few) positions are tested further.
    near = (x_lo[1:] <= x_hi[:-1]) & (y_lo[1:] <= y_hi[:-1]) & (y_lo[:-1] <= y_hi[1:])
    found, used = compact(near.view(-1), budget=near.numel())
    pos, env, step = found // n, found % n, torch.ones_like(found)
    if window >= 2:
        crowded = ((xs[2:] - xs[:-2]) <= 2 * rx.max()).view(-1)
        start, start_used = compact(crowded, budget=crowded.numel())
        partner = start[:, None] + torch.arange(2, window + 1, device=x.device) * n  # [C, W - 1]
        ok = start_used[:, None] & (partner < v * n)
        partner = partner.clamp(max=v * n - 1)
        lo_x, hi_x, lo_y, hi_y = (t.view(-1) for t in (x_lo, x_hi, y_lo, y_hi))
        own = start[:, None]
        far = (
            ok
            & (take(lo_x, partner) <= take(hi_x, own))
            & (take(lo_y, partner) <= take(hi_y, own))
            & (take(lo_y, own) <= take(hi_y, partner))
        )
        found, far_used = compact(far.view(-1), budget=far.numel())
        first = take(start, found // (window - 1))
        pos = torch.cat([pos, first // n])
        env = torch.cat([env, first % n])
        step = torch.cat([step, found % (window - 1) + 2])
        used = torch.cat([used, far_used])
    if not static_shapes(x) and pos.numel() == 0:
        zeros_b = torch.zeros(n, v, dtype=torch.bool, device=x.device)
        return zeros_b, zeros_b, torch.zeros_like(x), torch.zeros_like(x)
    first = env * v + pos
    order_flat = order.view(-1)
    p_idx, q_idx = take(order_flat, first), take(order_flat, (first + step).clamp(max=n * v - 1))
    a_idx, b_idx = torch.minimum(p_idx, q_idx), torch.maximum(p_idx, q_idx)

    def rows(idx: torch.Tensor) -> torch.Tensor:
        flat = env * v + idx
        return torch.stack([take(t.view(-1), flat) for t in (x, y, c, s, speed)], -1)

    intersecting, will, translation = _separating_axis_test(
        rows(a_idx), rows(b_idx), length, width, dt
    )

    # Scatter the pair results onto both vehicles; unused slots land on a sentinel column.
    acc = torch.zeros(n * (v + 1), 4, dtype=x.dtype, device=x.device)
    flags = torch.stack([intersecting, will], -1).to(x.dtype)
    half = 0.5 * translation
    for idx, direction in ((a_idx, 1.0), (b_idx, -1.0)):
        values = torch.cat([flags, direction * half], -1)
        target = env * (v + 1) + torch.where(used, idx, v)
        acc.index_add_(0, target, values)
    acc = acc.view(n, v + 1, 4)[:, :v]
    return acc[..., 0] > 0, acc[..., 1] > 0, acc[..., 2], acc[..., 3]
