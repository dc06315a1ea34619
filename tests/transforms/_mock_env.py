"""A small confounded SCM for transform and policy tests.

Per step ``t`` (``X_{-1} = 0``):

* ``U_t ~ Bern(0.5)``, latent confounder;
* ``Z_t = U_t + Bern(0.3)`` in ``{0, 1, 2}``, observed proxy of ``U_t``;
* ``W_t = (X_{t-1} + U_t + e_t, c_t)`` with ``e_t ~ U(-0.5, 0.5)``, ``c_t ~ U(-1, 3)``: an
  observed continuous vector in ``[-1, 3]^2``;
* expert: ``X_t = U_t`` with probability 0.9; reward ``1[X_t = U_t]``;
* the episode terminates with probability ``crash_prob`` per step (partial resets).
"""

from __future__ import annotations

import torch

from cil_torchrl.envs.common import ConfoundedEnv, Variable

__all__ = ["MockConfoundedEnv", "node_index", "causal_z_sets", "naive_z_sets"]


class MockConfoundedEnv(ConfoundedEnv):
    """Three per-step variables (U latent, Z discrete, W continuous 2-vector), binary action."""

    variables = (
        Variable("U", "discrete", observed=False, n=2, description="confounder"),
        Variable("Z", "discrete", observed=True, n=3, description="proxy of U"),
        Variable(
            "W",
            "continuous",
            observed=True,
            shape=(2,),
            low=-1.0,
            high=3.0,
            description="effect of X, U",
        ),
    )
    action = Variable("X", "discrete", observed=True, n=2, description="action")

    def __init__(self, *, crash_prob: float = 0.0, **kwargs) -> None:
        self.crash_prob = crash_prob
        super().__init__(**kwargs)
        self._u = torch.zeros(self.batch_size, dtype=torch.int64)
        self._x = torch.zeros(self.batch_size, dtype=torch.int64)
        self._values: dict[str, torch.Tensor] = {}

    def causal_diagram(self, horizon=None):
        from cil_torchrl.identify import CausalDiagram

        horizon = self._check_horizon(horizon)
        directed = []
        for t in range(horizon):
            directed += [(f"U{t}", f"Z{t}"), (f"U{t}", f"W{t}"), (f"U{t}", f"X{t}")]
            directed += [(f"X{t}", f"Y{horizon}"), (f"U{t}", f"Y{horizon}")]
            if t > 0:
                directed.append((f"X{t - 1}", f"W{t}"))
        index = node_index(horizon)
        time = {node: t for node, (_, t) in index.items()} | {f"Y{horizon}": horizon}
        variables = {node: var for node, (var, _) in index.items()} | {f"Y{horizon}": "Y"}
        latent = [f"U{t}" for t in range(horizon)] + [f"Y{horizon}"]
        order = [f"{v}{t}" for t in range(horizon) for v in ("U", "Z", "W", "X")] + [
            f"Y{horizon}"
        ]  # reveal order
        return CausalDiagram(directed, latent=latent, time=time, variables=variables, order=order)

    def _draw(self, mask: torch.Tensor, prev_x: torch.Tensor) -> dict[str, torch.Tensor]:
        g, shape = self.generator, self.batch_size
        u = (torch.rand(shape, generator=g) < 0.5).long()
        z = u + (torch.rand(shape, generator=g) < 0.3).long()
        e = torch.rand(shape, generator=g) - 0.5
        c = torch.rand(shape, generator=g) * 4.0 - 1.0
        w = torch.stack([(prev_x + u).float() + e, c], -1).clamp(-1.0, 3.0)
        x = torch.where(torch.rand(shape, generator=g) < 0.9, u, 1 - u)
        new = {"U": u, "Z": z, "W": w, "expert_action": x}
        if self._values:  # keep the episodes that are not being reset
            new = {
                k: torch.where(
                    mask.reshape((*shape, *[1] * (v.ndim - len(shape)))), v, self._values[k]
                )
                for k, v in new.items()
            }
        self._values = new
        self._u = new["U"]
        return dict(new)

    def _scm_reset(self, mask):
        return self._draw(mask, torch.zeros(self.batch_size, dtype=torch.int64))

    def _scm_step(self, action):
        reward = (action == self._u).float()
        crash = torch.rand(self.batch_size, generator=self.generator) < self.crash_prob
        values = self._draw(torch.ones(self.batch_size, dtype=torch.bool), action)
        return values, reward, crash


def node_index(horizon: int) -> dict[str, tuple[str, int]]:
    """``node -> (variable, time)`` for U, Z, W, X at steps ``0..horizon-1``."""
    return {f"{v}{t}": (v, t) for t in range(horizon) for v in ("U", "Z", "W", "X")}


def causal_z_sets(horizon: int) -> dict[str, set[str]]:
    """``Z_t = {Z_t, X_{t-1}}`` (``{Z_0}`` at step 0)."""
    return {f"X{t}": {f"Z{t}"} | ({f"X{t - 1}"} if t else set()) for t in range(horizon)}


def naive_z_sets(horizon: int) -> dict[str, set[str]]:
    """Every observed node before each action: Z and W up to ``t``, actions before ``t``."""
    return {
        f"X{t}": {f"{v}{s}" for s in range(t + 1) for v in ("Z", "W")} | {f"X{s}" for s in range(t)}
        for t in range(horizon)
    }
