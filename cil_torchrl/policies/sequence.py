"""Sequence imitators: a recurrent or causal-transformer BC actor that reads each step's own slots
once and remembers.

Where a π-backdoor set is the whole history, an MLP over ``Z_t`` needs an input that grows with
the horizon. A sequence imitator reads the per-step view of
:class:`~cil_torchrl.transforms.StepSlotTransform` — step ``t``'s own nodes masked to ``Z_t``,
``F_step`` features whatever ``t`` — into a TorchRL :class:`~torchrl.modules.GRUModule`,
:class:`~torchrl.modules.LSTMModule` or a :class:`CausalTransformerModule` (causal attention over
the steps of the episode so far), and maps its output and a learned embedding of
``step_count`` to the action distribution (the same heads as
:func:`~cil_torchrl.policies.make_bc_actor`). Because the step view only admits sets that grow,
the state at ``t`` is a function of ``Z_t`` exactly.

TorchRL's conventions carry it through both uses:

- **inside collectors** (one step at a time, the default): the env needs
  :class:`~torchrl.envs.transforms.InitTracker` (``"is_init"`` restarts the state at every
  episode start) and the RNN's :class:`~torchrl.envs.transforms.TensorDictPrimer`
  (``("next", "recurrent_state...")`` carried step to step; for the transformer, its fixed-size
  context buffer ``"context"`` / ``"context_length"``); :func:`sequence_env_transforms` builds
  both;
- **offline** on whole episodes ``[B, T]``: under
  :class:`~torchrl.modules.set_recurrent_mode` (``True``) the RNN runs over the time dim,
  splitting rows at ``is_init`` (the transformer attends within each episode of a row);
  :func:`~cil_torchrl.policies.fit_sequence_bc` fits that way, in minibatches of whole episodes
  ``[B, T, F_step]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Unbounded
from torchrl.envs.transforms import Compose, InitTracker, TensorDictPrimer
from torchrl.modules import MLP, GRUModule, LSTMModule, ProbabilisticActor, recurrent_mode
from torchrl.modules.utils import get_primers_from_module

from cil_torchrl.policies.bc import (
    MIXTURE_COMPONENTS,
    Distribution,
    action_head,
    probabilistic_actor,
)
from cil_torchrl.policies.networks import ViewInput
from cil_torchrl.transforms import VIEW_KEYS, ViewKeys
from cil_torchrl.variables import Variable

__all__ = [
    "IMITATORS",
    "SEQUENCE_CELLS",
    "CausalTransformerModule",
    "SequenceHead",
    "make_sequence_actor",
    "memory_keys",
    "sequence_env_transforms",
]

#: sequence models a sequence imitator can use: recurrent cells and a causal transformer
SEQUENCE_CELLS: tuple[str, ...] = ("gru", "lstm", "transformer")
#: the BC imitators an experiment can fit: an MLP over ``Z_t``, or a sequence imitator
IMITATORS: tuple[str, ...] = ("mlp", *SEQUENCE_CELLS)

Cell = Literal["gru", "lstm", "transformer"]

_INPUT_KEY = ("sequence", "input")
_FEATURES_KEY = ("sequence", "features")


class SequenceHead(nn.Module):
    """Maps ``(recurrent output [..., R], step_count [..., 1])`` to ``[..., out]`` with an MLP.

    Args:
        in_features: ``R``, the recurrent output width.
        out_features: output width.
        horizon: decisions per episode (``step_count`` in ``0..horizon-1``).
        hidden: hidden widths of the MLP (may be empty: a linear map).
        time_embedding: width of the learned step embedding (0: none).

    Examples:
        >>> import torch
        >>> head = SequenceHead(8, 3, horizon=4, hidden=(16,))
        >>> head(torch.zeros(2, 5, 8), torch.zeros(2, 5, 1, dtype=torch.int64)).shape
        torch.Size([2, 5, 3])
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        horizon: int,
        *,
        hidden: Sequence[int] = (128,),
        time_embedding: int = 16,
    ) -> None:
        super().__init__()
        for name, value, low in (("horizon", horizon, 1), ("time_embedding", time_embedding, 0)):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden):
            raise ValueError(f"hidden must be a sequence of positive widths, got {hidden!r}")
        self.horizon = horizon
        self.embedding = nn.Embedding(horizon, time_embedding) if time_embedding else None
        self.net = MLP(
            in_features=in_features + time_embedding,
            out_features=out_features,
            num_cells=list(hidden),
        )

    def forward(self, features: torch.Tensor, step_count: torch.Tensor) -> torch.Tensor:
        if step_count.numel() != features.shape[:-1].numel():
            raise ValueError(
                f"step_count of shape {tuple(step_count.shape)} does not match the batch "
                f"{tuple(features.shape[:-1])}"
            )
        step = step_count.reshape(features.shape[:-1]).long()
        if ((step < 0) | (step >= self.horizon)).any():
            raise ValueError(
                f"step_count must lie in 0..{self.horizon - 1}, got {step.unique().tolist()}"
            )
        if self.embedding is not None:
            features = torch.cat([features, self.embedding(step)], -1)
        return self.net(features)


class CausalTransformerModule(TensorDictModuleBase):
    """A causal-transformer encoder over the steps since ``"is_init"``, TorchRL-recurrent style.

    Each step's input is projected to ``d_model``, a learned embedding of its position in the
    episode is added, and a pre-norm :class:`~torch.nn.TransformerEncoder` runs with a causal
    attention mask (a step attends to itself and the earlier steps of its own episode); the
    output at step ``t`` is a function of the inputs ``0..t`` exactly, as an RNN's state is.

    - **Step mode** (collectors; the default): a **fixed-size context buffer** kept in the
      tensordict, ``"context"`` ``[..., horizon, input_size]`` with ``"context_length"``
      ``[..., 1]`` (both zeroed at ``"is_init"``, carried step to step under ``"next"`` like a
      recurrent state; :meth:`make_tensordict_primer` registers them). The step's input is
      written at ``context_length`` and the encoder runs over the buffer: ``O(horizon)`` per
      step and layer, and an episode may hold at most ``horizon`` decisions.
    - **Recurrent mode** (:class:`~torchrl.modules.set_recurrent_mode` ``True``; offline):
      rows ``[..., T, input_size]`` split into episodes at ``"is_init"``; a row that does not
      start one continues the context stored at its first step (collected batches), and rows
      without stored contexts (the replay buffer's episodes) start fresh. The next contexts are
      not written (they would be ``[..., T, horizon, input_size]``).

    Args:
        input_size: width of each step's input.
        d_model: width of the encoder.
        horizon: decisions per episode (the buffer's length and the positions embedded).
        layers: encoder layers.
        heads: attention heads (must divide ``d_model``).
        in_keys: ``(input, context, context length, is_init)``.
        out_keys: ``(features, ("next", context), ("next", context length))``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> m = CausalTransformerModule(3, 8, horizon=5, heads=2)
        >>> start = torch.ones(2, 1, dtype=torch.bool)
        >>> td = TensorDict({"input": torch.randn(2, 3), "is_init": start}, [2])
        >>> out = m(td)
        >>> out["features"].shape, out["next", "context_length"].squeeze(-1).tolist()
        (torch.Size([2, 8]), [1, 1])
    """

    def __init__(
        self,
        input_size: int,
        d_model: int,
        horizon: int,
        *,
        layers: int = 2,
        heads: int = 4,
        in_keys: Sequence[NestedKey] = ("input", "context", "context_length", VIEW_KEYS.is_init),
        out_keys: Sequence[NestedKey] = (
            "features",
            ("next", "context"),
            ("next", "context_length"),
        ),
    ) -> None:
        super().__init__()
        for name, value in (
            ("input_size", input_size),
            ("d_model", d_model),
            ("horizon", horizon),
            ("layers", layers),
            ("heads", heads),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if d_model % heads:
            raise ValueError(f"heads ({heads}) must divide d_model ({d_model})")
        self.in_keys, self.out_keys = list(in_keys), list(out_keys)
        if len(self.in_keys) != 4 or len(self.out_keys) != 3:
            raise ValueError(
                "in_keys must be (input, context, context length, is_init) and out_keys "
                f"(features, next context, next context length), got {in_keys} and {out_keys}"
            )
        self.input_size, self.horizon = input_size, horizon
        self.project = nn.Linear(input_size, d_model)
        self.position = nn.Embedding(horizon, d_model)
        layer = nn.TransformerEncoderLayer(
            d_model, heads, 2 * d_model, dropout=0.0, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.heads = heads

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """The primer of the context buffer and its length (zeros at reset)."""
        context, length = self.in_keys[1], self.in_keys[2]
        return TensorDictPrimer(
            {
                context: Unbounded(shape=(self.horizon, self.input_size)),
                length: Unbounded(shape=(1,), dtype=torch.int64),
            },
            expand_specs=True,
        )

    def _encode(self, inputs, positions, allowed) -> torch.Tensor:
        """``inputs [N, L, F]``, ``positions [N, L]``, ``allowed [N, L, L]`` -> ``[N, L, d]``."""
        x = self.project(inputs) + self.position(positions)
        mask = ~allowed.repeat_interleave(self.heads, 0)
        return self.encoder(x, mask=mask)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        key_in, key_ctx, key_len, key_init = self.in_keys
        x = tensordict.get(key_in)
        if x.shape[-1] != self.input_size:
            raise ValueError(f"{key_in} has {x.shape[-1]} features, expected {self.input_size}")
        is_init = tensordict.get(key_init).bool()
        H = self.horizon
        if recurrent_mode():
            return self._forward_rows(tensordict, x, is_init)
        batch = x.shape[:-1]
        context = tensordict.get(key_ctx, None)
        length = tensordict.get(key_len, None)
        if context is None:
            context = x.new_zeros(*batch, H, self.input_size)
            length = torch.zeros(*batch, 1, dtype=torch.int64, device=x.device)
        init = is_init.reshape(*batch, 1)
        length = torch.where(init, 0, length.long())
        if (length >= H).any():
            raise ValueError(f"the context holds {H} steps: an episode has more decisions")
        context = torch.where(init.unsqueeze(-1), 0.0, context)
        here = torch.arange(H, device=x.device) == length  # [*batch, H]
        context = torch.where(here.unsqueeze(-1), x.unsqueeze(-2), context)
        n = batch.numel()
        k = torch.arange(H, device=x.device)
        valid = (k <= length).reshape(n, 1, H)  # the steps so far, the current one included
        allowed = (valid & (k.unsqueeze(-1) >= k)) | torch.eye(H, dtype=torch.bool)
        out = self._encode(context.reshape(n, H, -1), k.expand(n, H), allowed)
        features = out[torch.arange(n), length.reshape(n)].reshape(*batch, -1)
        tensordict.set(self.out_keys[0], features)
        tensordict.set(self.out_keys[1], context)
        tensordict.set(self.out_keys[2], length + 1)
        return tensordict

    def _forward_rows(self, tensordict, x, is_init) -> TensorDictBase:
        """Recurrent mode: ``x [..., T, F]``, episodes split at ``is_init``."""
        key_ctx, key_len = self.in_keys[1:3]
        *batch, T, F = x.shape
        n, H = math.prod(batch), self.horizon
        x = x.reshape(n, T, F)
        init = is_init.reshape(n, T)
        t = torch.arange(T, device=x.device)
        start = torch.where(init, t, 0).cummax(-1).values  # each step's latest episode start
        first = init.cumsum(-1) == 0  # steps continuing the row's stored context
        context = tensordict.get(key_ctx, None)
        if context is not None:
            length0 = torch.where(init[:, 0], 0, tensordict.get(key_len).reshape(n, T)[:, 0].long())
            prefix = context.reshape(n, T, H, F)[:, 0]
        else:
            length0 = torch.zeros(n, dtype=torch.int64, device=x.device)
            prefix = x.new_zeros(n, 0, F)
        P = prefix.shape[1]
        positions = torch.where(first, length0.unsqueeze(-1) + t, t - start)
        if (positions >= H).any():
            raise ValueError(f"the context holds {H} steps: an episode has more decisions")
        segment = torch.cat(
            [x.new_zeros(n, P, dtype=torch.int64), init.long().cumsum(-1)], -1
        )  # [n, P + T]
        k = torch.arange(P + T, device=x.device)
        valid = torch.cat([k[:P] < length0.unsqueeze(-1), torch.ones_like(init)], -1)
        allowed = (
            (segment.unsqueeze(-1) == segment.unsqueeze(-2))
            & (k.unsqueeze(-1) >= k)
            & valid.unsqueeze(-2)
        ) | torch.eye(P + T, dtype=torch.bool, device=x.device)
        all_positions = torch.cat([k[:P].expand(n, P), positions], -1)
        out = self._encode(torch.cat([prefix, x], 1), all_positions, allowed)[:, P:]
        tensordict.set(self.out_keys[0], out.reshape(*batch, T, -1))
        return tensordict


def make_sequence_actor(
    observation_size: int,
    action: Variable,
    horizon: int,
    *,
    cell: Cell = "gru",
    recurrent_size: int = 128,
    hidden: Sequence[int] = (128,),
    time_embedding: int = 16,
    layers: int = 2,
    heads: int = 4,
    distribution: Distribution | None = None,
    components: int = MIXTURE_COMPONENTS,
    deterministic: bool = False,
    keys: ViewKeys = VIEW_KEYS,
) -> ProbabilisticActor:
    """A sequence BC imitator reading a step view ``(observation, observation_mask, step_count)``.

    Args:
        observation_size: ``F_step`` of the :class:`~cil_torchrl.transforms.StepSlotTransform`.
        action, horizon: as in :func:`~cil_torchrl.policies.make_bc_actor` (the action
            variable; decisions per episode).
        cell: ``"gru"`` (:class:`~torchrl.modules.GRUModule`), ``"lstm"``
            (:class:`~torchrl.modules.LSTMModule`) or ``"transformer"``
            (:class:`CausalTransformerModule`).
        recurrent_size: width of the recurrent state (the transformer's ``d_model``).
        hidden: hidden widths of the head on top of the recurrent output.
        time_embedding: width of the head's learned step embedding (0: none).
        layers, heads: the transformer's encoder layers and attention heads (ignored by RNNs).
        distribution, components, deterministic: as in
            :func:`~cil_torchrl.policies.make_bc_actor`.
        keys: the step view's keys (``transform.keys``): the actor reads
            ``keys.network_inputs`` and ``keys.is_init`` and writes ``keys.action``.

    Returns:
        A ``ProbabilisticActor`` writing ``"action"``; it reads ``"is_init"`` and its memory
        (:func:`memory_keys`: ``"recurrent_state"``, ``"recurrent_state_h"`` / ``"_c"``, or the
        transformer's ``"context"`` / ``"context_length"``) and writes the next one under
        ``"next"``. Without a recurrent-mode context it acts one step at a time.

    Raises:
        ValueError: unknown cell, bad sizes, or an unsupported action (see ``make_bc_actor``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.modules import set_recurrent_mode
        >>> from cil_torchrl.variables import Variable
        >>> actor = make_sequence_actor(
        ...     4, Variable("X", "discrete", observed=True, n=3), horizon=6, recurrent_size=8
        ... )
        >>> episodes = TensorDict(
        ...     {
        ...         "observation": torch.zeros(2, 6, 4),
        ...         "observation_mask": torch.ones(2, 6, 4, dtype=torch.bool),
        ...         "step_count": torch.arange(6).expand(2, 6).unsqueeze(-1),
        ...         "is_init": (torch.arange(6) == 0).expand(2, 6).unsqueeze(-1),
        ...     },
        ...     [2, 6],
        ... )
        >>> with set_recurrent_mode(True):
        ...     dist = actor.get_dist(episodes)
        >>> dist.logits.shape
        torch.Size([2, 6, 3])
    """
    if cell not in SEQUENCE_CELLS:
        raise ValueError(f"cell must be one of {SEQUENCE_CELLS}, got {cell!r}")
    if (
        isinstance(observation_size, bool)
        or not isinstance(observation_size, int)
        or observation_size < 0
    ):
        raise ValueError(f"observation_size must be an integer >= 0, got {observation_size!r}")
    if (
        isinstance(recurrent_size, bool)
        or not isinstance(recurrent_size, int)
        or recurrent_size < 1
    ):
        raise ValueError(f"recurrent_size must be an integer >= 1, got {recurrent_size!r}")
    head = action_head(action, distribution, components)
    step_input = ViewInput(observation_size)
    if cell == "gru":
        rnn = GRUModule(
            input_size=step_input.out_features,
            hidden_size=recurrent_size,
            in_keys=[_INPUT_KEY, "recurrent_state", keys.is_init],
            out_keys=[_FEATURES_KEY, ("next", "recurrent_state")],
        )
    elif cell == "lstm":
        rnn = LSTMModule(
            input_size=step_input.out_features,
            hidden_size=recurrent_size,
            in_keys=[_INPUT_KEY, "recurrent_state_h", "recurrent_state_c", keys.is_init],
            out_keys=[_FEATURES_KEY, ("next", "recurrent_state_h"), ("next", "recurrent_state_c")],
        )
    else:
        rnn = CausalTransformerModule(
            step_input.out_features,
            recurrent_size,
            horizon,
            layers=layers,
            heads=heads,
            in_keys=[_INPUT_KEY, "context", "context_length", keys.is_init],
            out_keys=[_FEATURES_KEY, ("next", "context"), ("next", "context_length")],
        )
    net: nn.Module = SequenceHead(
        recurrent_size, head.out_features, horizon, hidden=hidden, time_embedding=time_embedding
    )
    module = TensorDictSequential(
        TensorDictModule(step_input, in_keys=[keys.observation, keys.mask], out_keys=[_INPUT_KEY]),
        rnn,
        TensorDictModule(
            head.wrap(net), in_keys=[_FEATURES_KEY, keys.step], out_keys=head.dist_keys
        ),
    )
    return probabilistic_actor(module, action, head, deterministic, keys.action)


def memory_keys(policy: nn.Module) -> set[NestedKey]:
    """The keys a sequence policy carries from step to step (never read from offline data).

    Examples:
        >>> from cil_torchrl.envs import Variable
        >>> x = Variable("X", "discrete", observed=True, n=2)
        >>> actor = make_sequence_actor(4, x, horizon=3, cell="transformer", recurrent_size=8)
        >>> sorted(memory_keys(actor))
        ['context', 'context_length']
    """
    return {
        k
        for m in policy.modules()
        if isinstance(m, (GRUModule, LSTMModule, CausalTransformerModule))
        for k in m.in_keys[1:-1]
    }


def sequence_env_transforms(policy: nn.Module) -> Compose:
    """What an env needs to run ``policy`` step by step: ``InitTracker`` and the RNN primers.

    Append it to the env holding the policy's view (after the
    :class:`~cil_torchrl.transforms.StepSlotTransform`); for a policy without recurrent
    modules it holds the ``InitTracker`` only.

    Examples:
        >>> from cil_torchrl.variables import Variable
        >>> actor = make_sequence_actor(
        ...     4, Variable("X", "discrete", observed=True, n=2), horizon=3, recurrent_size=8
        ... )
        >>> [type(t).__name__ for t in sequence_env_transforms(actor)]
        ['InitTracker', 'TensorDictPrimer']
    """
    primers = get_primers_from_module(policy, warn=False)
    return Compose(InitTracker(), *([primers] if primers is not None else []))
