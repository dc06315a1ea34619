"""Networks reading a learner's masked view: ``(observation, observation_mask, step_count)``.

The input of every imitator is ``concat(observation, mask)``, so the network can tell a node
outside ``Z_t`` (mask 0) from a node whose encoding is zero. Across the steps of a sequential
problem an imitator either shares one network with a learned time embedding, or keeps one head
per decision ``t`` (the reference's per-step policies, batched into one module).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules import MLP

__all__ = ["ImitatorNetwork", "ViewInput", "check_sizes", "masked_input"]


def check_sizes(observation: torch.Tensor, mask: torch.Tensor, size: int) -> None:
    """Raises ``ValueError`` unless ``observation`` and ``mask`` are ``[..., size]`` alike."""
    if observation.shape[-1:] != (size,) or mask.shape != observation.shape:
        raise ValueError(
            f"expected observation and observation_mask of shape [..., {size}], got "
            f"{tuple(observation.shape)} and {tuple(mask.shape)}"
        )


def masked_input(observation: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``concat(observation, mask)``; a constant 1 when the view is empty (``F = 0``)."""
    if observation.shape[-1] == 0:
        return observation.new_ones(*observation.shape[:-1], 1)
    return torch.cat([observation, mask.to(observation.dtype)], -1)


class ViewInput(nn.Module):
    """The one encoder of a learner's view: ``observation ⊕ mask`` (:func:`masked_input`, sizes
    checked), followed by ``step_count / horizon`` when a ``horizon`` is given.

    Sequence imitators read the step view without the step (their head embeds it); the TorchRL
    baselines' policy and critic MLPs read it scaled to ``[0, 1]``.

    Args:
        observation_size: ``F``.
        horizon: scale the step by it and append it (``None``: no step input).

    Examples:
        >>> import torch
        >>> obs, mask = torch.zeros(2, 3), torch.ones(2, 3, dtype=torch.bool)
        >>> ViewInput(3)(obs, mask).shape
        torch.Size([2, 6])
        >>> ViewInput(3, horizon=4)(obs, mask, torch.tensor([[1], [2]]))[:, -1].tolist()
        [0.25, 0.5]
    """

    def __init__(self, observation_size: int, horizon: int | None = None) -> None:
        super().__init__()
        self.observation_size, self.horizon = observation_size, horizon

    @property
    def out_features(self) -> int:
        """Width of the output."""
        width = 2 * self.observation_size if self.observation_size else 1
        return width + (self.horizon is not None)

    def forward(
        self, observation: torch.Tensor, mask: torch.Tensor, step: torch.Tensor | None = None
    ) -> torch.Tensor:
        check_sizes(observation, mask, self.observation_size)
        x = masked_input(observation, mask)
        if self.horizon is None:
            return x
        return torch.cat([x, step.to(x.dtype) / float(self.horizon)], -1)


class ImitatorNetwork(nn.Module):
    """Maps ``(observation [..., F], mask [..., F], step_count [..., 1])`` to ``[..., out]``.

    Args:
        observation_size: ``F``, the width of the transform's observation.
        out_features: width of the output (logits, or ``2 * d`` Gaussian parameters).
        horizon: decisions per episode; ``step_count`` must lie in ``0..horizon-1``.
        shared: one network for every step (with a time embedding) instead of one per step.
        hidden: hidden layer widths.
        time_embedding: width of the learned step embedding of the shared network
            (``0``: none, a stationary policy).
        activation: hidden activation class.

    Examples:
        >>> import torch
        >>> net = ImitatorNetwork(6, 2, horizon=3, shared=False, hidden=(16,))
        >>> out = net(
        ...     torch.zeros(5, 6),
        ...     torch.zeros(5, 6, dtype=torch.bool),
        ...     torch.tensor([[0], [1], [2], [1], [0]]),
        ... )
        >>> out.shape
        torch.Size([5, 2])
    """

    def __init__(
        self,
        observation_size: int,
        out_features: int,
        horizon: int,
        *,
        shared: bool = True,
        hidden: Sequence[int] = (128, 128),
        time_embedding: int = 16,
        activation: type[nn.Module] = nn.ReLU,
    ) -> None:
        super().__init__()
        for name, value, low in (
            ("observation_size", observation_size, 0),
            ("horizon", horizon, 1),
            ("time_embedding", time_embedding, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if not hidden or any(
            isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden
        ):
            raise ValueError(
                f"hidden must be a non-empty sequence of positive widths, got {hidden!r}"
            )
        self.observation_size, self.horizon, self.shared = observation_size, horizon, shared
        in_features = 2 * observation_size if observation_size else 1
        kwargs = {
            "out_features": out_features,
            "num_cells": list(hidden),
            "activation_class": activation,
        }
        if shared:
            self.embedding = nn.Embedding(horizon, time_embedding) if time_embedding else None
            self.net = MLP(in_features=in_features + time_embedding, **kwargs)
        else:
            self.heads = nn.ModuleList(
                MLP(in_features=in_features, **kwargs) for _ in range(horizon)
            )

    def steps(self, step_count: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
        """``step_count`` as a long tensor of ``batch_shape``, checked to lie in the horizon."""
        if step_count.numel() != batch_shape.numel():
            raise ValueError(
                f"step_count of shape {tuple(step_count.shape)} does not match the batch "
                f"{tuple(batch_shape)}"
            )
        step = step_count.reshape(batch_shape).long()
        if ((step < 0) | (step >= self.horizon)).any():
            raise ValueError(
                f"step_count must lie in 0..{self.horizon - 1}, got {step.unique().tolist()}"
            )
        return step

    def forward(
        self, observation: torch.Tensor, mask: torch.Tensor, step_count: torch.Tensor
    ) -> torch.Tensor:
        check_sizes(observation, mask, self.observation_size)
        x = masked_input(observation, mask)
        step = self.steps(step_count, observation.shape[:-1])
        if self.shared:
            if self.embedding is not None:
                x = torch.cat([x, self.embedding(step)], -1)
            return self.net(x)
        flat_x, flat_step = x.reshape(-1, x.shape[-1]), step.reshape(-1)
        out = None
        for t in flat_step.unique().tolist():  # one batched matmul chain per head present
            rows = (flat_step == t).nonzero().squeeze(-1)
            y = self.heads[t](flat_x[rows])
            if out is None:
                out = y.new_empty(flat_x.shape[0], y.shape[-1])
            out = out.index_copy(0, rows, y)
        if out is None:  # empty batch
            out = self.heads[0](flat_x)
        return out.reshape(*x.shape[:-1], -1)
