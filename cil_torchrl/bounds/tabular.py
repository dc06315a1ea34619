"""Tabular estimates from expert episodes in the learner's discrete state.

The bounds of :mod:`cil_torchrl.bounds` read four things of the demonstrations: the expert's
propensity ``P(x | s)``, the observed successor law ``P(s' | s, x)`` (with an absorbing ``end``
state for episodes that stop early), the mean step reward ``E[r | s, x]`` and the first-state law
``ρ_0(s)``. They are plug-in frequencies pooled over the steps (``docs/bounds.md`` §3).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import torch

__all__ = ["Episodes", "TabularModel", "fit_tabular", "state_index"]


def state_index(values: Sequence[torch.Tensor], sizes: Sequence[int]) -> torch.Tensor:
    """The mixed-radix index of discrete node values (first node most significant).

    Args:
        values: one long tensor per node, all of one shape, ``values[i]`` in ``[0, sizes[i])``.
        sizes: the number of values of each node.

    Returns:
        A long tensor of that shape with values in ``[0, prod(sizes))``.

    Raises:
        ValueError: different numbers of values and sizes, or a value out of its range.

    Examples:
        >>> state_index([torch.tensor([0, 1, 1]), torch.tensor([2, 0, 2])], [2, 3])
        tensor([2, 3, 5])
    """
    if len(values) != len(sizes) or not values:
        raise ValueError(f"need one size per node, got {len(values)} values, {len(sizes)} sizes")
    index = torch.zeros_like(values[0], dtype=torch.int64)
    for value, size in zip(values, sizes, strict=True):
        value = value.long()
        if value.numel() and (value.min() < 0 or value.max() >= size):
            raise ValueError(f"node value outside [0, {size}): {value.unique().tolist()}")
        index = index * size + value
    return index


@dataclasses.dataclass(frozen=True)
class Episodes:
    """Demonstrations as padded ``[N, H]`` tensors in the learner's state.

    Attributes:
        states: long, the state index of each step.
        actions: long, the expert's action.
        rewards: float, the step reward (0 after the end).
        mask: bool, which steps happened (an episode that ends early is padded with ``False``).

    Raises:
        ValueError: mismatched shapes, or a mask that is not a prefix (a gap inside an episode).
    """

    states: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    mask: torch.Tensor

    def __post_init__(self) -> None:
        shape = self.states.shape
        if len(shape) != 2 or any(
            t.shape != shape for t in (self.actions, self.rewards, self.mask)
        ):
            raise ValueError(
                "states, actions, rewards and mask must share one [N, H] shape, got "
                f"{[tuple(t.shape) for t in (self.states, self.actions, self.rewards, self.mask)]}"
            )
        mask = self.mask.bool()
        if (mask[:, 1:] & ~mask[:, :-1]).any():
            raise ValueError("mask must be a prefix per episode (True, ..., True, False, ...)")
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "rewards", torch.where(mask, self.rewards.double(), 0.0))

    @property
    def horizon(self) -> int:
        """Decisions per episode (``H``)."""
        return self.states.shape[1]

    def returns(self) -> torch.Tensor:
        """``[N]``: each episode's return."""
        return self.rewards.sum(1)


@dataclasses.dataclass(frozen=True)
class TabularModel:
    """Plug-in tables of the expert's data (float64).

    Attributes:
        counts: ``[S, X]`` visits of ``(s, x)``.
        propensity: ``[S, X]`` ``P(x | s)`` (0 for an unseen state).
        successor: ``[S, X, S + 1]`` ``P(s' | s, x)``, the last column the ``end`` state (zero rows
            where ``(s, x)`` has no observed successor).
        has_successor: ``[S, X]`` bool, whether ``(s, x)`` has an observed successor.
        reward: ``[S, X]`` ``E[r | s, x]`` (0 where unseen).
        initial: ``[S]`` ``ρ_0(s)``.
        expert_value: the expert's mean return in the data (``V^E``).
        n_episodes: episodes the tables were fitted on.
    """

    counts: torch.Tensor
    propensity: torch.Tensor
    successor: torch.Tensor
    has_successor: torch.Tensor
    reward: torch.Tensor
    initial: torch.Tensor
    expert_value: float
    n_episodes: int

    @property
    def n_states(self) -> int:
        """Number of learner states ``S`` (``end`` excluded)."""
        return self.counts.shape[0]

    @property
    def n_actions(self) -> int:
        """Number of actions ``X``."""
        return self.counts.shape[1]


def fit_tabular(episodes: Episodes, n_states: int, n_actions: int) -> TabularModel:
    """The plug-in tables of ``episodes`` (see :class:`TabularModel`).

    A step's successor is the next step's state, ``end`` after an episode's last step when it
    stopped before the horizon, and none after the horizon's last step.

    Raises:
        ValueError: no episode, or a state / action index outside its range.

    Examples:
        >>> ep = Episodes(
        ...     states=torch.tensor([[0, 1], [0, 0]]),
        ...     actions=torch.tensor([[1, 0], [0, 0]]),
        ...     rewards=torch.tensor([[1.0, 2.0], [3.0, 0.0]]),
        ...     mask=torch.tensor([[True, True], [True, False]]),
        ... )
        >>> model = fit_tabular(ep, n_states=2, n_actions=2)
        >>> model.propensity[0].tolist(), model.successor[0, 0].tolist(), model.expert_value
        ([0.5, 0.5], [0.0, 0.0, 1.0], 3.0)
    """
    n, horizon = episodes.states.shape
    if n == 0:
        raise ValueError("no episodes to fit the tables on")
    mask = episodes.mask
    s, x = episodes.states[mask], episodes.actions[mask]
    for name, v, size in (("state", s, n_states), ("action", x, n_actions)):
        if v.numel() and (v.min() < 0 or v.max() >= size):
            raise ValueError(f"{name} index outside [0, {size})")
    cell = s * n_actions + x
    counts = torch.bincount(cell, minlength=n_states * n_actions).double()
    reward_sum = torch.bincount(cell, weights=episodes.rewards[mask], minlength=counts.numel())
    counts = counts.reshape(n_states, n_actions)
    reward = (reward_sum.reshape(n_states, n_actions) / counts.clamp(min=1)).double()
    visits = counts.sum(1, keepdim=True)
    propensity = counts / visits.clamp(min=1)

    # successors: the next step, or ``end`` (index S) when the episode stops before the horizon
    nxt = torch.full_like(episodes.states, -1)
    nxt[:, :-1] = torch.where(mask[:, 1:], episodes.states[:, 1:], n_states)
    has = mask & (nxt >= 0)
    pair = (episodes.states * n_actions + episodes.actions)[has] * (n_states + 1) + nxt[has]
    size = n_states * n_actions * (n_states + 1)
    succ = torch.bincount(pair, minlength=size).double().reshape(n_states, n_actions, -1)
    total = succ.sum(-1, keepdim=True)
    successor = succ / total.clamp(min=1)
    initial = torch.bincount(episodes.states[:, 0], minlength=n_states).double() / n
    return TabularModel(
        counts=counts,
        propensity=propensity,
        successor=successor,
        has_successor=total.squeeze(-1) > 0,
        reward=reward,
        initial=initial,
        expert_value=float(episodes.returns().mean()),
        n_episodes=n,
    )
