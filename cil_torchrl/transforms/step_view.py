"""A sequence learner's view: each step's own slots, read once, for imitators that remember.

An :class:`~cil_torchrl.transforms.AdjustmentSetTransform` in exact mode hands an MLP the whole
history ``Z_t`` at every step: ``F`` grows with the horizon, and fitting on ``N`` steps
materialises ``[N, F]``. A sequence imitator (:func:`~cil_torchrl.policies.make_sequence_actor`)
needs only what is *new* at each step: :class:`StepSlotTransform` writes, per step ``t``, the
encodings of the step's own nodes — every observed variable at ``t`` and the previous action
``X_{t-1}`` — masked to those in ``Z_t``. The imitator reads each node once, at its own step
(the *entry* step: ``t`` for ``V_t``, ``t + 1`` for ``X_t``), and keeps it in its state.

That is exact — the imitator at ``t`` depends on ``Z_t`` and nothing else — if and only if the
sets only grow: every node read at its entry step ``e`` is in every later ``Z_{t'}``
(``e <= t' < H``), and a node never in ``Z`` at its entry step is in no ``Z`` at all. The full
histories of the π-backdoor criterion and the naive "all observed" view have this form; minimal
sets that keep a bounded lag (``L_{t-1}`` but not ``L_{t-2}``) do not, and are refused with the
first node and action that break it.

Nothing is stored per env: the transform is stateless online, and offline it maps episodes
``[..., T]`` to ``[..., T, F_step]`` with ``F_step`` the width of one step's slots (independent
of ``T``), so memory is linear in the number of steps whatever the horizon.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite
from torchrl.envs.transforms import Transform

from cil_torchrl.transforms._layout import (
    SlotLayout,
    _width,
    check_view_container,
    encode,
    episode_length,
    set_view_specs,
)
from cil_torchrl.transforms.keys import VIEW_KEYS, ViewKeys
from cil_torchrl.variables import Variable

__all__ = ["StepSlotTransform", "learner_episodes", "INIT_KEY"]

#: TorchRL's episode-start marker (:class:`~torchrl.envs.transforms.InitTracker`)
INIT_KEY = VIEW_KEYS.is_init


class StepSlotTransform(Transform):
    """Writes each step's own slots of an exact adjustment-set view, masked to ``Z_t``.

    Step slots are the view's variables in its order: an observed variable ``V`` stands for
    ``V_t`` (lag 0), the action for ``X_{t-1}`` (lag 1; absent at ``t = 0``). Encodings are the
    adjustment transform's (one-hot / scaled to ``[-1, 1]`` / flattened).

    Args:
        z_sets: action node -> its conditioning set (or an ``ImitationResult``).
        diagram_or_node_index: the env's causal diagram or a mapping ``node -> (variable, time)``.
        variables: the env's per-step variables, the action variable included.
        horizon: decisions per episode.
        out_key: where the step's features go.
        mask_key: where their mask goes.

    Raises:
        ValueError: as :class:`~cil_torchrl.transforms.AdjustmentSetTransform`, and sets that do
            not only grow (see the module docstring), naming the first node and action.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> variables = (
        ...     Variable("Z", "discrete", observed=True, n=2),
        ...     Variable("X", "discrete", observed=True, n=2),
        ... )
        >>> index = {"Z0": ("Z", 0), "Z1": ("Z", 1), "X0": ("X", 0), "X1": ("X", 1)}
        >>> t = StepSlotTransform(
        ...     {"X0": {"Z0"}, "X1": {"Z0", "Z1", "X0"}}, index, variables, horizon=2
        ... )
        >>> t.observation_size
        4
        >>> episode = TensorDict(
        ...     {
        ...         ("observed", "Z"): torch.tensor([[1, 0]]),
        ...         "action": torch.tensor([[1, 0]]),
        ...         "step_count": torch.tensor([[[0], [1]]]),
        ...     },
        ...     batch_size=[1, 2],
        ... )
        >>> t(episode)["observation"]
        tensor([[[0., 1., 0., 0.],
                 [1., 0., 0., 1.]]])
        >>> t(episode)["observation_mask"].int()
        tensor([[[1, 1, 0, 0],
                 [1, 1, 1, 1]]], dtype=torch.int32)
    """

    def __init__(
        self,
        z_sets: Any,
        diagram_or_node_index: Any,
        variables: Sequence[Variable],
        horizon: int,
        out_key: NestedKey = VIEW_KEYS.observation,
        mask_key: NestedKey = VIEW_KEYS.mask,
    ) -> None:
        self._build(
            SlotLayout(z_sets, diagram_or_node_index, variables, horizon), out_key, mask_key
        )

    def _build(self, layout: SlotLayout, out_key: NestedKey, mask_key: NestedKey) -> None:
        if layout.window is not None:
            raise ValueError(
                f"a sequence imitator needs an exact-history view, got a {layout.window}-step "
                "window (a window forgets what a recurrent state keeps)"
            )
        self._variables: tuple[Variable, ...] = tuple(b.variable for b in layout.blocks)
        self._keys: tuple[NestedKey, ...] = tuple(b.key for b in layout.blocks)
        #: the keys this view writes (and every method built on it reads)
        self.keys = keys = ViewKeys(observation=out_key, mask=mask_key)
        step_member = _step_membership(layout, [1 if k == keys.action else 0 for k in self._keys])
        observed = [k for k in self._keys if k != keys.action]
        Transform.__init__(self, in_keys=[*observed, keys.step], out_keys=[out_key, mask_key])
        self.layout = layout
        widths = torch.tensor([_width(v) for v in self._variables], dtype=torch.int64)
        self.register_buffer("_step_member", step_member, persistent=False)
        slot_of_feature = torch.repeat_interleave(torch.arange(len(self._keys)), widths)
        self.register_buffer("_feature_slot", slot_of_feature, persistent=False)
        self._size = int(widths.sum())

    def set_container(self, container) -> None:
        """Attaches the view, refusing an env whose causal diagram is not the one it was built
        on (:func:`~cil_torchrl.transforms._layout.check_view_container`)."""
        check_view_container(self.layout, container)
        super().set_container(container)

    @classmethod
    def from_view(cls, view) -> StepSlotTransform:
        """The step view of an exact-mode :class:`~cil_torchrl.transforms.AdjustmentSetTransform`.

        Examples:
            >>> from cil_torchrl.envs import HighwayEnv
            >>> from cil_torchrl.transforms import AdjustmentSetTransform
            >>> env = HighwayEnv(horizon=50, backend="torch", seed=0)
            >>> naive = AdjustmentSetTransform.naive(env)
            >>> naive.observation_size, StepSlotTransform.from_view(naive).observation_size
            (845, 17)
        """
        step_view = cls.__new__(cls)
        step_view._build(view.layout, view.keys.observation, view.keys.mask)
        return step_view

    # ------------------------------------------------------------------ introspection
    @property
    def horizon(self) -> int:
        """Decisions per episode."""
        return self.layout.horizon

    @property
    def observation_size(self) -> int:
        """``F_step``: features of one step's own slots (independent of the horizon)."""
        return self._size

    @property
    def z_sets(self) -> dict[str, frozenset[str]]:
        """The validated conditioning sets, action node -> nodes."""
        return dict(self.layout.z_sets)

    def feature_mask(self, step: torch.Tensor) -> torch.Tensor:
        """``[*step.shape, F_step]`` bool: which of step ``t``'s own features are in ``Z_t``."""
        return self._step_member[step.clamp(0, self.horizon)][..., self._feature_slot]

    # ------------------------------------------------------------------ offline
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Per-step features ``[..., T, F_step]`` of whole episodes ``[..., T]`` (time last, from
        step 0).

        Also writes ``"is_init"`` (``step_count == 0``) where absent, as
        :class:`~torchrl.envs.transforms.InitTracker` does online, so recurrent imitators
        restart their state at every episode start.
        """
        episode_length(tensordict, self.horizon)
        step_count = tensordict.get(self.keys.step, None)
        if step_count is None:
            raise ValueError(
                f"episodes lack {self.keys.step!r}, which places each step in its episode"
            )
        if (step_count[..., 0, :] != 0).any():
            raise ValueError(
                "episodes must start at step 0 (step_count of the first step is not 0)"
            )
        nd = tensordict.batch_dims
        parts = []
        for var, key in zip(self._variables, self._keys, strict=True):
            values = encode(var, tensordict.get(key), nd)
            if key == self.keys.action:  # X_{t-1} at step t; nothing at t = 0
                values = torch.cat([torch.zeros_like(values[..., :1, :]), values[..., :-1, :]], -2)
            parts.append(values)
        step = step_count.reshape(tensordict.batch_size).long()
        self._write(tensordict, parts, step)
        if self.keys.is_init not in tensordict:
            tensordict.set(self.keys.is_init, (step == 0).unsqueeze(-1))
        return tensordict

    # ------------------------------------------------------------------ online (stateless)
    def _current(
        self, tensordict: TensorDictBase, previous_action: torch.Tensor | None
    ) -> list[torch.Tensor]:
        batch = tensordict.batch_size
        parts = []
        for var, key in zip(self._variables, self._keys, strict=True):
            if key == self.keys.action:
                if previous_action is None:
                    parts.append(torch.zeros(*batch, _width(var), device=tensordict.device))
                else:
                    parts.append(
                        encode(var, previous_action.reshape((*batch, *var.shape)), len(batch))
                    )
            else:
                parts.append(encode(var, tensordict.get(key), len(batch)))
        return parts

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        step = tensordict_reset.get(self.keys.step).reshape(tensordict_reset.batch_size).long()
        return self._write(tensordict_reset, self._current(tensordict_reset, None), step)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        step = next_tensordict.get(self.keys.step).reshape(next_tensordict.batch_size).long()
        previous_action = tensordict.get(self.keys.action)
        return self._write(next_tensordict, self._current(next_tensordict, previous_action), step)

    def _write(
        self, tensordict: TensorDictBase, parts: list[torch.Tensor], step: torch.Tensor
    ) -> TensorDictBase:
        mask = self.feature_mask(step)
        if parts:
            observation = torch.cat(parts, -1) * mask
        else:
            observation = torch.zeros(mask.shape, dtype=torch.float32, device=mask.device)
        tensordict.set(self.keys.observation, observation)
        tensordict.set(self.keys.mask, mask)
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        set_view_specs(observation_spec, self.keys, self.observation_size)
        return observation_spec


def _step_membership(layout: SlotLayout, lags: Sequence[int]) -> torch.Tensor:
    """``[H + 1, blocks]`` bool: block ``j``'s node at step ``t`` (``t - lag_j``) is in ``Z_t``.

    Raises:
        ValueError: a node read once at its entry step is not in every later ``Z`` (or is in a
            later ``Z`` without being in ``Z`` at its entry step).
    """
    H = layout.horizon
    member = layout.member[:H]  # [H, slots]
    counts = torch.tensor([b.positions.numel() for b in layout.blocks], dtype=torch.int64)
    block_of = torch.repeat_interleave(torch.arange(len(layout.blocks)), counts)  # [slots]
    time = (
        torch.cat([b.positions for b in layout.blocks])
        if layout.blocks
        else torch.zeros(0, dtype=torch.int64)
    )
    entry = time + torch.tensor(list(lags), dtype=torch.int64)[block_of]  # [slots]
    slots = torch.arange(time.numel())
    read = (entry < H) & member[entry.clamp(max=H - 1), slots]
    expected = read & (torch.arange(H)[:, None] >= entry[None, :])
    wrong = (member != expected).nonzero()
    if wrong.numel():
        t, k = (int(v) for v in wrong[0])
        block = layout.blocks[int(block_of[k])]
        node, action = f"{block.variable.name}{int(time[k])}", f"{layout.action_name}{t}"
        first = f"{layout.action_name}{int(entry[k])}"
        if member[t, k]:
            why = f"{node} is in the Z set of {action} but not in that of {first}"
        else:
            why = f"{node} is in the Z set of {first} but not in that of {action}"
        raise ValueError(
            "a sequence imitator reads each node once, at its own step, and remembers it, so its "
            f"Z sets must only grow; {why} (use the full-history sets, or the MLP imitator)"
        )
    out = torch.zeros(H + 1, len(layout.blocks), dtype=torch.bool)
    out[entry[read], block_of[read]] = True
    return out


def learner_episodes(view: StepSlotTransform, episodes: TensorDictBase) -> TensorDictBase:
    """Whole episodes ``[E, T]`` in a sequence learner's view, the data sequence imitators fit on.

    Returns ``"observation"`` / ``"observation_mask"`` ``[E, T, F_step]``, ``"step_count"``,
    ``"is_init"``, ``"action"`` and ``("collector", "mask")`` (the steps of each row's episode,
    as :func:`~cil_torchrl.data.collect_episodes` marks them). Unlike
    :func:`~cil_torchrl.transforms.learner_steps` nothing grows with the history: ``F_step`` is
    one step's own slots.

    Raises:
        ValueError: the episodes carry no ``("collector", "mask")``.
    """
    keys = view.keys
    keys.check_episodes(episodes)
    selected = episodes.select(*view.in_keys, keys.action, keys.episode_mask, strict=False)
    out = view(selected.clone(False))
    return out.select(*keys.step_keys, keys.is_init, keys.episode_mask)
