"""Def. 2.3 of Kumor, Zhang & Bareinboim (NeurIPS 2021) on given sets: check and shrink.

Actions ``X_1 ≺ ... ≺ X_n`` with sets ``Z_i ⊆ O ∩ before(X_i)`` satisfy Def. 2.3 iff for each
``i``, ``(X_i ⊥ Y | Z_i)`` in ``G'_i`` with ``X_i``'s outgoing edges cut, or ``X_i ∉ An(Y)`` in
``G'_i`` (``G'_i``: edges into every later action replaced by ``Z_j -> X_j``). This module tests
that condition; the search that finds such sets is :mod:`cil_torchrl.identify.sequential`, which
runs these tests as its safety net and for SHRINK, and never shares its projected problem with
them.

The tests run on the full diagram with the edges ``Z_j -> X_j`` of the later actions bundled
through one directed wire per action (:class:`_Rewiring`); nested sets (histories that grow)
share their wires, so a test costs ``O(N + |∪ Z_j|)`` rather than ``O(N + Σ |Z_j|)``, which is
quadratic in the horizon. A test is one Bayes-ball, which may visit the whole history (a latent
chain into the actions, an episode-long confounder), so testing explicit sets action by action
(:func:`check_z_sets`, :func:`check_sequential_pi_backdoor`) costs ``O(n N)``. Prefix sets (the
search's safety net, and :func:`shrink_z_sets` given a
:class:`~cil_torchrl.identify.PrefixZSets`) are verified by one ball grown from action to action
(:meth:`_Checker._grown`): a step re-expands only the states of the nodes whose moves change
(the two actions, the nodes entering the set, the children of the earlier action and the
parents of the later), so all actions together cost ``O(N + Σ_i deg(X_i))`` when no step has to
re-run its ball from empty (one test each time the kept states reach the outcome; none does on
the envs' diagrams). SHRINK costs one test per covariate tried.

One algorithm (the grown Bayes-ball of :class:`_Checker` and its callers), hence one module.

References:
    * D. Kumor, J. Zhang and E. Bareinboim. "Sequential Causal Imitation Learning with Unobserved
      Confounders". Advances in Neural Information Processing Systems 34 (NeurIPS), 2021.
    * Shachter 1998 (Bayes-ball): see :mod:`cil_torchrl.identify.diagram` for the full reference.
"""

from __future__ import annotations

from bisect import bisect_left, insort
from collections.abc import Callable, Container, Iterable, Mapping, Sequence

from cil_torchrl.identify._dag import (
    Dag,
    bayes_ball,
    format_set,
    format_trail,
    prune_separator,
    trail_to,
)
from cil_torchrl.identify._inputs import resolve_problem
from cil_torchrl.identify.diagram import CausalDiagram
from cil_torchrl.identify.sets import PrefixZSets, SetCheck

__all__ = ["check_z_sets", "check_sequential_pi_backdoor", "shrink_z_sets"]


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
