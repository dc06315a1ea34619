"""The racetrack environment: continuous steering with a drunk driver and a red-herring warning.

highway-env's ``racetrack-v0`` (no other vehicles, ego at a constant 10 m/s, 5 decisions/s) as a
time-unrolled SCM, one simulator per batch entry (paper §4.3, Fig. 6–7). Per episode and step:

=========  ==============================================================  ==========
node       mechanism                                                       seen by
=========  ==============================================================  ==========
``D``      driver impaired, ``Bern(d_prob)``, drawn once per episode        latent
``U_t``    fog, ``Bern(u_prob)`` per step / once per episode / Markov       latent
``W_t``    dashboard warning, ``Bern(w_probs[D, U_t])``                     observed
``P_t``    the ego's pose (x, y, heading): the simulator state              latent
``C_t``    signed lane-centring score ``±1 / (1 + 4 lat²)`` (sign of lat)   observed
``H_t``    heading error ``ego.heading - lane.heading``, wrapped to ±π      observed
``X_t``    steering in ``[-1, 1]`` (expert or imitator)                     observed
``Y``      cumulative reward ``Σ_t Y_t`` (terminal outcome)                 latent
=========  ==============================================================  ==========

Expert (reads ``D``, never ``W``): ``-H_t`` when ``|C_t| >= 0.9``, else
``-(1 - |C_t|) sign(C_t)``; a drunk driver adds ``N(0, 0.1²)`` noise; the result is clipped to
``±1.0`` (sober) or ``±0.6`` (drunk).

Reward of step ``t`` (the latent ``Y_t``, reported as ``"reward"``):
``centre(U_t) |C_t| - steer(U_t) |X_t| - heading(U_t) |H_t|`` with weights ``(1.0, 0.2, 0.05)``
in clear weather and ``(0.5, 0.1, 0.1)`` in fog.

Deviations from CausalGym's ``RaceSCM`` (reference §4 item 11), each deliberate:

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
``C_t, H_t, X_t -> Y``, ``P_t -> P_{t+1}``, ``X_t -> P_{t+1}``. The pose is latent because
``(C_t, H_t)`` does not determine where on the track the car is; projecting it out gives the
paper's ``X_t -> C_{t+1}``, ``X_t -> H_{t+1}`` and bidirected edges among the ``C``\\ s and
``H``\\ s. ``W_t`` is a collider on ``D -> W_t <- U_t -> Y``: the sequential π-backdoor sets
are the ``C`` and ``H`` histories with the past actions, never ``W``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np
import torch

from cil_torchrl.envs.common import ConfoundedEnv, Variable

if TYPE_CHECKING:  # envs import identify lazily, when a diagram is asked for
    from cil_torchrl.identify import CausalDiagram

__all__ = ["RacetrackEnv", "FOG_MODES", "expert_steering"]

#: how the fog ``U`` evolves: i.i.d. per step, once per episode, or a Markov chain
FOG_MODES = ("per_step", "episode", "markov")

#: expert constants (CausalGym ``RaceSCM``)
CENTRING_THRESHOLD = 0.9
DRUNK_NOISE_STD = 0.1
SOBER_CLIP, DRUNK_CLIP = 1.0, 0.6

#: reward weights ``(centre, steering, heading)`` in clear weather and in fog
REWARD_WEIGHTS = {"clear": (1.0, 0.2, 0.05), "fog": (0.5, 0.1, 0.1)}

#: the warning light: orange (paper Fig. 7), a square of this side (m) at the ego's nose
WARNING_COLOUR = (255, 100, 0)
WARNING_LIGHT_SIZE = 1.6

#: highway-env ``racetrack-v0`` settings the env relies on (merged over the user's config)
SIM_CONFIG = {
    "other_vehicles": 0,
    "duration": math.inf,  # the env's horizon, not highway-env's clock, ends episodes
    "observation": {"type": "Kinematics", "vehicles_count": 1, "features": ["presence"]},
}


def expert_steering(
    c: torch.Tensor,
    h: torch.Tensor,
    drunk: torch.Tensor,
    noise: torch.Tensor,
    noise_std: float = DRUNK_NOISE_STD,
) -> torch.Tensor:
    """The expert's steering given the centring score, heading error and drunkenness.

    Args:
        c: lane-centring score ``C_t`` (any shape).
        h: heading error ``H_t`` (same shape).
        drunk: ``D`` as a bool or 0/1 tensor (same shape).
        noise: standard-normal draws (same shape), used only where ``drunk``.
        noise_std: scale of a drunk driver's steering noise.

    Returns:
        Steering in ``[-1, 1]`` (``[-0.6, 0.6]`` when drunk), same shape.

    Examples:
        >>> import torch
        >>> expert_steering(torch.tensor([1.0, 0.5]), torch.tensor([0.2, 0.0]),
        ...                 torch.tensor([0, 0]), torch.zeros(2))
        tensor([-0.2000, -0.5000])
    """
    drunk = drunk.to(torch.bool)
    centred = c.abs() >= CENTRING_THRESHOLD
    steer = torch.where(centred, -h, -(1.0 - c.abs()) * torch.sign(c))
    steer = steer + torch.where(drunk, noise_std * noise, torch.zeros_like(noise))
    clip = torch.where(drunk, DRUNK_CLIP, SOBER_CLIP).to(steer.dtype)
    return torch.clamp(steer, -clip, clip)


class RacetrackEnv(ConfoundedEnv):
    """Sequential racetrack SCM on highway-env ``racetrack-v0`` (continuous steering).

    Args:
        horizon: steps per episode (paper: 200).
        batch_size: ``()`` or ``(N,)``; one highway-env simulator per entry.
        seed: seed of the SCM stream; each reset draws an int seed per simulator from it.
        confounding_strength: in ``[0, 1]``; the warning light's table becomes
            ``s * w_probs + (1 - s) * P(W=1)``, so ``P(W=1)`` is unchanged while ``W``'s
            dependence on ``D`` and ``U`` (the collider path) fades; at 0, ``W`` is pure noise.
        preset: ``"paper"``, the reference parameterisation (its only preset so far).
        d_prob: ``P(D=1)``, drunk driver.
        u_prob: ``P(U_t=1)``, fog (the stationary probability in every fog mode).
        w_probs: ``P(W_t=1)`` for ``(D, U) = (1, 1), (1, 0), (0, 1), (0, 0)``.
        fog: ``"per_step"`` (i.i.d., the reference), ``"episode"`` (one draw per episode) or
            ``"markov"`` (kept with probability ``fog_persistence``, else redrawn).
        fog_persistence: the Markov chain's probability of keeping the previous fog state.
        drunk_noise: standard deviation of a drunk driver's steering noise.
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
    """

    variables = (
        Variable("D", "discrete", observed=False, n=2, description="driver impaired (per episode)"),
        Variable("U", "discrete", observed=False, n=2, description="fog"),
        Variable("W", "discrete", observed=True, n=2, description="dashboard warning light"),
        Variable("P", "continuous", observed=False, shape=(3,), description="pose (x, y, heading)"),
        Variable("C", "continuous", observed=True, low=-1.0, high=1.0,
                 description="signed lane-centring score"),
        Variable("H", "continuous", observed=True, low=-math.pi, high=math.pi,
                 description="heading error (rad)"),
    )
    action = Variable("X", "continuous", observed=True, shape=(1,), low=-1.0, high=1.0,
                      description="steering")

    def __init__(
        self,
        horizon: int = 200,
        *,
        batch_size: Sequence[int] | torch.Size = (),
        seed: int | None = None,
        confounding_strength: float = 1.0,
        preset: str = "paper",
        d_prob: float = 0.5,
        u_prob: float = 0.2,
        w_probs: Sequence[float] = (0.5, 0.4, 0.3, 0.2),
        fog: Literal["per_step", "episode", "markov"] = "per_step",
        fog_persistence: float = 0.9,
        drunk_noise: float = DRUNK_NOISE_STD,
        sim_config: Mapping | None = None,
        device: torch.device | str | None = "cpu",
    ) -> None:
        w_probs = tuple(float(p) for p in w_probs)
        if len(w_probs) != 4:
            raise ValueError(f"w_probs must hold 4 probabilities ((D,U) = 11, 10, 01, 00), got {w_probs}")
        probabilities = [("d_prob", d_prob), ("u_prob", u_prob), ("fog_persistence", fog_persistence)]
        probabilities += [(f"w_probs[{i}]", p) for i, p in enumerate(w_probs)]
        for name, value in probabilities:
            if not 0.0 <= float(value) <= 1.0:  # also rejects NaN
                raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
        if fog not in FOG_MODES:
            raise ValueError(f"fog must be one of {FOG_MODES}, got {fog!r}")
        if not float(drunk_noise) >= 0.0:
            raise ValueError(f"drunk_noise must be >= 0, got {drunk_noise!r}")
        self.d_prob, self.u_prob = float(d_prob), float(u_prob)
        self.w_probs, self.fog = w_probs, fog
        self.fog_persistence, self.drunk_noise = float(fog_persistence), float(drunk_noise)
        self.sim_config = {**dict(sim_config or {}), **SIM_CONFIG}
        super().__init__(
            horizon=horizon,
            batch_size=batch_size,
            seed=seed,
            device=device,
            confounding_strength=confounding_strength,
            preset=preset,
        )
        import highway_env.envs  # imports pygame: only once an env is built

        n = self.batch_size.numel()
        self._sims = [
            highway_env.envs.RacetrackEnv(config=dict(self.sim_config), render_mode="rgb_array")
            for _ in range(n)
        ]
        self._w_table = self.warning_probabilities().to(self.device)
        ints, floats = torch.zeros(n, dtype=torch.int64), torch.zeros(n)
        self._state = {k: ints.clone().to(self.device) for k in ("D", "U", "W")}
        self._state.update({k: floats.clone().to(self.device) for k in ("C", "H", "expert")})
        self._state["P"] = torch.zeros(n, 3, device=self.device)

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
        """The unrolled diagram of the implemented mechanisms (see the module docstring)."""
        from cil_torchrl.identify import Confounder, StepTemplate, unroll

        horizon = self._check_horizon(horizon)
        template = StepTemplate(
            variables=["P", "C", "H", "W", "X"],
            edges=[
                ("P", "C", 0), ("P", "H", 0),  # the sensors read the pose
                ("C", "X", 0), ("H", "X", 0),  # the expert reads the sensors
                ("P", "P", 1), ("X", "P", 1),  # the simulator: next pose from pose and steering
            ],
            latent=["P"],
            confounders=[
                Confounder("D", ("X", "W"), "episode"),
                Confounder("U", ("W", "Y"), self.fog),
            ],
            outcome="Y",
            outcome_parents=["C", "H", "X"],
            outcome_mode="terminal",
        )
        return unroll(template, horizon)

    # ------------------------------------------------------------------ SCM
    def _rand(self, *shape: int) -> torch.Tensor:
        n = self.batch_size.numel()
        return torch.rand(n, *shape, generator=self.generator, device=self.device)

    def _draw_observation(self, new_episode: torch.Tensor) -> None:
        """Draws the fog, the warning light and the expert's decision of the current step."""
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
        st["W"] = (self._rand() < self._w_table[st["D"], fog]).long()
        noise = torch.randn(fog.shape, generator=self.generator, device=self.device)
        st["expert"] = expert_steering(st["C"], st["H"], st["D"], noise, self.drunk_noise)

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
            values.append((
                *vehicle.position,
                vehicle.heading,
                math.copysign(centring, lat),
                math.atan2(math.sin(error), math.cos(error)),
            ))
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
        seeds = torch.randint(2**31 - 1, mask.shape, generator=self.generator, device=self.device)
        drunk = (self._rand() < self.d_prob).long()
        st = self._state
        st["D"] = torch.where(mask, drunk, st["D"])
        rows = torch.nonzero(mask).squeeze(1).tolist()
        for i in rows:
            self._sims[i].reset(seed=int(seeds[i]))
        self._read_poses(rows)
        previous = {k: st[k].clone() for k in ("U", "W", "expert")}
        self._draw_observation(new_episode=mask)
        for k, old in previous.items():
            st[k] = torch.where(mask, st[k], old)
        return self._values()

    def _scm_step(
        self, action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        st = self._state
        steer = action.reshape(-1)
        table = torch.tensor([REWARD_WEIGHTS["clear"], REWARD_WEIGHTS["fog"]], device=self.device)
        centre, steering, heading = table[st["U"]].unbind(-1)
        reward = centre * st["C"].abs() - steering * steer.abs() - heading * st["H"].abs()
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
        if sim.viewer is None:
            from highway_env.envs.common.graphics import EnvViewer

            sim.viewer = EnvViewer(sim)
            sim.viewer.enabled = True  # highway-env disables drawing under SDL_VIDEODRIVER=dummy
        frame = sim.render()
        sim.enable_auto_render = False  # else the next step would also draw every simulator tick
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
