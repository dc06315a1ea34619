"""Single-action π-backdoor (Zhang, Kumor & Bareinboim, NeurIPS 2020), polynomial search.

``Z`` is π-backdoor admissible for action ``X`` and outcome ``Y`` iff ``Z`` holds only inputs
the imitator can use (observed nodes revealed before ``X``) and ``(Y ⊥ X | Z)`` once ``X``'s
outgoing edges are cut; the imitator ``π(x | z) = P(x | z)`` then reproduces ``P(y)`` in every
compatible model, and no imitator exists when no such ``Z`` does (the criterion is complete).
If ``X`` is not an ancestor of ``Y``, every policy imitates (``docs/pi-backdoor.md`` §2.1).

Search (``docs/pi-backdoor.md`` §3): a separator drawn from the candidates ``R`` exists iff the
canonical set ``Z0 = R ∩ An(X ∪ Y)`` separates (van der Zander, Liśkiewicz & Textor 2014/2019); it
is then pruned to an inclusion-minimal separator by two moral-graph closures (van der Zander &
Liśkiewicz, UAI 2019). ``O(|V| + |E|)``. The exhaustive mode tries subsets of ``R`` by increasing
size (``O(2^|R|)`` tests) and returns a minimum-cardinality set; it exists to cross-check.

References:
    * J. Zhang, D. Kumor and E. Bareinboim. "Causal Imitation Learning with Unobserved Confounders".
      Advances in Neural Information Processing Systems 33 (NeurIPS), 2020.
    * B. van der Zander, M. Liśkiewicz and J. Textor. "Separators and Adjustment Sets in Causal
      Graphs: Complete Criteria and an Algorithmic Framework". Artificial Intelligence 270, 2019.
    * B. van der Zander and M. Liśkiewicz. "Finding Minimal d-separators in Linear Time and
      Applications". Proceedings of the 35th Conference on Uncertainty in Artificial Intelligence
      (UAI 2019), PMLR 115, 2020.
"""

from __future__ import annotations

from collections.abc import Iterable
from itertools import combinations

from cil_torchrl.identify._dag import (
    Dag,
    ancestors_mask,
    bayes_ball,
    format_trail,
    minimal_separator,
    trail_to,
)
from cil_torchrl.identify._inputs import resolve_problem
from cil_torchrl.identify.diagram import CausalDiagram
from cil_torchrl.identify.result import ImitationResult

__all__ = ["find_pi_backdoor", "METHODS"]

#: search methods of :func:`find_pi_backdoor`
METHODS = ("poly", "exhaustive")


class _CutOut:
    """Adjacency of a DAG with the outgoing edges of one node removed (``G_{X underline}``)."""

    __slots__ = ("dag", "x", "kids")

    def __init__(self, dag: Dag, x: int) -> None:
        self.dag, self.x, self.kids = dag, x, frozenset(dag.children[x])

    def parents(self, v: int) -> tuple[int, ...]:
        ps = self.dag.parents[v]
        return tuple(p for p in ps if p != self.x) if v in self.kids else ps

    def children(self, v: int) -> tuple[int, ...]:
        return () if v == self.x else self.dag.children[v]


def _names(dag: Dag, ids: Iterable[int]) -> frozenset[str]:
    return frozenset(dag.names[i] for i in ids)


def _fmt(dag: Dag, ids: Iterable[int]) -> str:
    return "{" + ", ".join(dag.names[i] for i in sorted(ids)) + "}"


def find_pi_backdoor(
    diagram: CausalDiagram,
    action: str,
    outcome: str | Iterable[str],
    candidates: Iterable[str] | None = None,
    *,
    method: str = "poly",
) -> ImitationResult:
    """Finds a π-backdoor admissible conditioning set for one action.

    Args:
        diagram: the causal diagram.
        action: the action node ``X`` (observed).
        outcome: the outcome node ``Y`` (or several, imitated jointly).
        candidates: the inputs the imitator has (default: every observed node revealed before
            ``X``); each must be an observed node before ``X``.
        method: ``"poly"`` (canonical set, pruned to an inclusion-minimal set) or
            ``"exhaustive"`` (subsets by size: a minimum-cardinality set).

    Returns:
        An :class:`ImitationResult` with ``z_sets == {action: Z}`` when imitable; otherwise the
        ``reason`` names a back-door path that stays open given the canonical set. The output
        depends only on the diagram, never on set iteration or insertion order.

    Raises:
        ValueError: unknown method or nodes, a latent action, or inadmissible candidates.

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram
        >>> horn = [
        ...     ("F", "H"),
        ...     ("B", "H"),
        ...     ("S", "H"),
        ...     ("H", "X"),
        ...     ("X", "Y"),
        ...     ("F", "Y"),
        ...     ("B", "Y"),
        ...     ("S", "Y"),
        ... ]
        >>> r = find_pi_backdoor(CausalDiagram(horn, latent=["H", "Y"]), "X", "Y")
        >>> sorted(r.z_sets["X"])
        ['B', 'F', 'S']
        >>> r = find_pi_backdoor(CausalDiagram(horn, latent=["H", "S", "Y"]), "X", "Y")
        >>> r.imitable, r.reason.split(":")[0]
        (False, 'not imitable')
        >>> "X <- H <- S -> Y" in r.reason
        True
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    (x,), ys = resolve_problem(diagram, [action], outcome)
    dag = diagram._dag
    names = dag.names
    outcome_names = tuple(names[y] for y in ys)
    common = dict(
        diagram=diagram,
        actions=(names[x],),
        outcome=outcome_names,
        criterion="pi-backdoor",
        method=method,
    )
    if not ancestors_mask(dag, ys)[x]:
        return ImitationResult(
            imitable=True,
            z_sets={names[x]: frozenset()},
            reason=f"{names[x]} is not an ancestor of {_fmt(dag, ys)}: every policy imitates (Z = "
            f"{{}})",
            non_ancestor_actions=frozenset({names[x]}),
            **common,
        )
    y_set = set(ys)
    admissible = [v for v in range(x) if not dag.latent[v] and v not in y_set]
    if candidates is not None:
        chosen = set(diagram.ids(candidates, "candidates"))
        bad = sorted(chosen - set(admissible))
        if bad:
            raise ValueError(
                f"candidates {[names[b] for b in bad]} are not admissible inputs of {names[x]} "
                "(they must be observed nodes revealed before it, other than the outcome)"
            )
        admissible = [v for v in admissible if v in chosen]
    g = _CutOut(dag, x)
    ancestral = ancestors_mask(dag, [x, *ys], g.parents)
    z0 = [v for v in admissible if ancestral[v]]
    hit, pred = bayes_ball([x], set(z0), g.parents, g.children, y_set)
    common.update(candidates=_names(dag, admissible), canonical_set=_names(dag, z0))
    if hit is not None:
        path = format_trail(dag, trail_to(pred, hit), g.children)
        return ImitationResult(
            imitable=False,
            z_sets={},
            reason=(
                f"not imitable: {path} is open given the canonical set Z0 = {_fmt(dag, z0)}, so "
                f"no subset of the admissible inputs {_fmt(dag, admissible)} blocks every "
                f"back-door path from {names[x]} to {_fmt(dag, ys)}"
            ),
            failed_actions=(names[x],),
            **common,
        )
    if method == "poly":
        z = minimal_separator(g.parents, g.children, [x], ys, z0, ancestral)
    else:
        z = _smallest_separator(g, x, y_set, admissible)
    kind = "inclusion-minimal" if method == "poly" else "minimum-cardinality"
    return ImitationResult(
        imitable=True,
        z_sets={names[x]: _names(dag, z)},
        reason=(
            f"Z = {_fmt(dag, z)} ({kind}) blocks every back-door path from {names[x]} to "
            f"{_fmt(dag, ys)}; imitate with pi(x | z) = P(x | z)"
        ),
        **common,
    )


def _smallest_separator(g: _CutOut, x: int, ys: set[int], admissible: list[int]) -> list[int]:
    """The first separating subset of ``admissible`` by size, then by the diagram's order.

    Called only when the canonical set (itself a subset) separates, so a subset is found.
    """
    return next(
        list(z)
        for k in range(len(admissible) + 1)
        for z in combinations(admissible, k)
        if bayes_ball([x], set(z), g.parents, g.children, ys)[0] is None
    )
