"""Batched road queries on a straight multi-lane road: neighbours and collisions.

Vehicles are columns ``0 .. V-1`` of ``[N, V]`` tensors; index ``V`` is the sentinel "no
vehicle" throughout.

* :func:`neighbours_sorted` / :func:`neighbours_dense` — for every vehicle ``i`` and every
  group ``k`` of a membership mask ``[N, V, K]`` (e.g. "on lane k"), the nearest member ahead
  and behind along the road, as highway-env's ``Road.neighbour_vehicles`` does with one
  Python loop per query. The sorted variant orders each simulation by ``x`` once
  (``O(N V log V)``) and scans each group with a cumulative min / max (``O(N V K)``); the dense
  variant takes masked minima over all pairs (``O(N V^2 K)``). They agree except on exact ties
  in ``x``.
* :func:`collisions` — highway-env's separating-axis test (``utils.are_polygons_intersecting``)
  between rotated rectangles, with the one-tick look-ahead that produces an impact, on the
  ``window`` nearest vehicles in ``x`` order of each vehicle (a collision needs overlapping
  ``x`` extents, so only neighbours in sorted order can collide).
"""
from __future__ import annotations

import torch

__all__ = ["compact", "gather_rows", "inverse_permutation", "neighbours_sorted", "neighbours_dense", "collisions"]


def gather_rows(table: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Rows of a per-simulation table: ``table[n, index[n, ...]]``.

    Args:
        table: ``[N, R, F]``.
        index: int64 ``[N, *S]`` with values in ``[0, R)``.

    Returns:
        ``[N, *S, F]``.
    """
    n, r, f = table.shape
    offset = torch.arange(n, device=index.device).view(-1, *([1] * (index.dim() - 1))) * r
    return table.reshape(n * r, f)[(index + offset).reshape(-1)].view(*index.shape, f)


def compact(mask: torch.Tensor, budget: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat indices of the True entries of a 1-D mask whose index 0 is never True.

    On CPU this is ``mask.nonzero()``. On CUDA it is ``nonzero_static`` with ``budget``
    slots (default ``len(mask) // 4 + 1``), which avoids a host synchronisation; unused slots
    hold index 0 and are flagged False in ``used``, and entries beyond the budget are left for
    the caller's next call.

    Returns:
        ``(index, used)``: int64 and bool ``[M]``.
    """
    if mask.is_cuda:
        size = budget if budget is not None else mask.numel() // 4 + 1
        index = torch.nonzero_static(mask, size=size, fill_value=0)[:, 0]
        return index, index > 0
    index = mask.nonzero()[:, 0]
    return index, torch.ones_like(index, dtype=torch.bool)


def inverse_permutation(order: torch.Tensor) -> torch.Tensor:
    """``rank`` with ``rank[n, order[n, p]] = p`` for a batch of permutations ``[N, V]``."""
    positions = torch.arange(order.shape[1], device=order.device).expand_as(order)
    return torch.empty_like(order).scatter_(1, order, positions)


def neighbours_sorted(
    order: torch.Tensor, rank: torch.Tensor, member: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Nearest member ahead / behind of each vehicle, per group, by sorted scan.

    Args:
        order: int64 ``[N, V]``, vehicles sorted by increasing ``x``.
        rank: int64 ``[N, V]``, its inverse permutation.
        member: bool ``[N, V, K]``, vehicle ``j`` belongs to group ``k``.

    Returns:
        ``(front, rear)``: int64 ``[N, V, K]`` vehicle indices (``V``: none). A vehicle is never
        its own neighbour.

    Examples:
        >>> import torch
        >>> x = torch.tensor([[0.0, 10.0, 5.0]])
        >>> order = x.argsort(1)
        >>> member = torch.ones(1, 3, 1, dtype=torch.bool)
        >>> front, rear = neighbours_sorted(order, inverse_permutation(order), member)
        >>> front[0, :, 0].tolist(), rear[0, :, 0].tolist()
        ([2, 3, 1], [3, 2, 0])
    """
    n, v, k = member.shape
    # Scans run along the last (contiguous) dimension of a [N, K, V] layout.
    sorted_member = member.transpose(1, 2).gather(2, order[:, None, :].expand(n, k, v))
    pos = torch.arange(v, device=order.device)
    ahead = torch.where(sorted_member, pos, v).flip(2).cummin(2).values.flip(2)
    ahead = torch.cat([ahead[..., 1:], torch.full_like(ahead[..., :1], v)], 2)
    behind = torch.where(sorted_member, pos, -1).cummax(2).values
    behind = torch.cat([torch.full_like(behind[..., :1], v), behind[..., :-1]], 2)
    behind = torch.where(behind < 0, v, behind)
    order_pad = torch.cat([order, torch.full_like(order[:, :1], v)], 1)
    at_rank = rank[:, None, :].expand(n, k, v)

    def to_vehicles(sorted_pos: torch.Tensor) -> torch.Tensor:
        ids = order_pad.gather(1, sorted_pos.gather(2, at_rank).reshape(n, k * v)).view(n, k, v)
        return ids.transpose(1, 2).contiguous()

    return to_vehicles(ahead), to_vehicles(behind)


def neighbours_dense(x: torch.Tensor, member: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Nearest member ahead / behind of each vehicle, per group, by masked pairwise minima.

    Same contract as :func:`neighbours_sorted` with ``x`` (float ``[N, V]``) in place of the
    ordering.
    """
    n, v, k = member.shape
    dx = x[:, None, :] - x[:, :, None]  # [N, i, j]: x_j - x_i
    other = ~torch.eye(v, dtype=torch.bool, device=x.device)
    cand = member[:, None, :, :] & other[None, :, :, None]  # [N, i, j, K]
    inf = torch.tensor(float("inf"), device=x.device)
    ahead = torch.where(cand & (dx >= 0)[..., None], dx[..., None], inf)
    best, front = ahead.min(2)
    front = torch.where(torch.isinf(best), v, front)
    behind = torch.where(cand & (dx < 0)[..., None], -dx[..., None], inf)
    best, rear = behind.min(2)
    rear = torch.where(torch.isinf(best), v, rear)
    return front, rear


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
    distance = _interval_distance(-radius_a + vp.clamp(max=0.0), radius_a + vp.clamp(min=0.0), min_b, max_b)
    will = (distance <= 0).all(-1)
    best = distance.abs().argmin(-1, keepdim=True)
    magnitude = distance.abs().gather(-1, best)
    axis = axes.gather(1, best[..., None].expand(-1, 1, 2))[:, 0]
    # Oriented so that it pushes ``a`` away from ``b``: (centre_a - centre_b) . axis > 0.
    sign = torch.where(centre.gather(-1, best) < 0, 1.0, -1.0)
    translation = torch.where(will[:, None], magnitude * sign * axis, torch.zeros_like(axis))
    return intersecting, will, translation


def collisions(
    x: torch.Tensor,
    y: torch.Tensor,
    heading: torch.Tensor,
    speed: torch.Tensor,
    order: torch.Tensor,
    length: float,
    width: float,
    dt: float,
    window: int,
    margin: float = 0.5,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Separating-axis collision test of every vehicle against its ``window`` successors in
    ``x`` order.

    A cheap bounding-box test (boxes grown by their tick's displacement and ``margin``) selects
    the candidate pairs; the
    exact test runs on those only. For a pair ``(a, b)`` (``a`` the lower vehicle index, as in
    highway-env's loop) it reports whether the rectangles intersect now and whether they will
    within ``dt`` at constant velocity; in the latter case ``a`` receives half the minimal
    separating translation and ``b`` the opposite (summed over pairs).

    Args:
        x, y, heading, speed: float ``[N, V]`` vehicle states.
        order: int64 ``[N, V]``, vehicles sorted by ``x``.
        length, width: rectangle size (m).
        dt: look-ahead (s).
        window: how many successors in ``x`` order are tested.
        margin: inflation of the candidate boxes (m).

    Returns:
        ``(intersecting, will_intersect, impact_x, impact_y)``: bool ``[N, V]`` (vehicle is in
        an intersecting / will-intersect pair) and float ``[N, V]`` impact translations.

    On CUDA the candidates are compacted with ``nonzero_static`` (no host synchronisation),
    keeping at most ``N * V`` of them — far more than physically possible.
    """
    n, v = x.shape
    window = min(window, v - 1)
    if window < 1:
        zeros_b = torch.zeros(n, v, dtype=torch.bool, device=x.device)
        return zeros_b, zeros_b, torch.zeros_like(x), torch.zeros_like(x)
    hl, hw = length / 2, width / 2
    c, s = torch.cos(heading), torch.sin(heading)
    ext_x = hl * c.abs() + hw * s.abs()
    ext_y = hl * s.abs() + hw * c.abs()
    table = torch.stack([x, y, c, s, speed, ext_x, ext_y, speed * c * dt, speed * s * dt], -1)
    srt = table.gather(1, order[..., None].expand(n, v, table.shape[-1]))
    xs, ys = srt[..., 0], srt[..., 1]
    reach_x = srt[..., 5] + srt[..., 7].abs() + margin / 2
    reach_y = srt[..., 6] + srt[..., 8].abs() + margin / 2
    near = torch.zeros(n, v, window, dtype=torch.bool, device=x.device)
    for j in range(1, window + 1):
        near_x = (xs[:, j:] - xs[:, :-j]) <= reach_x[:, j:] + reach_x[:, :-j]
        near_y = (ys[:, j:] - ys[:, :-j]).abs() <= reach_y[:, j:] + reach_y[:, :-j]
        near[:, :-j, j - 1] = near_x & near_y
    if x.is_cuda:
        pairs = torch.nonzero_static(near, size=n * v, fill_value=0)
        used = torch.arange(n * v, device=x.device) < near.sum()
    else:
        pairs = near.nonzero()
        used = torch.ones(pairs.shape[0], dtype=torch.bool, device=x.device)
    env, pos, step = pairs.unbind(1)
    p_idx, q_idx = order[env, pos], order[env, (pos + step + 1).clamp(max=v - 1)]
    a_idx, b_idx = torch.minimum(p_idx, q_idx), torch.maximum(p_idx, q_idx)
    intersecting, will, translation = _separating_axis_test(
        table[env, a_idx, :5], table[env, b_idx, :5], length, width, dt)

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
