"""Integer-indexed DAG with exogenous confounder roots: the persistent structure every query uses.

A causal diagram (an ADMG, possibly with explicit latent nodes) is stored as a DAG whose ids
``0 .. n_nodes - 1`` are the diagram's nodes, in the diagram's order, and whose ids ``>= n_nodes``
are *confounder roots*: latent exogenous nodes with children only. A bidirected edge ``a <-> b``
is a root with the two children ``a`` and ``b``; a latent projection produces roots with any
number of children (one per maximal latent confounder, so its size stays linear in the number
of confounded nodes instead of quadratic). m-separation in the ADMG equals d-separation in this
DAG (``docs/pi-backdoor.md`` §1.1).

Every traversal here is linear in the part of the graph it visits; nothing is rebuilt per query:
graph surgery (cutting edges into / out of a set, re-wiring actions to their policy inputs) is
expressed through the ``parents`` / ``children`` callables the traversals take.

References:
    * Shachter 1998 (Bayes-ball) and Verma & Pearl 1990 (latent projection): see
      :mod:`cil_torchrl.identify.diagram` for the full references.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Container, Iterable, Sequence

__all__ = [
    "Dag",
    "ancestors_mask",
    "descendants_mask",
    "bayes_ball",
    "trail_to",
    "format_trail",
    "format_set",
    "districts",
    "project",
    "minimal_separator",
    "prune_separator",
]

Neighbours = Callable[[int], Sequence[int]]


class Dag:
    """Adjacency lists over ``n_nodes`` diagram nodes plus confounder roots (ids ``>= n_nodes``).

    Args:
        names: display names of all ids (nodes first, then roots).
        n_nodes: number of diagram nodes; ids from here on are confounder roots.
        parents: per id, the tuple of parent ids (roots have none).
        children: per id, the tuple of child ids.
        latent: per diagram node, whether the imitator never observes it.
    """

    __slots__ = ("names", "n_nodes", "parents", "children", "latent")

    def __init__(
        self,
        names: Sequence[str],
        n_nodes: int,
        parents: Sequence[tuple[int, ...]],
        children: Sequence[tuple[int, ...]],
        latent: Sequence[bool],
    ) -> None:
        self.names = list(names)
        self.n_nodes = n_nodes
        self.parents = list(parents)
        self.children = list(children)
        self.latent = list(latent)

    @classmethod
    def from_edges(
        cls,
        names: Sequence[str],
        latent: Sequence[bool],
        directed: Iterable[tuple[int, int]],
        confounders: Iterable[Sequence[int]],
        root_names: Sequence[str],
    ) -> Dag:
        """Builds the structure; child and parent lists come out sorted by id (deterministic)."""
        n = len(names)
        groups = [tuple(sorted(g)) for g in confounders]
        total = n + len(groups)
        pa: list[list[int]] = [[] for _ in range(total)]
        ch: list[list[int]] = [[] for _ in range(total)]
        for a, b in directed:
            ch[a].append(b)
            pa[b].append(a)
        for r, members in enumerate(groups, start=n):
            ch[r].extend(members)
            for m in members:
                pa[m].append(r)
        parents = [tuple(sorted(p)) for p in pa]
        children = [tuple(sorted(c)) for c in ch]
        return cls(list(names) + list(root_names), n, parents, children, latent)

    @property
    def size(self) -> int:
        """Number of ids (nodes and roots)."""
        return len(self.parents)

    def is_root(self, v: int) -> bool:
        """Whether ``v`` is a confounder root."""
        return v >= self.n_nodes

    def named_edges(self) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
        """The ADMG this structure stands for, by name: its directed edges (by source, then
        target id) and, per confounder root, a bidirected edge for each pair of its children.
        """
        names = self.names
        directed = [(names[a], names[b]) for a in range(self.n_nodes) for b in self.children[a]]
        bidirected = [
            (names[m[i]], names[m[j]])
            for r in range(self.n_nodes, self.size)
            for m in [self.children[r]]
            for i in range(len(m))
            for j in range(i + 1, len(m))
        ]
        return directed, bidirected

    def with_root(self, children: Iterable[int], name: str) -> Dag:
        """A copy with one extra confounder root (id ``size``) pointing into ``children``."""
        kids = tuple(sorted(set(children)))
        r = self.size
        parents = list(self.parents) + [()]
        for c in kids:
            parents[c] = parents[c] + (r,)
        return Dag(
            self.names + [name], self.n_nodes, parents, list(self.children) + [kids], self.latent
        )

    def with_sink(self, sources: Iterable[int], name: str) -> tuple[Dag, int]:
        """A copy with one extra latent node (id ``n_nodes``) whose parents are ``sources``.

        Used to treat a set of outcome nodes as one outcome (its joint distribution). Root ids
        shift by one.
        """
        n = self.n_nodes
        src = tuple(sorted(set(sources)))

        def shift(ids: tuple[int, ...]) -> tuple[int, ...]:
            return tuple(i + 1 if i >= n else i for i in ids)

        parents = (
            [shift(p) for p in self.parents[:n]] + [src] + [shift(p) for p in self.parents[n:]]
        )
        children = (
            [shift(c) for c in self.children[:n]] + [()] + [shift(c) for c in self.children[n:]]
        )
        for s in src:
            children[s] = children[s] + (n,)
        names = self.names[:n] + [name] + self.names[n:]
        return Dag(names, n + 1, parents, children, self.latent + [True]), n


def minimal_separator(
    parents: Neighbours,
    children: Neighbours,
    xs: Sequence[int],
    ys: Sequence[int],
    z0: Sequence[int],
    ancestral: bytearray,
) -> list[int]:
    """Prunes a separator ``z0 ⊆ An(xs ∪ ys)`` to an inclusion-minimal one (:func:`prune_separator`
    with the moral-graph closure of :func:`bayes_ball`). ``O(|V| + |E|)``.

    Args:
        ancestral: mask of ``An(xs ∪ ys)`` in the graph given by ``parents``/``children``.
    """

    def closure(sources: Sequence[int], cond: set[int]) -> bytearray:
        _, reach = bayes_ball(sources, cond, parents, children, allowed=ancestral, moral=True)
        mask = bytearray(len(ancestral))
        for state in reach:
            mask[state >> 1] = 1
        return mask

    return prune_separator(closure, xs, ys, z0)


def prune_separator(
    closure: Callable[[Sequence[int], set[int]], Sequence[int]],
    xs: Sequence[int],
    ys: Sequence[int],
    z0: Sequence[int],
) -> list[int]:
    """Prunes a separator ``z0 ⊆ An(xs ∪ ys)`` to an inclusion-minimal one (van der Zander &
    Liśkiewicz, UAI 2020): keep the members of ``z0`` the moral-graph closure of ``xs`` reaches,
    then those the closure of ``ys`` reaches given what is left.

    Args:
        closure: ``closure(sources, cond)[v]`` truthy iff ``v`` is reached from ``sources``
            given ``cond`` in the moral graph of ``An(xs ∪ ys)`` (``bayes_ball(moral=True)``).
    """
    near_x = closure(xs, set(z0))
    z1 = [v for v in z0 if near_x[v]]
    near_y = closure(ys, set(z1))
    return [v for v in z1 if near_y[v]]


def _reach_mask(size: int, seeds: Iterable[int], step: Neighbours) -> bytearray:
    """``mask[v] == 1`` iff ``v`` is reachable from a seed by repeated ``step`` (seeds included)."""
    mask = bytearray(size)
    stack = []
    for s in seeds:
        if not mask[s]:
            mask[s] = 1
            stack.append(s)
    while stack:
        for v in step(stack.pop()):
            if not mask[v]:
                mask[v] = 1
                stack.append(v)
    return mask


def ancestors_mask(dag: Dag, seeds: Iterable[int], parents: Neighbours | None = None) -> bytearray:
    """``mask[v] == 1`` iff ``v`` is an ancestor of a seed (seeds included); roots included."""
    return _reach_mask(dag.size, seeds, parents or dag.parents.__getitem__)


def descendants_mask(
    dag: Dag, seeds: Iterable[int], children: Neighbours | None = None
) -> bytearray:
    """``mask[v] == 1`` iff ``v`` is a descendant of a seed (seeds included)."""
    return _reach_mask(dag.size, seeds, children or dag.children.__getitem__)


def bayes_ball(
    sources: Iterable[int],
    conditioned: Container[int],
    parents: Neighbours,
    children: Neighbours,
    targets: Container[int] = (),
    *,
    allowed: Sequence[int] | None = None,
    moral: bool = False,
    wires: int | None = None,
) -> tuple[int | None, dict[int, int]]:
    """Breadth-first Bayes-ball (Shachter 1998) over the states ``(node, direction)``.

    A state is ``2 * v + 1`` when the ball arrived at ``v`` from a child (moving up) and
    ``2 * v`` when it arrived from a parent (moving down). A node outside ``conditioned`` passes
    a ball from a child to its parents and children and a ball from a parent to its children; a
    conditioned node bounces a ball from a parent back to its parents and stops one from a child.
    The nodes reached (in either direction) and not conditioned are exactly those d-connected to
    ``sources`` given ``conditioned``. Time and memory are linear in the visited edges.

    With ``moral=True`` an unconditioned node also passes a ball from a parent to its parents
    (colliders open), which, restricted to an ancestral set ``allowed``, walks the moral graph of
    that set: the ``REACHABLE`` closure of van der Zander & Liśkiewicz (UAI 2020) used to find
    minimal separators.

    Ids ``>= wires`` (if given) are *directed wires*: auxiliary nodes that stand for a bundle of
    edges (a wire between ``a`` and ``b`` is the edge ``a -> b``). A wire is never conditioned
    and passes a ball on in the direction it was moving (up to its parents, down to its
    children), so d-separation between the other nodes is that of the graph with the bundled
    edges themselves.

    Args:
        sources: start nodes (never conditioned).
        conditioned: the conditioning set ``Z``.
        parents / children: adjacency of the (possibly mutilated) graph.
        targets: stop as soon as one of these is reached.
        allowed: a mask over ids; if given, the ball never enters an id ``v`` with
            ``not allowed[v]``.
        moral: open every unconditioned collider (see above).
        wires: ids from here on are directed wires (see above).

    Returns:
        ``(target, pred)``: the first target reached (``None`` if none) and the predecessor map
        ``state -> previous state`` (``-1`` for start states) of every visited state.
    """
    pred: dict[int, int] = {}
    queue: deque[int] = deque()
    for s in sources:
        state = 2 * s + 1
        if state not in pred:
            pred[state] = -1
            queue.append(state)
            if s in targets:
                return s, pred
    while queue:
        state = queue.popleft()
        v = state >> 1
        up = state & 1
        if wires is not None and v >= wires:
            nexts_up, nexts_down = (parents(v), ()) if up else ((), children(v))
        elif v in conditioned:
            if up:
                continue
            nexts_up, nexts_down = parents(v), ()
        elif up or moral:
            nexts_up, nexts_down = parents(v), children(v)
        else:
            nexts_up, nexts_down = (), children(v)
        for p in nexts_up:
            nxt = 2 * p + 1
            if nxt not in pred and (allowed is None or allowed[p]):
                pred[nxt] = state
                if p in targets:
                    return p, pred
                queue.append(nxt)
        for c in nexts_down:
            nxt = 2 * c
            if nxt not in pred and (allowed is None or allowed[c]):
                pred[nxt] = state
                if c in targets:
                    return c, pred
                queue.append(nxt)
    return None, pred


def trail_to(pred: dict[int, int], target: int) -> list[int]:
    """The node sequence of the ball's trail from a source to ``target``, loops erased.

    A trail can leave a collider, go down to a conditioned descendant and bounce back; erasing
    the loop keeps the collider and yields a path whose colliders are ancestors of ``Z``.
    """
    state = 2 * target if 2 * target in pred else 2 * target + 1
    nodes = []
    while state != -1:
        nodes.append(state >> 1)
        state = pred[state]
    nodes.reverse()
    path: list[int] = []
    where: dict[int, int] = {}
    for v in nodes:
        if v in where:
            cut = where[v]
            for w in path[cut + 1 :]:
                del where[w]
            del path[cut + 1 :]
        else:
            where[v] = len(path)
            path.append(v)
    return path


def format_trail(dag: Dag, path: Sequence[int], children: Neighbours | None = None) -> str:
    """Renders a path as ``"X <- H <- S -> Y"``; a confounder root between two nodes is ``<->``."""
    get = children or dag.children.__getitem__
    out = [dag.names[path[0]]]
    i = 1
    while i < len(path):
        prev, v = path[i - 1], path[i]
        if dag.is_root(v) and i + 1 < len(path):
            out.append(f"<-> {dag.names[path[i + 1]]}")
            i += 2
            continue
        arrow = "->" if v in get(prev) else "<-"
        out.append(f"{arrow} {dag.names[v]}")
        i += 1
    return " ".join(out)


#: sets with more members than this are written as their first and last few members
SET_SHOWN = 12
#: members written at each end of a long set
_SET_ENDS = 4


def format_set(names: Sequence[str], noun: str = "nodes") -> str:
    """Renders ``names`` (already ordered) as ``"{A, B}"``; one with more than :data:`SET_SHOWN`
    members as its first and last few, ``…`` and its size, so that a reason stays readable.

    Examples:
        >>> format_set(["A", "B"])
        '{A, B}'
        >>> format_set([f"V{i}" for i in range(20)], "actions")
        '{V0, V1, V2, V3, …, V16, V17, V18, V19} (20 actions)'
    """
    if len(names) <= SET_SHOWN:
        return "{" + ", ".join(names) + "}"
    shown = [*names[:_SET_ENDS], "…", *names[-_SET_ENDS:]]
    return "{" + ", ".join(shown) + "}" + f" ({len(names)} {noun})"


def districts(dag: Dag) -> list[int]:
    """Component id per id (``-1`` for roots): nodes sharing a confounder root are joined.

    The id of a component is its smallest member (its earliest node in the order).
    """
    n = dag.n_nodes
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for r in range(n, dag.size):
        members = dag.children[r]
        if len(members) > 1:
            ra = find(members[0])
            for m in members[1:]:
                rb = find(m)
                if rb != ra:
                    if rb < ra:
                        ra, rb = rb, ra
                    parent[rb] = ra
    return [find(v) for v in range(n)] + [-1] * (dag.size - n)


def project(
    dag: Dag, region: Sequence[int] | bytearray, keep: Sequence[int], root_prefix: str = "U"
) -> tuple[Dag, list[int]]:
    """Latent projection of the subgraph induced by ``region`` onto ``keep``
    (``docs/pi-backdoor.md`` §1.2).

    * ``a -> b`` iff a directed path ``a -> ... -> b`` has all internal nodes outside ``keep``;
    * one confounder root per *source* of the projected-away part (a non-kept region node with
      no non-kept parent, bidirected roots included) whose non-kept descendants reach at least
      two kept nodes; its children are those kept nodes. Every projected ``a <-> b`` is covered
      by such a root, since a non-kept ancestor reaches everything its descendants reach.

    Cost: one traversal of the non-kept part per kept node and per source, i.e. linear when
    latent reaches are bounded (all of this project's diagram families).

    Args:
        region: ``region[v]`` truthy iff id ``v`` (node or root) is part of the subgraph.
        keep: kept node ids, in order; they become ids ``0 .. len(keep) - 1`` of the result.
        root_prefix: names of the new roots are ``f"{root_prefix}[a,b,...]"``.

    Returns:
        ``(projected, new_id)`` with ``new_id[v]`` the new id of a kept ``v`` (``-1`` otherwise).
    """
    new_id = [-1] * dag.size
    for i, v in enumerate(keep):
        new_id[v] = i
    pa_of, ch_of = dag.parents, dag.children

    def frontier(starts: Iterable[int]) -> list[int]:
        """Kept nodes reached from ``starts`` through non-kept region nodes (sorted new ids)."""
        seen = set()
        found = set()
        stack = list(starts)
        while stack:
            v = stack.pop()
            if v in seen or not region[v]:
                continue
            seen.add(v)
            if new_id[v] >= 0:
                found.add(new_id[v])
            else:
                stack.extend(ch_of[v])
        return sorted(found)

    directed = []
    for a in keep:
        kids = ch_of[a]
        if all(new_id[c] >= 0 or not region[c] for c in kids):
            na = new_id[a]
            directed.extend((na, new_id[c]) for c in kids if region[c])
        else:
            na = new_id[a]
            directed.extend((na, b) for b in frontier(kids))
    groups: dict[tuple[int, ...], None] = {}
    for v in range(dag.size):
        if not region[v] or new_id[v] >= 0:
            continue
        if any(region[p] and new_id[p] < 0 for p in pa_of[v]):
            continue
        members = tuple(frontier([v]))
        if len(members) > 1:
            groups.setdefault(members, None)
    names = [dag.names[v] for v in keep]
    root_names = [f"{root_prefix}[{','.join(names[m] for m in g)}]" for g in groups]
    latent = [dag.latent[v] for v in keep]
    return Dag.from_edges(names, latent, directed, list(groups), root_names), new_id
