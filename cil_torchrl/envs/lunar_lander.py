"""Lunar lander in gusts: gymnasium's ``LunarLander-v3`` (Box2D) as a confounded SCM.

A tower radios *hold* calls the expert pilot hears and the drone watching the landing does not;
a dashboard comm light flashes with incoming calls, but a gust's static lights it too. The gust
is gymnasium's own wind and turbulence, switched on for the steps it blows, and main-engine
thrust in a gust is expensive. Per step ``t``:

=========  ================================================================  ==========
node       mechanism                                                         seen by
=========  ================================================================  ==========
``U_t``    gust, ``Bern(u_prob)`` per step / once per episode / Markov        latent
``O_t``    gymnasium's 8-d observation of the lander state ``S_t``            observed
``R_t``    the tower's hold call, ``Bern(call_prob)`` i.i.d.                  latent
``W_t``    comm light, ``Bern(P(W=1 | R_t, U_t))``                           observed
``X_t``    engine command (expert: :func:`heuristic_action` of ``O_t``, or
           :func:`hold_action` when ``R_t = 1``)                              observed
``S_t+1``  Box2D: ``S_t`` under ``X_t``, gymnasium's wind and turbulence at
           ``wind_power U_t``, ``turbulence_power U_t``                       latent
``r_t``    gymnasium's reward minus ``gust_cost · m_power(X_t) · U_t``         latent
=========  ================================================================  ==========

The outcome ``Y_T = Σ_t r_t``; a crash, leaving the screen or coming to rest ends the episode
(gymnasium's ``terminated``), the horizon truncates it.

Why it bites (``docs/environments.md`` has the derivation): the causal imitator acts on
``P(hold | O_t) = call_prob`` and reproduces the expert; the naive one reads the comm light, which
in a gust is lit whatever the tower said, so it holds — fires the main engine — more often in
gusts, exactly where thrust costs ``gust_cost`` per unit of power.

Why the expert ignores the gust: an expert that reacted to ``U_t`` (a windsock the drone cannot
see) would open ``X_t <- U_t -> S_{t+1} -> Y``, which no set of observed nodes blocks; the hidden
cue the expert obeys is the call, which reaches ``Y`` only through ``X_t``.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np
import torch

from cil_torchrl.envs import _highway_scm as scm
from cil_torchrl.envs import rendering
from cil_torchrl.envs.common import ConfoundedEnv, Variable, binary

if TYPE_CHECKING:
    from tensordict import TensorDictBase

    from cil_torchrl.identify import CausalDiagram, StepTemplate

__all__ = [
    "GUST_MODES",
    "LANDER_PRESETS",
    "LEFT_ENGINE",
    "MAIN_ENGINE",
    "NOOP",
    "RIGHT_ENGINE",
    "LunarLanderContinuousEnv",
    "LunarLanderEnv",
    "heuristic_action",
    "hold_action",
    "main_engine_power",
    "require_box2d",
]

#: how the gust ``U`` evolves (the fog modes of the highway envs)
GUST_MODES = scm.FOG_MODES
#: gymnasium's discrete actions
NOOP, LEFT_ENGINE, MAIN_ENGINE, RIGHT_ENGINE = range(4)
#: gymnasium's observation bounds (all within this range), used for the spec and the encoding
OBS_BOUND = 10.0
#: an overlay marker's side (pixels) and colours
MARK = rendering.MARK
CALL_COLOUR = rendering.BRAKE_COLOUR
LIGHT_COLOUR = rendering.WARNING_COLOUR
GUST_COLOUR = (120, 200, 255)

#: preset name -> SCM arguments: ``"confounded"`` (the default: the regime where the naive
#: imitator's use of the comm light costs return), ``"gymnasium"`` (the underlying task: no gusts,
#: no calls, no gust cost — the expert is gymnasium's heuristic on plain ``LunarLander-v3``)
LANDER_PRESETS = MappingProxyType({
    "confounded": MappingProxyType({
        "u_prob": 0.3, "call_prob": 0.35, "w_probs": (0.95, 0.95, 0.95, 0.05), "gust": "per_step",
        "gust_persistence": 0.9, "wind_power": 10.0, "turbulence_power": 1.0, "gust_cost": 3.0,
    }),
    "gymnasium": MappingProxyType({
        "u_prob": 0.0, "call_prob": 0.0, "w_probs": (0.95, 0.95, 0.95, 0.05), "gust": "per_step",
        "gust_persistence": 0.9, "wind_power": 10.0, "turbulence_power": 1.0, "gust_cost": 0.0,
    }),
})  # fmt: skip

_OBSERVATION = Variable(
    "O", "continuous", observed=True, shape=(8,), low=-OBS_BOUND, high=OBS_BOUND,
    description="gymnasium observation: x, y, vx, vy, angle, angular velocity, leg contacts",
)  # fmt: skip
_VARIABLES = (
    _OBSERVATION,
    binary("W", observed=True, description="comm light (lit by calls; a gust's static lights it)"),
    binary("R", observed=False, description="tower's hold call (expert only)"),
    binary("U", observed=False, description="gust: gymnasium's wind and turbulence on"),
)


def require_box2d():
    """gymnasium's lunar-lander module; ImportError naming the ``box2d`` extra without Box2D."""
    try:
        from gymnasium.envs.box2d import lunar_lander
    except ImportError as err:
        raise ImportError(
            "the lunar-lander environments need Box2D: pip install 'cil-torchrl[box2d]' "
            f"(import failed: {err})"
        ) from err
    except Exception as err:  # gymnasium raises DependencyNotInstalled (not an ImportError)
        if type(err).__name__ != "DependencyNotInstalled":
            raise
        raise ImportError(
            f"the lunar-lander environments need Box2D: pip install 'cil-torchrl[box2d]' ({err})"
        ) from err
    return lunar_lander


def _heuristic_todo(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """gymnasium ``heuristic``'s ``(angle_todo, hover_todo)`` for a batch ``[..., 8]``."""
    x, y, vx, vy, angle, spin, leg0, leg1 = (obs[..., i] for i in range(8))
    angle_targ = np.clip(0.5 * x + vx, -0.4, 0.4)
    hover_targ = 0.55 * np.abs(x)
    contact = (leg0 != 0) | (leg1 != 0)
    angle_todo = np.where(contact, 0.0, (angle_targ - angle) * 0.5 - spin)
    hover_todo = np.where(contact, -0.5 * vy, (hover_targ - y) * 0.5 - 0.5 * vy)
    return angle_todo, hover_todo


def heuristic_action(obs: np.ndarray, continuous: bool) -> np.ndarray:
    """gymnasium's heuristic lander (``gymnasium.envs.box2d.lunar_lander.heuristic``), batched.

    Numpy, like the simulator it drives (on a handful of envs numpy is several times cheaper
    than torch's per-op overhead).

    Args:
        obs: observations ``[..., 8]``.
        continuous: the continuous action (``[..., 2]``: main, lateral) or the discrete one.

    Returns:
        ``[...]`` int64 actions in ``0..3``, or ``[..., 2]`` float32 in ``[-1, 1]``.

    Examples:
        >>> import numpy as np
        >>> obs = np.array([[0.0, 1.4, 0.0, -0.5, 0.0, 0.0, 0.0, 0.0]])
        >>> heuristic_action(obs, continuous=False), heuristic_action(obs, continuous=True)
        (array([0]), array([[-1., -0.]], dtype=float32))
    """
    angle_todo, hover_todo = _heuristic_todo(np.asarray(obs, np.float64))
    if continuous:
        return np.clip(np.stack([hover_todo * 20 - 1, -angle_todo * 20], -1), -1.0, 1.0).astype(
            np.float32
        )
    action = np.where(angle_todo > 0.05, LEFT_ENGINE, NOOP)
    action = np.where(angle_todo < -0.05, RIGHT_ENGINE, action)
    main = (hover_todo > np.abs(angle_todo)) & (hover_todo > 0.05)
    return np.where(main, MAIN_ENGINE, action).astype(np.int64)


def hold_action(obs: np.ndarray, base: np.ndarray, continuous: bool) -> np.ndarray:
    """The expert's answer to a hold call: full main engine while airborne and descending
    (arrest the descent), else ``base`` (the heuristic's action); the lateral command is kept.

    Examples:
        >>> import numpy as np
        >>> obs = np.array(
        ...     [
        ...         [0.0, 1.0, 0.0, -0.5, 0.0, 0.0, 0.0, 0.0],
        ...         [0.0, 0.0, 0.0, -0.1, 0.0, 0.0, 1.0, 1.0],
        ...     ]
        ... )
        >>> hold_action(obs, np.array([0, 0]), continuous=False)
        array([2, 0])
    """
    arrest = (obs[..., 6] == 0) & (obs[..., 7] == 0) & (obs[..., 3] < 0)
    if continuous:
        return np.stack([np.where(arrest, 1.0, base[..., 0]), base[..., 1]], -1).astype(np.float32)
    return np.where(arrest, MAIN_ENGINE, base).astype(np.int64)


def main_engine_power(
    action: np.ndarray | torch.Tensor, continuous: bool
) -> np.ndarray | torch.Tensor:
    """gymnasium's ``m_power`` of an action: 1 for the discrete main engine; for a continuous
    main command ``m > 0`` it is ``(clip(m, 0, 1) + 1) / 2`` (0.5..1), else 0.

    Computed in numpy (the env's simulators are); a tensor gives a tensor on its device.

    Examples:
        >>> import torch
        >>> main_engine_power(torch.tensor([[0.5, 0.0], [-0.2, 1.0]]), continuous=True)
        tensor([0.7500, 0.0000])
    """
    if isinstance(action, torch.Tensor):
        power = main_engine_power(action.cpu().numpy(), continuous)
        return torch.as_tensor(power, device=action.device)  # a 0-d action gives a numpy scalar
    if continuous:
        main = action[..., 0]
        return np.where(main > 0, (np.clip(main, 0.0, 1.0) + 1.0) * 0.5, 0.0)
    return (action == MAIN_ENGINE).astype(np.float32)


class LunarLanderEnv(ConfoundedEnv):
    """gymnasium's lunar lander with gusts, a hidden hold call and a comm light (discrete engines).

    Args:
        horizon: decisions per episode (gymnasium's ``TimeLimit`` is 1000; the heuristic lands in
            about 250).
        batch_size: ``()`` or ``(N,)``; one gymnasium simulator per entry.
        seed: seed of the SCM stream; each reset draws the simulators' seeds from it.
        device: where tensors live.
        confounding_strength: ``s`` in [0, 1]: ``P(W | R, U) = (1-s) w̄(R) + s w(R, U)`` with
            ``w̄(R)`` the gust-averaged table: at 0 the light carries no information about the
            gust (the diagram drops ``U → W``), at 1 it is ``w_probs``.
        u_prob: ``P(U_t = 1)`` (the stationary probability in every gust mode).
        call_prob: ``P(R_t = 1)``, a hold call.
        w_probs: ``P(W=1)`` for ``(R, U) = (1, 1), (1, 0), (0, 1), (0, 0)``.
        gust: ``"per_step"``, ``"episode"`` or ``"markov"``.
        gust_persistence: Markov gust: probability that ``U_t = U_{t-1}`` (else redrawn).
        wind_power: gymnasium's ``wind_power`` while a gust blows (0 in calm air).
        turbulence_power: gymnasium's ``turbulence_power`` while a gust blows.
        gust_cost: reward lost per unit of main-engine power fired in a gust.

    Examples:
        >>> env = LunarLanderEnv(horizon=5, batch_size=[2], seed=0)
        >>> td = env.rollout(5, env.expert_policy())
        >>> td["observed", "O"].shape, td["action"].shape, td["next", "reward"].shape
        (torch.Size([2, 5, 8]), torch.Size([2, 5]), torch.Size([2, 5, 1]))
        >>> sorted(td["observed"].keys()), sorted(td["latent"].keys())
        (['O', 'W'], ['R', 'U'])
    """

    continuous = False
    presets = LANDER_PRESETS
    experiment_preset = "confounded"
    variables = _VARIABLES
    action = Variable(
        "X", "discrete", observed=True, n=4, description="engine: NOOP, LEFT, MAIN, RIGHT"
    )
    #: names of the actions, for plots
    action_names = ("noop", "left", "main", "right")

    def __init__(
        self,
        *,
        horizon: int = 400,
        batch_size: Sequence[int] | torch.Size = (),
        seed: int | None = None,
        device: torch.device | str | None = "cpu",
        confounding_strength: float = 1.0,
        preset: str = "confounded",
        u_prob: float | None = None,
        call_prob: float | None = None,
        w_probs: Sequence[float] | None = None,
        gust: str | None = None,
        gust_persistence: float | None = None,
        wind_power: float | None = None,
        turbulence_power: float | None = None,
        gust_cost: float | None = None,
    ) -> None:
        lunar_lander = require_box2d()
        p = self.preset_arguments(
            preset, u_prob=u_prob, call_prob=call_prob, w_probs=w_probs, gust=gust,
            gust_persistence=gust_persistence, wind_power=wind_power,
            turbulence_power=turbulence_power, gust_cost=gust_cost,
        )  # fmt: skip
        self.u_prob = scm.check_probability("u_prob", p["u_prob"])
        self.call_prob = scm.check_probability("call_prob", p["call_prob"])
        self.w_probs = scm.check_distribution("w_probs", p["w_probs"], 4, normalised=False)
        self.gust = scm.check_choice("gust mode", p["gust"], GUST_MODES)
        self.gust_persistence = scm.check_probability("gust_persistence", p["gust_persistence"])
        for name, high in (("wind_power", 20.0), ("turbulence_power", 2.0)):
            if (
                not 0.0 <= float(p[name]) <= high
            ):  # gymnasium's recommended ranges; also rejects NaN
                raise ValueError(f"{name} must lie in [0, {high:g}], got {p[name]!r}")
        if not float(p["gust_cost"]) >= 0.0:
            raise ValueError(f"gust_cost must be >= 0, got {p['gust_cost']!r}")
        self.wind_power, self.turbulence_power = (
            float(p["wind_power"]),
            float(p["turbulence_power"]),
        )
        self.gust_cost = float(p["gust_cost"])
        n = self._init_env(horizon, batch_size, seed, device, confounding_strength, preset)
        self._sims = [
            lunar_lander.LunarLander(
                continuous=self.continuous, enable_wind=True, wind_power=0.0, turbulence_power=0.0
            )
            for _ in range(n)
        ]
        # ``warning_table`` indexes [cue, confounder]: here [R, U]
        self._light = scm.warning_table(
            self.w_probs, self.u_prob, self.confounding_strength
        ).numpy()
        self._gust = scm.FogProcess(
            self.gust, self.u_prob, self.gust_persistence, n, self.generator
        )
        # the nodes of the current step, flat [n, ...] numpy arrays (the simulators' own kind: on
        # a handful of envs torch's per-op overhead would dominate); replaced at every reset and
        # step, never written in place, as the published tensors share their memory
        zeros = np.zeros(n, np.int64)
        self._nodes = {"O": np.zeros((n, 8), np.float32), "W": zeros, "R": zeros, "U": zeros}
        self._nodes["expert_action"] = self._expert()
        self._finished = np.zeros(n, bool)

    @property
    def simulators(self) -> tuple:
        """The gymnasium ``LunarLander`` simulators, one per batch entry (read them, don't step
        them)."""
        return tuple(self._sims)

    # ------------------------------------------------------------------ SCM
    def _expert_given_call(self) -> tuple[np.ndarray, np.ndarray]:
        """The expert's action now without and with a hold call (flat batch)."""
        obs = self._nodes["O"]
        base = heuristic_action(obs, self.continuous)
        return base, hold_action(obs, base, self.continuous)

    def _expert(self) -> np.ndarray:
        base, held = self._expert_given_call()
        call = self._nodes["R"].astype(bool)
        return np.where(call[:, None] if self.continuous else call, held, base)

    def _uniforms(self, k: int) -> np.ndarray:
        """``[k, n]``: ``k`` successive draws of ``torch.rand(n)`` from the SCM stream."""
        n, g = len(self._sims), self.generator
        if g.device.type == "cpu":
            # the CPU generator fills a tensor element by element: one [k, n] draw is k draws of n
            return torch.rand((k, n), generator=g).numpy()
        return (
            torch.stack([torch.rand(n, generator=g, device=g.device) for _ in range(k)])
            .cpu()
            .numpy()
        )

    def _draw_cues(self, gust: torch.Tensor) -> dict[str, np.ndarray]:
        """The cues of the current step: the gust ``U_t`` (given), the call ``R_t`` and the comm
        light ``W_t`` (drawn)."""
        u = gust.cpu().numpy()
        call_draw, light_draw = self._uniforms(2)
        # compared in float32, as torch compares a float32 tensor with a Python float
        r = call_draw < np.float32(self.call_prob)
        w = light_draw < self._light[r.astype(np.int64), u.astype(np.int64)]
        return {"U": u.astype(np.int64), "R": r.astype(np.int64), "W": w.astype(np.int64)}

    def _publish(self) -> dict[str, torch.Tensor]:
        bs = self.batch_size
        return {
            k: torch.from_numpy(v.reshape((*bs, *v.shape[1:]))).to(self.device)
            for k, v in self._nodes.items()
        }

    def _scm_reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        mask = mask.reshape(-1)
        seeds = self._simulator_seeds(mask).tolist()
        starts = mask.cpu().numpy()
        rows = np.flatnonzero(starts).tolist()
        if rows:
            for i in rows:
                # gymnasium's reset ends with one no-op step, wind included: it must blow calm
                # (as in a fresh simulator), or the initial state would depend on the last
                # step's gust and a seeded reset would not reproduce the episode
                self._sims[i].wind_power = self._sims[i].turbulence_power = 0.0
            observation = self._nodes["O"].copy()
            observation[rows] = np.stack([self._sims[i].reset(seed=seeds[i])[0] for i in rows])
            self._nodes["O"] = observation
        self._finished = self._finished & ~starts
        for k, new in self._draw_cues(self._gust.reset(mask)).items():
            self._nodes[k] = np.where(starts, new, self._nodes[k])
        # the expert is a rule of (O, R): unchanged where no episode starts
        self._nodes["expert_action"] = self._expert()
        return self._publish()

    def _scm_step(
        self, action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        self._check_running(torch.from_numpy(self._finished))
        n = len(self._sims)
        commands = action.cpu().numpy().reshape(n, *self.action.shape)
        gust = self._nodes["U"].astype(bool)
        blowing = gust.tolist()
        # Python ints: what gymnasium's Discrete space checks
        orders = commands if self.continuous else commands.tolist()
        obs, reward = np.empty((n, 8), np.float32), np.empty(n, np.float64)
        terminated = np.empty(n, bool)
        for i, sim in enumerate(self._sims):
            sim.wind_power = self.wind_power if blowing[i] else 0.0
            sim.turbulence_power = self.turbulence_power if blowing[i] else 0.0
            obs[i], reward[i], terminated[i], _, _ = sim.step(orders[i])
        penalty = self.gust_cost * main_engine_power(commands, self.continuous) * gust
        reward = reward.astype(np.float32) - penalty
        self._finished = terminated.copy()  # the published flags are TorchRL's to rewrite
        self._nodes["O"] = obs
        self._nodes.update(self._draw_cues(self._gust.step()))
        self._nodes["expert_action"] = self._expert()
        bs = self.batch_size
        return (
            self._publish(),
            torch.from_numpy(reward.reshape(bs)).to(self.device),
            torch.from_numpy(terminated.reshape(bs)).to(self.device),
        )

    # ------------------------------------------------------------------ certificate hooks
    #: the hidden cue the expert obeys (:mod:`cil_torchrl.evaluation.certificate`)
    cue = "R"

    def cue_cells(self, tensordict: TensorDictBase | None = None) -> dict[str, torch.Tensor]:
        """Cells of the hold call's conditionals at the current step (certificate hook).

        The call ``R_t`` is drawn independently of everything before it, so ``P(R_t | O_t) =
        call_prob`` (causal: one cell) and ``P(R_t | O_t, W_t, U_t) = P(R_t | W_t, U_t)``
        (behaviour: ``(W_t, U_t)``) exactly. The naive ``P(R_t | O_t, W_t)`` is ``P(R_t | W_t)``
        exactly with per-step gusts (``U_t`` is then independent of ``O_t``); with episode or
        Markov gusts the lander's drift in ``O_t`` carries some information about ``U_t`` that
        the cell ``W_t`` ignores — an approximation. Reads the env's current step.
        """
        w, u = (torch.from_numpy(self._nodes[k]).to(self.device) for k in ("W", "U"))
        return {k: v.reshape(self.batch_size) for k, v in scm.signal_cells(w, u).items()}

    def expert_action_given_cue(self, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """``[*batch_size, 2, *action_shape]``: the expert's action now without and with a call."""
        actions = torch.as_tensor(np.stack(self._expert_given_call(), 1), device=self.device)
        return actions.reshape(*self.batch_size, 2, *self.action.shape)

    # ------------------------------------------------------------------ causal diagram
    def step_template(self) -> StepTemplate:
        """The per-step structure of the implemented mechanisms (see the module docstring).

        ``S`` (latent) is the Box2D state (terrain, legs, wind phase included); ``O`` is what the
        imitator sees of it. The gust ``U`` is a latent chain in the ``"markov"`` and
        ``"episode"`` modes (an episode's gust is a chain of copies, which d-separates alike) and
        acts on the next state: ``U_t → S_{t+1}``; it costs the main engine (``U_t → Y``) and,
        when ``confounding_strength > 0``, lights the comm light (``U_t → W_t``).
        """

        edges = [
            ("S", "O", 0), ("O", "X", 0), ("R", "X", 0), ("R", "W", 0),
            ("S", "S", 1), ("X", "S", 1), ("U", "S", 1),
        ]  # fmt: skip
        if self.confounding_strength > 0:
            edges.append(("U", "W", 0))
        return scm.signal_template(edges, self.outcome, chained=self.gust != "per_step")

    def causal_diagram(self, horizon: int | None = None) -> CausalDiagram:
        """The time-unrolled diagram of :meth:`step_template` over ``horizon`` steps.

        Examples:
            >>> env = LunarLanderEnv(horizon=2, seed=0)
            >>> from cil_torchrl.identify import find_sequential_pi_backdoor
            >>> result = find_sequential_pi_backdoor(
            ...     env.causal_diagram(), env.action_nodes(), env.outcome_node()
            ... )
            >>> result.imitable, any(v.startswith("W") for z in result.z_sets.values() for v in z)
            (True, False)
        """
        from cil_torchrl.identify import unroll

        return unroll(self.step_template(), self._check_horizon(horizon))

    # ------------------------------------------------------------------ rendering
    def render(self, index: int = 0, view: str = "truth") -> np.ndarray:
        """An ``rgb_array`` frame (``uint8``, ``400 x 600 x 3``) of simulator ``index``.

        Marks in the top-left corner: the comm light ``W`` (yellow, every view), the tower's call
        ``R`` (orange; ``"truth"`` and ``"expert"`` views) and, in the ``"truth"`` view, the gust
        ``U`` (a blue windsock streaming in the wind's direction). Rendering reads the state only:
        neither the SCM stream nor the simulators' random streams are touched. The simulators run
        without gymnasium's render mode, so the engines' flame particles (decoration only) are
        not drawn.
        """
        rendering.check_frame_request(view, index, len(self._sims))
        sim = self._sims[index]
        sim.render_mode = (
            "rgb_array"  # only while drawing: with a render mode gymnasium adds flame particles
        )
        try:
            frame = sim.render().copy()
        finally:
            sim.render_mode = None
        nodes = {k: int(self._nodes[k][index]) for k in ("W", "R", "U")}
        if nodes["U"] and view == "truth":
            rendering.fill_rect(frame, (6.0 * MARK, 2.5 * MARK), (3 * MARK, MARK // 2), GUST_COLOUR)
        step = int(self._step_count.reshape(-1)[index])
        return rendering.cue_marks(frame, nodes, step=step, view=view, confounder="U")

    def close(self, *, raise_if_closed: bool = True) -> None:
        for sim in self._sims:
            sim.close()
        super().close(raise_if_closed=raise_if_closed)


class LunarLanderContinuousEnv(LunarLanderEnv):
    """gymnasium's lunar lander with gusts, a hidden hold call and a comm light (continuous
    engines).

    Takes the arguments of :class:`LunarLanderEnv`; the action is gymnasium's continuous
    ``(main, lateral)`` in ``[-1, 1]²`` and a hold call sets the main command to 1.

    Examples:
        >>> env = LunarLanderContinuousEnv(horizon=3, batch_size=[2], seed=0)
        >>> td = env.rollout(3, env.expert_policy())
        >>> td["action"].shape, bool((td["action"].abs() <= 1).all())
        (torch.Size([2, 3, 2]), True)
    """

    continuous = True
    action = Variable("X", "continuous", observed=True, shape=(2,), low=-1.0, high=1.0,
                      description="engines: main and lateral command")  # fmt: skip
    action_names = None
