"""Tiny confounded envs for the baseline tests.

``ProxyToyEnv`` (discrete) and ``SteerToyEnv`` (continuous) share one SCM per step: a latent coin
``U``, an observed cue ``Z`` and an observed proxy ``W`` of ``U`` (``W = U`` with probability
0.8). The expert reads ``Z`` only, and the reward rewards matching it, so ``{Z_t}`` is the
π-backdoor set of ``X_t`` and ``W`` is an observed node outside it. ``flip_w=True`` publishes
``1 - W`` instead, consuming the same random numbers, so a learner that never reads ``W`` gives
bit-identical results on both variants. ``reward_scale`` scales the latent reward only.
"""

from __future__ import annotations

import torch

from cil_torchrl.envs.common import ConfoundedEnv, Variable


class ProxyToyEnv(ConfoundedEnv):
    """Discrete: expert plays ``Z`` (3 actions, action 2 never), reward ``1[X == Z]``."""

    variables = (
        Variable("U", "discrete", observed=False, n=2),
        Variable("Z", "discrete", observed=True, n=2),
        Variable("W", "discrete", observed=True, n=2),
    )
    action = Variable("X", "discrete", observed=True, n=3)

    def __init__(self, *, flip_w: bool = False, reward_scale: float = 1.0, **kwargs) -> None:
        self.flip_w = flip_w
        self.reward_scale = reward_scale
        super().__init__(**kwargs)
        self._values: dict[str, torch.Tensor] = {}

    def causal_diagram(self, horizon=None):
        from cil_torchrl.identify import CausalDiagram

        horizon = self._check_horizon(horizon)
        y = f"Y{horizon}"
        directed = []
        for t in range(horizon):
            directed += [
                (f"Z{t}", f"X{t}"),
                (f"U{t}", f"W{t}"),
                (f"X{t}", y),
                (f"Z{t}", y),
                (f"U{t}", y),
            ]
        index = self.node_index(horizon)
        time = {node: t for node, (_, t) in index.items()} | {y: horizon}
        variables = {node: var for node, (var, _) in index.items()} | {y: "Y"}
        latent = [f"U{t}" for t in range(horizon)] + [y]
        return CausalDiagram(directed, latent=latent, time=time, variables=variables)

    @staticmethod
    def node_index(horizon: int) -> dict[str, tuple[str, int]]:
        """``node -> (variable, time)`` of the unrolled diagram (the outcome excluded)."""
        return {f"{v}{t}": (v, t) for t in range(horizon) for v in ("U", "Z", "W", "X")}

    @staticmethod
    def causal_z_sets(horizon: int) -> dict[str, set[str]]:
        """The π-backdoor sets ``Z_t = {Z_t}`` (W, the proxy of the confounder, is outside)."""
        return {f"X{t}": {f"Z{t}"} for t in range(horizon)}

    @staticmethod
    def naive_z_sets(horizon: int) -> dict[str, set[str]]:
        """Every observed node before ``X_t``: Z and W up to ``t``, the actions before ``t``."""
        return {
            f"X{t}": {f"{v}{s}" for s in range(t + 1) for v in ("Z", "W")}
            | {f"X{s}" for s in range(t)}
            for t in range(horizon)
        }

    def _draw(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        u = (torch.rand(self.batch_size, generator=self.generator) < 0.5).long()
        z = (torch.rand(self.batch_size, generator=self.generator) < 0.5).long()
        keep = torch.rand(self.batch_size, generator=self.generator) < 0.8
        w = torch.where(keep, u, 1 - u)
        if self.flip_w:
            w = 1 - w
        new = {"U": u, "Z": z, "W": w, "expert_action": self._expert(z)}
        if self._values:  # episodes outside ``mask`` keep their current values
            new = {
                k: torch.where(
                    mask.reshape(*mask.shape, *[1] * (v.ndim - mask.ndim)), v, self._values[k]
                )
                for k, v in new.items()
            }
        self._values = new
        return dict(new)

    def _expert(self, z: torch.Tensor) -> torch.Tensor:
        return z

    def _reward(self, action: torch.Tensor) -> torch.Tensor:
        return (action == self._values["Z"]).float()

    def _scm_reset(self, mask):
        return self._draw(mask)

    def _scm_step(self, action):
        reward = self.reward_scale * self._reward(action)
        return (
            self._draw(torch.ones(self.batch_size, dtype=torch.bool)),
            reward,
            torch.zeros(self.batch_size, dtype=torch.bool),
        )


class SteerToyEnv(ProxyToyEnv):
    """Continuous: expert steers ``X = 0.6 (2Z - 1)`` in ``[-1, 1]``, reward ``-|X - 0.6(2Z-1)|``."""

    action = Variable("X", "continuous", observed=True, shape=(1,), low=-1.0, high=1.0)

    def _expert(self, z: torch.Tensor) -> torch.Tensor:
        return (0.6 * (2 * z - 1)).float().unsqueeze(-1)

    def _reward(self, action: torch.Tensor) -> torch.Tensor:
        return -(action - self._values["expert_action"]).abs().squeeze(-1)
