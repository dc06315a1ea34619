"""Ground floor: the descriptor of one SCM node, shared by every layer above ``identify``.

A :class:`Variable` says what one per-step node of a confounded environment is (its name, kind,
whether the imitator may see it, its categories or bounds). Environments declare them, the
learner's transforms lay out and encode them, and the imitators size their heads from the action
variable; keeping the class here means none of those layers imports another for a data class.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import torch
from torchrl.data import Bounded, Categorical, Unbounded

__all__ = ["Variable"]


@dataclasses.dataclass(frozen=True)
class Variable:
    """One per-step variable of an SCM environment.

    Args:
        name: the variable's name; the node of step ``t`` in the unrolled causal diagram is
            ``f"{name}{t}"`` (sequential envs) or ``name`` (single-step envs).
        kind: ``"discrete"`` (integer categories ``0..n-1``) or ``"continuous"``.
        observed: whether the imitator may see it (``("observed", name)``) or not
            (``("latent", name)``).
        n: number of categories of a discrete variable.
        shape: event shape (``()`` for a scalar, ``(1, 28, 28)`` for an MNIST image).
        low: lower bound of a continuous variable (used for specs and normalisation).
        high: upper bound of a continuous variable.
        description: one line saying what the variable means.

    Examples:
        >>> from cil_torchrl.variables import Variable
        >>> Variable("L", "discrete", observed=True, n=4, description="perceived lane")
        Variable(name='L', kind='discrete', observed=True, n=4, shape=(), low=None, high=None,
        description='perceived lane')
    """

    name: str
    kind: Literal["discrete", "continuous"]
    observed: bool
    n: int | None = None
    shape: tuple[int, ...] = ()
    low: float | None = None
    high: float | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("discrete", "continuous"):
            raise ValueError(
                f"Variable {self.name!r}: kind must be 'discrete' or 'continuous', got "
                f"{self.kind!r}"
            )
        if self.kind == "discrete" and (self.n is None or self.n < 2):
            raise ValueError(f"Variable {self.name!r}: a discrete variable needs n >= 2 categories")

    def spec(self, batch_size: torch.Size, device: torch.device | str | None = None):
        """The TorchRL spec of this variable for a batch of environments."""
        shape = torch.Size([*batch_size, *self.shape])
        if self.kind == "discrete":
            return Categorical(self.n, shape=shape, dtype=torch.int64, device=device)
        if self.low is not None and self.high is not None:
            return Bounded(self.low, self.high, shape=shape, dtype=torch.float32, device=device)
        return Unbounded(shape=shape, dtype=torch.float32, device=device)
