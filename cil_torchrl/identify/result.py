"""The answer of an identification search: verdict, conditioning sets, reason, intermediate sets.

References:
    * D. Kumor, J. Zhang and E. Bareinboim. "Sequential Causal Imitation Learning with Unobserved
      Confounders". Advances in Neural Information Processing Systems 34 (NeurIPS), 2021.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from cil_torchrl.identify.check import check_sequential_pi_backdoor
from cil_torchrl.identify.diagram import CausalDiagram
from cil_torchrl.identify.sets import (  # re-exported: their documented home
    PrefixZSets,
    SetCheck,
)

__all__ = ["ImitationResult", "PrefixZSets", "SetCheck"]


@dataclass(frozen=True, eq=False)
class ImitationResult:
    """Whether (and how) the expert's outcome distribution can be imitated.

    Attributes:
        diagram: the diagram the answer is about.
        actions: the actions, in the diagram's order.
        outcome: the outcome node(s).
        imitable: the verdict; ``bool(result)`` is the same.
        z_sets: action -> its conditioning set ``Z_i``; imitate with ``π_i(x_i | z_i) = P(x_i |
            z_i)``. Empty when not imitable.
        reason: why, in words; when not imitable it names the open path.
        criterion: ``"pi-backdoor"`` (single action) or ``"sequential-pi-backdoor"``.
        method: the search used (``"poly"``, ``"exhaustive"``, ``"findox"``).
        non_ancestor_actions: actions that are not ancestors of the outcome (any policy works).
        candidates: single step: the admissible inputs searched over (observed, before X).
        canonical_set: single step: ``Z0 = candidates ∩ An(X ∪ Y)``, valid iff any set is.
        ox: sequential: the absorption map ``O^X`` (node -> action), keys in the diagram's order.
        markov_boundary: sequential: the Markov boundary of ``O^X`` (Kumor et al. 2021, Lemma 3.1).
        boundary_actions: sequential: ``X^B`` (Kumor et al. 2021, Def. 3.1).
        failed_actions: actions that cannot be imitated.

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram, find_pi_backdoor
        >>> g = CausalDiagram([("Z", "X"), ("X", "Y"), ("Z", "Y")], latent=["Y"])
        >>> r = find_pi_backdoor(g, "X", "Y")
        >>> bool(r), sorted(r.z_sets["X"]), r.verify()
        (True, ['Z'], True)
    """

    diagram: CausalDiagram = field(repr=False)
    actions: tuple[str, ...]
    outcome: tuple[str, ...]
    imitable: bool
    z_sets: Mapping[str, frozenset[str]]
    reason: str
    criterion: str
    method: str
    non_ancestor_actions: frozenset[str] = frozenset()
    candidates: frozenset[str] | None = None
    canonical_set: frozenset[str] | None = None
    ox: Mapping[str, str] | None = None
    markov_boundary: frozenset[str] | None = None
    boundary_actions: frozenset[str] | None = None
    failed_actions: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.z_sets, PrefixZSets):
            object.__setattr__(self, "z_sets", MappingProxyType(dict(self.z_sets)))
        if self.ox is not None:
            object.__setattr__(self, "ox", MappingProxyType(dict(self.ox)))

    def __bool__(self) -> bool:
        return self.imitable

    def verify(self) -> bool:
        """Re-checks the answer with m-separation tests independent of the search.

        * imitable: the sets satisfy Def. 2.3 of Kumor et al. (2021) on the full diagram (explicit
          latents and all), checked by :func:`check_sequential_pi_backdoor` (for one action this is
          the π-backdoor criterion, or the action is not an ancestor of the outcome);
        * not imitable, single step: the canonical set ``Z0`` does not separate ``X`` and
          ``Y`` once ``X``'s outgoing edges are cut, which by the separator lemma rules out
          every admissible set;
        * not imitable, sequential: every failed action is an ancestor of the outcome (there is
          no polynomial certificate of non-existence; the search itself is Kumor et al.'s complete
          one).
        """
        g = self.diagram
        if self.imitable:
            return check_sequential_pi_backdoor(g, self.actions, self.outcome, self.z_sets)
        ancestors = g.ancestors(self.outcome)
        if not self.failed_actions or any(a not in ancestors for a in self.failed_actions):
            return False
        if self.criterion == "pi-backdoor":
            (x,) = self.actions
            return not g.mutilate(outgoing=[x]).m_separated(
                x, self.outcome, self.canonical_set or ()
            )
        return True

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (sets as lists in the diagram's order)."""
        pos = self.diagram.index

        def ordered(nodes) -> list[str] | None:
            return None if nodes is None else sorted(nodes, key=pos)

        return {
            "imitable": self.imitable,
            "criterion": self.criterion,
            "method": self.method,
            "actions": list(self.actions),
            "outcome": list(self.outcome),
            "z_sets": {a: ordered(z) for a, z in self.z_sets.items()},
            "reason": self.reason,
            "non_ancestor_actions": ordered(self.non_ancestor_actions),
            "failed_actions": list(self.failed_actions),
            "candidates": ordered(self.candidates),
            "canonical_set": ordered(self.canonical_set),
            "ox": None if self.ox is None else dict(self.ox),
            "markov_boundary": ordered(self.markov_boundary),
            "boundary_actions": ordered(self.boundary_actions),
        }
