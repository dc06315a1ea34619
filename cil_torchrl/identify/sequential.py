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

The Def. 2.3 tests (the safety net, :func:`check_z_sets`, SHRINK) run on the full diagram with
the edges ``Z_j -> X_j`` of the later actions bundled through one directed wire per action
(:class:`_Rewiring`); nested sets (histories that grow) share their wires, so a test costs
``O(N + |∪ Z_j|)`` rather than ``O(N + Σ |Z_j|)``, which is quadratic in the horizon. A test
is one Bayes-ball, which may visit the whole history (a latent chain into the actions, an
episode-long confounder), so testing explicit sets action by action (:func:`check_z_sets`,
:func:`check_sequential_pi_backdoor`) costs ``O(n N)``. Prefix sets (the safety net, and
:func:`shrink_z_sets` given a :class:`PrefixZSets`) are verified by one ball grown from action
to action (:meth:`_Checker._grown`): a step re-expands only the states of the nodes whose moves
change (the two actions, the nodes entering the set, the children of the earlier action and the
parents of the later), so all actions together cost ``O(N + Σ_i deg(X_i))`` when no step has to
re-run its ball from empty (one test each time the kept states reach the outcome; none does on
the envs' diagrams). SHRINK costs one test per covariate tried.

References:
    * D. Kumor, J. Zhang and E. Bareinboim. "Sequential Causal Imitation Learning with Unobserved
      Confounders". Advances in Neural Information Processing Systems 34 (NeurIPS), 2021.
    * Shachter 1998 (Bayes-ball) and Verma & Pearl 1990 (latent projection): see
      :mod:`cil_torchrl.identify.diagram` for the full references.
"""

from __future__ import annotations

from bisect import bisect_left, insort
from collections.abc import Callable, Container, Iterable, Mapping, Sequence
from dataclasses import dataclass

from cil_torchrl.identify._dag import (
    Dag,
    ancestors_mask,
    bayes_ball,
    format_set,
    format_trail,
    project,
    prune_separator,
    trail_to,
)
from cil_torchrl.identify._inputs import resolve_problem
from cil_torchrl.identify.diagram import CausalDiagram, as_node_set
from cil_torchrl.identify.result import ImitationResult, PrefixZSets, SetCheck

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


# ============================================================================ Def. 2.3 checker
class _Rewiring:
    """The edges ``Z_r -> X_r`` of ``G'_i``, bundled through one directed wire per action.

    ``X_r``'s only parent is its wire (id ``offset + r``, see :func:`bayes_ball`), whose parents
    are ``Z_r``. When ``Z_{r-1} ⊆ Z_r`` the wire of ``r - 1`` feeds the wire of ``r``, whose own
    parents are then only ``Z_r \\ Z_{r-1}``: histories that grow (nested sets) cost their union,
    not the sum of their sizes, in every traversal. A wire ``r <= i`` never leads into ``X_r``
    (``X_r`` keeps its own parents in ``G'_i``), only on down its chain.

    Build with :meth:`from_sets` (explicit sets, :meth:`replace` to update one) or
    :meth:`from_prefix` (prefixes ``base[:cuts[r]]`` of one list, never materialised).
    """

    __slots__ = (
        "actions",
        "offset",
        "sets",
        "base",
        "where",
        "cuts",
        "own",
        "up",
        "down",
        "chain",
        "fed",
    )

    def __init__(self, actions: list[int], offset: int) -> None:
        self.actions, self.offset = actions, offset
        self.sets: list[set[int]] | None = None  # explicit sets, or:
        self.base: list[int] = []  # prefix sets: the ordered list,
        self.where: dict[int, int] = {}  # the position in it,
        self.cuts: list[int] = []  # and the prefix length per rank
        self.own: list[tuple[int, ...]] = [() for _ in actions]  # nodes feeding each wire
        self.up: list[tuple[int, ...]] = [() for _ in actions]  # parents of each wire
        #: children of wire r when X_r is re-wired (r > i), and when it is not
        self.down: list[tuple[int, ...]] = [(a,) for a in actions]
        self.chain: list[tuple[int, ...]] = [() for _ in actions]
        self.fed: dict[int, list[int]] = {}  # node -> wire ids it feeds, ascending

    @classmethod
    def from_sets(cls, actions: list[int], offset: int, sets: list[set[int]]) -> _Rewiring:
        w = cls(actions, offset)
        w.sets = [set() for _ in actions]
        for r in range(len(actions) - 1, -1, -1):
            w.replace(r, sets[r])
        return w

    @classmethod
    def from_prefix(
        cls, actions: list[int], offset: int, base: list[int], cuts: list[int]
    ) -> _Rewiring:
        w = cls(actions, offset)
        w.base = list(base)
        w.where = {v: k for k, v in enumerate(base)}
        w.cuts = list(cuts)
        prev = 0
        for r, c in enumerate(cuts):
            linked = r > 0 and prev <= c
            w._set(r, base[prev:c] if linked else base[:c], linked)
            prev = c
        return w

    def _set(self, r: int, own: Iterable[int], linked: bool) -> None:
        """Wire ``r`` fed by ``own`` (and by wire ``r - 1`` if ``linked``)."""
        own = tuple(sorted(own))
        wire = self.offset + r
        for v in self.own[r]:
            self.fed[v].remove(wire)
        for v in own:
            insort(self.fed.setdefault(v, []), wire)
        self.own[r] = own
        self.up[r] = (*own, wire - 1) if linked else own
        if r:
            self.chain[r - 1] = (wire,) if linked else ()
            self.down[r - 1] = (self.actions[r - 1], *self.chain[r - 1])

    def _rewire(self, r: int) -> None:
        """Re-derives wire ``r``'s link and own parents from the explicit sets."""
        if r >= len(self.actions):
            return
        here = self.sets[r]
        below = self.sets[r - 1] if r else None
        linked = below is not None and below <= here
        self._set(r, here - below if linked else here, linked)

    def replace(self, r: int, new: set[int]) -> None:
        """Sets ``Z_r = new`` (explicit sets only)."""
        self.sets[r] = set(new)
        self._rewire(r)
        self._rewire(r + 1)

    def member(self, i: int) -> Container[int]:
        """``Z_i`` as a container."""
        if self.sets is not None:
            return self.sets[i]
        return _PrefixMember(self.where, self.cuts[i])


class _PrefixMember:
    __slots__ = ("where", "cut")

    def __init__(self, where: dict[int, int], cut: int) -> None:
        self.where, self.cut = where, cut

    def __contains__(self, v: object) -> bool:
        k = self.where.get(v)
        return k is not None and k < self.cut


class _Checker:
    """Def. 2.3 tests on the full diagram's DAG, one Bayes-ball per action over re-wired
    adjacency."""

    def __init__(self, dag: Dag, actions: list[int], targets: set[int]) -> None:
        self.dag, self.actions, self.targets = dag, actions, targets
        self.wires = dag.size  # wire ids (see _Rewiring) start here
        self.rank = [-1] * dag.size  # action rank per id (-1: not an action)
        for r, a in enumerate(actions):
            self.rank[a] = r
        # per id: children that are not actions, and action children by rank
        self.plain_kids: list[tuple[int, ...]] = []
        self.action_kids: list[tuple[int, ...]] = []
        #: per id: the rank of its latest action child (-1: none)
        self.last_action_kid = [-1] * dag.size
        for v, kids in enumerate(dag.children):
            acts = tuple(sorted((c for c in kids if self.rank[c] >= 0), key=self.rank.__getitem__))
            self.plain_kids.append(tuple(c for c in kids if self.rank[c] < 0) if acts else kids)
            self.action_kids.append(acts)
            if acts:
                self.last_action_kid[v] = self.rank[acts[-1]]

    def sets(self, sets: list[set[int]]) -> _Rewiring:
        """Explicit sets (per action rank) as the re-wiring the tests read."""
        return _Rewiring.from_sets(self.actions, self.wires, sets)

    def prefix(self, base: list[int], cuts: list[int]) -> _Rewiring:
        """Sets ``Z_r = base[:cuts[r]]`` as the re-wiring the tests read (never materialised)."""
        return _Rewiring.from_prefix(self.actions, self.wires, base, cuts)

    def _adjacency(self, i: int, z: _Rewiring):
        """``(parents, children of G'_i, children with X_i's out-edges cut)`` as callables."""
        rank, last_kid, wires = self.rank, self.last_action_kid, self.wires
        plain, action_kids = self.plain_kids, self.action_kids
        x = self.actions[i]
        dag_parents, dag_children = self.dag.parents, self.dag.children
        up, down, chain, fed = z.up, z.down, z.chain, z.fed.get

        def parents(v: int):
            if v >= wires:
                return up[v - wires]
            r = rank[v]
            return (wires + r,) if r > i else dag_parents[v]

        def children_full(v: int):
            if v >= wires:
                r = v - wires
                return down[r] if r > i else chain[r]
            if last_kid[v] > i:
                kids = [*plain[v], *(c for c in action_kids[v] if rank[c] <= i)]
            else:
                kids = dag_children[v]
            extra = fed(v)
            return [*kids, *extra] if extra else kids

        def children(v: int):
            return () if v == x else children_full(v)

        return parents, children_full, children

    def holds(self, i: int, cond, z: _Rewiring) -> bool:
        """Def. 2.3 for action ``i`` given ``Z_i = cond`` and the later sets in ``z``.

        ``(X_i ⊥ Y | Z_i)`` in ``G'_i`` with ``X_i``'s out-edges cut, or ``X_i ∉ An(Y)`` in
        ``G'_i``.
        """
        connected = self._ball(i, z, [self.actions[i]], cond) is True
        return not connected or not self._reaches_outcome(i, z)

    def _ball(
        self,
        i: int,
        z: _Rewiring,
        sources: Iterable[int],
        cond: Container[int],
        *,
        allowed: bytearray | None = None,
        moral: bool = False,
    ) -> bool | bytearray:
        """The Bayes-ball of :func:`bayes_ball` on ``G'_i`` with ``X_i``'s out-edges cut, over
        :meth:`_adjacency` inlined (the hot loop of every test; depth-first, no trail kept).

        Returns ``True`` as soon as the outcome is reached; otherwise the mask of the reached
        ids (``allowed`` and ``moral`` as in :func:`bayes_ball`; with ``moral`` the outcome
        does not stop the ball).
        """
        rank, last_kid, wires = self.rank, self.last_action_kid, self.wires
        plain, action_kids = self.plain_kids, self.action_kids
        dag_parents, dag_children = self.dag.parents, self.dag.children
        up, down, chain, fed = z.up, z.down, z.chain, z.fed.get
        targets = () if moral else self.targets
        x = self.actions[i]
        size = wires + len(self.actions)
        seen, reached = bytearray(2 * size), bytearray(size)
        expanded = bytearray(size) if moral else None  # an open node moves both ways alike
        stack = []
        for v in sources:
            seen[2 * v + 1] = reached[v] = 1
            stack.append(2 * v + 1)
        pop, push = stack.pop, stack.append
        while stack:
            state = pop()
            v = state >> 1
            ups = downs = extra = ()
            if v >= wires:  # a wire passes a ball on in its direction
                r = v - wires
                if state & 1:
                    ups = up[r]
                else:
                    downs = down[r] if r > i else chain[r]
            elif v in cond:  # bounces a ball from a parent back up, stops one from a child
                if state & 1:
                    continue
                r = rank[v]
                ups = (wires + r,) if r > i else dag_parents[v]
            else:
                if moral:
                    if expanded[v]:
                        continue
                    expanded[v] = 1
                if state & 1 or moral:
                    r = rank[v]
                    ups = (wires + r,) if r > i else dag_parents[v]
                if v != x:
                    if last_kid[v] > i:
                        downs = [*plain[v], *(c for c in action_kids[v] if rank[c] <= i)]
                    else:
                        downs = dag_children[v]
                    extra = fed(v) or ()
            for p in ups:
                s = 2 * p + 1
                if not seen[s] and p != x and (allowed is None or allowed[p]):
                    if p in targets:
                        return True
                    seen[s] = reached[p] = 1
                    push(s)
            for c in (*downs, *extra) if extra else downs:
                s = 2 * c
                if not seen[s] and (allowed is None or allowed[c]):
                    if c in targets:
                        return True
                    seen[s] = reached[c] = 1
                    push(s)
        return reached

    def _reaches_outcome(self, i: int, z: _Rewiring) -> bool:
        """Whether ``X_i`` is an ancestor of the outcome in ``G'_i``."""
        _, children_full, _ = self._adjacency(i, z)
        targets, x = self.targets, self.actions[i]
        stack, seen = [x], {x}
        while stack:
            for c in children_full(stack.pop()):
                if c in targets:
                    return True
                if c not in seen:
                    seen.add(c)
                    stack.append(c)
        return False

    def _open_path(self, i: int, cond, z: _Rewiring) -> tuple[list[int], object] | None:
        """``None`` if Def. 2.3 holds for action ``i``; else an open path (ids, wires left out)
        and the children (wires read through) it used."""
        x = self.actions[i]
        parents, children_full, children = self._adjacency(i, z)
        targets, wires = self.targets, self.wires
        hit, pred = bayes_ball([x], cond, parents, children, targets, wires=wires)
        if hit is None or not self._reaches_outcome(i, z):
            return None
        return self._unwired(trail_to(pred, hit), children_full)

    def _unwired(self, path: list[int], children_full) -> tuple[list[int], object]:
        """The path without its wires, and children that read through wires."""
        wires = self.wires

        def children(v: int) -> list[int]:
            out, stack = [], list(children_full(v))
            while stack:
                c = stack.pop()
                if c >= wires:
                    stack.extend(children_full(c))
                else:
                    out.append(c)
            return out

        return [v for v in path if v < wires], children

    def minimal_separator(self, i: int, cond: Sequence[int], z: _Rewiring) -> set[int]:
        """An inclusion-minimal subset of a separating ``cond`` (van der Zander & Liśkiewicz 2020).

        Runs on ``G'_i`` with ``X_i``'s outgoing edges cut: ``cond ∩ An(X_i ∪ Y)`` still
        separates (the separator lemma), and two moral-graph closures prune it. ``O(|V| + |E|)``,
        independent of ``|cond|``.
        """
        x = self.actions[i]
        parents, _, _ = self._adjacency(i, z)
        ancestral = bytearray(self.wires + len(self.actions))
        stack = [x, *self.targets]
        for v in stack:
            ancestral[v] = 1
        while stack:
            for q in parents(stack.pop()):
                if not ancestral[q] and q != x:
                    ancestral[q] = 1
                    stack.append(q)
        z0 = [v for v in cond if ancestral[v]]

        def closure(sources: Sequence[int], given: set[int]) -> bytearray:
            return self._ball(i, z, sources, given, allowed=ancestral, moral=True)

        return set(prune_separator(closure, [x], sorted(self.targets), z0))

    def explain(self, i: int, cond, z: _Rewiring) -> str:
        """Why Def. 2.3 fails for action ``i`` (an open back-door path); empty if it holds."""
        found = self._open_path(i, cond, z)
        if found is None:
            return ""
        path, children = found
        names = self.dag.names
        given = format_set([names[v] for v in sorted(cond)])
        later = " and the later actions fed their own sets" if i + 1 < len(self.actions) else ""
        return (
            f"{names[self.actions[i]]}: {format_trail(self.dag, path, children)} is open given "
            f"{given} (outgoing edges of {names[self.actions[i]]} cut{later})"
        )

    def first_failure(self, z: _Rewiring) -> int | None:
        """Rank of the first action whose test fails, or ``None`` (prefix sets: :meth:`_grown`)."""
        if z.sets is None:
            return self._grown(z)
        for i in range(len(self.actions)):
            if not self.holds(i, z.member(i), z):
                return i
        return None

    def _grown(self, z: _Rewiring) -> int | None:
        """:meth:`first_failure` for prefix sets: one Bayes-ball grown from action to action.

        The ball of :meth:`_ball` is a search over states (node, arrived from a child or not)
        whose moves depend on ``i``. ``seen`` holds a set of states closed under the moves of
        ``G'_i`` (cond ``Z_i``) that contains ``X_i``'s start and no outcome node: then
        ``X_i ⊥ Y | Z_i`` there, and action ``i`` holds. From ``i - 1`` to ``i`` the moves change
        only at ``X_{i-1}`` and ``X_i``, at the nodes entering or leaving the set, at the
        children of ``X_{i-1}`` (``X_{i-1}`` is no longer cut, a move up into it appears) and at
        the parents of ``X_i`` (a move down into it appears); the other moves lost are dropped
        safely. So the states kept stay closed once those nodes are re-expanded and the new
        moves followed: the step costs those nodes' degrees and the states first seen, and all
        steps together are linear in the graph when the cuts grow. The kept states may include
        some no longer reachable; when the outcome is reached the action's ball is re-run from
        empty, which is then exactly :meth:`holds`, so the verdict is that of the per-action
        loop, and the first failure the same.
        """
        rank, last_kid, wires = self.rank, self.last_action_kid, self.wires
        plain, action_kids = self.plain_kids, self.action_kids
        dag_parents, dag_children = self.dag.parents, self.dag.children
        up, down, chain, fed = z.up, z.down, z.chain, z.fed.get
        targets, actions, base, cuts, where = self.targets, self.actions, z.base, z.cuts, z.where
        seen = bytearray(2 * (wires + len(actions)))
        added: list[int] = []  # the states in seen, to clear them
        stack: list[int] = []

        def visit(s: int) -> bool:
            """Adds state ``s``; ``True`` if it is at an outcome node (the ball stops)."""
            if seen[s]:
                return False
            if s >> 1 in targets:
                return True
            seen[s] = 1
            added.append(s)
            stack.append(s)
            return False

        def run(i: int, cut: int) -> bool:
            """Expands the stacked states with the moves of ``G'_i``; ``True``: outcome reached."""
            x = actions[i]
            while stack:
                state = stack.pop()
                v = state >> 1
                ups = downs = extra = ()
                if v >= wires:
                    r = v - wires
                    if state & 1:
                        ups = up[r]
                    else:
                        downs = down[r] if r > i else chain[r]
                elif where.get(v, cut) < cut:  # in Z_i
                    if state & 1:
                        continue
                    r = rank[v]
                    ups = (wires + r,) if r > i else dag_parents[v]
                else:
                    if state & 1:
                        r = rank[v]
                        ups = (wires + r,) if r > i else dag_parents[v]
                    if v != x:
                        if last_kid[v] > i:
                            downs = [*plain[v], *(c for c in action_kids[v] if rank[c] <= i)]
                        else:
                            downs = dag_children[v]
                        extra = fed(v) or ()
                for q in ups:
                    if q != x and visit(2 * q + 1):
                        return True
                for c in (*downs, *extra) if extra else downs:
                    if visit(2 * c):
                        return True
            return False

        def reset() -> None:
            for s in added:
                seen[s] = 0
            added.clear()
            stack.clear()

        for i, x in enumerate(actions):
            cut = cuts[i]
            if i:
                prev, prev_cut = actions[i - 1], cuts[i - 1]
                lo, hi = sorted((prev_cut, cut))
                for v in (prev, x, *base[lo:hi]):  # moves changed: expand the kept states again
                    for s in (2 * v, 2 * v + 1):
                        if seen[s]:
                            stack.append(s)
                # a move up from a child of X_{i-1} into it (children with their own parents)
                for c in (*(c for c in dag_children[prev] if rank[c] <= i), *(fed(prev) or ())):
                    moving_up = 2 * c + int(c >= wires or where.get(c, cut) >= cut)
                    if seen[moving_up]:
                        visit(2 * prev + 1)  # an action: never an outcome node
                        break
                # a move down from an unconditioned parent of X_i into it
                for q in dag_parents[x]:
                    if where.get(q, cut) >= cut and (seen[2 * q] or seen[2 * q + 1]):
                        visit(2 * x)  # an action: not an outcome node
                        break
            visit(2 * x + 1)
            if not run(i, cut):
                continue
            reset()  # the kept states may reach further than the ball of X_i: run it alone
            visit(2 * x + 1)
            if run(i, cut) and self._reaches_outcome(i, z):
                return i
            reset()
        return None


def _admissible_sets(
    diagram: CausalDiagram, act: list[int], z_sets: Mapping[str, Iterable[str]]
) -> tuple[list[set[int]], dict[int, str]]:
    """``z_sets`` as id sets per action, inadmissible nodes removed, and why (per action rank).

    Raises:
        ValueError: not a mapping, keys that are not exactly the actions, unknown nodes.
    """
    if not isinstance(z_sets, Mapping):
        raise ValueError(
            f"z_sets must map each action to a collection of nodes, got {type(z_sets).__name__}"
        )
    names = diagram.nodes
    wanted = {names[a] for a in act}
    missing = sorted(wanted - set(z_sets), key=diagram.index)
    extra = sorted(set(z_sets) - wanted)
    if missing or extra:
        raise ValueError(
            f"z_sets must have exactly one entry per action; missing {missing}, not actions {extra}"
        )
    out, bad = [], {}
    for r, a in enumerate(act):
        ids = set(diagram.ids(z_sets[names[a]], f"z_sets[{names[a]!r}]"))
        latent = sorted(v for v in ids if names[v] in diagram.latent)
        late = sorted(v for v in ids if v >= a and names[v] not in diagram.latent)
        if latent or late:
            why = [f"the latent node {names[v]}" for v in latent] + [
                f"{names[v]}, which is not before it" for v in late
            ]
            bad[r] = f"{names[a]}: its set contains " + ", ".join(why)
            ids -= {*latent, *late}
        out.append(ids)
    return out, bad


def _explicit_sets(
    diagram: CausalDiagram, act: list[int], z_sets: Mapping[str, Iterable[str]]
) -> list[set[int]] | None:
    """Validated ``z_sets`` as id sets per action; ``None`` if some set is not admissible."""
    sets, bad = _admissible_sets(diagram, act, z_sets)
    return None if bad else sets


def check_z_sets(
    diagram: CausalDiagram,
    actions: str | Iterable[str],
    outcome: str | Iterable[str],
    z_sets: Mapping[str, Iterable[str]],
) -> SetCheck:
    """Def. 2.3 action by action, naming the first failing action and an open back-door path.

    The verdict is that of :func:`check_sequential_pi_backdoor` (for one action, the π-backdoor
    criterion); additionally each action gets its own verdict (its condition depends on its own
    set and the later ones) and the first failure is explained. A set holding a latent node, or
    a node not before its action, fails that action (its other nodes still feed the tests of the
    earlier actions). One Bayes-ball per action.

    Raises:
        ValueError: unknown nodes, or keys that are not exactly the actions.

    Examples:
        >>> from cil_torchrl.identify import load_example
        >>> g = load_example("k21_fig2c").diagram  # X1 -> W -> X2 -> Y <- Z, X1 <-> Z
        >>> c = check_z_sets(g, ["X1", "X2"], "Y", {"X1": [], "X2": []})
        >>> c.valid, dict(c.holds)
        (False, {'X1': True, 'X2': False})
        >>> c.reason
        'X2: X2 <- W <- X1 <-> Z -> Y is open given {} (outgoing edges of X2 cut)'
        >>> check_z_sets(g, ["X1", "X2"], "Y", {"X1": [], "X2": ["Z"]}).valid
        True
    """
    act, ys = resolve_problem(diagram, actions, outcome)
    sets, bad = _admissible_sets(diagram, act, z_sets)
    checker = _Checker(diagram._dag, act, set(ys))
    z = checker.sets(sets)
    names = diagram.nodes
    holds = {names[a]: r not in bad and checker.holds(r, sets[r], z) for r, a in enumerate(act)}
    first = next((r for r, a in enumerate(act) if not holds[names[a]]), None)
    if first is None:
        return SetCheck(holds, None, "")
    return SetCheck(
        holds, names[act[first]], bad.get(first) or checker.explain(first, sets[first], z)
    )


def check_sequential_pi_backdoor(
    diagram: CausalDiagram,
    actions: str | Iterable[str],
    outcome: str | Iterable[str],
    z_sets: Mapping[str, Iterable[str]],
) -> bool:
    """Whether ``z_sets`` satisfy the sequential π-backdoor (Kumor et al. 2021, Def. 2.3) on the
    full diagram.

    Each ``Z_i`` must be observed nodes before ``X_i``; then for each action, in ``G'_i`` (edges
    into later actions replaced by ``Z_j -> X_j``) either ``Z_i`` separates ``X_i`` from the
    outcome once ``X_i``'s outgoing edges are cut, or ``X_i`` is not an ancestor of the outcome.
    No graph is copied: each test is one Bayes-ball over re-wired adjacency, ``O(|V| + |E|)``.

    Raises:
        ValueError: unknown nodes, or keys that are not exactly the actions.

    Examples:
        >>> from cil_torchrl.identify import load_example
        >>> g = load_example("k21_fig2c").diagram  # X1 -> W -> X2 -> Y <- Z, X1 <-> Z
        >>> check_sequential_pi_backdoor(g, ["X1", "X2"], "Y", {"X1": [], "X2": ["Z"]})
        True
        >>> check_sequential_pi_backdoor(g, ["X1", "X2"], "Y", {"X1": [], "X2": []})
        False
    """
    act, ys = resolve_problem(diagram, actions, outcome)
    sets = _explicit_sets(diagram, act, z_sets)
    if sets is None:
        return False
    checker = _Checker(diagram._dag, act, set(ys))
    return checker.first_failure(checker.sets(sets)) is None


def shrink_z_sets(
    diagram: CausalDiagram,
    actions: str | Iterable[str],
    outcome: str | Iterable[str],
    z_sets: Mapping[str, Iterable[str]],
) -> dict[str, frozenset[str]]:
    """SHRINK: drops covariates while Def. 2.3 holds, until none can be dropped.

    Removing inputs of ``X_j`` only removes edges of ``G'_i`` for ``i < j``, which keeps every
    separation, so each action's test depends on its own set and the later ones: the sets are
    shrunk from the last action to the first. Within one set the latest covariates are kept
    preferentially: the search first looks for a valid suffix (the latest 1, 2, 4, ...
    covariates), then drops covariates of that suffix in halving blocks, earliest first, and
    re-tries single covariates until none can go. A set of ``n`` covariates of which ``k``
    stay costs ``O(k log n)`` tests (each a Bayes-ball, local when the set blocks nearby, and
    linear in the union of the later sets when they are nested, never in the sum of their
    sizes); sets given as a :class:`PrefixZSets` are never all materialised. The result is
    *minimal*: dropping any one covariate from any set breaks Def. 2.3 (minimal sets are not unique,
    and this is not a minimum-cardinality search).

    Raises:
        ValueError: the given sets do not satisfy Def. 2.3 (naming the first failing action and
            an open path), or malformed input.

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram
        >>> g = CausalDiagram([("Z", "X"), ("X", "Y"), ("Z", "Y"), ("V", "Z")], latent=["Y"])
        >>> shrink_z_sets(g, ["X"], "Y", {"X": ["V", "Z"]})
        {'X': frozenset({'Z'})}
    """
    act, ys = resolve_problem(diagram, actions, outcome)
    checker = _Checker(diagram._dag, act, set(ys))
    if isinstance(z_sets, PrefixZSets):
        names = diagram.nodes
        wanted = [names[a] for a in act]
        if sorted(z_sets) != sorted(wanted):
            raise ValueError(
                f"z_sets must have exactly one entry per action {wanted}, got {sorted(z_sets)}"
            )
        base = sorted(diagram.ids(z_sets.base, "z_sets"))  # ids in the diagram's order
        cuts = [z_sets.cut(n) for n in wanted]
        reach = [bisect_left(base, a) for a in act]
        if any(c > r for c, r in zip(cuts, reach, strict=True)) or any(
            names[v] in diagram.latent for v in base
        ):
            raise ValueError(
                "z_sets do not satisfy the sequential pi-backdoor criterion: a set holds latent "
                "or late nodes"
            )
        prefix = checker.prefix(base, cuts)
        failure = checker.first_failure(prefix)
        if failure is not None:
            why = checker.explain(failure, set(base[: cuts[failure]]), prefix)
            raise ValueError(
                "z_sets do not satisfy the sequential pi-backdoor criterion; nothing to shrink: "
                f"{why}"
            )

        def ordered(r: int) -> list[int]:
            return base[: cuts[r]]

    else:
        check = check_z_sets(diagram, actions, outcome, z_sets)
        if not check.valid:
            raise ValueError(
                "z_sets do not satisfy the sequential pi-backdoor criterion; nothing to shrink: "
                f"{check.reason}"
            )
        explicit = [sorted(s) for s in _explicit_sets(diagram, act, z_sets)]
        ordered = explicit.__getitem__
    return _shrink(diagram, act, checker, ordered)


def _shrink(
    diagram: CausalDiagram,
    act: list[int],
    checker: _Checker,
    ordered: Callable[[int], Sequence[int]],
) -> dict[str, frozenset[str]]:
    """Minimal sets from valid ones (``ordered(r)``: the set of action ``r``, in the diagram's
    order, asked for once, when its turn comes: sets given as prefixes are never all held)."""
    z = checker.sets([set() for _ in act])  # only the later sets matter for an action's test
    for i in range(len(act) - 1, -1, -1):

        def holds(trial: set[int], i: int = i) -> bool:
            return checker.holds(i, trial, z)

        full = ordered(i)
        if holds(set()):
            z.replace(i, set())
            continue
        k = 1
        while k < len(full) and not holds(set(full[-k:])):  # the latest covariates first
            k *= 2
        start = full[-k:] if k < len(full) else full
        if (
            len(start) > _LARGE_SET
        ):  # many covariates may stay: prune them all at once (inclusion-minimal)
            z.replace(i, checker.minimal_separator(i, start, z))
            continue
        current = _drop_blocks(holds, set(start), list(start))
        changed = True
        while changed:  # a covariate kept early may become droppable once others are gone
            changed = False
            for v in sorted(current):
                trial = current - {v}
                if holds(trial):
                    current, changed = trial, True
        z.replace(i, current)
    names = diagram.nodes
    return {names[a]: frozenset(names[v] for v in z.sets[r]) for r, a in enumerate(act)}


#: above this size a valid set is pruned by the linear-time minimal separator, not test by test
_LARGE_SET = 32


def _drop_blocks(holds, current: set[int], block: list[int]) -> set[int]:
    """Drops ``block`` from ``current`` if the rest still holds, else its halves (earlier first)."""
    trial = current.difference(block)
    if holds(trial):
        return trial
    if len(block) == 1:
        return current
    mid = len(block) // 2
    return _drop_blocks(holds, _drop_blocks(holds, current, block[:mid]), block[mid:])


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
