"""A tiny confounded env for pipeline tests: U -> X, U -> Y; the expert copies U, crashes at random."""

from __future__ import annotations

import torch

from cil_torchrl.envs.common import ConfoundedEnv, Variable


class CrashToyEnv(ConfoundedEnv):
    """Each step: latent coin U, observed Z; expert plays U xor Z; reward 1 if the action matches;
    the episode terminates with probability ``crash_prob`` per step."""

    variables = (
        Variable("U", "discrete", observed=False, n=2),
        Variable("Z", "discrete", observed=True, n=2),
    )
    action = Variable("X", "discrete", observed=True, n=2)

    def __init__(self, *, crash_prob: float = 0.2, **kwargs) -> None:
        self.crash_prob = crash_prob
        super().__init__(**kwargs)
        self._u = torch.zeros(self.batch_size, dtype=torch.int64)
        self._z = torch.zeros(self.batch_size, dtype=torch.int64)

    def causal_diagram(self, horizon=None):
        from cil_torchrl.identify import CausalDiagram

        horizon = self._check_horizon(horizon)
        directed = [(f"U{t}", f"X{t}") for t in range(horizon)] + [
            (f"Z{t}", f"X{t}") for t in range(horizon)
        ]
        directed += [(f"X{t}", f"Y{horizon}") for t in range(horizon)] + [
            (f"U{t}", f"Y{horizon}") for t in range(horizon)
        ]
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


class ColliderToyEnv(ConfoundedEnv):
    """A miniature sequential highway: the warning light W is a collider of the expert's private
    cue I and the fog U, and the fog decides whether acting (X=1) pays.

    Per step: I ~ Bern(0.5) (private cue), U ~ Bern(0.3) (fog), W = I and U (warning), expert
    X = I; reward +1 for X=1 in clear weather, -1 for X=1 in fog, 0 for X=0. The π-backdoor set
    is empty (every Z_t = past actions at most); conditioning on W makes an imitator act in fog.
    Exact per-step expected rewards: expert / causal 0.2, naive ≈ 0.076.
    """

    variables = (
        Variable("I", "discrete", observed=False, n=2),
        Variable("U", "discrete", observed=False, n=2),
        Variable("W", "discrete", observed=True, n=2),
    )
    action = Variable("X", "discrete", observed=True, n=2)

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self._i = torch.zeros(self.batch_size, dtype=torch.int64)
        self._u = torch.zeros(self.batch_size, dtype=torch.int64)

    def causal_diagram(self, horizon=None):
        from cil_torchrl.identify import CausalDiagram

        horizon = self._check_horizon(horizon)
        y = f"Y{horizon}"
        directed = []
        for t in range(horizon):
            directed += [
                (f"I{t}", f"X{t}"),
                (f"I{t}", f"W{t}"),
                (f"U{t}", f"W{t}"),
                (f"U{t}", y),
                (f"X{t}", y),
            ]
        latent = [f"I{t}" for t in range(horizon)] + [f"U{t}" for t in range(horizon)] + [y]
        time = {**{f"{v}{t}": t for t in range(horizon) for v in "IUWX"}, y: horizon}
        variables = {**{f"{v}{t}": v for t in range(horizon) for v in "IUWX"}, y: "Y"}
        return CausalDiagram(directed, latent=latent, time=time, variables=variables)

    def _draw(self, mask):
        i = (torch.rand(self.batch_size, generator=self.generator) < 0.5).long()
        u = (torch.rand(self.batch_size, generator=self.generator) < 0.3).long()
        self._i = torch.where(mask, i, self._i)
        self._u = torch.where(mask, u, self._u)
        return {
            "I": self._i,
            "U": self._u,
            "W": self._i & self._u,
            "expert_action": self._i.clone(),
        }

    def _scm_reset(self, mask):
        return self._draw(mask)

    def _scm_step(self, action):
        reward = action.float() * (1.0 - 2.0 * self._u.float())
        values = self._draw(torch.ones(self.batch_size, dtype=torch.bool))
        return values, reward, torch.zeros(self.batch_size, dtype=torch.bool)
