"""Small tabular confounded SCMs whose latent tables are known: the bounds' ground truth.

A :class:`TabularSCM` has a learner state ``s``, a latent ``u`` drawn from ``P(u | s)`` afresh each
step (``persistent=False``: assumption M of ``docs/bounds.md`` holds) or once per episode from
``P(u | s_0)`` (``persistent=True``: the observed process is not Markov), an expert
``P(x | s, u)``, successors ``P(s' | s, x, u)`` (the last one ``end``) and a reward ``r(s, x, u)``.
It gives the exact observational tables, the exact interventional value of any policy, the true
Γ of its expert, and sampled demonstrations.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from cil_torchrl.bounds.dp import check_policy
from cil_torchrl.bounds.tabular import Episodes, TabularModel

__all__ = ["TabularSCM", "true_gamma"]


def true_gamma(latent: torch.Tensor, expert: torch.Tensor) -> float:
    """The smallest Γ of the one-sided sensitivity model that an expert satisfies.

    ``Γ* = max odds(P(x | s, u)) / odds(P(x | s))`` over ``s, x`` with ``0 < P(x | s) < 1`` and
    ``u`` with ``P(u | s) > 0`` (``docs/bounds.md`` §3); ``inf`` when the latent makes an action
    certain that the state alone leaves uncertain.

    Args:
        latent: ``[S, U]`` ``P(u | s)``.
        expert: ``[S, U, X]`` ``P(x | s, u)``.

    Examples:
        >>> latent = torch.tensor([[0.5, 0.5]], dtype=torch.float64)
        >>> expert = torch.tensor([[[0.8, 0.2], [0.2, 0.8]]], dtype=torch.float64)
        >>> round(true_gamma(latent, expert), 6)  # odds 4 against the state's 1
        4.0
        >>> true_gamma(latent, torch.tensor([[[0.0, 1.0], [1.0, 0.0]]]))  # the XOR bandit
        inf
    """
    latent, expert = latent.double(), expert.double()
    e = (latent[..., None] * expert).sum(1, keepdim=True)  # [S, 1, X]
    relevant = (latent[..., None] > 0) & (e > 0) & (e < 1)
    if not relevant.any():
        return 1.0
    if (relevant & (expert >= 1)).any():
        return math.inf
    ratio = (expert / (1 - expert)) / (e / (1 - e))
    return float(torch.where(relevant, ratio, 0.0).max().clamp(min=1.0))


@dataclasses.dataclass(frozen=True)
class TabularSCM:
    """A tabular confounded decision process (see the module docstring).

    Attributes:
        initial: ``[S]`` first-state law.
        latent: ``[S, U]`` ``P(u | s)``.
        expert: ``[S, U, X]`` ``P(x | s, u)``.
        successor: ``[S, X, U, S + 1]`` ``P(s' | s, x, u)``, the last entry ``end``.
        reward: ``[S, X, U]`` the step reward.
        persistent: ``u`` drawn once per episode (not Markov) instead of every step.
    """

    initial: torch.Tensor
    latent: torch.Tensor
    expert: torch.Tensor
    successor: torch.Tensor
    reward: torch.Tensor
    persistent: bool = False

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(S, U, X)``."""
        s, u, x = self.expert.shape
        return s, u, x

    @classmethod
    def xor_bandit(cls) -> TabularSCM:
        """``U ~ Bern(1/2)``, the expert ``X = 1 - U``, ``Y = 1[X != U]``: one decision, no state.

        Examples:
            >>> scm = TabularSCM.xor_bandit()
            >>> scm.value(torch.tensor([[0.0, 1.0]]), 1), scm.expert_value(1)
            (0.5, 1.0)
        """
        successor = torch.zeros(1, 2, 2, 2, dtype=torch.float64)
        successor[..., 1] = 1.0  # always ends
        return cls(
            initial=torch.ones(1, dtype=torch.float64),
            latent=torch.tensor([[0.5, 0.5]], dtype=torch.float64),
            expert=torch.tensor([[[0.0, 1.0], [1.0, 0.0]]], dtype=torch.float64),
            successor=successor,
            reward=torch.tensor([[[0.0, 1.0], [1.0, 0.0]]], dtype=torch.float64),
        )

    @classmethod
    def random(
        cls,
        n_states: int,
        n_latent: int,
        n_actions: int,
        generator: torch.Generator,
        *,
        persistent: bool = False,
        expert_concentration: float = 1.0,
        end_prob: float = 0.1,
    ) -> TabularSCM:
        """A random SCM: Dirichlet tables, rewards uniform in ``[0, 1]``, each step ending with
        probability ``end_prob``; a small ``expert_concentration`` makes the expert nearly
        deterministic given ``u`` (a large true Γ)."""

        def dirichlet(*shape: int, alpha: float = 1.0) -> torch.Tensor:
            g = torch.distributions.Gamma(torch.tensor(alpha, dtype=torch.float64), 1.0)
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(torch.randint(2**31, (1,), generator=generator)))
                draws = g.sample(shape)
            return draws / draws.sum(-1, keepdim=True)

        moves = dirichlet(n_states, n_actions, n_latent, n_states) * (1.0 - end_prob)
        ends = torch.full((n_states, n_actions, n_latent, 1), end_prob, dtype=torch.float64)
        return cls(
            initial=dirichlet(n_states),
            latent=dirichlet(n_states, n_latent),
            expert=dirichlet(n_states, n_latent, n_actions, alpha=expert_concentration),
            successor=torch.cat([moves, ends], -1),
            reward=torch.rand(n_states, n_actions, n_latent, generator=generator).double(),
            persistent=persistent,
        )

    # ------------------------------------------------------------------ exact quantities
    def _evaluate(self, policy: torch.Tensor, horizon: int) -> float:
        """The exact value of ``policy`` (``[H, S, U, X]``, it may read ``u``)."""
        n_s, n_u, _ = self.shape
        if self.persistent:  # the state of the exact DP is (s, u); u fixed from the start
            v = torch.zeros(n_s, n_u, dtype=torch.float64)
            for t in reversed(range(horizon)):
                nxt = torch.cat([v, v.new_zeros(1, n_u)])  # [S + 1, U]
                cont = torch.einsum("sxut,tu->sxu", self.successor, nxt)
                v = (policy[t] * (self.reward + cont).transpose(1, 2)).sum(-1)
            return float(self.initial @ (self.latent * v).sum(1))
        v = torch.zeros(n_s, dtype=torch.float64)
        for t in reversed(range(horizon)):
            cont = self.successor @ torch.cat([v, v.new_zeros(1)])  # [S, X, U]
            q = (self.reward + cont).transpose(1, 2)  # [S, U, X]
            v = (self.latent * (policy[t] * q).sum(-1)).sum(1)
        return float(self.initial @ v)

    def value(self, policy: torch.Tensor, horizon: int) -> float:
        """The exact interventional value of a learner's ``policy`` (``[S, X]``, ``[H, S, X]``)."""
        n_s, n_u, n_x = self.shape
        policy = check_policy(policy, horizon, n_s, n_x)
        return self._evaluate(policy[:, :, None, :].expand(horizon, n_s, n_u, n_x), horizon)

    def expert_value(self, horizon: int) -> float:
        """The expert's exact value (``V^E``)."""
        return self._evaluate(self.expert.expand(horizon, *self.expert.shape), horizon)

    def true_gamma(self) -> float:
        """:func:`true_gamma` of this SCM's expert."""
        return true_gamma(self.latent, self.expert)

    def model(self, horizon: int) -> TabularModel:
        """The exact observational tables (what infinite data of a per-step-latent SCM show).

        Raises:
            ValueError: for a persistent latent (the per-state conditionals then depend on the
                step and the past; sample and :func:`~cil_torchrl.bounds.fit_tabular` instead).
        """
        if self.persistent:
            raise ValueError("exact tables need a per-step latent; sample episodes instead")
        joint = self.latent[..., None] * self.expert  # [S, U, X] P(u, x | s)
        propensity = joint.sum(1)
        weights = joint.transpose(1, 2) / propensity.clamp(min=1e-300)[..., None]  # P(u | s, x)
        successor = torch.einsum("sxu,sxut->sxt", weights, self.successor)
        return TabularModel(
            counts=propensity,
            propensity=propensity,
            successor=successor,
            has_successor=propensity > 0,
            reward=(weights * self.reward).sum(-1),
            initial=self.initial.double(),
            expert_value=self.expert_value(horizon),
            n_episodes=0,
        )

    # ------------------------------------------------------------------ sampling
    def sample(self, n: int, horizon: int, generator: torch.Generator) -> Episodes:
        """``n`` expert episodes of ``horizon`` steps (padded after ``end``)."""
        n_s, _, _ = self.shape

        def draw(probs: torch.Tensor) -> torch.Tensor:
            return torch.multinomial(probs.float(), 1, generator=generator).squeeze(-1)

        states = torch.zeros(n, horizon, dtype=torch.long)
        actions = torch.zeros(n, horizon, dtype=torch.long)
        rewards = torch.zeros(n, horizon, dtype=torch.float64)
        mask = torch.zeros(n, horizon, dtype=torch.bool)
        s = draw(self.initial.expand(n, n_s))
        u = draw(self.latent[s])
        alive = torch.ones(n, dtype=torch.bool)
        for t in range(horizon):
            if t and not self.persistent:
                u = draw(self.latent[s.clamp(max=n_s - 1)])
            x = draw(self.expert[s.clamp(max=n_s - 1), u])
            states[:, t], actions[:, t], mask[:, t] = s.clamp(max=n_s - 1), x, alive
            rewards[:, t] = torch.where(alive, self.reward[states[:, t], x, u], 0.0)
            s = draw(self.successor[states[:, t], x, u])
            alive = alive & (s < n_s)
        return Episodes(states * mask, actions * mask, rewards, mask)
