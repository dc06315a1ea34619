"""The SCM layer shared by the highway environments, batched over any :class:`TrafficBackend`.

Every function takes flat ``[N]`` tensors (the backend's batch) and draws every random sample
from the ``generator`` it is given — the env's SCM stream — with a fixed number of draws per
call, so a trajectory depends only on the seed and the actions. The mechanisms follow CausalGym's
highway SCM (``docs/reference-environments.md`` §2.3) with its bugs fixed; ``docs/environments.md``
lists every deviation.

References:
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import torch

from cil_torchrl.envs.backends import (
    BACKEND_NAMES,
    META_ACTIONS,
    TrafficBackend,
    TrafficConfig,
    make_backend,
)
from cil_torchrl.variables import Variable

if TYPE_CHECKING:
    from cil_torchrl.identify import StepTemplate

__all__ = [
    "DANGER_DISTANCE",
    "MERGE_FRONT_GAP",
    "MERGE_REAR_GAP",
    "BRAKING_THRESHOLD",
    "FOG_MODES",
    "BRAKE_LIGHT_MODES",
    "BRAKE_RESPONSES",
    "FOG_FASTER_REWARDS",
    "RECKLESS_PENALTY",
    "LANE_LEFT",
    "IDLE",
    "LANE_RIGHT",
    "FASTER",
    "SLOWER",
    "META_ACTION",
    "ROAD_SENSOR_EDGES",
    "ROAD_DYNAMICS_EDGES",
    "check_probability",
    "check_distribution",
    "check_choice",
    "resolve_traffic_config",
    "env_traffic_config",
    "build_backend",
    "bernoulli",
    "FogProcess",
    "tailgating",
    "perceive_lane",
    "front_braking",
    "brake_light",
    "lanes_open",
    "warning_table",
    "warning_light",
    "signal_cells",
    "signal_nodes",
    "signal_template",
    "fog_evidence",
    "expert_action",
    "step_reward",
]

#: tailgating threshold on the bumper-to-bumper gap (m)
DANGER_DISTANCE = 20.0
#: a lane is open if the vehicle ahead in it is at least this far (centre distance - length, m)
MERGE_FRONT_GAP = 10.0
#: ... and the vehicle behind in it at least this far (m)
MERGE_REAR_GAP = 5.0
#: the front car "brakes" when it commands an acceleration below this (m/s^2)
BRAKING_THRESHOLD = -1.0
FOG_MODES = ("per_step", "episode", "markov")
BRAKE_LIGHT_MODES = ("physical", "exogenous")
#: when the expert obeys the brake light: only while tailgating (reference) or in every state
BRAKE_RESPONSES = ("tailgating", "always")
#: the reward of FASTER in fog: half the speed (reference) or the reckless-driving penalty
FOG_FASTER_REWARDS = ("half_speed", "reckless")
#: the reward of a reckless FASTER (tailgating; in the "reckless" regime, any FASTER in fog)
RECKLESS_PENALTY = {"clear": -10.0, "fog": -20.0}
LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(5)
#: the action ``X`` of every highway-env task: highway-env's ``DiscreteMetaAction`` index
META_ACTION = Variable(
    "X", "discrete", observed=True, n=5, description="meta-action: " + ", ".join(META_ACTIONS)
)
#: step-template edges of the traffic state ``S`` shared by the highway SCMs: ``S`` causes the
#: sensors ``D, L, A, B``, and the open lanes ``A, B`` are read at the lane ``L`` ...
ROAD_SENSOR_EDGES = (
    ("S", "D", 0), ("S", "L", 0), ("S", "A", 0), ("S", "B", 0),
    ("L", "A", 0), ("L", "B", 0),
)  # fmt: skip
#: ... and ``S`` evolves as ``S_{t-1}, X_{t-1} → S_t`` (the simulator)
ROAD_DYNAMICS_EDGES = (("S", "S", 1), ("X", "S", 1))


# ---------------------------------------------------------------------- validation
def check_probability(name: str, value: float) -> float:
    """``value`` as a float in ``[0, 1]``; raises ValueError (NaN included) otherwise."""
    try:
        p = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}") from None
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return p


def check_distribution(
    name: str, values: Sequence[float], size: int, *, normalised: bool
) -> tuple[float, ...]:
    """``size`` probabilities (summing to one when ``normalised``); ValueError otherwise."""
    try:
        probs = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {size} probabilities, got {values!r}") from None
    if len(probs) != size or not all(0.0 <= p <= 1.0 for p in probs):
        raise ValueError(f"{name} must be {size} probabilities in [0, 1], got {values!r}")
    if normalised and not math.isclose(sum(probs), 1.0, abs_tol=1e-6):
        raise ValueError(f"{name} must sum to 1, got {values!r} (sum {sum(probs)})")
    return probs


def check_choice(name: str, value: str, choices: Sequence[str]) -> str:
    """``value`` if it is one of ``choices``; ValueError naming the choices otherwise."""
    if value not in choices:
        raise ValueError(f"unknown {name} {value!r}; choose one of {list(choices)}")
    return value


def resolve_traffic_config(traffic_config: TrafficConfig | Mapping | None) -> TrafficConfig:
    """A :class:`TrafficConfig` from ``None`` (defaults), a dict of its fields, or itself."""
    if traffic_config is None:
        return TrafficConfig()
    if isinstance(traffic_config, TrafficConfig):
        return traffic_config
    if isinstance(traffic_config, Mapping):
        try:
            return TrafficConfig(**traffic_config)
        except TypeError as err:
            raise ValueError(f"bad traffic_config {dict(traffic_config)!r}: {err}") from None
    raise ValueError(
        "traffic_config must be a TrafficConfig, a dict or None, got "
        f"{type(traffic_config).__name__}"
    )


def env_traffic_config(
    backend: str | TrafficBackend, traffic_config: TrafficConfig | Mapping | None
) -> TrafficConfig:
    """The :class:`TrafficConfig` of a highway env: ``traffic_config``, else the config of a
    given backend instance, else the defaults (see :func:`resolve_traffic_config`)."""
    given = (
        backend.config
        if isinstance(backend, TrafficBackend) and traffic_config is None
        else traffic_config
    )
    return resolve_traffic_config(given)


def build_backend(
    backend: str | TrafficBackend,
    batch: int,
    traffic_config: TrafficConfig | Mapping | None,
    device,
    horizon: int,
) -> TrafficBackend:
    """The backend named ``backend`` (or ``backend`` itself, an instance of any
    :class:`TrafficBackend`), checked to hold ``batch`` simulations and to simulate ``horizon``
    decisions faithfully."""
    if isinstance(backend, TrafficBackend):
        if backend.batch_size != batch:
            raise ValueError(
                f"the backend holds {backend.batch_size} simulations, the env needs {batch}"
            )
        if traffic_config is not None and resolve_traffic_config(traffic_config) != backend.config:
            raise ValueError(
                "traffic_config differs from the given backend's config; pass only one of them"
            )
    else:
        check_choice("backend", backend, BACKEND_NAMES)
        backend = make_backend(backend, batch, resolve_traffic_config(traffic_config), device)
    seconds = horizon / backend.config.policy_frequency
    if seconds > backend.max_episode_seconds:
        backend.close()
        raise ValueError(
            f"horizon {horizon} ({seconds:g} s) exceeds what the {type(backend).__name__} "
            f"simulates faithfully ({backend.max_episode_seconds:g} s)"
        )
    return backend


# ---------------------------------------------------------------------- random primitives
def bernoulli(
    p: torch.Tensor | float, shape: torch.Size, generator: torch.Generator
) -> torch.Tensor:
    """Bool samples with ``P(True) = p`` (one uniform draw per element)."""
    return torch.rand(shape, generator=generator, device=generator.device) < p


class FogProcess:
    """The fog confounder ``U_t`` of a batch, drawn i.i.d. per step, once per episode, or as a
    stationary Markov chain.

    ``per_step``: ``U_t ~ Bern(p)`` i.i.d.; ``episode``: ``U_t = U_0 ~ Bern(p)``; ``markov``:
    ``U_0 ~ Bern(p)`` and ``U_t = U_{t-1}`` with probability ``persistence``, else a fresh
    ``Bern(p)`` draw (so ``P(U_t = 1) = p`` at every step). Each call draws two uniforms per env.
    """

    def __init__(
        self, mode: str, prob: float, persistence: float, batch: int, generator: torch.Generator
    ) -> None:
        self.mode = check_choice("fog mode", mode, FOG_MODES)
        self.prob = prob
        self.persistence = persistence
        self.generator = generator
        self.value = torch.zeros(batch, dtype=torch.bool, device=generator.device)

    def reset(self, mask: torch.Tensor) -> torch.Tensor:
        fresh = bernoulli(self.prob, self.value.shape, self.generator)
        bernoulli(self.persistence, self.value.shape, self.generator)  # keeps two draws per call
        self.value = torch.where(mask, fresh, self.value)
        return self.value

    def step(self) -> torch.Tensor:
        fresh = bernoulli(self.prob, self.value.shape, self.generator)
        keep = bernoulli(self.persistence, self.value.shape, self.generator)
        if self.mode == "per_step":
            self.value = fresh
        elif self.mode == "markov":
            self.value = torch.where(keep, self.value, fresh)
        return self.value


# ---------------------------------------------------------------------- mechanisms
def tailgating(state) -> torch.Tensor:
    """``D = 1[a front car exists and its gap is below DANGER_DISTANCE]`` (0 without one)."""
    return state["front_exists"] & (state["front_gap"] < DANGER_DISTANCE)


def perceive_lane(
    true_lane: torch.Tensor, fog: torch.Tensor, l_dist: Sequence[float], lanes: int, generator
) -> torch.Tensor:
    """The lane reading ``L``: the true lane in clear weather; in fog ``true + {-1, 0, +1}``
    with probabilities ``l_dist``, falling back to the true lane off the road."""
    r = torch.rand(true_lane.shape, generator=generator, device=generator.device)
    offset = (r >= l_dist[0]).long() + (r >= l_dist[0] + l_dist[1]).long() - 1
    noisy = true_lane + offset
    noisy = torch.where((noisy < 0) | (noisy >= lanes), true_lane, noisy)
    return torch.where(fog, noisy, true_lane)


def front_braking(state) -> torch.Tensor:
    """Whether the front car is really braking (commanded acceleration below the threshold)."""
    return state["front_exists"] & (state["front_accel"] < BRAKING_THRESHOLD)


def brake_light(state, i_prob: float, mode: str, generator) -> torch.Tensor:
    """The brake light ``I`` the expert sees (one uniform draw per env).

    ``physical``: ``I ~ Bern(i_prob)`` if the front car is braking, ``Bern(1 - i_prob)`` if a front
    car exists but is not braking, 0 without a front car. ``exogenous``: ``I ~ Bern(1 - i_prob)``
    whatever the traffic (the reference's effective behaviour, whose braking test never fired).
    """
    r = torch.rand(state["front_exists"].shape, generator=generator, device=generator.device)
    if mode == "exogenous":
        return r < 1.0 - i_prob
    braking = front_braking(state)
    p = torch.where(braking, torch.full_like(r, i_prob), torch.full_like(r, 1.0 - i_prob))
    return state["front_exists"] & (r < p)


def lanes_open(
    state, perceived_lane: torch.Tensor, lanes: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(A, B)``: whether the lanes left / right of the *perceived* lane have room to merge
    (the vehicle ahead in it at least MERGE_FRONT_GAP away, the one behind MERGE_REAR_GAP)."""

    def open_at(target: torch.Tensor) -> torch.Tensor:
        valid = (target >= 0) & (target < lanes)
        idx = target.clamp(0, lanes - 1).unsqueeze(-1)
        front = state["lane_front_gap"].gather(-1, idx).squeeze(-1)
        rear = state["lane_rear_gap"].gather(-1, idx).squeeze(-1)
        return valid & (front >= MERGE_FRONT_GAP) & (rear >= MERGE_REAR_GAP)

    return open_at(perceived_lane - 1), open_at(perceived_lane + 1)


def warning_table(w_probs: Sequence[float], u_prob: float, strength: float) -> torch.Tensor:
    """``P(W = 1 | I, U)`` as a ``[2, 2]`` table indexed ``[I, U]``.

    ``w_probs`` is the reference's ``(p(I=1,U=1), p(I=1,U=0), p(I=0,U=1), p(I=0,U=0))``. The table
    is ``(1 - s) * w̄(I) + s * w(I, U)`` with ``w̄(I) = u_prob * w(I, 1) + (1 - u_prob) * w(I, 0)``:
    at ``s = 0`` the light ignores the fog (same ``P(W | I)``), at ``s = 1`` it is the reference's.
    """
    w = torch.tensor([[w_probs[3], w_probs[2]], [w_probs[1], w_probs[0]]], dtype=torch.float32)
    mean = u_prob * w[:, 1:] + (1.0 - u_prob) * w[:, :1]
    return (1.0 - strength) * mean + strength * w


def warning_light(
    brake: torch.Tensor, fog: torch.Tensor, table: torch.Tensor, generator
) -> torch.Tensor:
    """The dashboard warning ``W ~ Bern(table[I, U])`` (one uniform draw per env)."""
    p = table.to(brake.device)[brake.long(), fog.long()]
    return bernoulli(p, brake.shape, generator)


def signal_cells(lamp: torch.Tensor, confounder: torch.Tensor) -> dict[str, torch.Tensor]:
    """The certificate's cells for a signal ``R_t`` drawn independently of the past and relayed
    by the lamp ``W_t ~ P(W | R_t, U_t)``: causal one cell, naive ``W_t``, behaviour ``(W_t,
    U_t)`` (see the envs' ``cue_cells`` for when the naive cell is exact)."""
    return {
        "causal": torch.zeros_like(lamp),
        "naive": lamp.clone(),
        "behaviour": 2 * lamp + confounder,
    }


def signal_nodes(batch: int, features: int, device) -> dict[str, torch.Tensor]:
    """The zeroed nodes of a signal env before its first reset: the observation ``O``
    (``[batch, features]``), the lamp ``W``, the signal ``R`` and the confounder ``U``."""
    zeros = torch.zeros(batch, dtype=torch.int64, device=device)
    return {
        "O": torch.zeros(batch, features, device=device),
        "W": zeros,
        "R": zeros.clone(),
        "U": zeros.clone(),
    }


def signal_template(edges: list, outcome: str, chained: bool) -> StepTemplate:
    """The step template of a signal env: nodes ``U, S, O, R, W, X`` with ``U, S, R`` latent,
    the outcome read from ``S, X, U``, the given ``edges`` plus ``U_{t-1} → U_t`` when the
    confounder is ``chained`` (not drawn afresh per step)."""
    from cil_torchrl.identify import StepTemplate

    return StepTemplate(
        variables=["U", "S", "O", "R", "W", "X"],
        edges=[*edges, ("U", "U", 1)] if chained else edges,
        latent=["U", "S", "R"],
        outcome=outcome,
        outcome_parents=["S", "X", "U"],
    )


def fog_evidence(
    *,
    prev_action: torch.Tensor,
    prev_lane: torch.Tensor,
    has_prev: torch.Tensor,
    lane: torch.Tensor,
    lanes: int,
) -> torch.Tensor:
    """The expert's fog detector: after the first step, the lane expected from ``L_{t-1}`` and
    ``X_{t-1}`` (clamped to the road) differs from the reading ``L_t``."""
    shift = (prev_action == LANE_RIGHT).long() - (prev_action == LANE_LEFT).long()
    expected = (prev_lane + shift).clamp(0, lanes - 1)
    return has_prev & (expected != lane)


def expert_action(
    *,
    prev_action: torch.Tensor,
    prev_lane: torch.Tensor,
    has_prev: torch.Tensor,
    lane: torch.Tensor,
    brake: torch.Tensor,
    tailgate: torch.Tensor,
    left_open: torch.Tensor,
    right_open: torch.Tensor,
    lanes: int,
    brake_response: str = "tailgating",
) -> torch.Tensor:
    """The expert's rule (``docs/reference-environments.md`` §2.3, bugs fixed); it never reads the
    warning light.

    1. Fog detector (:func:`fog_evidence`) → drive carefully.
    2. Brake light on → SLOWER: only while tailgating (``brake_response="tailgating"``, the
       reference) or in every state (``"always"``: the expert slows for brake lights ahead).
    3. Tailgating → LANE_LEFT if the left lane is open, else LANE_RIGHT if the right one is, unless
       driving carefully; otherwise SLOWER.
    4. Otherwise FASTER, or IDLE when driving carefully.
    """
    careful = fog_evidence(
        prev_action=prev_action, prev_lane=prev_lane, has_prev=has_prev, lane=lane, lanes=lanes
    )
    free = torch.where(careful, IDLE, FASTER)
    dodge = torch.where(
        ~careful & left_open, LANE_LEFT, torch.where(~careful & right_open, LANE_RIGHT, SLOWER)
    )
    obey = (
        brake & tailgate
        if check_choice("brake_response", brake_response, BRAKE_RESPONSES) == "tailgating"
        else brake
    )
    action = torch.where(obey, SLOWER, torch.where(tailgate, dodge, free))
    return action.long()


def step_reward(
    action: torch.Tensor,
    tailgate: torch.Tensor,
    left_open: torch.Tensor,
    right_open: torch.Tensor,
    fog: torch.Tensor,
    speed_after: torch.Tensor,
    fog_faster: str = "half_speed",
) -> torch.Tensor:
    """The reference's per-step reward of decision ``t``, with the ego's speed after it.

    -10 for a lane change towards a lane read as closed; else -10 (-20 in fog) for FASTER while
    tailgating; else, for FASTER in fog, half the speed (``fog_faster="half_speed"``, the
    reference) or the fog's reckless-driving penalty -20 (``"reckless"``: speeding up in fog is
    as reckless as speeding into the car ahead); else the speed.
    """
    check_choice("fog_faster", fog_faster, FOG_FASTER_REWARDS)
    bad_merge = ((action == LANE_LEFT) & ~left_open) | ((action == LANE_RIGHT) & ~right_open)
    faster = action == FASTER
    speed = speed_after.to(torch.float32)
    fog_faster_reward = (
        0.5 * speed
        if fog_faster == "half_speed"
        else torch.full_like(speed, RECKLESS_PENALTY["fog"])
    )
    reward = torch.where(fog & faster, fog_faster_reward, speed)
    reckless = torch.where(fog, RECKLESS_PENALTY["fog"], RECKLESS_PENALTY["clear"])
    reward = torch.where(tailgate & faster, reckless, reward)
    return torch.where(bad_merge, torch.full_like(reward, -10.0), reward)
