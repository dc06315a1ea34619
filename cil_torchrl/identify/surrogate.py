"""Data-dependent imitation through an imitation surrogate (Zhang, Kumor & Bareinboim
2020; ``docs/pi-backdoor.md`` §2.2).

When no π-backdoor set exists, ``P(y)`` may still be imitable for the given ``P(o)``: if an
observed set ``S`` separates the policy regime ``X̂`` (a new root with the single edge
``X̂ -> X``) from ``Y`` (an *i-surrogate*), any policy with ``P(s | do(π)) = P(s)`` also has
``P(y | do(π)) = P(y)``. For input-free policies ``π(x)``,
``P(s | do(π)) = Σ_x π(x) P(s | do(x))``, so it suffices to identify ``P(s | do(x))`` (here by
the back-door or the front-door formula) and solve a linear feasibility problem in ``π``.

:func:`find_imitation_surrogate` returns an inclusion-minimal i-surrogate (van der Zander &
Liśkiewicz's separator search in the augmented graph, restricted to observed nodes other than
``X``), the policy subspace (input-free), and the formula as data: :class:`BackDoorFormula` /
:class:`FrontDoorFormula` evaluate ``P(s | do(x))`` from a discrete joint distribution.

References:
    * J. Pearl. "Causal Diagrams for Empirical Research". Biometrika 82(4), 1995.
    * Zhang, Kumor & Bareinboim 2020 (i-surrogates) and van der Zander & Liśkiewicz 2019 (minimal
      separators): see :mod:`cil_torchrl.identify.single_step` for the full references.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from cil_torchrl.identify._dag import (
    ancestors_mask,
    bayes_ball,
    descendants_mask,
    format_trail,
    minimal_separator,
    trail_to,
)
from cil_torchrl.identify._inputs import resolve_problem
from cil_torchrl.identify.diagram import CausalDiagram

__all__ = ["BackDoorFormula", "FrontDoorFormula", "SurrogateResult", "find_imitation_surrogate"]

_TOL = 1e-9


def _marginal(joint: Mapping[tuple, float], idx: tuple[int, ...]) -> dict[tuple, float]:
    out: dict[tuple, float] = defaultdict(float)
    for key, p in joint.items():
        out[tuple(key[i] for i in idx)] += p
    return out


def _checked(joint: Mapping[tuple, float], width: int) -> dict[tuple, float]:
    """Validates a joint distribution keyed by value tuples of length ``width``."""
    if not isinstance(joint, Mapping) or not joint:
        raise ValueError("joint must be a non-empty mapping from value tuples to probabilities")
    total = 0.0
    for key, p in joint.items():
        if not isinstance(key, tuple) or len(key) != width:
            raise ValueError(
                f"joint keys must be tuples of {width} values (see `variables`), got {key!r}"
            )
        if not isinstance(p, (int, float)) or isinstance(p, bool) or not math.isfinite(p) or p < 0:
            raise ValueError(f"joint probabilities must be finite and >= 0, got {p!r} at {key!r}")
        total += p
    if abs(total - 1.0) > 1e-6:
        raise ValueError(f"joint probabilities must sum to 1, got {total!r}")
    return {k: float(p) for k, p in joint.items() if p > 0}


def _ratio(num: float, den: float, what: str) -> float:
    if den <= _TOL:
        raise ValueError(f"positivity violated: P({what}) = 0, the formula is undefined")
    return num / den


def _unwrap(s: tuple) -> object:
    return s[0] if len(s) == 1 else s


def _set(names: tuple[str, ...]) -> str:
    return ", ".join(names)


class _Formula(ABC):
    """``P(s | do(x))`` as a formula over the joint of :attr:`variables`: the treatment, the
    variables the formula sums over (:attr:`_summed`), then the outcome."""

    treatment: str
    outcome: tuple[str, ...]

    @property
    @abstractmethod
    def _summed(self) -> tuple[str, ...]:
        """The variables between the treatment and the outcome in :attr:`variables`."""

    @property
    def variables(self) -> tuple[str, ...]:
        """Order of the values in the keys of the joint ``evaluate`` expects."""
        return (self.treatment, *self._summed, *self.outcome)

    def evaluate(self, joint: Mapping[tuple, float]) -> dict[object, dict[object, float]]:
        """``P(s | do(x))`` for every ``x`` and ``s`` in the support of ``joint``."""
        k = len(self._summed)
        pj = _checked(joint, len(self.variables))
        return self._evaluate(pj, tuple(range(1, 1 + k)), tuple(range(1 + k, len(self.variables))))

    @abstractmethod
    def _evaluate(
        self, pj: dict[tuple, float], mid_idx: tuple[int, ...], s_idx: tuple[int, ...]
    ) -> dict[object, dict[object, float]]:
        """The formula on the checked joint ``pj``; ``mid_idx`` / ``s_idx`` index the summed
        variables and the outcome in its keys."""


@dataclass(frozen=True)
class BackDoorFormula(_Formula):
    """``P(s | do(x)) = Σ_z P(s | x, z) P(z)`` (back-door adjustment by ``adjustment``).

    ``evaluate`` takes a joint over :attr:`variables` (in that order) and returns
    ``{x: {s: P(s | do(x))}}`` (``s`` a value, or a tuple for several outcome variables).

    Examples:
        >>> f = BackDoorFormula("X", ("S",), ("Z",))
        >>> joint = {(x, z, s): 0.125 for x in (0, 1) for z in (0, 1) for s in (0, 1)}
        >>> f.evaluate(joint)[1][1]
        0.5
        >>> str(f)
        'P(S | do(X)) = sum_{Z} P(S | X, Z) P(Z)'
    """

    treatment: str
    outcome: tuple[str, ...]
    adjustment: tuple[str, ...]

    @property
    def _summed(self) -> tuple[str, ...]:
        return self.adjustment

    def _evaluate(
        self, pj: dict[tuple, float], z_idx: tuple[int, ...], s_idx: tuple[int, ...]
    ) -> dict[object, dict[object, float]]:
        p_z = _marginal(pj, z_idx)
        p_xz = _marginal(pj, (0, *z_idx))
        p_xzs = _marginal(pj, (0, *z_idx, *s_idx))
        xs = sorted({key[0] for key in pj})
        ss = sorted(_marginal(pj, s_idx))
        out = {}
        for x in xs:
            row = {}
            for s in ss:
                row[_unwrap(s)] = sum(
                    _ratio(
                        p_xzs.get((x, *z, *s), 0.0),
                        p_xz.get((x, *z), 0.0),
                        f"{self.treatment}={x}, {z}",
                    )
                    * pz
                    for z, pz in p_z.items()
                )
            out[x] = row
        return out

    def __str__(self) -> str:
        s, x, z = _set(self.outcome), self.treatment, _set(self.adjustment)
        if not self.adjustment:
            return f"P({s} | do({x})) = P({s} | {x})"
        return f"P({s} | do({x})) = sum_{{{z}}} P({s} | {x}, {z}) P({z})"


@dataclass(frozen=True)
class FrontDoorFormula(_Formula):
    """``P(s | do(x)) = Σ_m P(m | x) Σ_x' P(s | m, x') P(x')`` (front-door through ``mediators``).

    ``evaluate`` takes a joint over :attr:`variables` (in that order) and returns
    ``{x: {s: P(s | do(x))}}``.

    Examples:
        >>> f = FrontDoorFormula("X", ("W",), ("S",))
        >>> f.variables
        ('X', 'W', 'S')
        >>> str(f)
        "P(S | do(X)) = sum_{W} P(W | X) sum_{X'} P(S | W, X') P(X')"
    """

    treatment: str
    mediators: tuple[str, ...]
    outcome: tuple[str, ...]

    @property
    def _summed(self) -> tuple[str, ...]:
        return self.mediators

    def _evaluate(
        self, pj: dict[tuple, float], m_idx: tuple[int, ...], s_idx: tuple[int, ...]
    ) -> dict[object, dict[object, float]]:
        p_x = _marginal(pj, (0,))
        p_xm = _marginal(pj, (0, *m_idx))
        p_xms = _marginal(pj, (0, *m_idx, *s_idx))
        ms = sorted(_marginal(pj, m_idx))
        ss = sorted(_marginal(pj, s_idx))
        out = {}
        for (x,), px in sorted(p_x.items()):
            row = {}
            for s in ss:
                total = 0.0
                for m in ms:
                    p_m_given_x = p_xm.get((x, *m), 0.0) / px
                    if p_m_given_x <= 0.0:
                        continue
                    inner = sum(
                        _ratio(
                            p_xms.get((x2, *m, *s), 0.0),
                            p_xm.get((x2, *m), 0.0),
                            f"{self.treatment}={x2}, {m}",
                        )
                        * px2
                        for (x2,), px2 in p_x.items()
                    )
                    total += p_m_given_x * inner
                row[_unwrap(s)] = total
            out[x] = row
        return out

    def __str__(self) -> str:
        s, x, m = _set(self.outcome), self.treatment, _set(self.mediators)
        return (
            f"P({s} | do({x})) = sum_{{{m}}} P({m} | {x}) sum_{{{x}'}} P({s} | {m}, {x}') P({x}')"
        )


@dataclass(frozen=True)
class SurrogateResult:
    """An i-surrogate with an identified ``P(s | do(x))``, or the reason there is none.

    Attributes:
        found: whether a surrogate with an identification formula was found (``bool(result)``).
        surrogate: the i-surrogate ``S`` (inclusion-minimal among observed nodes other than ``X``).
        inputs: the policy inputs of the identifiable subspace (input-free policies: ``∅``).
        formula: a :class:`BackDoorFormula` or :class:`FrontDoorFormula` for ``P(s | do(x))``.
        reason: what was found, or why nothing was.

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram
        >>> g = CausalDiagram(
        ...     [("X", "W"), ("W", "S"), ("S", "Y")], bidirected=[("X", "S")], latent=["Y"]
        ... )
        >>> r = find_imitation_surrogate(g, "X", "Y")
        >>> sorted(r.surrogate), str(r.formula)
        (['S'], "P(S | do(X)) = sum_{W} P(W | X) sum_{X'} P(S | W, X') P(X')")
    """

    found: bool
    surrogate: frozenset[str]
    inputs: frozenset[str]
    formula: BackDoorFormula | FrontDoorFormula | None
    reason: str

    def __bool__(self) -> bool:
        return self.found


def find_imitation_surrogate(
    diagram: CausalDiagram, action: str, outcome: str | Iterable[str]
) -> SurrogateResult:
    """Finds an imitation surrogate ``S`` and an identification formula for ``P(s | do(x))``.

    Args:
        diagram: the causal diagram.
        action: the (observed) action ``X``.
        outcome: the latent outcome ``Y`` (or several).

    Returns:
        A :class:`SurrogateResult`; with it, a policy ``π(x)`` imitates iff
        ``Σ_x π(x) P(s | do(x)) = P(s)`` for every ``s``, a linear feasibility problem.

    Raises:
        ValueError: unknown nodes or a latent action.
    """
    (x,), ys = resolve_problem(diagram, [action], outcome)
    dag = diagram._dag
    names = dag.names
    xhat = dag.size
    aug = dag.with_root([x], "X^")
    y_set = set(ys)
    ancestral = ancestors_mask(aug, [xhat, *ys])
    candidates = [v for v in range(dag.n_nodes) if not dag.latent[v] and v != x and v not in y_set]
    z0 = [v for v in candidates if ancestral[v]]
    hit, pred = bayes_ball(
        [xhat], set(z0), aug.parents.__getitem__, aug.children.__getitem__, y_set
    )
    if hit is not None:
        path = format_trail(aug, trail_to(pred, hit))
        return SurrogateResult(
            False,
            frozenset(),
            frozenset(),
            None,
            f"no observed set separates the policy regime from the outcome: {path} stays open",
        )
    s_ids = minimal_separator(
        aug.parents.__getitem__, aug.children.__getitem__, [xhat], ys, z0, ancestral
    )
    surrogate = tuple(names[s] for s in s_ids)
    formula = _back_door(diagram, x, s_ids) or _front_door(diagram, x, s_ids)
    if formula is None:
        return SurrogateResult(
            False,
            frozenset(surrogate),
            frozenset(),
            None,
            f"{{{_set(surrogate)}}} is an i-surrogate, but P({_set(surrogate)} | do({names[x]})) "
            "is identified neither by a back-door nor by the front-door formula",
        )
    return SurrogateResult(
        True,
        frozenset(surrogate),
        frozenset(),
        formula,
        f"{{{_set(surrogate)}}} is an i-surrogate; {formula}; a policy pi({names[x]}) imitates iff "
        f"sum_x pi(x) P(s | do(x)) = P(s) for every s",
    )


def _back_door(diagram: CausalDiagram, x: int, s_ids: list[int]) -> BackDoorFormula | None:
    """A minimal back-door adjustment set among observed non-descendants of ``x``, if one exists."""
    dag = diagram._dag
    kids = set(dag.children[x])

    def parents(v: int) -> tuple[int, ...]:
        ps = dag.parents[v]
        return tuple(p for p in ps if p != x) if v in kids else ps

    def children(v: int) -> tuple[int, ...]:
        return () if v == x else dag.children[v]

    below = descendants_mask(dag, [x])
    s_set = set(s_ids)
    ancestral = ancestors_mask(dag, [x, *s_ids], parents)
    z0 = [
        v
        for v in range(dag.n_nodes)
        if ancestral[v] and not below[v] and not dag.latent[v] and v not in s_set
    ]
    if bayes_ball([x], set(z0), parents, children, s_set)[0] is not None:
        return None
    z = minimal_separator(parents, children, [x], s_ids, z0, ancestral)
    names = dag.names
    return BackDoorFormula(names[x], tuple(names[s] for s in s_ids), tuple(names[v] for v in z))


def _front_door(diagram: CausalDiagram, x: int, s_ids: list[int]) -> FrontDoorFormula | None:
    """The front-door formula with the observed nodes on the causal paths ``x -> S``, if valid.

    Conditions (Pearl 2009, Def. 3.3.3): the mediators ``M`` intercept every directed path from
    ``x`` to ``S``; no back-door path from ``x`` to ``M`` is open; ``x`` blocks every back-door
    path from ``M`` to ``S``.
    """
    dag = diagram._dag
    below = descendants_mask(dag, [x])
    above = ancestors_mask(dag, s_ids)
    s_set = set(s_ids)
    mediators = [
        v
        for v in range(dag.n_nodes)
        if below[v] and above[v] and v != x and v not in s_set and not dag.latent[v]
    ]
    if not mediators:
        return None
    m_set = set(mediators)
    stack, seen = [x], {x}
    while stack:
        for c in dag.children[stack.pop()]:
            if c in s_set:
                return None
            if c not in seen and c not in m_set:
                seen.add(c)
                stack.append(c)
    g = diagram.mutilate(outgoing=[dag.names[x]])
    names = dag.names
    m_names = [names[m] for m in mediators]
    s_names = [names[s] for s in s_ids]
    if not g.m_separated(names[x], m_names):
        return None
    if not diagram.mutilate(outgoing=m_names).m_separated(m_names, s_names, [names[x]]):
        return None
    return FrontDoorFormula(names[x], tuple(m_names), tuple(s_names))
