"""Single-step highway (paper §4.2.1, Fig. 2; Zhang et al. 2020's highD graph) on highway-env.

One longitudinal decision in live traffic. At the decision (the physical traffic state ``S``
is the backend's state, latent):

* ``U`` weather ~ ``Bern(u_prob)``, once per episode;
* ``Z`` = speed of the front car if it is within 30 m (centre distance), else 30 m/s ("free
  road") — from ``S``;
* ``L`` = the front car's tail light: on iff that car is really braking (commanded acceleration
  below -1 m/s²) — from ``S``, so ``L`` and ``Z`` share the latent cause ``S`` but ``L`` is *not*
  a function of ``Z``;
* ``W`` = ``L ∧ V`` with ``V ~ Bern((1 - s) u_prob + s U)`` ("left car braking") — ``L, U``;
* ``X`` = action SLOWER / IDLE / FASTER (expert: ``L, Z``);
* ``Y = U ⊕ 1[X' - Z > -0.4]`` with ``X'`` the ego's speed one second later, a deterministic
  function of ``X`` (the ego's speed controller; spawn spacing rules out a crash within it).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch

from cil_torchrl.envs import _highway_scm as scm
from cil_torchrl.envs.backends import TrafficBackend, TrafficConfig
from cil_torchrl.envs.common import ConfoundedEnv, Variable
from cil_torchrl.envs.rendering import draw_traffic_overlays

__all__ = ["SingleStepHighwayEnv", "FRONT_RANGE", "CLOSING_MARGIN"]

#: the front car is "seen" within this centre distance (m); beyond it Z reads the free-road 30 m/s
FRONT_RANGE = 30.0
#: Y's closing test: ``X' - Z > -CLOSING_MARGIN``
CLOSING_MARGIN = 0.4
#: action index -> highway-env meta-action
_META = torch.tensor([scm.SLOWER, scm.IDLE, scm.FASTER])
_SLOWER, _IDLE, _FASTER = range(3)


class SingleStepHighwayEnv(ConfoundedEnv):
    """The single-step highway SCM (paper Fig. 2) as a batched TorchRL environment.

    Args:
        batch_size: ``()`` or ``(N,)`` independent highways.
        seed: seed of the SCM stream (episode seeds for the simulator are drawn from it).
        device: where tensors live.
        backend: ``"highway-env"``, ``"torch"``, or a :class:`TrafficBackend` of ``N`` simulations.
        traffic_config: a :class:`TrafficConfig`, a dict of its fields, or ``None`` (highway-v0).
        confounding_strength: ``s`` in [0, 1]: ``W = L ∧ V`` with ``P(V = 1 | U) = (1-s) u_prob
            + s U``; at 0 ``W`` ignores the weather (the diagram drops ``U → W``), at 1 it is the
            reference's ``W = U ∧ L``.
        u_prob: ``P(U = 1)`` (reference: 0.62).

    Examples:
        >>> env = SingleStepHighwayEnv(batch_size=[3], backend="torch", seed=0)
        >>> td = env.rollout(1, env.expert_policy())
        >>> td["next", "done"].all().item(), sorted(td["observed"].keys())
        (True, ['W', 'Z'])
    """

    variables = (
        Variable("Z", "continuous", observed=True, low=0.0, high=40.0, description="front-car speed reading (m/s)"),
        Variable("W", "discrete", observed=True, n=2, description="left car braking light"),
        Variable("L", "discrete", observed=False, n=2, description="front car's tail light (really braking)"),
        Variable("U", "discrete", observed=False, n=2, description="weather"),
        Variable("speed", "continuous", observed=False, description="ego speed (m/s): 25 before, X' after"),
    )
    action = Variable("X", "discrete", observed=True, n=3, description="SLOWER, IDLE, FASTER")

    def __init__(
        self,
        *,
        batch_size: Sequence[int] | torch.Size = (),
        seed: int | None = None,
        device: torch.device | str | None = "cpu",
        backend: str | TrafficBackend = "highway-env",
        traffic_config: TrafficConfig | Mapping | None = None,
        confounding_strength: float = 1.0,
        u_prob: float = 0.62,
    ) -> None:
        given = backend.config if isinstance(backend, TrafficBackend) and traffic_config is None else traffic_config
        self.traffic_config = scm.resolve_traffic_config(given)
        self.u_prob = scm.check_probability("u_prob", u_prob)
        super().__init__(horizon=1, batch_size=batch_size, seed=seed, device=device, confounding_strength=confounding_strength)
        n = max(self.batch_size.numel(), 1)
        self.backend = scm.build_backend(backend, n, traffic_config, self.device, 1)
        zeros = torch.zeros(n, device=self.device)
        self._nodes = {"Z": zeros.clone(), "W": zeros.long(), "L": zeros.long(), "U": zeros.long(), "speed": zeros.clone()}
        self._nodes["expert_action"] = zeros.long()

    @property
    def is_single_step(self) -> bool:
        return True

    def _publish(self) -> dict[str, torch.Tensor]:
        return {k: v.reshape(self.batch_size) for k, v in self._nodes.items()}

    # ------------------------------------------------------------------ SCM
    def _scm_reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        mask, g = mask.reshape(-1), self.generator
        seeds = torch.randint(0, 2**31 - 1, mask.shape, generator=g, device=self.device)
        self.backend.reset(mask, seeds)
        state = self.backend.state()
        visible = state["front_exists"] & (state["front_gap"] + self.traffic_config.vehicle_length <= FRONT_RANGE)
        z = torch.where(visible, state["front_speed"], torch.full_like(state["front_speed"], FRONT_RANGE))
        tail = visible & scm.front_braking(state)
        weather = scm.bernoulli(self.u_prob, mask.shape, g)
        s = self.confounding_strength
        witness = scm.bernoulli((1.0 - s) * self.u_prob + s * weather.float(), mask.shape, g)
        speed = state["ego_speed"].to(torch.float32)
        expert = torch.where(tail | (z < speed), _SLOWER, torch.where(z > speed, _FASTER, _IDLE)).long()
        fresh = {"Z": z.float(), "W": (tail & witness).long(), "L": tail.long(), "U": weather.long(), "speed": speed}
        fresh["expert_action"] = expert
        for name, value in fresh.items():
            self._nodes[name] = torch.where(mask, value, self._nodes[name])
        return self._publish()

    def _scm_step(self, action: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        action = action.reshape(-1)
        self.backend.step(_META.to(action.device)[action])
        speed_after = self.backend.state()["ego_speed"].to(torch.float32)
        closing = (speed_after - self._nodes["Z"]) > -CLOSING_MARGIN
        reward = (self._nodes["U"].bool() ^ closing).float()
        self._nodes["speed"] = speed_after
        done = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        return self._publish(), reward.reshape(self.batch_size), done

    # ------------------------------------------------------------------ causal diagram
    def causal_diagram(self, horizon: int | None = None):
        """Fig. 2 with the physical traffic state made explicit.

        ``S → Z``, ``S → L`` (latent traffic), ``Z → X``, ``L → X``, ``L → W``, ``U → W`` (when
        ``confounding_strength > 0``), ``U → Y``, ``X → Y``, ``Z → Y``; latent ``S, L, U``.

        Examples:
            >>> from cil_torchrl.identify import find_pi_backdoor
            >>> env = SingleStepHighwayEnv(backend="torch", seed=0)
            >>> sorted(find_pi_backdoor(env.causal_diagram(), "X", "Y").z_sets["X"])
            ['Z']
        """
        from cil_torchrl.identify import CausalDiagram

        self._check_horizon(horizon)
        directed = [("S", "Z"), ("S", "L"), ("Z", "X"), ("L", "X"), ("L", "W"), ("U", "Y"), ("X", "Y"), ("Z", "Y")]
        if self.confounding_strength > 0:
            directed.append(("U", "W"))
        return CausalDiagram(directed, latent=("S", "L", "U", "Y"))

    # ------------------------------------------------------------------ rendering
    def render(self, index: int = 0, view: str = "truth") -> np.ndarray:
        """An ``rgb_array`` frame of env ``index``: the tail light ``L`` in orange (not in the
        ``"imitator"`` view), ``W`` as the yellow warning mark. Never draws SCM randomness."""
        frame, pixels = self.backend.render(index)
        n = {k: float(v[index]) for k, v in self._nodes.items()}
        text = f"Z={n['Z']:.1f} W={int(n['W'])} speed={n['speed']:.1f}"
        if view != "imitator":
            text += f" L={int(n['L'])}"
        return draw_traffic_overlays(
            frame,
            pixels,
            lane_width=self.traffic_config.lane_width,
            vehicle_length=self.traffic_config.vehicle_length,
            view=view,
            fog=bool(n["U"]),
            brake_light=bool(n["L"]),
            warning=bool(n["W"]),
            text=text,
        )

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.backend.close()
        super().close(raise_if_closed=raise_if_closed)
