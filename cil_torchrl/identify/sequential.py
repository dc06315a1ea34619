"""Sequential π-backdoor (Kumor, Zhang & Bareinboim, NeurIPS 2021), on the latent projection.

Actions ``X_1 ≺ ... ≺ X_n`` are imitable, with ``π_i(x_i | z_i) = P(x_i | z_i)``, iff sets
``Z_i ⊆ O ∩ before(X_i)`` satisfy Def. 2.3: for each ``i``, ``(X_i ⊥ Y | Z_i)`` in ``G'_i``
with ``X_i``'s outgoing edges cut, or ``X_i ∉ An(Y)`` in ``G'_i`` (``G'_i``: edges into every
later action replaced by ``Z_j -> X_j``). The search (``docs/pi-backdoor.md`` §5.2):

0. actions that are not ancestors of ``Y`` get ``Z_i = ∅`` (any policy);
1. ``H``: latent projection of ``G[An(Y)]`` onto ``(O ∩ An(Y)) ∪ {Y}`` (read through the
   latents, never built); a set of outcome nodes is first joined into one latent sink (imitating
   their joint distribution);
2. ``O^X`` by FINDOX with the clarified test HVC* (cut the tested action's own out-edges,
   condition on the earlier parents of the c-component, cut the later actions already in
   ``O^X``); stop when a pass adds no key;
3. not imitable iff an action misses ``O^X`` (Kumor et al. 2021, Thms. 3.3 and 4.1);
4. ``Z_i = (MB ∪ X^B) ∩ before(X_i)`` with ``MB`` the Markov boundary of ``O^X`` in ``H`` with
   the out-edges of ``X' = O^X ∩ X`` cut (Lemma 3.1) and ``X^B`` the boundary actions;
5. the sets are re-checked against Def. 2.3 (a cheap safety net); 6. optional SHRINK.

Cost: ``H`` is never built (a latent state chain gives it quadratically many edges); every
query goes through the explicit latents of ``G[An(Y)]`` (:class:`_Problem`), so with ``N``
nodes and edges there: c-components ``O(N)``; a FINDOX pass ``O(N)`` (effective children
aggregated per latent node); each HVC* first answers from the uncut c-component in amortised
``O(1)`` (no node of it after ``X_i`` is outside ``O^X``) and otherwise runs one Bayes-ball on
the c-factor, ``O(N)``; FINDOX makes at most ``n + 1`` passes (in practice 2-3); the
construction ``O(N)``. The sets ``Z_i`` are prefixes of one ordered list, kept as such
(:class:`PrefixZSets`), so memory stays linear in the horizon. A non-imitable result explains
only its first eight failing actions (one Bayes-ball on the c-factor each, ``O(N)``) and lists
the others, a set of more than 12 nodes abbreviated, so its reason has a bounded length.

The Def. 2.3 tests (the safety net, :func:`check_z_sets`, SHRINK) live in
:mod:`cil_torchrl.identify.check`, which never sees the search's projected problem; this module
re-exports them. It is one algorithm (FINDOX and the construction on the implicit ``H``), hence
one module above the usual size.

References:
    * D. Kumor, J. Zhang and E. Bareinboim. "Sequential Causal Imitation Learning with Unobserved
      Confounders". Advances in Neural Information Processing Systems 34 (NeurIPS), 2021.
    * Shachter 1998 (Bayes-ball) and Verma & Pearl 1990 (latent projection): see
      :mod:`cil_torchrl.identify.diagram` for the full references.
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Container, Iterable, Mapping
from dataclasses import dataclass

from cil_torchrl.identify._dag import (
    ancestors_mask,
    bayes_ball,
    format_set,
    format_trail,
    project,
    trail_to,
)
from cil_torchrl.identify._inputs import resolve_problem
from cil_torchrl.identify.check import (  # the last three re-exported: their documented home
    _Checker,
    _shrink,
    check_sequential_pi_backdoor,
    check_z_sets,
    shrink_z_sets,
)
from cil_torchrl.identify.diagram import CausalDiagram, as_node_set
from cil_torchrl.identify.result import ImitationResult
from cil_torchrl.identify.sets import PrefixZSets

__all__ = [
    "find_sequential_pi_backdoor",
    "check_sequential_pi_backdoor",
    "check_z_sets",
    "shrink_z_sets",
    "temporal_order",
    "ancestral_graph",
    "ch_plus",
    "pa_plus",
    "find_ox",
    "markov_boundary",
    "boundary_actions",
    "construct_z_sets",
]


# ============================================================================ the projected problem
class _Projection:
    """``H``: the latent projection of ``G[An(Y)]`` onto ``(O ∩ An(Y)) ∪ {Y}``.

    ``H`` ids ``0 .. n-1`` are the kept nodes in the diagram's order (so "before" is "smaller
    id"), the outcome last (several outcome nodes are joined in one latent sink, whose
    distribution is their joint); ids from ``n`` on are confounder roots.
    """

    def __init__(self, diagram: CausalDiagram, ys: list[int]) -> None:
        dag = diagram._dag
        if len(ys) == 1:
            graph, target = dag, ys[0]
        else:
            graph, target = dag.with_sink(ys, "(" + ",".join(dag.names[y] for y in ys) + ")")
        self.region = ancestors_mask(graph, [target])
        self.keep = [
            v
            for v in range(graph.n_nodes)
            if self.region[v] and (not graph.latent[v] or v == target)
        ]
        self.h, self.new_id = project(graph, self.region, self.keep)
        self.target = self.new_id[target]


class _Problem:
    """A sequential problem on ``G[An(Y)]`` with its explicit latents, read as its projection ``H``.

    ``H`` (the latent projection onto ``(O ∩ An(Y)) ∪ {Y}``) is never built: it can have
    quadratically many edges (a latent state chain ``S_t -> S_{t+1}`` makes every action an
    effective parent of every later sensor), while every query the search makes is answered
    through the latents in linear time: effective children and parents (``ch⁺``, ``pa⁺``) by
    walks through latent nodes (aggregated per latent node when a whole pass needs them),
    c-components as the components of the latent nodes joined to their children (two kept
    nodes share a latent ancestor through latents iff they are so joined), and each HVC* test
    on the c-factor with its latent intermediates (d-separation is preserved by projection).
    Ids are the diagram's own (several outcome nodes are first joined in one latent sink, the
    target); "before" is "smaller id".
    """

    def __init__(
        self, diagram: CausalDiagram, actions: str | Iterable[str], outcome: str | Iterable[str]
    ) -> None:
        act, ys = resolve_problem(diagram, actions, outcome)
        self.diagram = diagram
        self.g = diagram._dag
        self.g_actions = act
        self.g_outcomes = ys
        self.outcome_names = tuple(self.g.names[y] for y in ys)
        if len(ys) == 1:
            graph, target = self.g, ys[0]
        else:
            graph, target = self.g.with_sink(ys, "(" + ",".join(self.g.names[y] for y in ys) + ")")
        self.h, self.target = graph, target
        self.region = region = ancestors_mask(graph, [target])
        n = graph.n_nodes
        #: kept: the nodes of H (observed ancestors of the target, and the target)
        self.kept = kept = bytearray(graph.size)
        for v in range(n):
            if region[v] and (not graph.latent[v] or v == target):
                kept[v] = 1
        self.keep = [v for v in range(n) if kept[v]]
        #: hidden: latent nodes of the region, confounder roots included
        self.hidden = [v for v in range(graph.size) if region[v] and not kept[v]]
        self.children = [
            tuple(c for c in graph.children[v] if region[c]) if region[v] else ()
            for v in range(graph.size)
        ]
        self.non_ancestors = [a for a in act if not region[a]]
        self.actions = [a for a in act if region[a]]
        self.is_action = bytearray(graph.size)
        for a in self.actions:
            self.is_action[a] = 1
        #: c-component id per id of the region (latent nodes joined to their children; the
        #: id is the component's smallest member); ids outside the region are their own
        self.district = self._districts()
        #: c-component id per kept node (``-1`` elsewhere)
        self.comp = [c if kept[v] else -1 for v, c in enumerate(self.district)]

    def _districts(self) -> list[int]:
        """c-component id per id: latent nodes of the region joined to their children."""
        h = self.h
        parent = list(range(h.size))

        def find(a: int) -> int:
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        for v in self.hidden:
            rv = find(v)
            for c in self.children[v]:
                rc = find(c)
                if rc != rv:
                    if rc < rv:
                        rv, rc = rc, rv
                    parent[rc] = rv
        return [find(v) for v in range(h.size)]

    def effective_children_all(self, starts: Iterable[int]) -> set[int]:
        """Kept nodes reached from ``starts`` (their children) through latent nodes only."""
        kept, children = self.kept, self.children
        found, seen = set(), set()
        stack = [c for s in starts for c in children[s]]
        while stack:
            v = stack.pop()
            if kept[v]:
                found.add(v)
            elif v not in seen:
                seen.add(v)
                stack.extend(children[v])
        return found

    def effective_parents_all(self, starts: Iterable[int]) -> set[int]:
        """Kept nodes with a directed path into ``starts`` whose internal nodes are latent."""
        kept, region, parents = self.kept, self.region, self.h.parents
        found, seen = set(), set()
        stack = [q for s in starts for q in parents[s]]
        while stack:
            v = stack.pop()
            if not region[v]:
                continue
            if kept[v]:
                found.add(v)
            elif v not in seen:
                seen.add(v)
                stack.extend(parents[v])
        return found

    def name(self, v: int) -> str:
        return self.h.names[v]

    def names(self, ids: Iterable[int]) -> frozenset[str]:
        return frozenset(self.h.names[i] for i in ids)

    def fmt(self, ids: Iterable[int]) -> str:
        return format_set([self.h.names[i] for i in sorted(ids)])

    def ids(self, nodes: Iterable[str], what: str) -> list[int]:
        """Ids of nodes named by the caller; they must be observed ancestors of the outcome."""
        pos = {self.h.names[i]: i for i in self.keep if i != self.target}
        names = as_node_set(nodes, what)
        bad = [n for n in names if n not in pos]
        if bad:
            raise ValueError(f"{what}: {sorted(bad)} are not observed ancestors of the outcome")
        return sorted(pos[n] for n in names)


# ============================================================================ FINDOX with HVC*
class _FindOX:
    """FINDOX (Kumor et al. 2021, Alg. 1) with the clarified HASVALIDCONDITIONING of
    ``docs/pi-backdoor.md`` §5.2.

    The c-components of ``H`` are found once (:attr:`_Problem.district`). A test reads its
    c-factor from them whenever no later action of ``O^X`` lies in the tested node's component
    (the cut (c) then changes nothing), so it costs only the Bayes-ball, which stops at the first
    late node it reaches; otherwise the cut component is rebuilt for that test.
    """

    def __init__(self, p: _Problem) -> None:
        self.p = p
        self.ox: dict[int, int] = {}
        self.last_failure: dict[int, int] = {}
        #: per c-component of H: its kept members, ascending
        self.members: dict[int, list[int]] = {}
        for v in p.keep:
            self.members.setdefault(p.comp[v], []).append(v)
        # per c-component of H: its members not yet in O^X, ascending (popped from the end)
        self.pending = {c: list(m) for c, m in self.members.items()}
        #: per c-component of H: its latest action in O^X (the cut (c) matters only before it)
        self.latest_action: dict[int, int] = {}
        # per c-component of H: pa(C) \ C, built on the first explanation
        self._outer: dict[int, set[int]] | None = None

    def run(self) -> dict[int, int]:
        """Passes in reverse order until no key is added; ``ch⁺`` is aggregated per latent node.

        A latent node comes after its parents, so when a pass reaches it every kept node it
        leads to (through latents) has been visited: its aggregate (whether it leads to a kept
        node, whether all of those are in ``O^X``, their earliest absorbing action) is then what
        each kept parent would read from its effective children.
        """
        p, ox, latest = self.p, self.ox, self.latest_action
        kept, children, is_action, comp = p.kept, p.children, p.is_action, p.comp
        order = sorted([*p.keep, *(v for v in p.hidden if v < p.h.n_nodes)], reverse=True)
        none = p.h.size  # larger than every action id
        while True:
            added = False
            agg: dict[
                int, tuple[bool, bool, int]
            ] = {}  # latent node -> (leads to kept, all in O^X, min action)
            for v in order:
                has, every, low = False, True, none
                for c in children[v]:
                    if kept[c]:
                        has = True
                        x = ox.get(c)
                        if x is None:
                            every = False
                        elif x < low:
                            low = x
                    else:
                        c_has, c_every, c_low = agg[c]
                        if c_has:
                            has = True
                            every = every and c_every
                            if c_low < low:
                                low = c_low
                if not kept[v]:
                    agg[v] = (has, every, low)
                    continue
                if v == p.target:
                    continue
                if has and every:
                    xi = low
                elif is_action[v]:
                    xi = v
                else:
                    continue
                if ox.get(v) == xi:
                    continue
                if self.c_factor_test(v, xi)[0]:
                    added |= v not in ox
                    ox[v] = xi
                    if is_action[v] and v > latest.get(comp[v], -1):
                        latest[comp[v]] = v
                else:
                    self.last_failure[v] = xi
            if not added:
                return ox

    def _late_pending(self, v: int, xi: int) -> bool:
        """Whether the uncut c-component of ``v`` has a node after ``xi`` outside ``O^X ∪ {v}``."""
        ox = self.ox
        lst = self.pending[self.p.comp[v]]
        while lst and lst[-1] in ox:
            lst.pop()
        if lst and lst[-1] == v:
            lst.pop()
            while lst and lst[-1] in ox:
                lst.pop()
            top = lst[-1] if lst else -1
            lst.append(v)
        else:
            top = lst[-1] if lst else -1
        return top > xi

    def _cut_factor(self, v: int, xi: int) -> set[int]:
        """``C`` and its latent intermediates, the edges into the later actions of ``O^X`` cut:
        the latent nodes joined to their children, from ``v``."""
        p, ox = self.p, self.ox
        kept, children_of, parents_of, is_action = p.kept, p.children, p.h.parents, p.is_action
        in_g = {v}
        stack = [v]
        while stack:
            u = stack.pop()
            for q in parents_of[u]:
                if not kept[q] and q not in in_g:
                    in_g.add(q)
                    stack.append(q)
            if kept[u]:
                continue
            for c in children_of[u]:
                # (c): later actions already in O^X lose their incoming edges
                if c not in in_g and not (kept[c] and c > xi and is_action[c] and c in ox):
                    in_g.add(c)
                    stack.append(c)
        return in_g

    def _outer_parents(self, c: int) -> set[int]:
        """``pa(C) \\ C`` of the uncut c-component ``c``: kept parents of its nodes outside it."""
        if self._outer is None:
            p = self.p
            kept, district, region, parents_of = p.kept, p.district, p.region, p.h.parents
            self._outer = {}
            for u in range(p.h.size):
                if region[u]:
                    d = district[u]
                    for q in parents_of[u]:
                        if kept[q] and district[q] != d:
                            self._outer.setdefault(d, set()).add(q)
        return self._outer.get(c, set())

    def c_factor_test(self, v: int, xi: int, *, explain: bool = False) -> tuple[bool, str]:
        """HVC*(H, O^X, v, X_i); returns ``(passed, witness)``, the witness (with ``explain``) an
        open path when it fails.

        The c-component ``C`` of ``v`` (with the edges into the later actions of ``O^X`` cut)
        and its latent intermediates are those of ``H`` when no such action lies in it, and are
        otherwise found by :meth:`_cut_factor`; the c-factor keeps them and the kept parents of
        both (``pa(C)``, without incoming edges); its projection is the c-factor of ``H``, so
        the separation is the same. The conditioning set and the late nodes are read on the fly,
        for the nodes the Bayes-ball reaches (``C`` and ``pa(C)``).
        """
        if not self._late_pending(v, xi):  # exact accept: the cut C is a part of the uncut one
            return True, ""
        p, ox = self.p, self.ox
        kept, children_of, parents_of = p.kept, p.children, p.h.parents
        c = p.comp[v]
        cut = self.latest_action.get(c, -1) > xi
        if cut:
            in_g: Container[int] = self._cut_factor(v, xi)
            comp = sorted(u for u in in_g if kept[u])
            if not any(u > xi and u not in ox and u != v for u in comp):
                return True, ""
        else:
            in_g = _Component(p.district, c)
            comp = self.members[c]
        own = v == xi  # (a): the tested action's own outgoing edges are causal, not back-door

        def parents(u: int) -> tuple[int, ...]:
            if u not in in_g:
                return ()
            ps = parents_of[u]
            return tuple(q for q in ps if q != v) if own and v in ps else ps

        def children(u: int) -> list[int]:
            if own and u == v:
                return []
            return [c for c in children_of[u] if c in in_g]

        hit, pred = bayes_ball(
            [v], _Given(kept, ox, v, xi), parents, children, _Late(kept, ox, v, xi, in_g)
        )
        if hit is None:
            return True, ""
        if not explain:
            return False, ""
        in_c = set(comp)
        outer = (
            {q for u in in_g for q in parents_of[u] if kept[q] and q not in in_c}
            if cut
            else self._outer_parents(c)
        )
        # (b): the earlier members and parents of C outside O^X
        cond = {u for u in comp if u < xi and u not in ox and u != v}
        cond |= {q for q in outer if q < xi and q not in ox}
        path = format_trail(p.h, trail_to(pred, hit), children)
        return False, f"{path} is open given {p.fmt(cond)} in the c-factor of {p.fmt(comp)}"


class _Component(Container[int]):
    """Membership in one c-component of ``H`` with its latent intermediates."""

    __slots__ = ("district", "c")

    def __init__(self, district: list[int], c: int) -> None:
        self.district, self.c = district, c

    def __contains__(self, u: object) -> bool:
        return self.district[u] == self.c


class _Given(Container[int]):
    """HVC*'s conditioning set among ``C ∪ pa(C)``: kept nodes before ``X_i`` outside
    ``O^X ∪ {v}`` (the earlier members of ``C \\ O^X`` and, (b), of ``pa(C) \\ (C ∪ O^X)``)."""

    __slots__ = ("kept", "ox", "v", "xi")

    def __init__(self, kept: bytearray, ox: Container[int], v: int, xi: int) -> None:
        self.kept, self.ox, self.v, self.xi = kept, ox, v, xi

    def __contains__(self, u: object) -> bool:
        return u < self.xi and self.kept[u] and u != self.v and u not in self.ox


class _Late(Container[int]):
    """HVC*'s ``T``: members of ``C`` after ``X_i`` outside ``O^X ∪ {v}`` (``C``: the kept
    nodes of ``in_g``)."""

    __slots__ = ("kept", "ox", "v", "xi", "in_g")

    def __init__(
        self, kept: bytearray, ox: Container[int], v: int, xi: int, in_g: Container[int]
    ) -> None:
        self.kept, self.ox, self.v, self.xi, self.in_g = kept, ox, v, xi, in_g

    def __contains__(self, u: object) -> bool:
        return u > self.xi and self.kept[u] and u != self.v and u not in self.ox and u in self.in_g


# =================================================================== construction (Kumor et al. §3)
@dataclass(frozen=True)
class _Construction:
    base: list[int]  # (MB ∪ X^B) ∩ O, ascending ids
    markov_boundary: list[int]
    boundary_actions: list[int]


def _construct(p: _Problem, ox: Mapping[int, int]) -> _Construction:
    """Markov boundary (Lemma 3.1, in ``H`` with the out-edges of ``X'`` cut) and ``X^B`` (Def.
    3.1).

    Linear: ``ch⁺`` of the keys and ``pa⁺`` of the members by one shared walk each through the
    latents; "every effective child is a key" per latent node by one pass in reverse order.
    """
    keys = set(ox)
    acts = {a for a in keys if p.is_action[a]}
    touched = keys | p.effective_children_all(keys - acts)
    comps = {p.comp[v] for v in touched}
    members = [v for v in p.keep if p.comp[v] in comps]
    mb = set(members) | {q for q in p.effective_parents_all(members) if q not in acts}
    mb -= keys
    kept, children = p.kept, p.children
    all_keys: dict[int, bool] = {}  # latent node -> every kept node it leads to is a key
    for v in sorted((v for v in p.hidden if v < p.h.n_nodes), reverse=True):
        all_keys[v] = all(c in keys if kept[c] else all_keys[c] for c in children[v])

    def leaves_keys(a: int) -> bool:
        return any((c not in keys) if kept[c] else not all_keys.get(c, True) for c in children[a])

    xb = [a for a in sorted(acts) if leaves_keys(a)]
    base = sorted((mb | set(xb)) - {p.target})
    return _Construction(base, sorted(mb - {p.target}), xb)


# ============================================================================ public pieces
def temporal_order(diagram: CausalDiagram, nodes: Iterable[str] | None = None) -> tuple[str, ...]:
    """The diagram's order ``≺`` (restricted to ``nodes`` if given).

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram
        >>> temporal_order(CausalDiagram([("B", "A"), ("A", "C")]), ["C", "B"])
        ('B', 'C')
    """
    if nodes is None:
        return diagram.order
    return tuple(diagram.nodes[i] for i in sorted(diagram.ids(nodes)))


def ancestral_graph(diagram: CausalDiagram, outcome: str | Iterable[str]) -> CausalDiagram:
    """``G^Y`` projected: the latent projection of ``G[An(Y)]`` onto ``(O ∩ An(Y)) ∪ {Y}``.

    This is the diagram the sequential algorithm works on; several outcome nodes are joined in
    one latent sink named ``"(Y1,Y2,...)"`` (their joint distribution is the target).

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram
        >>> g = CausalDiagram([("I", "X"), ("I", "W"), ("X", "Y"), ("W", "Q")], latent=["I", "Y"])
        >>> h = ancestral_graph(g, "Y")
        >>> h.nodes, h.bidirected
        (('X', 'Y'), ())
    """
    ys = sorted(diagram.ids(outcome, "outcome"))
    if not ys:
        raise ValueError("at least one outcome node is required")
    proj = _Projection(diagram, ys)
    h = proj.h
    names = h.names[: h.n_nodes]
    sink = proj.target if len(ys) > 1 else None
    time = None
    if diagram.time is not None:
        time = {n: diagram.time[n] for i, n in enumerate(names) if i != sink}
        if sink is not None:
            time[names[sink]] = max(diagram.time[diagram.nodes[y]] for y in ys)
    variables = None
    if diagram.variables is not None:
        variables = {
            n: diagram.variables[n]
            for i, n in enumerate(names)
            if i != sink and n in diagram.variables
        }
    directed, bidirected = h.named_edges()
    return CausalDiagram(
        directed,
        bidirected=bidirected,
        latent=[names[proj.target]],
        time=time,
        order=names,
        variables=variables,
    )


def ch_plus(diagram: CausalDiagram, nodes: str | Iterable[str]) -> frozenset[str]:
    """Effective children ``ch⁺``: observed nodes reached from ``nodes`` by directed paths whose
    internal nodes are all latent (``nodes`` excluded).

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram
        >>> sorted(ch_plus(CausalDiagram([("A", "L"), ("L", "B"), ("A", "C")], latent=["L"]), "A"))
        ['B', 'C']
    """
    return _effective(diagram, nodes, diagram._dag.children)


def pa_plus(diagram: CausalDiagram, nodes: str | Iterable[str]) -> frozenset[str]:
    """Effective parents ``pa⁺``: observed nodes with a directed path into ``nodes`` whose
    internal nodes are all latent (``nodes`` excluded).

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram
        >>> sorted(pa_plus(CausalDiagram([("A", "L"), ("L", "B"), ("C", "B")], latent=["L"]), "B"))
        ['A', 'C']
    """
    dag = diagram._dag
    n = dag.n_nodes
    return _effective(diagram, nodes, [tuple(q for q in ps if q < n) for ps in dag.parents])


def _effective(diagram: CausalDiagram, nodes: str | Iterable[str], step) -> frozenset[str]:
    seeds = set(diagram.ids(nodes))
    dag = diagram._dag
    found, seen = set(), set()
    stack = [w for s in seeds for w in step[s]]
    while stack:
        v = stack.pop()
        if v in seen:
            continue
        seen.add(v)
        if dag.latent[v]:
            stack.extend(step[v])
        elif v not in seeds:
            found.add(v)
    return frozenset(dag.names[v] for v in found)


def find_ox(
    diagram: CausalDiagram, actions: str | Iterable[str], outcome: str | Iterable[str]
) -> dict[str, str]:
    """``O^X`` of FINDOX with HVC* (``docs/pi-backdoor.md`` §5.2): node -> the action it is absorbed
    into.

    Keys come in the diagram's order. Actions that are not ancestors of the outcome are ignored.

    Examples:
        >>> from cil_torchrl.identify import load_example
        >>> g = load_example("k21_fig2c").diagram  # X1 -> W -> X2 -> Y <- Z, X1 <-> Z
        >>> find_ox(g, ["X1", "X2"], "Y")
        {'X1': 'X2', 'W': 'X2', 'X2': 'X2'}
    """
    p = _Problem(diagram, actions, outcome)
    ox = _FindOX(p).run()
    return {p.name(k): p.name(ox[k]) for k in sorted(ox)}


def _given_ox(p: _Problem, ox: Mapping[str, str] | None) -> dict[int, int]:
    if ox is None:
        return _FindOX(p).run()
    keys = p.ids(list(ox), "ox")
    values = p.ids(list(dict.fromkeys(ox.values())), "ox values")
    if any(not p.is_action[v] for v in values):
        raise ValueError("ox values must be actions that are ancestors of the outcome")
    pos = {p.name(k): k for k in keys}
    return {pos[k]: p.ids([v], "ox values")[0] for k, v in ox.items()}


def _problem_construction(
    diagram: CausalDiagram,
    actions: str | Iterable[str],
    outcome: str | Iterable[str],
    ox: Mapping[str, str] | None,
) -> tuple[_Problem, _Construction]:
    """The problem and its construction from ``ox`` (default: FINDOX), as the public steps use."""
    p = _Problem(diagram, actions, outcome)
    return p, _construct(p, _given_ox(p, ox))


def markov_boundary(
    diagram: CausalDiagram,
    actions: str | Iterable[str],
    outcome: str | Iterable[str],
    ox: Mapping[str, str] | None = None,
) -> frozenset[str]:
    """The Markov boundary ``Pa(C(Ch(O^X))) \\ O^X`` in ``H`` with the out-edges of ``O^X ∩ X`` cut
    (Kumor et al. 2021, Lemma 3.1).

    Args:
        ox: an absorption map (default: :func:`find_ox`).

    Examples:
        >>> from cil_torchrl.identify import load_example
        >>> g = load_example("k21_fig2c").diagram  # X1 -> W -> X2 -> Y <- Z, X1 <-> Z
        >>> sorted(markov_boundary(g, ["X1", "X2"], "Y"))
        ['Z']
    """
    p, c = _problem_construction(diagram, actions, outcome, ox)
    return p.names(c.markov_boundary)


def boundary_actions(
    diagram: CausalDiagram,
    actions: str | Iterable[str],
    outcome: str | Iterable[str],
    ox: Mapping[str, str] | None = None,
) -> frozenset[str]:
    """``X^B``: actions in ``O^X`` with a child in ``H`` outside ``O^X`` (Kumor et al. 2021, Def.
    3.1).

    Examples:
        >>> from cil_torchrl.identify import find_ox, load_example
        >>> g = load_example("k21_fig2c").diagram  # X1 -> W -> X2 -> Y <- Z, X1 <-> Z
        >>> ox = find_ox(g, ["X1", "X2"], "Y")  # computed once, reusable by the other steps
        >>> sorted(boundary_actions(g, ["X1", "X2"], "Y", ox))
        ['X2']
    """
    p, c = _problem_construction(diagram, actions, outcome, ox)
    return p.names(c.boundary_actions)


def construct_z_sets(
    diagram: CausalDiagram,
    actions: str | Iterable[str],
    outcome: str | Iterable[str],
    ox: Mapping[str, str] | None = None,
) -> dict[str, frozenset[str]]:
    """``Z_i = (MB ∪ X^B) ∩ O ∩ before(X_i)`` (Kumor et al. 2021, Thm. 3.1); ``∅`` for non-ancestor
    actions.

    Valid (Def. 2.3) whenever every action that is an ancestor of the outcome is in ``O^X``.

    Examples:
        >>> from cil_torchrl.identify import load_example
        >>> g = load_example("k21_fig2c").diagram  # X1 -> W -> X2 -> Y <- Z, X1 <-> Z
        >>> {a: sorted(z) for a, z in construct_z_sets(g, ["X1", "X2"], "Y").items()}
        {'X1': [], 'X2': ['Z']}
    """
    p, c = _problem_construction(diagram, actions, outcome, ox)
    return dict(_prefix_sets(p, c).items())


def _prefix_sets(p: _Problem, c: _Construction) -> PrefixZSets:
    """The construction's sets by name: prefixes of ``base`` (empty for non-ancestor actions)."""
    names, region = p.g.names, p.region
    cuts = {names[a]: bisect_left(c.base, a) if region[a] else 0 for a in p.g_actions}
    return PrefixZSets([names[b] for b in c.base], cuts)


# ============================================================================ the search
#: a non-imitable result explains its first failing actions (one Bayes-ball each), lists the rest
_EXPLAINED = 8


def find_sequential_pi_backdoor(
    diagram: CausalDiagram,
    actions: str | Iterable[str],
    outcome: str | Iterable[str],
    *,
    shrink: bool = False,
) -> ImitationResult:
    """Finds sequential π-backdoor sets ``Z_i`` for the actions, or proves there are none.

    Args:
        diagram: the causal diagram (explicit latents are projected away first).
        actions: the action nodes (any order; they are sorted by the diagram's order).
        outcome: the outcome node, or several (their joint distribution is imitated).
        shrink: greedily drop covariates while Def. 2.3 holds (coordinate-wise minimal sets;
            one Def. 2.3 test per covariate, meant for small and medium diagrams).

    Returns:
        An :class:`ImitationResult`. ``z_sets`` is a :class:`PrefixZSets` (linear memory)
        unless ``shrink``; ``ox``, ``markov_boundary`` and ``boundary_actions`` hold the
        intermediate sets; when not imitable, ``failed_actions`` lists the actions outside
        ``O^X`` and ``reason`` gives, for each of the first eight, a path its test could not
        block (a set of more than 12 nodes is written as its first and last four and its size).

    Raises:
        ValueError: malformed input (see :func:`check_sequential_pi_backdoor`).

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram, load_example
        >>> g = load_example("k21_fig2c").diagram  # X1 -> W -> X2 -> Y <- Z, X1 <-> Z
        >>> r = find_sequential_pi_backdoor(g, ["X1", "X2"], "Y")
        >>> {a: sorted(z) for a, z in r.z_sets.items()}, sorted(r.ox)
        ({'X1': [], 'X2': ['Z']}, ['W', 'X1', 'X2'])
        >>> late = CausalDiagram(
        ...     g.directed, bidirected=g.bidirected, latent=["Y"], order=["X1", "W", "X2", "Z", "Y"]
        ... )
        >>> find_sequential_pi_backdoor(late, ["X1", "X2"], "Y").imitable
        False
    """
    p = _Problem(diagram, actions, outcome)
    search = _FindOX(p)
    ox = search.run()
    g_names = p.g.names
    common = dict(
        diagram=diagram,
        actions=tuple(g_names[a] for a in p.g_actions),
        outcome=p.outcome_names,
        criterion="sequential-pi-backdoor",
        method="findox",
        non_ancestor_actions=frozenset(g_names[a] for a in p.non_ancestors),
        ox={p.name(k): p.name(ox[k]) for k in sorted(ox)},
    )
    missing = [a for a in p.actions if a not in ox]
    if missing:
        lines = []
        for a in missing[:_EXPLAINED]:
            xi = search.last_failure[a]
            _, why = search.c_factor_test(a, xi, explain=True)
            lines.append(f"{p.name(a)} cannot enter O^X: {why}")
        rest = [p.name(a) for a in missing[_EXPLAINED:]]
        if rest:
            lines.append(
                f"and {len(rest)} more cannot enter O^X either (see failed_actions): "
                + format_set(rest, "actions")
            )
        return ImitationResult(
            imitable=False,
            z_sets={},
            reason="not imitable (Kumor et al. 2021, Thms. 3.3 and 4.1): " + "; ".join(lines),
            failed_actions=tuple(p.name(a) for a in missing),
            **common,
        )
    c = _construct(p, ox)
    z = _prefix_sets(p, c)
    act = p.g_actions
    g_base = c.base
    reach = [bisect_left(g_base, a) for a in act]
    cuts = [reach[r] if p.region[a] else 0 for r, a in enumerate(act)]
    checker = _Checker(p.g, act, set(p.g_outcomes))
    failure = checker.first_failure(checker.prefix(g_base, cuts))
    if failure is not None:
        raise RuntimeError(
            f"internal error: the constructed set for {g_names[act[failure]]} fails Def. 2.3; "
            "please report this diagram"
        )
    if shrink:
        z = _shrink(diagram, act, checker, lambda r: g_base[: cuts[r]])
    n_trivial = len(p.non_ancestors)
    return ImitationResult(
        imitable=True,
        z_sets=z,
        reason=(
            f"every action is in O^X ({len(ox)} nodes); Z_i = (MB ∪ X^B) ∩ before(X_i) satisfies "
            "the sequential pi-backdoor"
            + (" after SHRINK" if shrink else "")
            + (
                f"; {n_trivial} action(s) are not ancestors of the outcome (any policy)"
                if n_trivial
                else ""
            )
        ),
        markov_boundary=p.names(c.markov_boundary),
        boundary_actions=p.names(c.boundary_actions),
        **common,
    )
