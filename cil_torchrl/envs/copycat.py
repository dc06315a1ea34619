"""Copycat highway: an ABS light caused by the ego's own braking, on the highway SCM layer.

The sequential highway's traffic and mechanisms without the fog, with a *persistent* brake light
and one new dashboard signal ``K`` that the ego's previous action causes:

* ``I_t`` brake light of the front car (latent, exogenous): ``I_0 ~ Bern(brake_prob)``, then
  ``I_t = I_{t-1}`` with probability ``brake_persistence``, else a fresh ``Bern(brake_prob)``;
* ``D_t, L_t, A_t, B_t`` tailgating, lane, open lanes — from the traffic state ``S_t``;
* ``K_t`` ABS light: ``Bern(k_on)`` after a SLOWER (``X_{t-1} = SLOWER``), ``Bern(k_off)``
  otherwise (and at ``t = 0``);
* ``X_t`` expert: SLOWER when tailgating under a brake light; else, tailgating, a lane change
  to an open lane (left first), else SLOWER; FASTER when not tailgating. It never reads ``K``;
* reward: the highway's (``-10`` for a lane change to a closed lane, ``-10`` for FASTER while
  tailgating, else the speed after the action).

What the π-backdoor criterion says (asserted in the tests): every valid ``Z_t`` holds the past
actions (the persistent brake light makes ``X_{t-1}`` evidence of ``I_t``), and then ``K_t`` is
*admissible* — its only parent ``X_{t-1}`` is in ``Z_t``. A perfectly fitted imitator with or
without ``K`` reproduces the expert. What it does not protect against is estimation: ``K`` is a
near-copy of the previous action, so a learner that leans on it (finite data, a window that
drops ``X_{t-1}``, regularisation) can brake because it braked — copycat lock-in (de Haan et al.
2019). The env provides the measures: :func:`lock_in_rate` and :func:`agreement`.

References:
    * P. de Haan, D. Jayaraman and S. Levine. "Causal Confusion in Imitation Learning". Advances in
      Neural Information Processing Systems 32 (NeurIPS), 2019.
    * C. Wen, J. Lin, T. Darrell, D. Jayaraman and Y. Gao. "Fighting Copycat Agents in Behavioral
      Cloning from Observation Histories". Advances in Neural Information Processing Systems 33
      (NeurIPS), 2020.
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np
import torch

from cil_torchrl.envs import _highway_scm as scm
from cil_torchrl.envs.backends import TrafficBackend, TrafficConfig
from cil_torchrl.envs.common import ConfoundedEnv, Variable, binary
from cil_torchrl.envs.rendering import caption, draw_traffic_overlays, fill_rect, pixels_per_metre

if TYPE_CHECKING:
    from cil_torchrl.identify import CausalDiagram, StepTemplate

__all__ = [
    "ABS_COLOUR",
    "COPYCAT_PRESETS",
    "CopycatHighwayEnv",
    "agreement",
    "copycat_variables",
    "lock_in_rate",
]

#: preset name -> SCM arguments (one regime so far: the default)
COPYCAT_PRESETS = MappingProxyType(
    {
        "copycat": MappingProxyType(
            {"brake_prob": 0.5, "brake_persistence": 0.8, "k_on": 0.95, "k_off": 0.05}
        ),
    }
)
#: the ABS light's colour (drawn behind the ego)
ABS_COLOUR = (255, 0, 255)


def copycat_variables(lanes: int) -> tuple[Variable, ...]:
    """The per-step variables of the copycat highway on a road of ``lanes`` lanes."""
    return (
        binary("D", observed=True, description="tailgating: front gap below 20 m"),
        Variable("L", "discrete", observed=True, n=lanes, description="lane of the ego"),
        binary("A", observed=True, description="left lane open"),
        binary("B", observed=True, description="right lane open"),
        binary("K", observed=True, description="ABS light: lit after the ego's SLOWER"),
        binary(
            "I", observed=False, description="front car's brake light (persistent, expert only)"
        ),
        Variable("speed", "continuous", observed=False, description="ego speed in m/s (part of S)"),
    )


def lock_in_rate(actions: torch.Tensor, mask: torch.Tensor, run: int = 5) -> dict[str, float]:
    """How often the first SLOWER of an episode starts a run of at least ``run`` SLOWERs.

    Args:
        actions: ``[E, T]`` meta-actions.
        mask: ``[E, T]`` bool, the steps of each episode.
        run: the run length counted as lock-in.

    Returns:
        ``{"rate", "episodes"}``: the fraction of episodes with a SLOWER whose first SLOWER is
        followed by ``run - 1`` more, and how many episodes had a SLOWER.

    Examples:
        >>> import torch
        >>> a = torch.tensor([[3, 4, 4, 4, 3], [4, 3, 3, 3, 3], [3, 3, 3, 3, 3]])
        >>> lock_in_rate(a, torch.ones(3, 5, dtype=torch.bool), run=3)
        {'rate': 0.5, 'episodes': 2}
    """
    if actions.shape != mask.shape or actions.ndim != 2:
        raise ValueError(
            f"actions and mask must both be [E, T], got {tuple(actions.shape)} and "
            f"{tuple(mask.shape)}"
        )
    if isinstance(run, bool) or not isinstance(run, int) or run < 1:
        raise ValueError(f"run must be an integer >= 1, got {run!r}")
    slower = (actions == scm.SLOWER) & mask
    has = slower.any(1)
    first = slower.long().argmax(1)
    steps = first[:, None] + torch.arange(run)[None, :]
    inside = steps < actions.shape[1]
    window = slower.gather(1, steps.clamp(max=actions.shape[1] - 1)) & inside
    locked = window.all(1) & has
    episodes = int(has.sum())
    return {
        "rate": float(locked.sum()) / episodes if episodes else float("nan"),
        "episodes": episodes,
    }


def agreement(predicted: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> float:
    """Fraction of the masked steps where ``predicted == target`` (an imitator's action against
    the expert's on the same states).

    Examples:
        >>> import torch
        >>> agreement(
        ...     torch.tensor([[1, 2, 3]]),
        ...     torch.tensor([[1, 2, 4]]),
        ...     torch.tensor([[True, True, False]]),
        ... )
        1.0
    """
    if not (predicted.shape == target.shape == mask.shape):
        raise ValueError(
            f"shapes differ: {tuple(predicted.shape)}, {tuple(target.shape)}, {tuple(mask.shape)}"
        )
    n = int(mask.sum())
    if n == 0:
        raise ValueError("agreement over an empty mask")
    return float(((predicted == target) & mask).sum()) / n


class CopycatHighwayEnv(ConfoundedEnv):
    """The copycat highway: an ABS light ``K`` lit by the ego's own SLOWER (torch traffic).

    Args:
        horizon: decisions per episode.
        batch_size: ``()`` or ``(N,)`` independent highways.
        seed: seed of the SCM stream (the simulators' episode seeds are drawn from it).
        device: where tensors live.
        backend: ``"torch"`` (default, vectorised), ``"highway-env"``, or a :class:`TrafficBackend`.
        traffic_config: a :class:`TrafficConfig`, a dict of its fields, or ``None`` (highway-v0).
        confounding_strength: ``s`` in [0, 1], the copycat strength: the ABS light after a SLOWER
            is ``Bern(s k_on + (1 - s) k_off)``; at 0 it is noise (the diagram drops
            ``X_{t-1} → K_t``), at 1 it is ``Bern(k_on)``.
        preset: ``"copycat"`` (:data:`COPYCAT_PRESETS`); the arguments below default to its values.
        brake_prob: stationary ``P(I_t = 1)``.
        brake_persistence: ``P(I_t = I_{t-1})`` by persistence (else redrawn).
        k_on: ``P(K_t = 1)`` after a SLOWER (at full strength).
        k_off: ``P(K_t = 1)`` otherwise.

    Examples:
        >>> env = CopycatHighwayEnv(horizon=4, batch_size=[2], seed=0)
        >>> td = env.rollout(4, env.expert_policy(), break_when_any_done=False)
        >>> sorted(td["observed"].keys()), td["observed", "K"].shape
        (['A', 'B', 'D', 'K', 'L'], torch.Size([2, 4]))
    """

    presets = COPYCAT_PRESETS
    experiment_preset = "copycat"
    variables = copycat_variables(4)
    action = scm.META_ACTION
    action_names = ("left", "idle", "right", "faster", "slower")

    def __init__(
        self,
        *,
        horizon: int = 40,
        batch_size: Sequence[int] | torch.Size = (),
        seed: int | None = None,
        device: torch.device | str | None = "cpu",
        backend: str | TrafficBackend = "torch",
        traffic_config: TrafficConfig | Mapping | None = None,
        confounding_strength: float = 1.0,
        preset: str = "copycat",
        brake_prob: float | None = None,
        brake_persistence: float | None = None,
        k_on: float | None = None,
        k_off: float | None = None,
    ) -> None:
        self.traffic_config = scm.env_traffic_config(backend, traffic_config)
        p = self.preset_arguments(
            preset,
            brake_prob=brake_prob,
            brake_persistence=brake_persistence,
            k_on=k_on,
            k_off=k_off,
        )
        self.brake_prob = scm.check_probability("brake_prob", p["brake_prob"])
        self.brake_persistence = scm.check_probability("brake_persistence", p["brake_persistence"])
        self.k_on = scm.check_probability("k_on", p["k_on"])
        self.k_off = scm.check_probability("k_off", p["k_off"])
        self.variables = copycat_variables(self.traffic_config.lanes_count)
        n = self._init_env(horizon, batch_size, seed, device, confounding_strength, preset)
        self.backend = scm.build_backend(backend, n, traffic_config, self.device, horizon)
        s = self.confounding_strength
        #: ``P(K = 1 | X_{t-1} = SLOWER)``, ``P(K = 1)`` otherwise
        self.abs_probabilities = (s * self.k_on + (1.0 - s) * self.k_off, self.k_off)
        self._brake = scm.FogProcess(
            "markov", self.brake_prob, self.brake_persistence, n, self.generator
        )
        zeros = torch.zeros(n, dtype=torch.int64, device=self.device)
        self._nodes = {
            v.name: zeros.clone() if v.kind == "discrete" else zeros.float() for v in self.variables
        }
        self._nodes["expert_action"] = zeros.clone()
        self._braked = torch.zeros(n, dtype=torch.bool, device=self.device)

    # ------------------------------------------------------------------ SCM
    def _sample_nodes(self, state, brake: torch.Tensor) -> dict[str, torch.Tensor]:
        lanes, g = self.traffic_config.lanes_count, self.generator
        lane = state["ego_lane"]
        left, right = scm.lanes_open(state, lane, lanes)
        p_on, p_off = self.abs_probabilities
        p = torch.where(self._braked, p_on, p_off)
        nodes = {
            "D": scm.tailgating(state).long(),
            "L": lane,
            "A": left.long(),
            "B": right.long(),
            "K": scm.bernoulli(p, lane.shape, g).long(),
            "I": brake.long(),
            "speed": state["ego_speed"].to(torch.float32),
        }
        nodes["expert_action"] = scm.expert_action(
            prev_action=torch.zeros_like(lane),
            prev_lane=lane,
            has_prev=torch.zeros_like(self._braked),
            lane=lane,
            brake=brake,
            tailgate=nodes["D"].bool(),
            left_open=left,
            right_open=right,
            lanes=lanes,
        )
        return nodes

    def _publish(self) -> dict[str, torch.Tensor]:
        return {k: v.reshape(self.batch_size).clone() for k, v in self._nodes.items()}

    def _scm_reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        mask = mask.reshape(-1)
        seeds = self._simulator_seeds(mask)
        self.backend.reset(mask, seeds)
        self._braked = self._braked & ~mask
        fresh = self._sample_nodes(self.backend.state(), self._brake.reset(mask))
        for name, value in fresh.items():
            self._nodes[name] = torch.where(mask, value, self._nodes[name])
        return self._publish()

    def _scm_step(
        self, action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        action = action.reshape(-1)
        self.backend.step(action)
        state = self.backend.state()
        n = self._nodes
        no_fog = torch.zeros_like(self._braked)
        reward = scm.step_reward(
            action, n["D"].bool(), n["A"].bool(), n["B"].bool(), no_fog, state["ego_speed"]
        )
        self._braked = action == scm.SLOWER
        self._nodes = self._sample_nodes(state, self._brake.step())
        return (
            self._publish(),
            reward.reshape(self.batch_size),
            state["crashed"].reshape(self.batch_size),
        )

    # ------------------------------------------------------------------ causal diagram
    def step_template(self) -> StepTemplate:
        """The per-step structure of the mechanisms (see the module docstring).

        ``S`` (latent) is the traffic state; the brake light ``I`` is a latent chain
        (``I_{t-1} → I_t``); the ABS light's parent is the previous action
        (``X_{t-1} → K_t``, absent at ``confounding_strength = 0``).
        """
        from cil_torchrl.identify import StepTemplate

        edges = [
            *scm.ROAD_SENSOR_EDGES, ("I", "I", 1),
            ("D", "X", 0), ("I", "X", 0), ("A", "X", 0), ("B", "X", 0),
            *scm.ROAD_DYNAMICS_EDGES,
        ]  # fmt: skip
        if self.confounding_strength > 0:
            edges.append(("X", "K", 1))
        return StepTemplate(
            variables=["S", "I", "D", "L", "A", "B", "K", "X"],
            edges=edges,
            latent=["S", "I"],
            outcome=self.outcome,
            outcome_parents=["X", "D", "A", "B", "S"],
        )

    def causal_diagram(self, horizon: int | None = None) -> CausalDiagram:
        """The time-unrolled diagram of :meth:`step_template` over ``horizon`` steps.

        Examples:
            >>> env = CopycatHighwayEnv(horizon=2, seed=0)
            >>> from cil_torchrl.identify import check_sequential_pi_backdoor
            >>> g = env.causal_diagram()
            >>> history = ["A0", "B0", "D0", "L0", "X0", "A1", "B1", "D1", "L1"]
            >>> check_sequential_pi_backdoor(
            ...     g,
            ...     env.action_nodes(),
            ...     env.outcome_node(),
            ...     {"X0": ["A0", "B0", "D0"], "X1": [*history, "K1"]},
            ... )
            True
        """
        from cil_torchrl.identify import unroll

        return unroll(self.step_template(), self._check_horizon(horizon))

    # ------------------------------------------------------------------ rendering
    def render(self, index: int = 0, view: str = "truth") -> np.ndarray:
        """An ``rgb_array`` frame of env ``index``: the brake light (not in the ``"imitator"``
        view) and the ABS light (magenta, behind the ego). Never draws from the SCM stream."""
        frame, pixels = self.backend.render(index)
        n = {k: int(v[index]) for k, v in self._nodes.items() if k != "speed"}
        cfg = self.traffic_config
        step = int(self._step_count.reshape(-1)[index])
        text = f"t={step} D={n['D']} A={n['A']} B={n['B']} K={n['K']}"
        if view != "imitator":
            text += f" I={n['I']}"
        out = draw_traffic_overlays(
            frame, pixels, lane_width=cfg.lane_width, vehicle_length=cfg.vehicle_length, view=view,
            brake_light=bool(n["I"]), text=None,
        )  # fmt: skip
        if n["K"]:
            ego, scale = pixels["ego"], pixels_per_metre(pixels, cfg.lane_width)
            size = (0.8 * scale, 1.6 * scale)
            fill_rect(
                out,
                (ego[0] - cfg.vehicle_length * scale / 2 + size[0] / 2, ego[1]),
                size,
                ABS_COLOUR,
            )
        return caption(out, text)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.backend.close()
        super().close(raise_if_closed=raise_if_closed)
