"""Observed SCM nodes as float feature tensors, for TorchRL's standard transforms.

The envs keep each SCM node in its natural form: a discrete node is an ``int64`` tensor of shape
``[*batch]`` (no feature dim), an image ``[*batch, 1, 28, 28]``. That is what the SCM and the
:class:`~cil_torchrl.transforms.AdjustmentSetTransform` need, but TorchRL's generic transforms
expect float features with a trailing dim: ``CatTensors`` over ``("observed", *)`` fails on the
mixed shapes, and ``ObservationNorm`` cannot standardise integer categories.
:class:`ObservedTensor` writes, next to the untouched nodes, one float tensor
``[*batch, width]`` per observed node, under ``("observed_tensor", name)``; every standard
transform works on those.

Pattern (documented in ``docs/architecture.md``)::

    env = TransformedEnv(
        HighwayEnv(...),
        Compose(
            ObservedTensor.from_env(base),  # ("observed_tensor", V), float [N, w]
            CatTensors(
                [("observed_tensor", v) for v in base.observed_variables()[:-1]],
                "features",
                del_keys=False,
            ),
            ObservationNorm(in_keys=["features"], standard_normal=True),  # then init_stats(...)
        ),
    )

``encoding="value"`` (default) keeps the node's value as a float (a discrete node's category
index, a continuous node unscaled, an image flattened) so ``ObservationNorm`` standardises real
values; ``encoding="onehot"`` uses the view's encoding (one-hot categories, bounded continuous
nodes scaled to ``[-1, 1]``), which is already on a common scale and needs no normalisation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.transforms import Transform

from cil_torchrl.transforms._layout import _width, encode
from cil_torchrl.variables import Variable

__all__ = ["ObservedTensor"]

Encoding = Literal["value", "onehot"]


class ObservedTensor(Transform):
    """Writes each observed node as a float feature tensor ``[*batch, width]``.

    Args:
        variables: the env's per-step variables (latent ones are skipped: they are never read).
        encoding: ``"value"`` (width = the node's element count; discrete categories as float
            indices) or ``"onehot"`` (the :class:`AdjustmentSetTransform` encoding).
        in_root: where the nodes are read (``("observed", name)``).
        out_root: where the feature tensors go (``(out_root, name)``).

    Raises:
        ValueError: no observed variable, an unknown encoding, or ``out_root == in_root``
            (the nodes must stay as they are for the SCM and the views).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> t = ObservedTensor(
        ...     [
        ...         Variable("L", "discrete", observed=True, n=3),
        ...         Variable("S", "continuous", observed=True, low=0.0, high=2.0),
        ...     ]
        ... )
        >>> td = t(
        ...     TensorDict(
        ...         {
        ...             ("observed", "L"): torch.tensor([2, 0]),
        ...             ("observed", "S"): torch.tensor([0.5, 2.0]),
        ...         },
        ...         [2],
        ...     )
        ... )
        >>> td["observed_tensor", "L"], td["observed_tensor", "S"]
        (tensor([[2.],
                [0.]]), tensor([[0.5000],
                [2.0000]]))
    """

    def __init__(
        self,
        variables: Sequence[Variable],
        *,
        encoding: Encoding = "value",
        in_root: str = "observed",
        out_root: str = "observed_tensor",
    ) -> None:
        if encoding not in ("value", "onehot"):
            raise ValueError(f"encoding must be 'value' or 'onehot', got {encoding!r}")
        if out_root == in_root:
            raise ValueError(
                f"out_root must differ from in_root {in_root!r}: the nodes themselves stay "
                "unchanged"
            )
        observed = tuple(v for v in variables if v.observed)
        if not observed:
            raise ValueError("ObservedTensor needs at least one observed variable")
        in_keys: list[NestedKey] = [(in_root, v.name) for v in observed]
        out_keys: list[NestedKey] = [(out_root, v.name) for v in observed]
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.variables, self.encoding, self.out_root = observed, encoding, out_root

    @classmethod
    def from_env(cls, env, **kwargs) -> ObservedTensor:
        """The transform for the observed variables of ``env`` (a ``ConfoundedEnv``)."""
        return cls(env.variables, **kwargs)

    def width(self, var: Variable) -> int:
        """Features of ``var``'s tensor."""
        return _width(var) if self.encoding == "onehot" else math.prod(var.shape)

    def _features(self, var: Variable, value: torch.Tensor) -> torch.Tensor:
        batch_ndim = value.ndim - len(var.shape)
        if self.encoding == "onehot":
            return encode(var, value, batch_ndim)
        return value.to(torch.float32).reshape(*value.shape[:batch_ndim], -1)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        keys = next_tensordict.keys(include_nested=True)
        for var, in_key, out_key in zip(self.variables, self.in_keys, self.out_keys, strict=True):
            if in_key in keys:
                next_tensordict.set(out_key, self._features(var, next_tensordict.get(in_key)))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Offline use (episodes ``[..., T]``, replay-buffer samples): same as inside an env."""
        return self._call(tensordict)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch, device = observation_spec.shape, observation_spec.device
        if self.out_root not in observation_spec.keys(True):
            observation_spec[self.out_root] = Composite(shape=batch, device=device)
        for var, out_key in zip(self.variables, self.out_keys, strict=True):
            shape = (*batch, self.width(var))
            if self.encoding == "onehot":
                low, high = (0.0, 1.0) if var.kind == "discrete" else (-1.0, 1.0)
                bounded = var.kind == "discrete" or (var.low is not None and var.high is not None)
            elif var.kind == "discrete":
                low, high, bounded = 0.0, float(var.n - 1), True
            else:
                low, high, bounded = var.low, var.high, var.low is not None and var.high is not None
            spec = (
                Bounded(low, high, shape=shape, dtype=torch.float32, device=device)
                if bounded
                else Unbounded(shape=shape, dtype=torch.float32, device=device)
            )
            observation_spec[out_key] = spec
        return observation_spec
