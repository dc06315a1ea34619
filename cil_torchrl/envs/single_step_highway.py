"""Single-step highway (paper §4.2.1, Fig. 2; Zhang et al. 2020's highD graph) on highway-env.

One longitudinal decision in live traffic. At the decision (the physical traffic state ``S``
is the backend's state, latent):

* ``U`` weather ~ ``Bern(u_prob)``, once per episode;
* ``Z`` = speed of the front car if it is within 30 m (centre distance), else 30 m/s ("free
  road") — from ``S``;
* ``L`` = the front car's tail light: on iff that car is really braking (commanded acceleration
  below -1 m/s²) — from ``S``, so ``L`` and ``Z`` share the latent cause ``S`` but ``L`` is *not*
  a function of ``Z``;
* ``W`` = ``L ∧ V`` ("left car braking") with the witness ``V`` seen in bad weather
  (``witness="weather"``, reference: ``V ~ Bern((1 - s) u_prob + s U)``) or in clear weather only
  (``witness="clear"``: ``V ~ Bern((1 - s)(1 - u_prob) + s (1 - U))``) — ``L, U``;
* ``X`` = action SLOWER / IDLE / FASTER (expert: ``L, Z``);
* ``Y = U ⊕ 1[X' - Z > -0.4]`` with ``X'`` the ego's speed one second later, a deterministic
  function of ``X`` (the ego's speed controller; spawn spacing rules out a crash within it).

Presets: ``"paper"`` (the reference: ``W = U ∧ L``; the expert slows for a tail light *or* a
slower front car, and since every other car is slower than the ego at spawn, the tail light never
changes its action) and ``"confounded"`` (the default of ``cil-torchrl experiment``): the expert
slows only for a tail light and otherwise holds its speed behind a car (FASTER on a free road),
and bad weather hides the left car's brake lights, ``W = ¬U ∧ L``. The graph is the same
(``L → X``, ``L → W ← U``); the naive imitator, reading ``W = 0`` as "the front car is probably not
braking", holds its speed in bad weather, where ``Y`` rewards falling back, and, since ``W = 0`` is
also what bad weather shows, brakes more than the expert in clear weather, where ``Y`` rewards
keeping up (``docs/environments.md``).

References:
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
    * J. Zhang, D. Kumor and E. Bareinboim. "Causal Imitation Learning with Unobserved Confounders".
      Advances in Neural Information Processing Systems 33 (NeurIPS), 2020.
    * R. Krajewski, J. Bock, L. Kloeker and L. Eckstein. "The highD Dataset: A Drone Dataset of
      Naturalistic Vehicle Trajectories on German Highways for Validation of Highly Automated
      Driving Systems". 21st International Conference on Intelligent Transportation Systems (ITSC),
      IEEE, 2018.
    * E. Leurent. "An Environment for Autonomous Driving Decision-Making". GitHub repository
      eleurent/highway-env, 2018.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType

import numpy as np
import torch
from tensordict import TensorDictBase

from cil_torchrl.envs import _highway_scm as scm
from cil_torchrl.envs.backends import TrafficBackend, TrafficConfig
from cil_torchrl.envs.common import ConfoundedEnv, Variable, binary
from cil_torchrl.envs.rendering import draw_traffic_overlays

__all__ = ["SingleStepHighwayEnv", "FRONT_RANGE", "CLOSING_MARGIN", "WITNESS_MODES", "EXPERT_RULES"]

#: in which weather the left car's brake light (the witness ``V`` of ``W = L ∧ V``) is seen
WITNESS_MODES = ("weather", "clear")
#: the expert's rule: slow for a tail light or a slower car (reference), or for a tail light only
EXPERT_RULES = ("relative_speed", "tail_light")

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
        confounding_strength: ``s`` in [0, 1]: ``W = L ∧ V`` with ``P(V = 1 | U) = (1-s) P(V = 1)
            + s V(U)``; at 0 ``W`` ignores the weather (the diagram drops ``U → W``), at 1 it is
            the preset's ``W = U ∧ L`` (paper) or ``W = ¬U ∧ L`` (confounded).
        preset: ``"paper"`` (default) or ``"confounded"``; the arguments below default to it.
        u_prob: ``P(U = 1)`` (reference: 0.62).
        witness: ``"weather"`` (``V = U``, reference) or ``"clear"`` (``V = ¬U``).
        expert_rule: ``"relative_speed"`` (reference: SLOWER if ``L`` or ``Z`` below the ego's
            speed, FASTER if above, else IDLE) or ``"tail_light"`` (SLOWER if ``L``, FASTER if
            ``Z`` is above the ego's speed, else IDLE).

    Examples:
        >>> env = SingleStepHighwayEnv(batch_size=[3], backend="torch", seed=0)
        >>> td = env.rollout(1, env.expert_policy())
        >>> td["next", "done"].all().item(), sorted(td["observed"].keys())
        (True, ['W', 'Z'])
    """

    variables = (
        Variable(
            "Z",
            "continuous",
            observed=True,
            low=0.0,
            high=40.0,
            description="front-car speed reading (m/s)",
        ),
        binary("W", observed=True, description="left car braking light"),
        binary("L", observed=False, description="front car's tail light (really braking)"),
        binary("U", observed=False, description="weather"),
        Variable(
            "speed",
            "continuous",
            observed=False,
            description="ego speed (m/s): 25 before, X' after",
        ),
    )
    action = Variable("X", "discrete", observed=True, n=3, description="SLOWER, IDLE, FASTER")
    presets = MappingProxyType(
        {
            "paper": MappingProxyType(
                {"u_prob": 0.62, "witness": "weather", "expert_rule": "relative_speed"}
            ),
            "confounded": MappingProxyType(
                {"u_prob": 0.62, "witness": "clear", "expert_rule": "tail_light"}
            ),
        }
    )
    experiment_preset = "confounded"
    cue = "L"

    def __init__(
        self,
        *,
        batch_size: Sequence[int] | torch.Size = (),
        seed: int | None = None,
        device: torch.device | str | None = "cpu",
        backend: str | TrafficBackend = "highway-env",
        traffic_config: TrafficConfig | Mapping | None = None,
        confounding_strength: float = 1.0,
        preset: str = "paper",
        u_prob: float | None = None,
        witness: str | None = None,
        expert_rule: str | None = None,
    ) -> None:
        p = self.preset_arguments(preset, u_prob=u_prob, witness=witness, expert_rule=expert_rule)
        self.traffic_config = scm.env_traffic_config(backend, traffic_config)
        self.u_prob = scm.check_probability("u_prob", p["u_prob"])
        self.witness = scm.check_choice("witness", p["witness"], WITNESS_MODES)
        self.expert_rule = scm.check_choice("expert_rule", p["expert_rule"], EXPERT_RULES)
        n = self._init_env(1, batch_size, seed, device, confounding_strength, preset)
        self.backend = scm.build_backend(backend, n, traffic_config, self.device, 1)
        zeros = torch.zeros(n, device=self.device)
        self._nodes = {
            "Z": zeros.clone(),
            "W": zeros.long(),
            "L": zeros.long(),
            "U": zeros.long(),
            "speed": zeros.clone(),
        }
        self._nodes["expert_action"] = zeros.long()

    @property
    def is_single_step(self) -> bool:
        return True

    def _publish(self) -> dict[str, torch.Tensor]:
        return {k: v.reshape(self.batch_size) for k, v in self._nodes.items()}

    # ------------------------------------------------------------------ SCM
    def _scm_reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        mask, g = mask.reshape(-1), self.generator
        seeds = self._simulator_seeds(mask)
        self.backend.reset(mask, seeds)
        state = self.backend.state()
        visible = state["front_exists"] & (
            state["front_gap"] + self.traffic_config.vehicle_length <= FRONT_RANGE
        )
        z = torch.where(
            visible, state["front_speed"], torch.full_like(state["front_speed"], FRONT_RANGE)
        )
        tail = visible & scm.front_braking(state)
        weather = scm.bernoulli(self.u_prob, mask.shape, g)
        s = self.confounding_strength
        seen = weather if self.witness == "weather" else ~weather
        seen_prob = self.u_prob if self.witness == "weather" else 1.0 - self.u_prob
        witness = scm.bernoulli((1.0 - s) * seen_prob + s * seen.float(), mask.shape, g)
        speed = state["ego_speed"].to(torch.float32)
        expert = self._rule(tail, z, speed)
        fresh = {
            "Z": z.float(),
            "W": (tail & witness).long(),
            "L": tail.long(),
            "U": weather.long(),
            "speed": speed,
        }
        fresh["expert_action"] = expert
        for name, value in fresh.items():
            self._nodes[name] = torch.where(mask, value, self._nodes[name])
        return self._publish()

    def _rule(self, tail: torch.Tensor, z: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """The expert: SLOWER for a tail light (or, ``relative_speed``, a slower front car),
        FASTER when the front car (or the free road) is faster than the ego, else IDLE."""
        slower = tail | (z < speed) if self.expert_rule == "relative_speed" else tail
        return torch.where(slower, _SLOWER, torch.where(z > speed, _FASTER, _IDLE)).long()

    # ------------------------------------------------------------------ certificate hooks
    def cue_cells(self, tensordict: TensorDictBase | None = None) -> dict[str, torch.Tensor]:
        """Cells of the tail light's conditionals (certificate hook): the causal cell is ``Z``
        in 1 m/s bins (one more cell for the free road, ``Z = 30`` beyond range), the naive cell
        adds ``W``, the behaviour cell adds ``U``; ``P(L | Z)`` is estimated within a bin (an
        approximation of the continuous reading)."""
        n = self._nodes
        free = n["Z"] == FRONT_RANGE
        causal = torch.where(free, 0, 1 + n["Z"].floor().long().clamp(0, int(FRONT_RANGE) + 10))
        naive = 2 * causal + n["W"]
        cells = {"causal": causal, "naive": naive, "behaviour": 2 * naive + n["U"]}
        return {k: v.reshape(self.batch_size) for k, v in cells.items()}

    def expert_action_given_cue(self, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """``[*batch_size, 2]``: the expert's action with the tail light off and on."""
        n = self._nodes
        off = self._rule(torch.zeros_like(n["L"], dtype=torch.bool), n["Z"], n["speed"])
        on = self._rule(torch.ones_like(n["L"], dtype=torch.bool), n["Z"], n["speed"])
        return torch.stack([off, on], -1).reshape(*self.batch_size, 2)

    def _scm_step(
        self, action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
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
        directed = [
            ("S", "Z"),
            ("S", "L"),
            ("Z", "X"),
            ("L", "X"),
            ("L", "W"),
            ("U", "Y"),
            ("X", "Y"),
            ("Z", "Y"),
        ]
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
