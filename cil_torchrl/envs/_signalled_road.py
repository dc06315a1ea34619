"""The SCM shared by the merge and roundabout envs: a hidden signal, weather and a dashboard lamp.

A highway-env task (one simulator per batch entry) becomes a time-unrolled SCM. Per step ``t``:

=========  ================================================================  ==========
node       mechanism                                                         seen by
=========  ================================================================  ==========
``S_t``    the highway-env simulator state (every vehicle)                   latent
``O_t``    features of ``S_t`` (:meth:`SignalledRoadEnv._features`)          observed
``R_t``    another driver's signal, ``Bern(signal_prob)`` i.i.d.             latent
``U_t``    the weather, ``Bern(u_prob)`` per step / once per episode /       latent
           Markov (the fog modes of the highway envs)
``W_t``    dashboard lamp, ``Bern(P(W=1 | R_t, U_t))``                       observed
``X_t``    meta-action (expert: the env's rule of ``O_t`` and ``R_t``)        observed
``S_t+1``  highway-env's dynamics of ``S_t`` under ``X_t``                   latent
``r_t``    highway-env's reward minus ``weather_cost`` when ``U_t = 1`` and   latent
           ``X_t`` is one of the env's :attr:`~SignalledRoadEnv.weather_costly`
=========  ================================================================  ==========

The outcome is ``Y_T = Σ_t r_t``; highway-env's own termination (a crash; for merge also
passing the ramp) ends an episode, the horizon truncates it.

The signal is exogenous: it changes what the expert does, never the other driver's motion
(highway-env's vehicles drive their own IDM). A signal that moved the other car would open
``X_t <- R_t -> S_{t+1} -> Y``, which no set of observed nodes blocks; this one reaches ``Y``
only through ``X_t``, so the env is π-backdoor imitable, with every adjustment set free of
``W_t`` (a collider on ``R_t -> W_t <- U_t -> Y``). The weather changes the reward of some
actions, not highway-env's physics.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING, ClassVar

import numpy as np
import torch

from cil_torchrl.envs import _highway_scm as scm
from cil_torchrl.envs import _highway_sims as sims
from cil_torchrl.envs import rendering
from cil_torchrl.envs.common import ConfoundedEnv, Variable, binary

if TYPE_CHECKING:
    from tensordict import TensorDictBase

    from cil_torchrl.identify import CausalDiagram, StepTemplate

__all__ = [
    "FEATURE_BOUND",
    "LANE_LEFT",
    "IDLE",
    "LANE_RIGHT",
    "FASTER",
    "SLOWER",
    "WEATHER_MODES",
    "META_ACTION",
    "SignalledRoadEnv",
    "front_gap",
    "road_presets",
    "road_variables",
]

#: highway-env's ``DiscreteMetaAction`` indices
LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(5)
#: how the weather ``U`` evolves (the fog modes of the highway envs)
WEATHER_MODES = scm.FOG_MODES
#: every feature of ``O`` is scaled to lie in ``[-FEATURE_BOUND, FEATURE_BOUND]`` (and clipped)
FEATURE_BOUND = 1.0
#: the longest gap (m) a feature reports; farther or absent vehicles read as this far
GAP_CAP = 100.0
#: an overlay marker's side (pixels) and colours
MARK = rendering.MARK
SIGNAL_COLOUR = rendering.BRAKE_COLOUR
LAMP_COLOUR = rendering.WARNING_COLOUR

META_ACTION = scm.META_ACTION


def road_variables(
    features: Sequence[str], signal: str, lamp: str, weather: str
) -> tuple[Variable, ...]:
    """The per-step variables of a signalled-road SCM (``O``, ``W``, ``R``, ``U``)."""
    return (
        Variable(
            "O", "continuous", observed=True, shape=(len(features),), low=-FEATURE_BOUND,
            high=FEATURE_BOUND, description="features: " + ", ".join(features),
        ),
        binary("W", observed=True, description=lamp),
        binary("R", observed=False, description=signal + " (expert only)"),
        binary("U", observed=False, description=weather),
    )  # fmt: skip


def road_presets(w_probs: Sequence[float]) -> Mapping[str, Mapping[str, object]]:
    """The presets of a signalled road whose lamp lights with ``w_probs`` (``P(W=1)`` for
    ``(R, U) = (1, 1), (1, 0), (0, 1), (0, 0)``).

    ``"confounded"``: the regime where the naive imitator's use of the lamp costs return;
    ``"highway-env"``: the underlying task (no weather, no signal, no weather cost — the
    expert's base rule on plain highway-env).

    Examples:
        >>> road_presets((0.95, 0.95, 0.95, 0.05))["highway-env"]["signal_prob"]
        0.0
    """
    lamp = {"w_probs": w_probs, "weather": "per_step", "weather_persistence": 0.9}
    return MappingProxyType(
        {
            "confounded": MappingProxyType(
                {"u_prob": 0.3, "signal_prob": 0.35, **lamp, "weather_cost": 1.0}
            ),
            "highway-env": MappingProxyType(
                {"u_prob": 0.0, "signal_prob": 0.0, **lamp, "weather_cost": 0.0}
            ),
        }
    )


def front_gap(road, vehicle, lane_index=None) -> tuple[float, float]:
    """``(gap, closing speed)`` to the nearest vehicle ahead of ``vehicle`` on ``lane_index``
    (default: its own lane): bumper-to-bumper distance capped at :data:`GAP_CAP`, and
    ``vehicle.speed - front.speed`` (``0`` without a vehicle ahead)."""
    front, _ = road.neighbour_vehicles(vehicle, lane_index or vehicle.lane_index)
    if front is None:
        return GAP_CAP, 0.0
    gap = float(np.linalg.norm(front.position - vehicle.position)) - vehicle.LENGTH
    return min(gap, GAP_CAP), float(vehicle.speed - front.speed)


class SignalledRoadEnv(ConfoundedEnv):
    """Base class of the highway-env tasks with a hidden signal, weather and a dashboard lamp.

    Subclasses set :attr:`task` (the ``highway_env.envs`` class), :attr:`variables` (from
    :func:`road_variables`), :attr:`weather_costly`, :attr:`presets`, the feature scales
    :attr:`feature_scales`, and implement :meth:`_features` (raw features of one simulator) and
    :meth:`expert_rule` (the expert's action from scaled features and the signal).

    Args:
        horizon: decisions per episode (``None``: the task's :attr:`default_horizon`).
        batch_size: ``()`` or ``(N,)``; one highway-env simulator per entry.
        seed: seed of the SCM stream; each reset draws the simulators' seeds from it.
        device: where tensors live.
        confounding_strength: ``s`` in [0, 1]: ``P(W | R, U) = (1-s) w̄(R) + s w(R, U)`` with
            ``w̄(R)`` the weather-averaged table: at 0 the lamp carries no information about the
            weather (the diagram drops ``U -> W``), at 1 it is ``w_probs``.
        preset: a key of :attr:`presets`; every argument below defaults to the preset's value.
        u_prob: ``P(U_t = 1)`` (the stationary probability in every weather mode).
        signal_prob: ``P(R_t = 1)``.
        w_probs: ``P(W=1)`` for ``(R, U) = (1, 1), (1, 0), (0, 1), (0, 0)``.
        weather: ``"per_step"``, ``"episode"`` or ``"markov"``.
        weather_persistence: Markov weather: probability that ``U_t = U_{t-1}`` (else redrawn).
        weather_cost: reward lost by an action of :attr:`weather_costly` while ``U_t = 1``.
        sim_config: extra highway-env config (copied; ``duration`` and ``observation`` are
            always overridden).

    Raises:
        ValueError: a probability outside [0, 1], an unknown weather mode, a negative cost.
    """

    action = META_ACTION
    experiment_preset = "confounded"
    cue = "R"
    #: the ``highway_env.envs`` class simulated
    task: ClassVar[str]
    #: meta-actions whose reward drops by ``weather_cost`` in bad weather
    weather_costly: ClassVar[tuple[int, ...]]
    #: raw feature ``i`` is divided by ``feature_scales[i]`` (then clipped to ±FEATURE_BOUND)
    feature_scales: ClassVar[tuple[float, ...]]
    #: the weather's colour in the ``"truth"`` view
    weather_colour: ClassVar[tuple[int, int, int]]
    #: the weather's caption in the ``"truth"`` view
    weather_name: ClassVar[str]
    #: decisions per episode unless told otherwise
    default_horizon: ClassVar[int]

    def __init__(
        self,
        *,
        horizon: int | None = None,
        batch_size: Sequence[int] | torch.Size = (),
        seed: int | None = None,
        device: torch.device | str | None = "cpu",
        confounding_strength: float = 1.0,
        preset: str = "confounded",
        u_prob: float | None = None,
        signal_prob: float | None = None,
        w_probs: Sequence[float] | None = None,
        weather: str | None = None,
        weather_persistence: float | None = None,
        weather_cost: float | None = None,
        sim_config: Mapping | None = None,
    ) -> None:
        p = self.preset_arguments(
            preset, u_prob=u_prob, signal_prob=signal_prob, w_probs=w_probs, weather=weather,
            weather_persistence=weather_persistence, weather_cost=weather_cost,
        )  # fmt: skip
        self.u_prob = scm.check_probability("u_prob", p["u_prob"])
        self.signal_prob = scm.check_probability("signal_prob", p["signal_prob"])
        self.w_probs = scm.check_distribution("w_probs", p["w_probs"], 4, normalised=False)
        self.weather = scm.check_choice("weather mode", p["weather"], WEATHER_MODES)
        self.weather_persistence = scm.check_probability(
            "weather_persistence", p["weather_persistence"]
        )
        try:
            cost = float(p["weather_cost"])
        except (TypeError, ValueError):
            cost = float("nan")
        if not cost >= 0.0:  # also rejects NaN
            raise ValueError(f"weather_cost must be a number >= 0, got {p['weather_cost']!r}")
        self.weather_cost = cost
        if sim_config is not None and not isinstance(sim_config, Mapping):
            raise ValueError(f"sim_config must be a mapping, got {type(sim_config).__name__}")
        self.sim_config = dict(sim_config or {})
        horizon = self.default_horizon if horizon is None else horizon
        n = self._init_env(horizon, batch_size, seed, device, confounding_strength, preset)
        self._sims = sims.build_simulators(self.task, self.sim_config, n)
        self._tracked: list = [None] * n
        self._scales = np.asarray(self.feature_scales, np.float64)
        self._costly = torch.tensor(self.weather_costly, device=self.device)
        # ``warning_table`` indexes [cue, confounder]: here [R, U]
        self._lamp = scm.warning_table(self.w_probs, self.u_prob, self.confounding_strength).to(
            self.device
        )
        self._weather = scm.FogProcess(
            self.weather, self.u_prob, self.weather_persistence, n, self.generator
        )
        self._nodes = scm.signal_nodes(n, len(self.feature_scales), self.device)
        self._nodes["expert_action"] = torch.zeros(n, dtype=torch.int64, device=self.device)
        self._finished = torch.zeros(n, dtype=torch.bool, device=self.device)

    @property
    def simulators(self) -> tuple:
        """The highway-env simulators, one per batch entry (read them, don't step them)."""
        return tuple(self._sims)

    # ------------------------------------------------------------------ task hooks
    @abc.abstractmethod
    def _track(self, sim):
        """The vehicle of a freshly reset simulator whose driver signals (kept for the episode)."""

    @abc.abstractmethod
    def _features(self, sim, tracked) -> Sequence[float]:
        """The raw (unscaled) features of one simulator's current state."""

    @staticmethod
    @abc.abstractmethod
    def expert_rule(features: np.ndarray, signal: np.ndarray) -> np.ndarray:
        """The expert's meta-action from scaled features ``[n, k]`` and the signal ``[n]``."""

    # ------------------------------------------------------------------ SCM
    def _read_features(self, rows: Sequence[int]) -> None:
        if not rows:
            return
        raw = np.array([self._features(self._sims[i], self._tracked[i]) for i in rows])
        scaled = np.clip(raw / self._scales, -FEATURE_BOUND, FEATURE_BOUND)
        self._nodes["O"][rows] = torch.as_tensor(scaled, dtype=torch.float32, device=self.device)

    def _expert_given_signal(self) -> tuple[np.ndarray, np.ndarray]:
        """The expert's action now without and with the signal (flat batch)."""
        obs = self._nodes["O"].cpu().numpy()
        n = obs.shape[0]
        return (
            self.expert_rule(obs, np.zeros(n, bool)),
            self.expert_rule(obs, np.ones(n, bool)),
        )

    def _draw_cues(self, weather: torch.Tensor) -> None:
        """The signal ``R_t``, the lamp ``W_t`` and the expert's ``X_t`` of the current step."""
        n = self._nodes
        n["U"] = weather.long()
        n["R"] = scm.bernoulli(self.signal_prob, weather.shape, self.generator).long()
        n["W"] = scm.warning_light(n["R"].bool(), weather, self._lamp, self.generator).long()
        off, on = self._expert_given_signal()
        signal = n["R"].cpu().numpy().astype(bool)
        n["expert_action"] = torch.as_tensor(np.where(signal, on, off), device=self.device)

    def _publish(self) -> dict[str, torch.Tensor]:
        bs = self.batch_size
        return {
            k: v.reshape(torch.Size([*bs, *v.shape[1:]])).clone() for k, v in self._nodes.items()
        }

    def _scm_reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        mask = mask.reshape(-1)
        seeds = self._simulator_seeds(mask)
        rows = sims.reset_simulators(self._sims, mask, seeds)
        for i in rows:
            self._tracked[i] = self._track(self._sims[i])
        self._read_features(rows)
        self._finished = self._finished & ~mask
        previous = {k: v.clone() for k, v in self._nodes.items() if k != "O"}
        self._draw_cues(self._weather.reset(mask))
        for k, old in previous.items():
            self._nodes[k] = torch.where(mask, self._nodes[k], old)
        return self._publish()

    def _scm_step(
        self, action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        self._check_running(self._finished)
        action = action.reshape(-1)
        n = len(self._sims)
        reward, terminated = np.empty(n, np.float64), np.empty(n, bool)
        for i, (sim, command) in enumerate(zip(self._sims, action.tolist(), strict=True)):
            _, reward[i], terminated[i], _, _ = sim.step(command)
        self._read_features(range(n))
        costly = torch.isin(action, self._costly) & self._nodes["U"].bool()
        reward = torch.as_tensor(reward, dtype=torch.float32, device=self.device)
        reward = reward - self.weather_cost * costly.to(torch.float32)
        terminated = torch.as_tensor(terminated, device=self.device)
        self._finished = terminated.clone()
        self._draw_cues(self._weather.step())
        return self._publish(), reward.reshape(self.batch_size), terminated.reshape(self.batch_size)

    # ------------------------------------------------------------------ certificate hooks
    def cue_cells(self, tensordict: TensorDictBase | None = None) -> dict[str, torch.Tensor]:
        """Cells of the signal's conditionals at the current step (certificate hook).

        ``R_t`` is drawn independently of everything before it, so ``P(R_t | Z_t) =
        signal_prob`` (causal: one cell) and ``P(R_t | Z_t, W_t, U_t) = P(R_t | W_t, U_t)``
        (behaviour: ``(W_t, U_t)``) exactly. The naive ``P(R_t | Z_t, W_t)`` is ``P(R_t | W_t)``
        exactly with per-step weather (``U_t`` is then independent of ``Z_t``); with episode or
        Markov weather the past lamps in ``Z_t`` carry information about ``U_t`` that the cell
        ``W_t`` ignores — an approximation. Reads the env's current step.

        Examples:
            >>> from cil_torchrl.envs import MergeEnv
            >>> env = MergeEnv(horizon=2, batch_size=(3,), seed=0)
            >>> td = env.reset()
            >>> cells = env.cue_cells(td)
            >>> bool((cells["naive"] == td["observed", "W"]).all()), cells["causal"].tolist()
            (True, [0, 0, 0])
        """
        cells = scm.signal_cells(self._nodes["W"], self._nodes["U"])
        return {k: v.reshape(self.batch_size) for k, v in cells.items()}

    def expert_action_given_cue(self, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """``[*batch_size, 2]``: the expert's action now without and with the signal."""
        actions = torch.as_tensor(np.stack(self._expert_given_signal(), 1), device=self.device)
        return actions.reshape(*self.batch_size, 2)

    # ------------------------------------------------------------------ causal diagram
    def step_template(self) -> StepTemplate:
        """The per-step structure of the implemented mechanisms (see the module docstring).

        ``S`` (latent) is the simulator state, ``O`` the features the imitator sees of it. The
        weather ``U`` is a latent chain in the ``"markov"`` and ``"episode"`` modes (an
        episode's weather is a chain of copies, which d-separates alike); it changes the reward
        (``U_t -> Y``) and, when the lamp's table depends on it (``confounding_strength > 0``
        and ``w_probs`` not flat in ``U``), the lamp (``U_t -> W_t``).
        """

        edges = [
            ("S", "O", 0), ("O", "X", 0), ("R", "X", 0),
            ("S", "S", 1), ("X", "S", 1),
        ]  # fmt: skip
        if bool((self._lamp_table()[0] != self._lamp_table()[1]).any()):
            edges.append(("R", "W", 0))
        if bool((self._lamp_table()[:, 0] != self._lamp_table()[:, 1]).any()):
            edges.append(("U", "W", 0))
        return scm.signal_template(edges, self.outcome, chained=self.weather != "per_step")

    def _lamp_table(self) -> torch.Tensor:
        return scm.warning_table(self.w_probs, self.u_prob, self.confounding_strength)

    def causal_diagram(self, horizon: int | None = None) -> CausalDiagram:
        """The time-unrolled diagram of :meth:`step_template` over ``horizon`` steps.

        Examples:
            >>> from cil_torchrl.envs import MergeEnv
            >>> from cil_torchrl.identify import find_sequential_pi_backdoor
            >>> env = MergeEnv(horizon=2, seed=0)
            >>> g = env.causal_diagram()
            >>> result = find_sequential_pi_backdoor(g, env.action_nodes(), env.outcome_node())
            >>> result.imitable, any(v.startswith("W") for z in result.z_sets.values() for v in z)
            (True, False)
        """
        from cil_torchrl.identify import unroll

        return unroll(self.step_template(), self._check_horizon(horizon))

    # ------------------------------------------------------------------ rendering
    def render(self, index: int = 0, view: str = "truth") -> np.ndarray:
        """An ``rgb_array`` frame (``uint8``) of simulator ``index`` with the SCM overlays.

        Marks in the top-left corner: the lamp ``W`` (yellow, every view), the signal ``R``
        (orange; ``"truth"`` and ``"expert"`` views); in the ``"truth"`` view bad weather
        (``U = 1``) tints the frame. Rendering reads the state only: neither the SCM stream nor
        the simulators' random streams are touched.
        """
        rendering.check_frame_request(view, index, len(self._sims))
        frame = sims.render_simulator(self._sims[index]).copy()
        nodes = {k: int(self._nodes[k][index]) for k in ("W", "R", "U")}
        if nodes["U"] and view == "truth":
            frame = rendering.fog_haze(frame, colour=self.weather_colour)
        step = int(self._step_count.reshape(-1)[index])
        return rendering.cue_marks(frame, nodes, step=step, view=view, confounder=self.weather_name)

    def close(self, *, raise_if_closed: bool = True) -> None:
        for sim in self._sims:
            sim.close()
        super().close(raise_if_closed=raise_if_closed)
