"""Tiny confounded SCMs shared by the transform, policy, baseline and pipeline tests.

Every env here redraws its per-step variables each step from the env's generator, keeps the
values of episodes that are not being reset, and unrolls one per-step diagram over the horizon
(:class:`ToyEnv`); the subclasses say what is drawn, what the expert plays and what is rewarded:

* :class:`MockConfoundedEnv`: ``U`` latent, ``Z = U + Bern(0.3)`` a proxy of ``U``, ``W`` a
  continuous 2-vector effect of ``X_{t-1}`` and ``U``; the expert plays ``U`` w.p. 0.9, reward
  ``1[X = U]``, random crashes (partial resets).
* :class:`ProxyToyEnv` (discrete) and :class:`SteerToyEnv` (continuous): a latent coin ``U``, an
  observed cue ``Z`` and a proxy ``W`` of ``U`` (``W = U`` w.p. 0.8); the expert reads ``Z`` only,
  so ``{Z_t}`` is the π-backdoor set of ``X_t`` and ``W`` is an observed node outside it.
* :class:`CrashToyEnv`: latent ``U``, observed ``Z``, expert ``U xor Z``, random crashes.
* :class:`ColliderToyEnv`: a miniature sequential highway whose warning light is a collider.
"""

from __future__ import annotations

import abc

import torch

from cil_torchrl.envs.common import ConfoundedEnv, Variable

__all__ = [
    "ToyEnv",
    "MockConfoundedEnv",
    "ProxyToyEnv",
    "SteerToyEnv",
    "CrashToyEnv",
    "ColliderToyEnv",
]


class ToyEnv(ConfoundedEnv):
    """A per-step SCM unrolled over the horizon, terminal outcome ``Y{T}``.

    Subclasses set ``variables`` and ``action`` (the reveal order within a step is ``variables``
    then the action), ``edges`` (``(parent, child)`` within a step; ``"Y"`` is the terminal
    outcome), ``lagged_edges`` (``(parent at t-1, child at t)``), and implement :meth:`_sample`
    (fresh values of every variable and ``"expert_action"``) and :meth:`_reward`. With
    ``crash_prob`` set, each step terminates w.p. ``crash_prob``, drawn before the next values.
    """

    edges: tuple[tuple[str, str], ...] = ()
    lagged_edges: tuple[tuple[str, str], ...] = ()
    #: pass the reveal order to the diagram (else the diagram's own time-then-topological order)
    explicit_order = False

    def __init__(self, *, crash_prob: float | None = None, **kwargs) -> None:
        self.crash_prob = crash_prob
        super().__init__(**kwargs)
        self._values: dict[str, torch.Tensor] = {}

    @classmethod
    def step_nodes(cls) -> tuple[str, ...]:
        """The per-step variable names in reveal order, the action last."""
        return (*(v.name for v in cls.variables), cls.action.name)

    @classmethod
    def node_index(cls, horizon: int) -> dict[str, tuple[str, int]]:
        """``node -> (variable, time)`` of the unrolled diagram (the outcome excluded)."""
        return {f"{v}{t}": (v, t) for t in range(horizon) for v in cls.step_nodes()}

    @classmethod
    def naive_z_sets(cls, horizon: int) -> dict[str, set[str]]:
        """Every observed node before each action: the observed variables up to ``t``, the
        actions before ``t``."""
        observed = [v.name for v in cls.variables if v.observed]
        return {
            f"X{t}": {f"{v}{s}" for s in range(t + 1) for v in observed}
            | {f"X{s}" for s in range(t)}
            for t in range(horizon)
        }

    def causal_diagram(self, horizon=None):
        from cil_torchrl.identify import CausalDiagram

        horizon = self._check_horizon(horizon)
        y = f"Y{horizon}"

        def at(name: str, t: int) -> str:
            return y if name == "Y" else f"{name}{t}"

        directed = []
        for t in range(horizon):
            directed += [(at(a, t), at(b, t)) for a, b in self.edges]
            if t > 0:
                directed += [(at(a, t - 1), at(b, t)) for a, b in self.lagged_edges]
        index = self.node_index(horizon)
        time = {node: t for node, (_, t) in index.items()} | {y: horizon}
        variables = {node: var for node, (var, _) in index.items()} | {y: "Y"}
        hidden = [v.name for v in self.variables if not v.observed]
        latent = [f"{v}{t}" for v in hidden for t in range(horizon)] + [y]
        order = [*index, y] if self.explicit_order else None
        return CausalDiagram(directed, latent=latent, time=time, variables=variables, order=order)

    @abc.abstractmethod
    def _sample(self, prev_action: torch.Tensor) -> dict[str, torch.Tensor]:
        """Fresh values of every variable and ``"expert_action"`` for every episode."""

    @abc.abstractmethod
    def _reward(self, action: torch.Tensor) -> torch.Tensor:
        """The step's reward from the current values (before the next draw)."""

    def _draw(self, mask: torch.Tensor, prev_action: torch.Tensor) -> dict[str, torch.Tensor]:
        new = self._sample(prev_action)
        if self._values:  # episodes outside ``mask`` keep their current values
            new = {
                k: torch.where(
                    mask.reshape((*mask.shape, *[1] * (v.ndim - mask.ndim))), v, self._values[k]
                )
                for k, v in new.items()
            }
        self._values = new
        return dict(new)

    def _scm_reset(self, mask):
        return self._draw(mask, torch.zeros(self.batch_size, dtype=torch.int64))

    def _scm_step(self, action):
        reward = self._reward(action)
        if self.crash_prob is None:
            crash = torch.zeros(self.batch_size, dtype=torch.bool)
        else:
            crash = torch.rand(self.batch_size, generator=self.generator) < self.crash_prob
        values = self._draw(torch.ones(self.batch_size, dtype=torch.bool), action)
        return values, reward, crash

    def _coin(self, p: float) -> torch.Tensor:
        """``Bern(p)`` per episode, as int64."""
        return (torch.rand(self.batch_size, generator=self.generator) < p).long()


class MockConfoundedEnv(ToyEnv):
    """Per step ``t`` (``X_{-1} = 0``):

    * ``U_t ~ Bern(0.5)``, latent confounder;
    * ``Z_t = U_t + Bern(0.3)`` in ``{0, 1, 2}``, observed proxy of ``U_t``;
    * ``W_t = (X_{t-1} + U_t + e_t, c_t)`` with ``e_t ~ U(-0.5, 0.5)``, ``c_t ~ U(-1, 3)``: an
      observed continuous vector in ``[-1, 3]^2``;
    * expert: ``X_t = U_t`` with probability 0.9; reward ``1[X_t = U_t]``;
    * the episode terminates with probability ``crash_prob`` per step (partial resets).
    """

    variables = (
        Variable("U", "discrete", observed=False, n=2, description="confounder"),
        Variable("Z", "discrete", observed=True, n=3, description="proxy of U"),
        Variable(
            "W",
            "continuous",
            observed=True,
            shape=(2,),
            low=-1.0,
            high=3.0,
            description="effect of X, U",
        ),
    )
    action = Variable("X", "discrete", observed=True, n=2, description="action")
    edges = (("U", "Z"), ("U", "W"), ("U", "X"), ("X", "Y"), ("U", "Y"))
    lagged_edges = (("X", "W"),)
    explicit_order = True

    def __init__(self, *, crash_prob: float = 0.0, **kwargs) -> None:
        super().__init__(crash_prob=crash_prob, **kwargs)

    @staticmethod
    def causal_z_sets(horizon: int) -> dict[str, set[str]]:
        """``Z_t = {Z_t, X_{t-1}}`` (``{Z_0}`` at step 0)."""
        return {f"X{t}": {f"Z{t}"} | ({f"X{t - 1}"} if t else set()) for t in range(horizon)}

    def _sample(self, prev_action):
        g, shape = self.generator, self.batch_size
        u = self._coin(0.5)
        z = u + self._coin(0.3)
        e = torch.rand(shape, generator=g) - 0.5
        c = torch.rand(shape, generator=g) * 4.0 - 1.0
        w = torch.stack([(prev_action + u).float() + e, c], -1).clamp(-1.0, 3.0)
        x = torch.where(torch.rand(shape, generator=g) < 0.9, u, 1 - u)
        return {"U": u, "Z": z, "W": w, "expert_action": x}

    def _reward(self, action):
        return (action == self._values["U"]).float()


class ProxyToyEnv(ToyEnv):
    """Discrete: expert plays ``Z`` (3 actions, action 2 never), reward ``1[X == Z]``.

    ``flip_w=True`` publishes ``1 - W`` instead, consuming the same random numbers, so a learner
    that never reads ``W`` gives bit-identical results on both variants. ``reward_scale`` scales
    the latent reward only.
    """

    variables = (
        Variable("U", "discrete", observed=False, n=2),
        Variable("Z", "discrete", observed=True, n=2),
        Variable("W", "discrete", observed=True, n=2),
    )
    action = Variable("X", "discrete", observed=True, n=3)
    edges = (("Z", "X"), ("U", "W"), ("X", "Y"), ("Z", "Y"), ("U", "Y"))

    def __init__(self, *, flip_w: bool = False, reward_scale: float = 1.0, **kwargs) -> None:
        self.flip_w = flip_w
        self.reward_scale = reward_scale
        super().__init__(**kwargs)

    @staticmethod
    def causal_z_sets(horizon: int) -> dict[str, set[str]]:
        """The π-backdoor sets ``Z_t = {Z_t}`` (W, the proxy of the confounder, is outside)."""
        return {f"X{t}": {f"Z{t}"} for t in range(horizon)}

    def _sample(self, prev_action):
        u, z = self._coin(0.5), self._coin(0.5)
        keep = torch.rand(self.batch_size, generator=self.generator) < 0.8
        w = torch.where(keep, u, 1 - u)
        if self.flip_w:
            w = 1 - w
        return {"U": u, "Z": z, "W": w, "expert_action": self._expert(z)}

    def _expert(self, z: torch.Tensor) -> torch.Tensor:
        return z

    def _reward(self, action):
        return self.reward_scale * (action == self._values["Z"]).float()


class SteerToyEnv(ProxyToyEnv):
    """Continuous: expert steers ``X = 0.6 (2Z - 1)`` in ``[-1, 1]``, reward
    ``-|X - 0.6 (2Z - 1)|``."""

    action = Variable("X", "continuous", observed=True, shape=(1,), low=-1.0, high=1.0)

    def _expert(self, z):
        return (0.6 * (2 * z - 1)).float().unsqueeze(-1)

    def _reward(self, action):
        return -self.reward_scale * (action - self._values["expert_action"]).abs().squeeze(-1)


class CrashToyEnv(ToyEnv):
    """Each step: latent coin U, observed Z; expert plays U xor Z; reward 1 if the action
    matches; the episode terminates with probability ``crash_prob`` per step."""

    variables = (
        Variable("U", "discrete", observed=False, n=2),
        Variable("Z", "discrete", observed=True, n=2),
    )
    action = Variable("X", "discrete", observed=True, n=2)
    edges = (("U", "X"), ("Z", "X"), ("X", "Y"), ("U", "Y"))

    def __init__(self, *, crash_prob: float = 0.2, **kwargs) -> None:
        super().__init__(crash_prob=crash_prob, **kwargs)

    def _sample(self, prev_action):
        u, z = self._coin(0.5), self._coin(0.5)
        return {"U": u, "Z": z, "expert_action": u ^ z}

    def _reward(self, action):
        return (action == self._values["expert_action"]).float()


class ColliderToyEnv(ToyEnv):
    """A miniature sequential highway: the warning light W is a collider of the expert's private
    cue I and the fog U, and the fog decides whether acting (X=1) pays.

    Per step: I ~ Bern(0.5) (private cue), U ~ Bern(0.3) (fog), W = I and U (warning), expert
    X = I; reward +1 for X=1 in clear weather, -1 for X=1 in fog, 0 for X=0. The π-backdoor set
    is empty (every Z_t = past actions at most); conditioning on W makes an imitator act in fog.
    Exact per-step expected rewards: expert / causal 0.2, naive ≈ 0.076.
    """

    variables = (
        Variable("I", "discrete", observed=False, n=2),
        Variable("U", "discrete", observed=False, n=2),
        Variable("W", "discrete", observed=True, n=2),
    )
    action = Variable("X", "discrete", observed=True, n=2)
    edges = (("I", "X"), ("I", "W"), ("U", "W"), ("U", "Y"), ("X", "Y"))

    def _sample(self, prev_action):
        i, u = self._coin(0.5), self._coin(0.3)
        return {"I": i, "U": u, "W": i & u, "expert_action": i.clone()}

    def _reward(self, action):
        return action.float() * (1.0 - 2.0 * self._values["U"].float())
