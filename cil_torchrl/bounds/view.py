"""The learner's discrete state on an env, and a tabular policy that acts on it.

:class:`StateSpace` names the observed discrete nodes that make the state (every observed
discrete node of the env's step by default) and encodes them, from an env's raw episodes (the
``("observed", name)`` entries) or from a learner's view (:class:`~cil_torchrl.transforms.
AdjustmentSetTransform`'s ``"observation"``: the one-hot slot of each node at the current step).
:class:`TabularPolicy` reads that state and the step count and acts by a ``[H, S, X]`` table.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.nn.probabilistic import InteractionType, interaction_type

from cil_torchrl.bounds.tabular import Episodes, state_index
from cil_torchrl.transforms import VIEW_KEYS

__all__ = ["StateSpace", "TabularPolicy"]


@dataclasses.dataclass(frozen=True)
class StateSpace:
    """The discrete nodes whose joint value is the learner's state.

    Attributes:
        nodes: node names, most significant first.
        sizes: their numbers of values.

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> space = StateSpace.from_env(HighwayEnv(horizon=2, backend="torch", seed=0))
        >>> space.nodes, space.n_states
        (('D', 'L', 'A', 'B', 'W'), 64)
    """

    nodes: tuple[str, ...]
    sizes: tuple[int, ...]

    @property
    def n_states(self) -> int:
        """Number of states (the product of the sizes)."""
        n = 1
        for size in self.sizes:
            n *= size
        return n

    @classmethod
    def from_env(cls, env, nodes: Sequence[str] | None = None) -> StateSpace:
        """The state of ``env``'s observed discrete step nodes (``nodes``: a subset, in order).

        Raises:
            ValueError: an unknown, latent or non-discrete node.
        """
        return cls.from_variables(env.variables, nodes)

    @classmethod
    def from_variables(cls, variables, nodes: Sequence[str] | None = None) -> StateSpace:
        """As :meth:`from_env`, from the per-step variables (a view's ``layout.variables``)."""
        observed = {v.name: v for v in variables if v.observed}
        names = tuple(observed) if nodes is None else tuple(nodes)
        for name in names:
            var = observed.get(name)
            if var is None or var.kind != "discrete" or tuple(var.shape) != ():
                raise ValueError(
                    f"the bounds need scalar discrete observed nodes; {name!r} is not one "
                    f"(observed nodes: {sorted(observed)})"
                )
        if not names:
            raise ValueError("the learner's state needs at least one observed discrete node")
        return cls(names, tuple(int(observed[n].n) for n in names))

    def encode(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The state index from the raw ``("observed", name)`` entries."""
        return state_index([tensordict.get(("observed", n)) for n in self.nodes], self.sizes)

    def decode_view(self, view, observation: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        """The state index from a view's ``observation`` at step ``step`` (``[*batch]`` long).

        Raises:
            ValueError: the view lacks a node's slot at the current step.
        """
        values = []
        exact = view.window is None
        for name in self.nodes:
            block = next((b for b in view.layout.blocks if b.variable.name == name), None)
            target = step if exact else torch.zeros_like(step)
            positions = None if block is None else block.positions.to(step.device)
            idx = None if positions is None else torch.searchsorted(positions, target)
            if (
                idx is None
                or (idx >= positions.numel()).any()
                or (positions[idx.clamp(max=positions.numel() - 1)] != target).any()
            ):
                raise ValueError(
                    f"the view does not hold node {name!r} at the current step; the tabular "
                    "policy needs a view that sees every state node now (the naive view does)"
                )
            first = block.offset + idx * block.width
            cols = first[..., None] + torch.arange(block.width, device=step.device)
            values.append(observation.gather(-1, cols).argmax(-1))
        return state_index(values, self.sizes)

    def episodes(self, rollouts: TensorDictBase) -> Episodes:
        """:class:`Episodes` of collected ``[N, H]`` rollouts (``collect_episodes``' layout)."""
        mask = rollouts.get(VIEW_KEYS.episode_mask)
        states = torch.where(mask, self.encode(rollouts.select("observed")), 0)
        actions = torch.where(mask, rollouts.get("action").long(), 0)
        rewards = rollouts.get(("next", "reward")).squeeze(-1)
        return Episodes(states, actions, rewards, mask)


class TabularPolicy(TensorDictModuleBase):
    """Acts by a ``[H, S, X]`` table on the state decoded from a view's observation.

    It samples from the table, or takes its mode under ``set_exploration_type(DETERMINISTIC)``
    (or ``MODE``); a one-hot table (the robust imitator) is the same either way.

    Args:
        table: ``[H, S, X]`` (or ``[S, X]``, any step) action probabilities.
        space: the state's nodes.
        view: the learner's view whose ``"observation"`` the policy reads.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.transforms import AdjustmentSetTransform
        >>> env = HighwayEnv(horizon=3, batch_size=[2], backend="torch", seed=0)
        >>> view = AdjustmentSetTransform.naive(env)
        >>> space = StateSpace.from_env(env)
        >>> table = torch.zeros(space.n_states, 5)
        >>> table[:, 4] = 1.0  # always SLOWER
        >>> policy = TabularPolicy(table, space, view)
        >>> td = TransformedEnv(env, view.clone()).rollout(3, policy)
        >>> td["action"].unique().tolist()
        [4]
    """

    in_keys = [VIEW_KEYS.observation, VIEW_KEYS.step]
    out_keys = [VIEW_KEYS.action]

    def __init__(self, table: torch.Tensor, space: StateSpace, view) -> None:
        super().__init__()
        table = torch.as_tensor(table, dtype=torch.float32)
        if table.dim() == 2:
            table = table[None]
        if table.dim() != 3 or table.shape[1] != space.n_states:
            raise ValueError(
                f"table must be [H, S, X] or [S, X] with S = {space.n_states}, got "
                f"{list(table.shape)}"
            )
        self.register_buffer("table", table)
        self.space, self.view = space, view

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        step = tensordict.get(VIEW_KEYS.step).reshape(tensordict.batch_size).long()
        obs = tensordict.get(VIEW_KEYS.observation)
        state = self.space.decode_view(self.view, obs, step)
        probs = self.table[step.clamp(max=self.table.shape[0] - 1), state]
        mode = interaction_type() in (InteractionType.DETERMINISTIC, InteractionType.MODE)
        if mode:
            action = probs.argmax(-1)
        else:
            flat = probs.reshape(-1, probs.shape[-1])
            action = torch.multinomial(flat, 1).reshape(probs.shape[:-1])
        tensordict.set(VIEW_KEYS.action, action)
        return tensordict
