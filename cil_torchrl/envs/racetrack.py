"""The racetrack environment: continuous steering, an impaired driver and a red-herring warning.

highway-env's ``racetrack-v0`` (no other vehicles, ego at a constant 10 m/s, 5 decisions/s) as a
time-unrolled SCM, one simulator per batch entry (paper §4.3, Fig. 6–7). Per episode and step:

=========  ==============================================================  ==========
node       mechanism                                                       seen by
=========  ==============================================================  ==========
``D``      driver impaired, ``Bern(d_prob)``: once per episode (a drunk     latent
           driver, ``impairment="episode"``) or per step (a tired driver's
           momentary lapse, ``impairment="per_step"``)
``U_t``    fog, ``Bern(u_prob)`` per step / once per episode / Markov       latent
``W_t``    dashboard warning, ``Bern(w_probs[D, U_t])``                     observed
``P_t``    the ego's pose (x, y, heading): the simulator state              latent
``C_t``    signed lane-centring score ``±1 / (1 + 4 lat²)`` (sign of lat)   observed
``H_t``    heading error ``ego.heading - lane.heading_at(lon)``, wrapped    observed
``X_t``    steering in ``[-1, 1]`` (expert or imitator)                     observed
``Y``      cumulative reward ``Σ_t Y_t`` (terminal outcome)                 latent
=========  ==============================================================  ==========

Expert (reads ``D``, never ``W``): ``-H_t`` when ``|C_t| >= 0.9``, else
``-(1 - |C_t|) sign(C_t)``; an impaired driver adds ``N(0, drunk_noise²)`` noise; the result is
clipped to ``±1.0`` (sober) or ``±impaired_clip`` (impaired).

Reward of step ``t`` (the latent ``Y_t``, reported as ``"reward"``):
``centre(U_t) |C_t| - steer(U_t) |X_t| - heading(U_t) |H_t| - slide(U_t) X_t²``.

Presets (:attr:`RacetrackEnv.presets`; explicit arguments override them):

* ``"paper"`` — the reference parameterisation (the env's default): a drunk driver
  (``impairment="episode"``, ``d_prob=0.5``, noise 0.1, clip 0.6), ``w_probs=(0.5, 0.4, 0.3,
  0.2)``, weights ``(1.0, 0.2, 0.05, 0)`` in clear weather and ``(0.5, 0.1, 0.1, 0)`` in fog;
* ``"confounded"`` — the default of ``cil-torchrl experiment``: a tired driver whose attention
  lapses at random steps (``impairment="per_step"``, ``d_prob=0.5``: a lapse adds
  ``N(0, 0.3²)`` to the steering, no reduced clip); the dashboard's amber assist lamp lights on
  a lapse (the attention monitor) and whenever fog blinds the lane-keeping camera ("assist
  unavailable"), ``w_probs=(1, 1, 1, 0)``; fog leaves the dry-weather weights alone but the
  damp track makes lateral load costly, ``slide = 10`` in fog (``0`` in clear weather). A naive
  imitator reads the lit lamp as "a lapse is likely" — and the lamp is lit in every foggy step,
  so it lapses most where lapses cost most. ``docs/environments.md`` derives the bias.

Deviations from CausalGym's ``RaceSCM`` (``docs/reference-environments.md`` §4 item 11), each
deliberate:

* the centring term is ``|C_t|`` in clear weather too (the reference pays a constant ``1.0``,
  so centring only mattered in fog — a bug);
* ``H`` is declared on ``[-π, π]``, its real range (the reference declares ``±1``);
* the user's ``sim_config`` is copied, never mutated;
* kept: the reward of step ``t`` reads the pre-action ``C_t`` and ``H_t``. The outcome is the
  cumulative reward, so the effect of ``X_t`` on the pose is scored at step ``t + 1`` (only
  the last action's effect on the final pose, which is not a node of the diagram, is unscored).
  This keeps every parent of ``Y`` a node of the unrolled diagram.
* highway-env's own time limit never truncates (its ``duration`` is infinite); the env
  truncates at ``horizon``, and terminates when the simulator does (off road).
* the simulator's own observation is unused, so it is configured to the cheapest one.

Causal diagram (:meth:`RacetrackEnv.causal_diagram`): ``D -> X_t``, ``D -> W_t``,
``U_t -> W_t``, ``U_t -> Y``, ``P_t -> C_t``, ``P_t -> H_t``, ``C_t -> X_t``, ``H_t -> X_t``,
``C_t, H_t, X_t -> Y``, ``P_t -> P_{t+1}``, ``X_t -> P_{t+1}`` (``D`` one node ``D0``, or one
per step ``D_t``; ``D -> W`` and ``U -> W`` only where the warning table at the current strength
depends on them). The pose is latent because ``(C_t, H_t)`` does not determine where on the
track the car is; projecting it out gives the paper's ``X_t -> C_{t+1}``, ``X_t -> H_{t+1}`` and
bidirected edges among the ``C``\\ s and ``H``\\ s. ``W_t`` is a collider on
``D -> W_t <- U_t -> Y``, so no π-backdoor set contains ``W``. With one drunk driver for the
episode the sets are the whole ``C``, ``H`` and past-action histories (``D`` reaches every
action, so each past action must be in ``Z_t``, and each opens a collider its ``C`` and ``H``
must close); with per-step lapses the current step ``{C_t, H_t}`` is a valid set.

References:
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
    * E. Leurent. "An Environment for Autonomous Driving Decision-Making". GitHub repository
      eleurent/highway-env, 2018.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch

from cil_torchrl.envs._highway_sims import (
    CHEAP_OBSERVATION,
    build_simulators,
    render_simulator,
    reset_simulators,
)
from cil_torchrl.envs.common import ConfoundedEnv, Variable, binary

if TYPE_CHECKING:  # envs import identify lazily, when a diagram is asked for
    from tensordict import TensorDictBase

    from cil_torchrl.identify import CausalDiagram

__all__ = [
    "FOG_MODES",
    "IMPAIRMENT_MODES",
    "RACETRACK_PRESETS",
    "RacetrackEnv",
    "expert_steering",
    "reward_terms",
]

#: how the fog ``U`` evolves: i.i.d. per step, once per episode, or a Markov chain
FOG_MODES = ("per_step", "episode", "markov")
#: how the driver's impairment ``D`` is drawn: once per episode (drunk) or per step (lapses)
IMPAIRMENT_MODES = ("episode", "per_step")

#: expert constants (CausalGym ``RaceSCM``)
CENTRING_THRESHOLD = 0.9
DRUNK_NOISE_STD = 0.1
SOBER_CLIP, DRUNK_CLIP = 1.0, 0.6

#: reward weights ``(centre, steering, heading, slide)`` of the reference, clear weather and fog
REWARD_WEIGHTS = MappingProxyType({"clear": (1.0, 0.2, 0.05, 0.0), "fog": (0.5, 0.1, 0.1, 0.0)})

#: preset name -> SCM arguments of :class:`RacetrackEnv` (the module docstring tells their story)
RACETRACK_PRESETS = MappingProxyType({
    "paper": MappingProxyType({
        "impairment": "episode", "d_prob": 0.5, "u_prob": 0.2, "w_probs": (0.5, 0.4, 0.3, 0.2),
        "fog": "per_step", "fog_persistence": 0.9, "drunk_noise": DRUNK_NOISE_STD,
        "impaired_clip": DRUNK_CLIP, "reward_weights": dict(REWARD_WEIGHTS),
    }),
    "confounded": MappingProxyType({
        "impairment": "per_step", "d_prob": 0.5, "u_prob": 0.2, "w_probs": (1.0, 1.0, 1.0, 0.0),
        "fog": "per_step", "fog_persistence": 0.9, "drunk_noise": 0.3, "impaired_clip": SOBER_CLIP,
        "reward_weights": {"clear": (1.0, 0.2, 0.05, 0.0), "fog": (1.0, 0.2, 0.05, 10.0)},
    }),
})  # fmt: skip

#: the warning light: orange (paper Fig. 7), a square of this side (m) at the ego's nose
WARNING_COLOUR = (255, 100, 0)
WARNING_LIGHT_SIZE = 1.6

#: highway-env ``racetrack-v0`` settings the env relies on (merged over the user's config)
SIM_CONFIG = {
    "other_vehicles": 0,
    "duration": math.inf,  # the env's horizon, not highway-env's clock, ends episodes
    "observation": {**CHEAP_OBSERVATION, "features": ["presence"]},
}


def expert_steering(
    c: torch.Tensor,
    h: torch.Tensor,
    drunk: torch.Tensor,
    noise: torch.Tensor,
    noise_std: float = DRUNK_NOISE_STD,
    impaired_clip: float = DRUNK_CLIP,
) -> torch.Tensor:
    """The expert's steering given the centring score, heading error and impairment.

    Args:
        c: lane-centring score ``C_t`` (any shape).
        h: heading error ``H_t`` (same shape).
        drunk: ``D`` as a bool or 0/1 tensor (same shape).
        noise: standard-normal draws (same shape), used only where ``drunk``.
        noise_std: scale of an impaired driver's steering noise.
        impaired_clip: an impaired driver's steering bound (a sober one's is ``1.0``).

    Returns:
        Steering in ``[-1, 1]`` (``[-impaired_clip, impaired_clip]`` when impaired), same shape.

    Examples:
        >>> import torch
        >>> expert_steering(
        ...     torch.tensor([1.0, 0.5]),
        ...     torch.tensor([0.2, 0.0]),
        ...     torch.tensor([0, 0]),
        ...     torch.zeros(2),
        ... )
        tensor([-0.2000, -0.5000])
    """
    drunk = drunk.to(torch.bool)
    centred = c.abs() >= CENTRING_THRESHOLD
    steer = torch.where(centred, -h, -(1.0 - c.abs()) * torch.sign(c))
    steer = steer + torch.where(drunk, noise_std * noise, torch.zeros_like(noise))
    clip = torch.where(drunk, impaired_clip, SOBER_CLIP).to(steer.dtype)
    return torch.clamp(steer, -clip, clip)


def reward_terms(
    weights: torch.Tensor, fog: torch.Tensor, c: torch.Tensor, h: torch.Tensor, steer: torch.Tensor
) -> dict[str, torch.Tensor]:
    """The step reward's four terms; they add up (in this order) to the env's reward.

    Args:
        weights: ``(2, 4)`` ``(centre, steering, heading, slide)`` weights, clear weather then fog.
        fog: ``U_t`` (0/1 integers), any shape.
        c, h, steer: centring score, heading error and steering, the same shape.

    Returns:
        ``{"centring", "steering", "heading", "slide"}``, each shaped like ``fog``; the penalties
        are negative.

    Examples:
        >>> import torch
        >>> terms = reward_terms(
        ...     torch.tensor([[1.0, 0.5, 0.25, 0.0], [1.0, 0.5, 0.25, 10.0]]),  # clear, fog
        ...     torch.tensor([0, 1]),
        ...     torch.tensor([1.0, 1.0]),
        ...     torch.tensor([0.0, 0.0]),
        ...     torch.tensor([0.5, 0.5]),
        ... )
        >>> sorted(terms), sum(terms.values()).tolist()  # fog's slide costs 10 * 0.5²
        (['centring', 'heading', 'slide', 'steering'], [0.75, -1.75])
    """
    centre, steering, heading, slide = weights[fog].unbind(-1)
    return {
        "centring": centre * c.abs(),
        "steering": -(steering * steer.abs()),
        "heading": -(heading * h.abs()),
        "slide": -(slide * steer.square()),
    }


def _check_weights(
    reward_weights: Mapping[str, Sequence[float]],
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``(clear, fog)`` 4-tuples of finite weights from a ``{"clear": ..., "fog": ...}`` mapping."""
    if not isinstance(reward_weights, Mapping) or set(reward_weights) != {"clear", "fog"}:
        raise ValueError(
            f"reward_weights must map 'clear' and 'fog' to 4 weights, got {reward_weights!r}"
        )
    out = []
    for weather in ("clear", "fog"):
        weights = tuple(float(w) for w in reward_weights[weather])
        if len(weights) != 4 or not all(math.isfinite(w) for w in weights):
            raise ValueError(
                f"reward_weights[{weather!r}] must be 4 finite weights (centre, steering, "
                f"heading, slide), got {reward_weights[weather]!r}"
            )
        out.append(weights)
    return out[0], out[1]


class RacetrackEnv(ConfoundedEnv):
    """Sequential racetrack SCM on highway-env ``racetrack-v0`` (continuous steering).

    Args:
        horizon: steps per episode (paper: 200).
        batch_size: ``()`` or ``(N,)``; one highway-env simulator per entry.
        seed: seed of the SCM stream; each reset draws an int seed per simulator from it.
        confounding_strength: in ``[0, 1]``; the warning light's table becomes
            ``s * w_probs + (1 - s) * P(W=1)``, so ``P(W=1)`` is unchanged while ``W``'s
            dependence on ``D`` and ``U`` (the collider path) fades; at 0, ``W`` is pure noise
            and the diagram drops ``D -> W`` and ``U -> W``.
        preset: ``"paper"`` (default: the reference) or ``"confounded"`` (see the module
            docstring); every argument below defaults to the preset's value.
        impairment: ``"episode"`` (one draw of ``D`` per episode: a drunk driver) or
            ``"per_step"`` (a fresh draw each step: momentary lapses).
        d_prob: ``P(D=1)``: a drunk driver, or a lapse at a given step.
        u_prob: ``P(U_t=1)``, fog (the stationary probability in every fog mode).
        w_probs: ``P(W_t=1)`` for ``(D, U) = (1, 1), (1, 0), (0, 1), (0, 0)``.
        fog: ``"per_step"`` (i.i.d., the reference), ``"episode"`` (one draw per episode) or
            ``"markov"`` (kept with probability ``fog_persistence``, else redrawn).
        fog_persistence: the Markov chain's probability of keeping the previous fog state.
        drunk_noise: standard deviation of an impaired driver's steering noise.
        impaired_clip: an impaired driver's steering bound, in ``(0, 1]``.
        reward_weights: ``{"clear": w, "fog": w}``, each ``(centre, steering, heading, slide)``.
        sim_config: extra highway-env config (copied; ``other_vehicles``, ``duration`` and
            ``observation`` are always overridden).
        device: where tensors live.

    Examples:
        >>> import torch
        >>> from cil_torchrl.envs import RacetrackEnv
        >>> env = RacetrackEnv(horizon=3, batch_size=(2,), seed=0)
        >>> td = env.rollout(3, env.expert_policy())
        >>> td["action"].shape, td["next", "observed", "C"].shape
        (torch.Size([2, 3, 1]), torch.Size([2, 3]))
        >>> bool((td["action"].abs() <= 1).all())
        True
        >>> RacetrackEnv(horizon=3, seed=0, preset="confounded").warning_probabilities()
        tensor([[0., 1.],
                [1., 1.]])
    """

    variables = (
        binary(
            "D",
            observed=False,
            description="driver impaired (drunk for the episode, or a lapse at this step)",
        ),
        binary("U", observed=False, description="fog"),
        binary("W", observed=True, description="dashboard warning light"),
        Variable("P", "continuous", observed=False, shape=(3,), description="pose (x, y, heading)"),
        Variable(
            "C",
            "continuous",
            observed=True,
            low=-1.0,
            high=1.0,
            description="signed lane-centring score",
        ),
        Variable(
            "H",
            "continuous",
            observed=True,
            low=-math.pi,
            high=math.pi,
            description="heading error (rad)",
        ),
    )
    action = Variable(
        "X", "continuous", observed=True, shape=(1,), low=-1.0, high=1.0, description="steering"
    )
    presets = RACETRACK_PRESETS
    experiment_preset = "confounded"
    cue = "D"

    def __init__(
        self,
        horizon: int = 200,
        *,
        batch_size: Sequence[int] | torch.Size = (),
        seed: int | None = None,
        confounding_strength: float = 1.0,
        preset: str = "paper",
        impairment: Literal["episode", "per_step"] | None = None,
        d_prob: float | None = None,
        u_prob: float | None = None,
        w_probs: Sequence[float] | None = None,
        fog: Literal["per_step", "episode", "markov"] | None = None,
        fog_persistence: float | None = None,
        drunk_noise: float | None = None,
        impaired_clip: float | None = None,
        reward_weights: Mapping[str, Sequence[float]] | None = None,
        sim_config: Mapping | None = None,
        device: torch.device | str | None = "cpu",
    ) -> None:
        p = self.preset_arguments(
            preset, impairment=impairment, d_prob=d_prob, u_prob=u_prob, w_probs=w_probs, fog=fog,
            fog_persistence=fog_persistence, drunk_noise=drunk_noise, impaired_clip=impaired_clip,
            reward_weights=reward_weights,
        )  # fmt: skip
        w_probs = tuple(float(q) for q in p["w_probs"])
        if len(w_probs) != 4:
            raise ValueError(
                f"w_probs must hold 4 probabilities ((D,U) = 11, 10, 01, 00), got {w_probs}"
            )
        probabilities = [
            ("d_prob", p["d_prob"]),
            ("u_prob", p["u_prob"]),
            ("fog_persistence", p["fog_persistence"]),
        ]
        probabilities += [(f"w_probs[{i}]", q) for i, q in enumerate(w_probs)]
        for name, value in probabilities:
            if not 0.0 <= float(value) <= 1.0:  # also rejects NaN
                raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
        if p["fog"] not in FOG_MODES:
            raise ValueError(f"fog must be one of {FOG_MODES}, got {p['fog']!r}")
        if p["impairment"] not in IMPAIRMENT_MODES:
            raise ValueError(
                f"impairment must be one of {IMPAIRMENT_MODES}, got {p['impairment']!r}"
            )
        if not float(p["drunk_noise"]) >= 0.0:
            raise ValueError(f"drunk_noise must be >= 0, got {p['drunk_noise']!r}")
        if not 0.0 < float(p["impaired_clip"]) <= 1.0:
            raise ValueError(f"impaired_clip must lie in (0, 1], got {p['impaired_clip']!r}")
        self.impairment = p["impairment"]
        self.d_prob, self.u_prob = float(p["d_prob"]), float(p["u_prob"])
        self.w_probs, self.fog = w_probs, p["fog"]
        self.fog_persistence, self.drunk_noise = (
            float(p["fog_persistence"]),
            float(p["drunk_noise"]),
        )
        self.impaired_clip = float(p["impaired_clip"])
        clear, fog_weights = _check_weights(p["reward_weights"])
        self.reward_weights = MappingProxyType({"clear": clear, "fog": fog_weights})
        self.sim_config = {**dict(sim_config or {}), **SIM_CONFIG}
        self._init_env(horizon, batch_size, seed, device, confounding_strength, preset)
        n = self.batch_size.numel()
        self._sims = build_simulators("RacetrackEnv", self.sim_config, n)
        self._w_table = self.warning_probabilities().to(self.device)
        self._weights = torch.tensor([clear, fog_weights], device=self.device)
        ints, floats = torch.zeros(n, dtype=torch.int64), torch.zeros(n)
        self._state = {k: ints.clone().to(self.device) for k in ("D", "U", "W")}
        self._state.update(
            {k: floats.clone().to(self.device) for k in ("C", "H", "expert", "noise")}
        )
        self._state["P"] = torch.zeros(n, 3, device=self.device)
        # whether the episode's first action left the sober rule (what a history reveals of D)
        self._state["revealed"] = ints.clone().to(self.device)

    # ------------------------------------------------------------------ knobs
    def warning_probabilities(self) -> torch.Tensor:
        """``P(W=1 | D=d, U=u)``, a ``(2, 2)`` table indexed ``[d, u]``, at the current strength."""
        p11, p10, p01, p00 = self.w_probs
        table = torch.tensor([[p00, p01], [p10, p11]], dtype=torch.float32)
        weights = torch.tensor([1 - self.d_prob, self.d_prob]).unsqueeze(1) * torch.tensor(
            [1 - self.u_prob, self.u_prob]
        ).unsqueeze(0)
        marginal = (weights * table).sum()
        s = self.confounding_strength
        return s * table + (1 - s) * marginal

    # ------------------------------------------------------------------ diagram
    def causal_diagram(self, horizon: int | None = None) -> CausalDiagram:
        """The unrolled diagram of the implemented mechanisms (see the module docstring).

        ``D -> W`` (``U -> W``) is an edge exactly when the warning table in use depends on
        ``D`` (on ``U``); at ``confounding_strength=0`` it depends on neither.
        """
        from cil_torchrl.identify import Confounder, StepTemplate, unroll

        horizon = self._check_horizon(horizon)
        table = self.warning_probabilities()
        on_d = bool((table[0] != table[1]).any())
        on_u = bool((table[:, 0] != table[:, 1]).any())
        template = StepTemplate(
            variables=["P", "C", "H", "W", "X"],
            edges=[
                ("P", "C", 0), ("P", "H", 0),  # the sensors read the pose
                ("C", "X", 0), ("H", "X", 0),  # the expert reads the sensors
                ("P", "P", 1), ("X", "P", 1),  # the simulator: next pose from pose and steering
            ],
            latent=["P"],
            confounders=[
                Confounder("D", ("X", "W") if on_d else ("X",), self.impairment),
                Confounder("U", ("W", "Y") if on_u else ("Y",), self.fog),
            ],
            outcome="Y",
            outcome_parents=["C", "H", "X"],
            outcome_mode="terminal",
        )  # fmt: skip
        return unroll(template, horizon)

    # ------------------------------------------------------------------ certificate hooks
    def cue_cells(self, tensordict: TensorDictBase | None = None) -> dict[str, torch.Tensor]:
        """Cells of the current step for the certificate: what each view knows about ``D``.

        Per-step lapses: ``D_t`` is independent of the pose and of everything before step ``t``,
        so ``P(D_t | Z_t) = P(D_t)`` for any causal view (one cell), ``P(D_t | Z_t, W_t) =
        P(D_t | W_t)`` (cell ``W_t``) and the behaviour cell is ``(W_t, U_t)``. A drunk driver
        for the episode: at ``t = 0`` nothing is known beyond ``W_0`` (naive) and ``(W_0, U_0)``
        (behaviour); from ``t = 1`` on the history reveals ``D`` exactly (a sober driver's
        first action is the sober rule, a drunk one's is not), so every view's cell is the
        revealed value. The env tracks what its own episode's history reveals, so the cells
        stay right when an imitator, not the expert, acted. ``tensordict`` is not read: the
        cells come from the env's state of the current step.

        Examples:
            >>> env = RacetrackEnv(horizon=2, batch_size=(3,), seed=0, preset="confounded")
            >>> td = env.reset()
            >>> cells = env.cue_cells(td)
            >>> bool((cells["naive"] == td["observed", "W"]).all()), cells["causal"].tolist()
            (True, [0, 0, 0])
        """
        st, shape = self._state, self.batch_size
        w, u = st["W"], st["U"]
        if self.impairment == "per_step":
            cells = {"causal": torch.zeros_like(w), "naive": w, "behaviour": 2 * w + u}
        else:
            later = self._step_count.reshape(-1) > 0
            revealed = st["revealed"]
            cells = {
                "causal": torch.where(later, 1 + revealed, 0),
                "naive": torch.where(later, 2 + revealed, w),
                "behaviour": torch.where(later, 4 + revealed, 2 * w + u),
            }
        return {view: cell.reshape(shape).clone() for view, cell in cells.items()}

    def expert_action_given_cue(self, tensordict: TensorDictBase | None = None) -> torch.Tensor:
        """``[*batch, 2, 1]``: the expert's steering now if sober (``D = 0``) and if impaired.

        Both use the current ``C_t``, ``H_t`` and this step's noise draw (the expert's own,
        independent of every other node), so entry ``[..., D, :]`` is the expert's action.

        Examples:
            >>> env = RacetrackEnv(horizon=2, batch_size=(3,), seed=0, preset="confounded")
            >>> td = env.reset()
            >>> both = env.expert_action_given_cue(td)
            >>> (
            ...     both.shape,
            ...     bool(
            ...         (
            ...             both.gather(1, td["latent", "D"].view(3, 1, 1)).squeeze(1)
            ...             == td["expert_action"]
            ...         ).all()
            ...     ),
            ... )
            (torch.Size([3, 2, 1]), True)
        """
        st = self._state
        actions = [
            expert_steering(
                st["C"],
                st["H"],
                torch.full_like(st["D"], d),
                st["noise"],
                self.drunk_noise,
                self.impaired_clip,
            )
            for d in (0, 1)
        ]
        return torch.stack(actions, -1).reshape(*self.batch_size, 2, 1)

    # ------------------------------------------------------------------ SCM
    def _rand(self, *shape: int) -> torch.Tensor:
        n = self.batch_size.numel()
        return torch.rand(n, *shape, generator=self.generator, device=self.device)

    def _draw_observation(self, new_episode: torch.Tensor) -> None:
        """Draws the fog, the lapse (per-step impairment), the warning light and the expert's
        decision."""
        st = self._state
        fresh_fog = (self._rand() < self.u_prob).long()
        if self.fog == "per_step":
            fog = fresh_fog
        elif self.fog == "episode":
            fog = torch.where(new_episode, fresh_fog, st["U"])
        else:
            keep = (self._rand() < self.fog_persistence) & ~new_episode
            fog = torch.where(keep, st["U"], fresh_fog)
        st["U"] = fog
        if self.impairment == "per_step":
            st["D"] = (self._rand() < self.d_prob).long()
        st["W"] = (self._rand() < self._w_table[st["D"], fog]).long()
        st["noise"] = torch.randn(fog.shape, generator=self.generator, device=self.device)
        st["expert"] = expert_steering(
            st["C"], st["H"], st["D"], st["noise"], self.drunk_noise, self.impaired_clip
        )

    def _read_poses(self, rows: Sequence[int]) -> None:
        """Reads ``P``, ``C`` and ``H`` of the listed simulators."""
        if not rows:
            return
        values = []
        for i in rows:
            sim = self._sims[i]
            vehicle = sim.vehicle
            lon, lat = vehicle.lane.local_coordinates(vehicle.position)
            centring = 1.0 / (1.0 + sim.config["lane_centering_cost"] * lat**2)
            error = vehicle.heading - vehicle.lane.heading_at(lon)
            values.append(
                (
                    *vehicle.position,
                    vehicle.heading,
                    math.copysign(centring, lat),
                    math.atan2(math.sin(error), math.cos(error)),
                )
            )
        values = torch.tensor(values, dtype=torch.float64, device=self.device)
        index = torch.as_tensor(rows, device=self.device)
        st = self._state
        st["P"][index] = values[:, :3].to(torch.float32)
        st["C"][index] = values[:, 3].to(torch.float32)
        st["H"][index] = values[:, 4].to(torch.float32)

    def _values(self) -> dict[str, torch.Tensor]:
        bs, st = self.batch_size, self._state
        out = {
            name: st[name].reshape(torch.Size([*bs, *self.variable(name).shape])).clone()
            for name in ("D", "U", "W", "P", "C", "H")
        }
        out["expert_action"] = st["expert"].reshape(*bs, 1).clone()
        return out

    def _scm_reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        mask = mask.reshape(-1)
        seeds = self._simulator_seeds(mask)
        st = self._state
        if self.impairment == "episode":
            drunk = (self._rand() < self.d_prob).long()
            st["D"] = torch.where(mask, drunk, st["D"])
        rows = reset_simulators(self._sims, mask, seeds)
        self._read_poses(rows)
        redrawn = ("U", "W", "noise", "expert") + (("D",) if self.impairment == "per_step" else ())
        previous = {k: st[k].clone() for k in redrawn}
        self._draw_observation(new_episode=mask)
        for k, old in previous.items():
            st[k] = torch.where(mask, st[k], old)
        st["revealed"] = torch.where(mask, 0, st["revealed"])
        return self._values()

    def _scm_step(
        self, action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        st = self._state
        steer = action.reshape(-1)
        terms = reward_terms(self._weights, st["U"], st["C"], st["H"], steer)
        reward = terms["centring"] + terms["steering"] + terms["heading"] + terms["slide"]
        first = self._step_count.reshape(-1) == 0
        sober = expert_steering(st["C"], st["H"], torch.zeros_like(st["D"]), st["noise"])
        st["revealed"] = torch.where(first, (steer != sober).long(), st["revealed"])
        terminated = torch.zeros(steer.numel(), dtype=torch.bool, device=self.device)
        steer_np = steer.detach().cpu().numpy().astype(np.float32)
        for i, sim in enumerate(self._sims):
            _, _, term, _, _ = sim.step(steer_np[i : i + 1])
            terminated[i] = bool(term)
        self._read_poses(range(len(self._sims)))
        self._draw_observation(new_episode=torch.zeros_like(terminated))
        return self._values(), reward.reshape(self.batch_size), terminated.reshape(self.batch_size)

    # ------------------------------------------------------------------ rendering
    def render(self, index: int = 0) -> np.ndarray:
        """An ``rgb_array`` frame (``uint8``, ``600 x 600 x 3``) of simulator ``index``.

        Fog (``U_t = 1``) hazes the frame, a lit warning light (``W_t = 1``) is an orange square
        at the ego's nose, and ``D = 1`` writes "Driver impaired" (paper Fig. 7). It reads the
        state only: the SCM stream and the simulators' dynamics are untouched.
        """
        from cil_torchrl.envs import rendering

        n = len(self._sims)
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n:
            raise ValueError(f"index must be an integer in [0, {n}), got {index!r}")
        sim, st = self._sims[index], self._state
        frame = render_simulator(sim)
        if bool(st["U"][index]):
            frame = rendering.fog_haze(frame)
        if bool(st["W"][index]):
            surface, vehicle = sim.viewer.sim_surface, sim.vehicle
            direction = np.array([math.cos(vehicle.heading), math.sin(vehicle.heading)])
            nose = surface.pos2pix(*(vehicle.position + 0.5 * vehicle.LENGTH * direction))
            side = WARNING_LIGHT_SIZE * surface.scaling
            rendering.fill_rect(frame, nose, (side, side), WARNING_COLOUR)
        if bool(st["D"][index]):
            frame = rendering.caption(frame, "Driver impaired")
        return frame
