"""Sequential highway (paper §4.2.2, Fig. 4): fog, a noisy lane sensor, a privileged brake
light and a red-herring dashboard warning, on highway-env traffic.

Per step ``t`` (the physical traffic state ``S_t`` is the backend's state, latent):

* ``U_t`` fog ~ :class:`~cil_torchrl.envs._highway_scm.FogProcess` (per step, per episode or
  Markov);
* ``D_t`` = tailgating (front gap < 20 m) — from ``S_t``;
* ``L_t`` = lane reading: the true lane, in fog shifted by ``{-1, 0, +1} ~ l_dist`` — ``S_t, U_t``;
* ``I_t`` = brake light: ``Bern(i_prob)`` when the front car really brakes (commanded acceleration
  below -1 m/s²), ``Bern(1 - i_prob)`` otherwise — ``S_t`` (``brake_light="exogenous"``: pure
  noise);
* ``A_t`` / ``B_t`` = room to merge left / right of the *perceived* lane — ``S_t, L_t``;
* ``W_t`` ~ ``Bern(P(W | I_t, U_t))`` dashboard warning — ``I_t, U_t`` (fog-free at strength 0);
* ``X_t`` = action (expert: ``X_{t-1}, L_{t-1}, L_t, I_t, D_t, A_t, B_t``); a *trembling*
  expert (``expert_noise = ε > 0``) instead takes a uniformly random meta-action with probability
  ``ε``, by exogenous coins drawn per step (the diagram is unchanged);
* ``S_{t+1}`` = highway-env dynamics of ``S_t`` under ``X_t``;
* reward ``r_t`` from ``X_t, D_t, A_t, B_t, U_t`` and the ego's speed in ``S_{t+1}``; the outcome
  ``Y_T = Σ_t r_t`` (a crash ends the episode).

Presets (:attr:`HighwayEnv.presets`): ``"paper"`` is the reference parameterisation (the env's
default); ``"confounded"`` (the default of ``cil-torchrl experiment``) keeps every edge of Fig. 4
and changes three mechanisms so that the naive imitator's use of ``W`` costs return: the expert
slows for a brake light in every state (not only while tailgating) and the brake light is a coin
flip (``I_t ~ Bern(1/2)``, exogenous), fog blinds the dashboard warning (it relays the brake light
with the reference's 0.9 / 0.1 in clear weather and fires with 0.1 whatever ``I`` in fog), and
speeding up in fog earns the fog's reckless-driving penalty (-20) instead of half the speed.
``docs/environments.md`` derives what each does to the naive imitator.

References:
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
    * E. Leurent. "An Environment for Autonomous Driving Decision-Making". GitHub repository
      eleurent/highway-env, 2018.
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
from cil_torchrl.envs.rendering import draw_traffic_overlays

if TYPE_CHECKING:
    from tensordict import TensorDictBase

    from cil_torchrl.identify import CausalDiagram, StepTemplate

__all__ = ["HighwayEnv", "highway_variables", "HIGHWAY_PRESETS"]

#: preset name -> SCM arguments of :class:`HighwayEnv` (and
#: :class:`~cil_torchrl.envs.HighwayMDPEnv`)
HIGHWAY_PRESETS = MappingProxyType({
    "paper": MappingProxyType({
        "u_prob": 0.2, "l_dist": (0.2, 0.6, 0.2), "i_prob": 0.9, "w_probs": (0.9, 0.6, 0.4, 0.1),
        "fog": "per_step", "fog_persistence": 0.9, "brake_light": "physical",
        "brake_response": "tailgating", "fog_faster": "half_speed",
    }),
    "confounded": MappingProxyType({
        "u_prob": 0.2, "l_dist": (0.2, 0.6, 0.2), "i_prob": 0.5, "w_probs": (0.1, 0.9, 0.1, 0.1),
        "fog": "per_step", "fog_persistence": 0.9, "brake_light": "exogenous",
        "brake_response": "always", "fog_faster": "reckless",
    }),
})  # fmt: skip


def highway_variables(lanes: int) -> tuple[Variable, ...]:
    """The per-step variables of the sequential highway SCM on a road of ``lanes`` lanes."""
    return (
        binary("D", observed=True, description="tailgating: front gap below 20 m"),
        Variable(
            "L", "discrete", observed=True, n=lanes, description="lane reading (noisy in fog)"
        ),
        binary("A", observed=True, description="left lane (of the reading) open"),
        binary("B", observed=True, description="right lane (of the reading) open"),
        binary("W", observed=True, description="dashboard warning light (red herring)"),
        binary("I", observed=False, description="front car's brake light (expert only)"),
        binary("U", observed=False, description="fog"),
        Variable(
            "lane",
            "discrete",
            observed=False,
            n=lanes,
            description="true lane of the ego (part of S)",
        ),
        binary("brake", observed=False, description="front car really braking (part of S)"),
        Variable("speed", "continuous", observed=False, description="ego speed in m/s (part of S)"),
    )


class HighwayEnv(ConfoundedEnv):
    """The sequential highway SCM (paper Fig. 4) as a batched TorchRL environment.

    Args:
        horizon: decisions per episode (paper: 100); highway-env never truncates earlier.
        batch_size: ``()`` or ``(N,)`` independent highways.
        seed: seed of the SCM stream (episode seeds for the simulator are drawn from it).
        device: where tensors live.
        backend: ``"highway-env"`` (faithful, a few steps/s), ``"torch"`` (vectorised), or a
            :class:`TrafficBackend` instance holding ``N`` simulations.
        traffic_config: a :class:`TrafficConfig`, a dict of its fields, or ``None`` (highway-v0).
        confounding_strength: ``s`` in [0, 1]: ``P(W | I, U) = (1-s) w̄(I) + s w(I, U)`` with
            ``w̄(I)`` the fog-averaged table, so at 0 the warning light carries no information
            about the fog (and the diagram drops ``U → W``); at 1 it is the preset's table.
        preset: ``"paper"`` (default: the reference) or ``"confounded"`` (see the module
            docstring); every argument below defaults to the preset's value.
        u_prob: ``P(U_t = 1)``.
        l_dist: lane-reading offset ``(-1, 0, +1)`` probabilities in fog.
        i_prob: brake-light accuracy (exogenous: ``P(I_t = 1) = 1 - i_prob``).
        w_probs: ``P(W=1)`` for ``(I,U) = (1,1), (1,0), (0,1), (0,0)``.
        fog: ``"per_step"`` (reference), ``"episode"`` or ``"markov"``.
        fog_persistence: Markov fog: probability that ``U_t = U_{t-1}`` (else redrawn).
        brake_light: ``"physical"`` (``I`` follows the front car's real braking) or
            ``"exogenous"`` (``I`` independent noise, the reference's effective behaviour: see
            ``docs/environments.md`` for why only this variant is π-backdoor imitable).
        brake_response: the expert obeys the brake light ``"tailgating"`` (reference) or
            ``"always"``.
        fog_faster: reward of FASTER in fog: ``"half_speed"`` (reference) or ``"reckless"`` (-20).
        expert_noise: ``ε`` in [0, 1]: the expert trembles, taking a uniformly random meta-action
            with probability ``ε`` at each step (default 0: the rule always). Not part of a
            preset; with ``ε > 0`` every action has probability at least ``ε / 5`` in every state,
            so the latent cue moves the expert's odds by a finite factor (the true Γ of
            ``docs/bounds.md`` is finite). No random number is drawn for it at ``ε = 0``.

    Examples:
        >>> env = HighwayEnv(horizon=3, batch_size=[2], backend="torch", seed=0)
        >>> td = env.rollout(3, env.expert_policy(), break_when_any_done=False)
        >>> td["next", "observed", "L"].shape, td["next", "reward"].shape
        (torch.Size([2, 3]), torch.Size([2, 3, 1]))
        >>> sorted(td["observed"].keys())
        ['A', 'B', 'D', 'L', 'W']
    """

    variables = highway_variables(4)
    action = scm.META_ACTION
    presets = HIGHWAY_PRESETS
    experiment_preset = "confounded"
    cue = "I"

    def __init__(
        self,
        *,
        horizon: int = 100,
        batch_size: Sequence[int] | torch.Size = (),
        seed: int | None = None,
        device: torch.device | str | None = "cpu",
        backend: str | TrafficBackend = "highway-env",
        traffic_config: TrafficConfig | Mapping | None = None,
        confounding_strength: float = 1.0,
        preset: str = "paper",
        u_prob: float | None = None,
        l_dist: Sequence[float] | None = None,
        i_prob: float | None = None,
        w_probs: Sequence[float] | None = None,
        fog: str | None = None,
        fog_persistence: float | None = None,
        brake_light: str | None = None,
        brake_response: str | None = None,
        fog_faster: str | None = None,
        expert_noise: float = 0.0,
    ) -> None:
        p = self.preset_arguments(
            preset, u_prob=u_prob, l_dist=l_dist, i_prob=i_prob, w_probs=w_probs, fog=fog,
            fog_persistence=fog_persistence, brake_light=brake_light, brake_response=brake_response,
            fog_faster=fog_faster,
        )  # fmt: skip
        self.traffic_config = scm.env_traffic_config(backend, traffic_config)
        self.u_prob = scm.check_probability("u_prob", p["u_prob"])
        self.l_dist = scm.check_distribution("l_dist", p["l_dist"], 3, normalised=True)
        self.i_prob = scm.check_probability("i_prob", p["i_prob"])
        self.w_probs = scm.check_distribution("w_probs", p["w_probs"], 4, normalised=False)
        self.fog = scm.check_choice("fog mode", p["fog"], scm.FOG_MODES)
        self.fog_persistence = scm.check_probability("fog_persistence", p["fog_persistence"])
        self.brake_light = scm.check_choice("brake_light", p["brake_light"], scm.BRAKE_LIGHT_MODES)
        self.brake_response = scm.check_choice(
            "brake_response", p["brake_response"], scm.BRAKE_RESPONSES
        )
        self.fog_faster = scm.check_choice("fog_faster", p["fog_faster"], scm.FOG_FASTER_REWARDS)
        self.expert_noise = scm.check_probability("expert_noise", expert_noise)
        self.variables = highway_variables(self.traffic_config.lanes_count)
        n = self._init_env(horizon, batch_size, seed, device, confounding_strength, preset)
        self.backend = scm.build_backend(backend, n, traffic_config, self.device, horizon)
        self._warning = scm.warning_table(self.w_probs, self.u_prob, self.confounding_strength)
        self._fog = scm.FogProcess(self.fog, self.u_prob, self.fog_persistence, n, self.generator)
        zeros = torch.zeros(n, dtype=torch.int64, device=self.device)
        self._nodes: dict[str, torch.Tensor] = {
            v.name: zeros.clone() if v.kind == "discrete" else zeros.float() for v in self.variables
        }
        self._nodes["expert_action"] = zeros.clone()
        self._prev_action = zeros.clone()
        self._prev_lane = zeros.clone()
        self._has_prev = torch.zeros(n, dtype=torch.bool, device=self.device)
        # the trembling expert's coins of the current step: whether it trembles, and its action
        self._tremble = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._tremble_action = zeros.clone()

    # ------------------------------------------------------------------ SCM
    def _sample_nodes(self, state, fog: torch.Tensor) -> dict[str, torch.Tensor]:
        """Every node of the current step from the physical state ``S_t`` and the fog ``U_t``."""
        lanes, g = self.traffic_config.lanes_count, self.generator
        lane = state["ego_lane"]
        reading = scm.perceive_lane(lane, fog, self.l_dist, lanes, g)
        brake = scm.brake_light(state, self.i_prob, self.brake_light, g)
        warning = scm.warning_light(brake, fog, self._warning, g)
        left, right = scm.lanes_open(state, reading, lanes)
        return {
            "D": scm.tailgating(state).long(),
            "L": reading,
            "A": left.long(),
            "B": right.long(),
            "W": warning.long(),
            "I": brake.long(),
            "U": fog.long(),
            "lane": lane,
            "brake": scm.front_braking(state).long(),
            "speed": state["ego_speed"].to(torch.float32),
        }

    def _expert(self, brake: torch.Tensor | None = None) -> torch.Tensor:
        """The expert's action now, with the brake light ``brake`` (default: the real ``I_t``)."""
        n = self._nodes
        action = scm.expert_action(
            prev_action=self._prev_action,
            prev_lane=self._prev_lane,
            has_prev=self._has_prev,
            lane=n["L"],
            brake=n["I"].bool() if brake is None else brake,
            tailgate=n["D"].bool(),
            left_open=n["A"].bool(),
            right_open=n["B"].bool(),
            lanes=self.traffic_config.lanes_count,
            brake_response=self.brake_response,
        )
        if self.expert_noise > 0:  # the same coins whatever the brake light (counterfactuals)
            action = torch.where(self._tremble, self._tremble_action, action)
        return action

    def _draw_tremble(self, mask: torch.Tensor | None = None) -> None:
        """The trembling expert's coins of the new step (of the envs in ``mask``, at a reset)."""
        if self.expert_noise == 0:
            return
        g, n = self.generator, self._tremble.shape
        tremble = scm.bernoulli(self.expert_noise, n, g)
        action = torch.randint(self.action.n, n, generator=g, device=g.device)
        if mask is not None:
            tremble = torch.where(mask, tremble, self._tremble)
            action = torch.where(mask, action, self._tremble_action)
        self._tremble, self._tremble_action = tremble, action

    def _publish(self) -> dict[str, torch.Tensor]:
        return {k: v.reshape(self.batch_size) for k, v in self._nodes.items()}

    def _scm_reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        mask = mask.reshape(-1)
        seeds = self._simulator_seeds(mask)
        self.backend.reset(mask, seeds)
        fresh = self._sample_nodes(self.backend.state(), self._fog.reset(mask))
        for name, value in fresh.items():
            self._nodes[name] = torch.where(mask, value, self._nodes[name])
        self._has_prev = self._has_prev & ~mask
        self._draw_tremble(mask)
        self._nodes["expert_action"] = self._expert()
        return self._publish()

    def _scm_step(
        self, action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        action = action.reshape(-1)
        self.backend.step(action)
        state = self.backend.state()
        n = self._nodes
        reward = scm.step_reward(
            action,
            n["D"].bool(),
            n["A"].bool(),
            n["B"].bool(),
            n["U"].bool(),
            state["ego_speed"],
            self.fog_faster,
        )
        self._prev_action, self._prev_lane = action.clone(), n["L"].clone()
        self._has_prev = torch.ones_like(self._has_prev)
        self._nodes = self._sample_nodes(state, self._fog.step())
        self._draw_tremble()
        self._nodes["expert_action"] = self._expert()
        return (
            self._publish(),
            reward.reshape(self.batch_size),
            state["crashed"].reshape(self.batch_size),
        )

    # ------------------------------------------------------------------ certificate hooks
    def cue_cells(self, tensordict: TensorDictBase | None = None) -> dict[str, torch.Tensor]:
        """Cells of the brake light's conditionals at the current step (certificate hook).

        With the exogenous brake light ``I_t`` is independent of everything before ``W_t``, so
        ``P(I_t | Z_t) = P(I_t)`` (causal: one cell) and ``P(I_t | Z_t, W_t, U_t) = P(I_t | W_t,
        U_t)`` (behaviour: ``(W_t, U_t)``) exactly. The naive ``P(I_t | Z_t, W_t)`` depends on
        ``Z_t`` through what it says about the fog; its cell is ``(W_t, F_t)`` with ``F_t`` the
        expert's fog detector (the lane reading disagrees with the last lane and action) — an
        approximation: the rest of the window (past warnings, in episode or Markov fog) is not
        used. Reads the env's current step; ``tensordict`` is not needed.

        Raises:
            ValueError: with the physical brake light (``I`` then depends on the traffic, the
                cells above are wrong, and the env is not π-backdoor imitable anyway).
        """
        if self.brake_light != "exogenous":
            raise ValueError(
                "the certificate needs brake_light='exogenous' (the physical brake light is not "
                "imitable)"
            )
        n = self._nodes
        evidence = scm.fog_evidence(
            prev_action=self._prev_action,
            prev_lane=self._prev_lane,
            has_prev=self._has_prev,
            lane=n["L"],
            lanes=self.traffic_config.lanes_count,
        )
        cells = {
            "causal": torch.zeros_like(n["W"]),
            "naive": 2 * n["W"] + evidence.long(),
            "behaviour": 2 * n["W"] + n["U"],
        }
        return {k: v.reshape(self.batch_size) for k, v in cells.items()}

    def expert_latent_cells(self, episodes: TensorDictBase) -> torch.Tensor:
        """``[N, T]`` long: the cell of what the expert's rule reads beyond a step's observed nodes.

        The rule reads the brake light ``I_t`` and the fog detector ``F_t`` (the lane reading
        disagrees with the last lane and action) besides ``D_t, A_t, B_t``; the cell is
        ``2 I_t + F_t``. The traffic and the fog reach the expert's action only through these
        cells, so they are the latent ``u`` of the true Γ (``docs/bounds.md`` §3).

        Args:
            episodes: collected ``[N, T]`` episodes of this env (``collect_episodes``' layout).

        Examples:
            >>> from cil_torchrl.data import collect_episodes
            >>> env = HighwayEnv(horizon=4, batch_size=[2], backend="torch", seed=0)
            >>> episodes = collect_episodes(env, env.expert_policy(), 2, progress=False)
            >>> env.expert_latent_cells(episodes).shape
            torch.Size([2, 4])
        """
        return 2 * episodes.get(("latent", "I")) + self._episode_fog_evidence(episodes).long()

    def expert_propensity(self, episodes: TensorDictBase) -> torch.Tensor:
        """``[N, T, 5]``: the expert's exact ``P(x | inputs)`` at each step of ``episodes``.

        The rule's action from the step's ``D, A, B``, ``I`` and fog detector (one-hot), mixed
        with the uniform law by ``expert_noise``: ``(1 - ε) 1[x = rule] + ε / 5``. It depends on
        the step only through the observed nodes and :meth:`expert_latent_cells`.

        Examples:
            >>> from cil_torchrl.data import collect_episodes
            >>> env = HighwayEnv(horizon=4, batch_size=[2], backend="torch", seed=0)
            >>> episodes = collect_episodes(env, env.expert_policy(), 2, progress=False)
            >>> p = env.expert_propensity(episodes)  # a deterministic expert: its own actions
            >>> bool((p.argmax(-1) == episodes["action"]).all()), p.sum(-1).unique().tolist()
            (True, [1.0])
        """
        observed = episodes.get("observed")
        lane, action = observed.get("L"), episodes.get("action")
        rule = scm.expert_action(
            prev_action=action.roll(1, -1),
            prev_lane=lane.roll(1, -1),
            has_prev=self._has_previous_step(lane),
            lane=lane,
            brake=episodes.get(("latent", "I")).bool(),
            tailgate=observed.get("D").bool(),
            left_open=observed.get("A").bool(),
            right_open=observed.get("B").bool(),
            lanes=self.traffic_config.lanes_count,
            brake_response=self.brake_response,
        )
        onehot = torch.nn.functional.one_hot(rule, self.action.n).double()
        return (1 - self.expert_noise) * onehot + self.expert_noise / self.action.n

    @staticmethod
    def _has_previous_step(lane: torch.Tensor) -> torch.Tensor:
        has_prev = torch.zeros_like(lane, dtype=torch.bool)
        has_prev[..., 1:] = True
        return has_prev

    def _episode_fog_evidence(self, episodes: TensorDictBase) -> torch.Tensor:
        """``[N, T]`` bool: the expert's fog detector at each step of collected episodes."""
        lane = episodes.get(("observed", "L"))
        return scm.fog_evidence(
            prev_action=episodes.get("action").roll(1, -1),
            prev_lane=lane.roll(1, -1),
            has_prev=self._has_previous_step(lane),
            lane=lane,
            lanes=self.traffic_config.lanes_count,
        )

    def expert_action_given_cue(self, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """``[*batch_size, 2]``: the expert's action now with the brake light off and on."""
        n = self._nodes["I"]
        off, on = torch.zeros_like(n, dtype=torch.bool), torch.ones_like(n, dtype=torch.bool)
        actions = torch.stack([self._expert(off), self._expert(on)], -1)
        return actions.reshape(*self.batch_size, 2)

    # ------------------------------------------------------------------ causal diagram
    def step_template(self) -> StepTemplate:
        """The per-step structure of the implemented mechanisms (see the module docstring).

        ``S`` (latent) is the physical traffic state: it causes ``D, L, A, B`` (and ``I`` when the
        brake light is physical), evolves as ``S_{t-1}, X_{t-1} → S_t``, and feeds the reward
        (ego speed after the action, crashes). The fog is a :class:`Confounder` of ``L``, ``Y``
        and, when ``confounding_strength > 0``, ``W``.
        """
        from cil_torchrl.identify import Confounder, StepTemplate

        edges = [
            *scm.ROAD_SENSOR_EDGES, ("I", "W", 0),
            ("D", "X", 0), ("L", "X", 0), ("I", "X", 0), ("A", "X", 0), ("B", "X", 0),
            ("X", "X", 1), ("L", "X", 1),
            *scm.ROAD_DYNAMICS_EDGES,
        ]  # fmt: skip
        if self.brake_light == "physical":
            edges.append(("S", "I", 0))
        fog_children = ["L", "Y"] + (["W"] if self.confounding_strength > 0 else [])
        return StepTemplate(
            variables=["S", "D", "L", "I", "A", "B", "W", "X"],
            edges=edges,
            latent=["S", "I"],
            confounders=[Confounder("U", children=fog_children, mode=self.fog)],
            outcome=self.outcome,
            outcome_parents=["X", "D", "A", "B", "S"],
            outcome_mode=self._outcome_mode,
        )

    _outcome_mode = "terminal"

    def causal_diagram(self, horizon: int | None = None) -> CausalDiagram:
        """The time-unrolled diagram of :meth:`step_template` over ``horizon`` steps.

        Examples:
            >>> env = HighwayEnv(horizon=2, backend="torch", seed=0, brake_light="exogenous")
            >>> from cil_torchrl.identify import find_sequential_pi_backdoor
            >>> g = env.causal_diagram()
            >>> sorted(
            ...     find_sequential_pi_backdoor(g, env.action_nodes(), env.outcome_node()).z_sets[
            ...         "X1"
            ...     ]
            ... )
            ['A0', 'A1', 'B0', 'B1', 'D0', 'D1', 'L0', 'L1', 'X0']
        """
        from cil_torchrl.identify import unroll

        return unroll(self.step_template(), self._check_horizon(horizon))

    # ------------------------------------------------------------------ rendering
    def render(self, index: int = 0, view: str = "truth") -> np.ndarray:
        """An ``rgb_array`` frame of env ``index`` with the SCM overlays of the paper's Fig. 3.

        ``view`` is ``"truth"`` (fog haze drawn), ``"expert"`` or ``"imitator"`` (no brake light).
        Rendering never draws from the SCM stream.
        """
        frame, pixels = self.backend.render(index)
        n = {k: int(v[index]) for k, v in self._nodes.items() if k != "speed"}
        cfg = self.traffic_config
        step = int(self._step_count.reshape(-1)[index])
        text = f"t={step} L={n['L']} D={n['D']} A={n['A']} B={n['B']} W={n['W']}"
        if view != "imitator":
            text += f" I={n['I']}"
        return draw_traffic_overlays(
            frame,
            pixels,
            lane_width=cfg.lane_width,
            vehicle_length=cfg.vehicle_length,
            view=view,
            fog=bool(n["U"]),
            true_lane=n["lane"],
            perceived_lane=n["L"],
            brake_light=bool(n["I"]),
            warning=bool(n["W"]),
            text=text,
        )

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.backend.close()
        super().close(raise_if_closed=raise_if_closed)
