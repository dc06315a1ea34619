"""Sequence imitators: a recurrent BC actor that reads each step's own slots once and remembers.

Where a π-backdoor set is the whole history, an MLP over ``Z_t`` needs an input that grows with
the horizon. A sequence imitator reads the per-step view of
:class:`~cil_torchrl.transforms.StepSlotTransform` — step ``t``'s own nodes masked to ``Z_t``,
``F_step`` features whatever ``t`` — into a TorchRL :class:`~torchrl.modules.GRUModule` or
:class:`~torchrl.modules.LSTMModule`, and maps the recurrent output and a learned embedding of
``step_count`` to the action distribution (the same heads as
:func:`~cil_torchrl.policies.make_bc_actor`). Because the step view only admits sets that grow,
the state at ``t`` is a function of ``Z_t`` exactly.

TorchRL's conventions carry it through both uses:

- **inside collectors** (one step at a time, the default): the env needs
  :class:`~torchrl.envs.transforms.InitTracker` (``"is_init"`` restarts the state at every
  episode start) and the RNN's :class:`~torchrl.envs.transforms.TensorDictPrimer`
  (``("next", "recurrent_state...")`` carried step to step); :func:`sequence_env_transforms`
  builds both;
- **offline** on whole episodes ``[B, T]``: under
  :class:`~torchrl.modules.set_recurrent_mode` (``True``) the RNN runs over the time dim,
  splitting rows at ``is_init``; :func:`~cil_torchrl.policies.fit_sequence_bc` fits that way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs.transforms import Compose, InitTracker
from torchrl.modules import MLP, GRUModule, LSTMModule, ProbabilisticActor
from torchrl.modules.utils import get_primers_from_module

from cil_torchrl.policies.bc import (
    Distribution,
    GaussianHead,
    action_head,
    probabilistic_actor,
)
from cil_torchrl.policies.networks import check_sizes, masked_input
from cil_torchrl.transforms import VIEW_KEYS, ViewKeys
from cil_torchrl.variables import Variable

__all__ = [
    "IMITATORS",
    "SEQUENCE_CELLS",
    "SequenceHead",
    "StepInput",
    "make_sequence_actor",
    "sequence_env_transforms",
]

#: recurrent cells a sequence imitator can use
SEQUENCE_CELLS: tuple[str, ...] = ("gru", "lstm")
#: the BC imitators an experiment can fit: an MLP over ``Z_t``, or a sequence imitator
IMITATORS: tuple[str, ...] = ("mlp", *SEQUENCE_CELLS)

Cell = Literal["gru", "lstm"]

_INPUT_KEY = ("sequence", "input")
_FEATURES_KEY = ("sequence", "features")


class StepInput(nn.Module):
    """``(observation [..., F], mask [..., F])`` -> ``concat(observation, mask)`` (checked sizes).

    Examples:
        >>> import torch
        >>> StepInput(3)(torch.zeros(2, 3), torch.ones(2, 3, dtype=torch.bool)).shape
        torch.Size([2, 6])
    """

    def __init__(self, observation_size: int) -> None:
        super().__init__()
        self.observation_size = observation_size

    @property
    def out_features(self) -> int:
        """Width of the output."""
        return 2 * self.observation_size if self.observation_size else 1

    def forward(self, observation: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        check_sizes(observation, mask, self.observation_size)
        return masked_input(observation, mask)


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
                f"step_count of shape {tuple(step_count.shape)} does not match the batch {tuple(features.shape[:-1])}"
            )
        step = step_count.reshape(features.shape[:-1]).long()
        if ((step < 0) | (step >= self.horizon)).any():
            raise ValueError(
                f"step_count must lie in 0..{self.horizon - 1}, got {step.unique().tolist()}"
            )
        if self.embedding is not None:
            features = torch.cat([features, self.embedding(step)], -1)
        return self.net(features)


def make_sequence_actor(
    observation_size: int,
    action: Variable,
    horizon: int,
    *,
    cell: Cell = "gru",
    recurrent_size: int = 128,
    hidden: Sequence[int] = (128,),
    time_embedding: int = 16,
    distribution: Distribution | None = None,
    deterministic: bool = False,
    keys: ViewKeys = VIEW_KEYS,
) -> ProbabilisticActor:
    """A recurrent BC imitator reading a step view ``(observation, observation_mask, step_count)``.

    Args:
        observation_size: ``F_step`` of the :class:`~cil_torchrl.transforms.StepSlotTransform`.
        action: the env's action variable (discrete: categorical; continuous: Gaussian).
        horizon: decisions per episode.
        cell: ``"gru"`` (:class:`~torchrl.modules.GRUModule`) or ``"lstm"``
            (:class:`~torchrl.modules.LSTMModule`).
        recurrent_size: width of the recurrent state.
        hidden: hidden widths of the head on top of the recurrent output.
        time_embedding: width of the head's learned step embedding (0: none).
        distribution, deterministic: as in :func:`~cil_torchrl.policies.make_bc_actor`.
        keys: the step view's keys (``transform.keys``): the actor reads
            ``keys.network_inputs`` and ``keys.is_init`` and writes ``keys.action``.

    Returns:
        A ``ProbabilisticActor`` writing ``"action"``; it reads ``"is_init"`` and its recurrent
        state (``"recurrent_state"``, or ``"recurrent_state_h"`` / ``"_c"``) and writes the next
        state under ``"next"``. Without a recurrent-mode context it acts one step at a time.

    Raises:
        ValueError: unknown cell, bad sizes, or an unsupported action (see ``make_bc_actor``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.modules import set_recurrent_mode
        >>> from cil_torchrl.variables import Variable
        >>> actor = make_sequence_actor(4, Variable("X", "discrete", observed=True, n=3), horizon=6, recurrent_size=8)
        >>> episodes = TensorDict({"observation": torch.zeros(2, 6, 4),
        ...                        "observation_mask": torch.ones(2, 6, 4, dtype=torch.bool),
        ...                        "step_count": torch.arange(6).expand(2, 6).unsqueeze(-1),
        ...                        "is_init": (torch.arange(6) == 0).expand(2, 6).unsqueeze(-1)}, [2, 6])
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
    head = action_head(action, distribution)
    step_input = StepInput(observation_size)
    if cell == "gru":
        rnn = GRUModule(
            input_size=step_input.out_features,
            hidden_size=recurrent_size,
            in_keys=[_INPUT_KEY, "recurrent_state", keys.is_init],
            out_keys=[_FEATURES_KEY, ("next", "recurrent_state")],
        )
    else:
        rnn = LSTMModule(
            input_size=step_input.out_features,
            hidden_size=recurrent_size,
            in_keys=[_INPUT_KEY, "recurrent_state_h", "recurrent_state_c", keys.is_init],
            out_keys=[_FEATURES_KEY, ("next", "recurrent_state_h"), ("next", "recurrent_state_c")],
        )
    net: nn.Module = SequenceHead(
        recurrent_size, head.out_features, horizon, hidden=hidden, time_embedding=time_embedding
    )
    if head.event_shape is not None:
        net = GaussianHead(net, head.event_shape)
    module = TensorDictSequential(
        TensorDictModule(step_input, in_keys=[keys.observation, keys.mask], out_keys=[_INPUT_KEY]),
        rnn,
        TensorDictModule(net, in_keys=[_FEATURES_KEY, keys.step], out_keys=head.dist_keys),
    )
    return probabilistic_actor(module, action, head, deterministic, keys.action)


def sequence_env_transforms(policy: nn.Module) -> Compose:
    """What an env needs to run ``policy`` step by step: ``InitTracker`` and the RNN primers.

    Append it to the env holding the policy's view (after the
    :class:`~cil_torchrl.transforms.StepSlotTransform`); for a policy without recurrent
    modules it holds the ``InitTracker`` only.

    Examples:
        >>> from cil_torchrl.variables import Variable
        >>> actor = make_sequence_actor(4, Variable("X", "discrete", observed=True, n=2), horizon=3, recurrent_size=8)
        >>> [type(t).__name__ for t in sequence_env_transforms(actor)]
        ['InitTracker', 'TensorDictPrimer']
    """
    primers = get_primers_from_module(policy, warn=False)
    return Compose(InitTracker(), *([primers] if primers is not None else []))
