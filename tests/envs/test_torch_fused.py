"""The fused tick (``TorchTrafficBackend(fused=True)``) against the eager reference, and the
backend on CUDA (each skips cleanly where it cannot run)."""

from __future__ import annotations

import functools

import pytest
import torch

from cil_torchrl.envs.backends import TrafficConfig
from cil_torchrl.envs.backends.torch_traffic import TorchTrafficBackend

#: dense traffic, so that a few decisions hold crashes and MOBIL lane changes
DENSE = dict(vehicles_count=30, vehicles_density=2.0)
DISCRETE = ("crashed", "lane", "target_lane", "speed_index")
CONTINUOUS = ("x", "y", "speed", "heading")

needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")


@functools.cache
def _compile_unavailable() -> str | None:
    """Why ``torch.compile`` cannot run here (``None``: it can)."""
    try:
        torch.compile(lambda t: t * 2 + 1, dynamic=False, fullgraph=True)(torch.ones(3))
    except Exception as error:  # no C++ compiler, no inductor: any failure means "skip"
        return f"torch.compile unavailable: {type(error).__name__}: {error}"
    return None


@pytest.fixture
def compiled():
    reason = _compile_unavailable()
    if reason is not None:
        pytest.skip(reason)


def _episode(n, seeds, actions, device="cpu", **options):
    """Every decision's state of ``n`` simulations stepped through ``actions``."""
    sim = TorchTrafficBackend(n, TrafficConfig(**DENSE), device, **options)
    sim.reset(torch.ones(n, dtype=torch.bool, device=device), torch.as_tensor(seeds).to(device))
    states = []
    for a in actions:
        sim.step(a.to(device))
        states.append({k: getattr(sim, k).cpu().clone() for k in DISCRETE + CONTINUOUS})
    return states


def _actions(n, decisions, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return [torch.randint(0, 5, (n,), generator=gen) for _ in range(decisions)]


def _assert_same_episodes(reference, other, atol):
    """Every crash, lane, target lane and speed index equal; positions and speeds within
    ``atol``."""
    for step, (ref, got) in enumerate(zip(reference, other, strict=True)):
        for k in DISCRETE:
            assert torch.equal(ref[k], got[k]), (step, k)
        for k in CONTINUOUS:
            assert torch.allclose(ref[k], got[k], rtol=0.0, atol=atol), (step, k)


@pytest.mark.slow
def test_fused_tick_gives_the_eager_episodes_on_many_seeds(compiled):
    n, actions = 64, _actions(64, 10)
    eager = _episode(n, range(n), actions)
    fused = _episode(n, range(n), actions, fused=True)
    # the comparison has something to compare: crashes and IDM lane changes happened
    assert bool(eager[-1]["crashed"].any())
    assert bool((eager[-1]["lane"][:, 1:] != eager[0]["lane"][:, 1:]).any())
    _assert_same_episodes(eager, fused, atol=1e-2)


@pytest.mark.slow
def test_fused_episode_depends_only_on_its_seed_and_actions(compiled):
    actions = _actions(3, 6, seed=1)
    big = _episode(3, [11, 42, 7], actions, fused=True)
    small = _episode(1, [42], [a[1:2] for a in actions], fused=True)
    for b, s in zip(big, small, strict=True):
        for k in DISCRETE + CONTINUOUS:
            assert torch.equal(b[k][1], s[k][0]), k


@needs_cuda
def test_cuda_backend_gives_the_cpu_episodes():
    actions = _actions(16, 6)
    _assert_same_episodes(
        _episode(16, range(16), actions), _episode(16, range(16), actions, "cuda"), atol=1e-2
    )


@needs_cuda
@pytest.mark.slow
def test_fused_tick_on_cuda_gives_the_eager_episodes(compiled):
    actions = _actions(16, 6)
    eager = _episode(16, range(16), actions, "cuda")
    _assert_same_episodes(eager, _episode(16, range(16), actions, "cuda", fused=True), atol=1e-2)
