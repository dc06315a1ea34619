"""A tiny confounded env for pipeline tests: U -> X, U -> Y; the expert copies U, crashes at random."""
from __future__ import annotations

import torch

from cil_torchrl.envs.common import ConfoundedEnv, Variable


class CrashToyEnv(ConfoundedEnv):
    """Each step: latent coin U, observed Z; expert plays U xor Z; reward 1 if the action matches;
    the episode terminates with probability ``crash_prob`` per step."""

    variables = (Variable("U", "discrete", observed=False, n=2), Variable("Z", "discrete", observed=True, n=2))
    action = Variable("X", "discrete", observed=True, n=2)

    def __init__(self, *, crash_prob: float = 0.2, **kwargs) -> None:
        self.crash_prob = crash_prob
        super().__init__(**kwargs)
        self._u = torch.zeros(self.batch_size, dtype=torch.int64)
        self._z = torch.zeros(self.batch_size, dtype=torch.int64)

    def causal_diagram(self, horizon=None):
        from cil_torchrl.identify import CausalDiagram

        horizon = self._check_horizon(horizon)
        directed = [(f"U{t}", f"X{t}") for t in range(horizon)] + [(f"Z{t}", f"X{t}") for t in range(horizon)]
        directed += [(f"X{t}", f"Y{horizon}") for t in range(horizon)] + [(f"U{t}", f"Y{horizon}") for t in range(horizon)]
        latent = [f"U{t}" for t in range(horizon)] + [f"Y{horizon}"]
        return CausalDiagram(directed, latent=latent)

    def _draw(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        u = (torch.rand(self.batch_size, generator=self.generator) < 0.5).long()
        z = (torch.rand(self.batch_size, generator=self.generator) < 0.5).long()
        self._u = torch.where(mask, u, self._u)
        self._z = torch.where(mask, z, self._z)
        return {"U": self._u, "Z": self._z, "expert_action": self._u ^ self._z}

    def _scm_reset(self, mask):
        return self._draw(mask)

    def _scm_step(self, action):
        reward = (action == (self._u ^ self._z)).float()
        crash = torch.rand(self.batch_size, generator=self.generator) < self.crash_prob
        return self._draw(torch.ones(self.batch_size, dtype=torch.bool)), reward, crash
