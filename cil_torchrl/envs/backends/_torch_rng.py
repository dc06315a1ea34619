"""Counter-based random numbers for batched simulations.

Every uniform is a pure function of ``(seed, counter, slot)``: a 32-bit integer hash
(Wellons' *lowbias32* mixer) of the three, computed with int64 tensor arithmetic that never
overflows. Simulation ``i`` therefore draws exactly the same numbers whatever the batch size,
the device, or the other simulations in the batch — the property that makes a batched
episode a function of its own seed and actions only.

Cost: ``O(N * K)`` integer operations for ``K`` draws of ``N`` simulations, no state; any
subset of the draws can be computed alone.
"""

from __future__ import annotations

import torch

__all__ = ["seed_key", "counter_uniform"]

_M32 = 0xFFFFFFFF
_M16 = 0xFFFF


def _mul32(x: torch.Tensor, c: int) -> torch.Tensor:
    """``(x * c) mod 2**32`` for ``0 <= x, c < 2**32`` without int64 overflow."""
    lo, hi = c & _M16, c >> 16
    return (x * lo + (((x * hi) & _M16) << 16)) & _M32


def _mix32(x: torch.Tensor) -> torch.Tensor:
    """The lowbias32 bijection of ``[0, 2**32)``."""
    x = x ^ (x >> 16)
    x = _mul32(x, 0x7FEB352D)
    x = x ^ (x >> 15)
    x = _mul32(x, 0x846CA68B)
    return x ^ (x >> 16)


def seed_key(seeds: torch.Tensor) -> torch.Tensor:
    """Hashes int64 seeds (any value, negative included) to 32-bit stream keys.

    Args:
        seeds: int64 tensor of seeds.

    Returns:
        int64 tensor of the same shape with values in ``[0, 2**32)``.
    """
    seeds = seeds.to(torch.int64)
    lo, hi = seeds & _M32, (seeds >> 32) & _M32
    return _mix32(lo ^ _mix32(hi ^ 0x9E3779B9))


def counter_uniform(
    key: torch.Tensor, counter: torch.Tensor, slots: int | torch.Tensor
) -> torch.Tensor:
    """Uniforms in ``[0, 1)`` for draws of each stream at ``counter``.

    Args:
        key: int64 stream keys from :func:`seed_key`, shape ``S``.
        counter: int64 per-stream counters (e.g. the step index), shape ``S``.
        slots: how many draws per stream (draws ``0 .. slots - 1``), or an int64 tensor of
            draw indices of shape ``S + [K]`` (or broadcastable to it), to compute only those.

    Returns:
        float32 ``S + [K]``; entry ``[..., k]`` depends only on the stream's key, counter and
        draw index.

    Examples:
        >>> import torch
        >>> key = seed_key(torch.tensor([0, 7]))
        >>> u = counter_uniform(key, torch.zeros(2, dtype=torch.int64), 3)
        >>> torch.equal(u[1], counter_uniform(key[1:], torch.zeros(1, dtype=torch.int64), 3)[0])
        True
        >>> torch.equal(
        ...     u[:, 2:],
        ...     counter_uniform(key, torch.zeros(2, dtype=torch.int64), torch.tensor([[2], [2]])),
        ... )
        True
    """
    if isinstance(slots, int):
        slots = torch.arange(slots, device=key.device, dtype=torch.int64)
    h = _mix32(key ^ _mix32((counter & _M32) ^ 0x85EBCA6B))
    s = _mix32((slots + 0x27D4EB2F) & _M32)
    h = _mix32(h[..., None] ^ s)
    return (h >> 8).to(torch.float32) * (1.0 / (1 << 24))
