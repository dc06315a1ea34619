"""The conditioning sets an identification hands out, and a Def. 2.3 verdict on given sets.

:class:`PrefixZSets` (sets that are prefixes of one ordered list, linear memory in the horizon)
and :class:`SetCheck` (the sequential π-backdoor verdict, action by action) sit below both the
checker (:mod:`cil_torchrl.identify.check`) and :class:`~cil_torchrl.identify.ImitationResult`,
which both use them.

References:
    * D. Kumor, J. Zhang and E. Bareinboim. "Sequential Causal Imitation Learning with Unobserved
      Confounders". Advances in Neural Information Processing Systems 34 (NeurIPS), 2021.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["PrefixZSets", "SetCheck"]


class PrefixZSets(Mapping[str, frozenset[str]]):
    """Conditioning sets that are prefixes of one ordered node list, materialised on access.

    The sequential construction gives every action ``Z_i = B ∩ before(X_i)`` for one set ``B``
    (Kumor et al. 2021, Thm. 3.1), so storing ``B`` in order plus one cut per action takes linear
    memory, while explicit sets take ``Θ(Σ|Z_i|)`` (quadratic in the horizon). Each set is built on
    first access and cached.

    Args:
        base: the nodes of ``B`` in the diagram's order.
        cuts: action -> number of leading ``base`` nodes in its set.

    Examples:
        >>> z = PrefixZSets(("A", "B", "C"), {"X1": 1, "X2": 3})
        >>> sorted(z["X2"]), len(z), z == {"X1": frozenset({"A"}), "X2": frozenset({"A", "B", "C"})}
        (['A', 'B', 'C'], 2, True)
    """

    __slots__ = ("_base", "_cuts", "_cache")

    def __init__(self, base: Sequence[str], cuts: Mapping[str, int]) -> None:
        self._base = tuple(base)
        self._cuts = dict(cuts)
        self._cache: dict[str, frozenset[str]] = {}

    def __getitem__(self, action: str) -> frozenset[str]:
        z = self._cache.get(action)
        if z is None:
            z = self._cache[action] = frozenset(self._base[: self._cuts[action]])
        return z

    def __iter__(self) -> Iterator[str]:
        return iter(self._cuts)

    def __len__(self) -> int:
        return len(self._cuts)

    @property
    def base(self) -> tuple[str, ...]:
        """The ordered node list ``B`` every set is a prefix of."""
        return self._base

    def cut(self, action: str) -> int:
        """How many leading nodes of :attr:`base` the set of ``action`` holds."""
        return self._cuts[action]

    def ordered(self, action: str) -> tuple[str, ...]:
        """The set of ``action`` as a tuple in the diagram's order (no set built)."""
        return self._base[: self._cuts[action]]

    def __repr__(self) -> str:
        return f"PrefixZSets({len(self._cuts)} actions, base of {len(self._base)} nodes)"


@dataclass(frozen=True)
class SetCheck:
    """Def. 2.3 (sequential π-backdoor) verdict on given conditioning sets, action by action.

    Action ``X_i``'s condition depends only on its own set and the later ones (``G'_i`` re-wires
    the later actions to their sets), so each action has its own verdict; the sets are valid iff
    every action's holds. For one action this is the π-backdoor criterion (or the action is not
    an ancestor of the outcome).

    Attributes:
        holds: action -> whether its condition holds (in the diagram's order).
        first_failure: the earliest action whose condition fails (``None`` if valid).
        reason: why it fails: the open path, or the inadmissible node (empty if valid).

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram, check_z_sets
        >>> g = CausalDiagram([("Z", "X"), ("X", "Y"), ("Z", "Y")], latent=["Y"])
        >>> check_z_sets(g, "X", "Y", {"X": []}).reason
        'X: X <- Z -> Y is open given {} (outgoing edges of X cut)'
    """

    holds: Mapping[str, bool]
    first_failure: str | None
    reason: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "holds", dict(self.holds))  # a private copy (a plain dict pickles)

    @property
    def valid(self) -> bool:
        """Whether every action's condition holds."""
        return self.first_failure is None

    def __bool__(self) -> bool:
        return self.valid

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``valid``, ``first_failure``, ``reason`` and the per-action ``holds``."""
        return {
            "valid": self.valid,
            "first_failure": self.first_failure,
            "reason": self.reason,
            "holds": dict(self.holds),
        }
