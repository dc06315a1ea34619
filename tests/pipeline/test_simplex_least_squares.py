"""solve_surrogate_policy's simplex least squares (scipy.optimize for more than two actions)
reaches the optimum the package's former projected-gradient solver reached, on the simplex."""

from __future__ import annotations

import pytest
import torch

from cil_torchrl.pipeline.mnist import solve_surrogate_policy


def _former_projected_gradient(a: torch.Tensor, b: torch.Tensor, iters: int = 20000):
    """The former solver (commit c4cfc8e), run longer: the reference optimum."""
    n = a.shape[1]
    pi = torch.full((n,), 1.0 / n, dtype=torch.float64)
    step = 1.0 / max(float(torch.linalg.matrix_norm(a, 2)) ** 2, 1e-12)
    for _ in range(iters):
        v = pi - step * (a.T @ (a @ pi - b))
        u, _ = torch.sort(v, descending=True)
        css = u.cumsum(0) - 1
        idx = torch.arange(1, n + 1, dtype=v.dtype)
        rho = int((u - css / idx > 0).nonzero().max())
        pi = (v - css[rho] / (rho + 1)).clamp_min(0)
    return pi


@pytest.mark.parametrize("n", [3, 4, 6])
@pytest.mark.parametrize("feasible", [True, False])
def test_matches_the_former_optimum(n, feasible):
    gen = torch.Generator().manual_seed(n)
    do = torch.rand(n, 5, dtype=torch.float64, generator=gen)
    do /= do.sum(1, keepdim=True)
    weights = torch.rand(n if feasible else 5, dtype=torch.float64, generator=gen)
    p_s = weights / weights.sum() @ do if feasible else weights / weights.sum()
    pi, residual = solve_surrogate_policy(do, p_s)
    assert pi.min() >= 0 and float(pi.sum()) == pytest.approx(1.0, abs=1e-12)
    reference = _former_projected_gradient(do.T, p_s)

    def loss(p):
        return float(((do.T @ p - p_s) ** 2).sum())

    assert loss(pi) <= loss(reference) + 1e-12
    if feasible:
        assert residual < 1e-6
    else:
        assert residual > 1e-3  # no policy reproduces a P(s) outside the hull of the rows


def test_two_actions_keep_the_closed_form():
    do = torch.tensor([[0.8, 0.2], [0.3, 0.7]], dtype=torch.float64)
    pi, residual = solve_surrogate_policy(do, torch.tensor([0.55, 0.45], dtype=torch.float64))
    assert pi.tolist() == pytest.approx([0.5, 0.5], abs=1e-15) and residual < 1e-15
