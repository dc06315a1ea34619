"""Causal diagrams: acyclic directed mixed graphs with explicit latents, times and a reveal order.

A :class:`CausalDiagram` is immutable. It is validated once, then stored as an integer-indexed
DAG in which every bidirected edge is an exogenous latent root (``docs/pi-backdoor.md`` §1.1), so
each query (ancestors, m-separation, projection) is a linear-time traversal of one persistent
structure. Node names are opaque strings: time steps come from ``time``, never from digits in names,
and latency comes from ``latent``, never from name prefixes.

References:
    * R. D. Shachter. "Bayes-Ball: The Rational Pastime (for Determining Irrelevance and Requisite
      Information in Belief Networks and Influence Diagrams)". Proceedings of the 14th Conference on
      Uncertainty in Artificial Intelligence (UAI), 1998.
    * T. Verma and J. Pearl. "Equivalence and Synthesis of Causal Models". Proceedings of the 6th
      Conference on Uncertainty in Artificial Intelligence (UAI), 1990.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Iterable, Mapping
from itertools import pairwise
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from cil_torchrl.identify._dag import (
    Dag,
    ancestors_mask,
    bayes_ball,
    descendants_mask,
    districts,
    project,
)

if TYPE_CHECKING:
    import networkx as nx
    from matplotlib.axes import Axes

__all__ = ["CausalDiagram", "as_node_set", "parse_json"]

_JSON_KEYS = ("directed", "bidirected", "latent", "time", "order", "variables")


def as_node_set(nodes: str | Iterable[str], what: str) -> list[str]:
    """A single node name or an iterable of names, as a duplicate-free list (first-seen order)."""
    if isinstance(nodes, str):
        return [nodes]
    if not isinstance(nodes, Iterable):
        raise ValueError(f"{what} must be a node name or a collection of node names, got {nodes!r}")
    out = list(dict.fromkeys(nodes))
    for n in out:
        if not isinstance(n, str):
            raise ValueError(f"{what} must contain node names (str), got {n!r}")
    return out


def parse_json(text: str | bytes, malformed: str) -> Any:
    """``json.loads(text)``, or a ``ValueError`` ``"{malformed}: {error}"`` for malformed JSON."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{malformed}: {err}") from None
    except RecursionError:  # a document nested thousands deep: no diagram looks like that
        raise ValueError(f"{malformed}: nested too deeply") from None


def _pairs(edges: Any, what: str) -> list[tuple[str, str]]:
    if isinstance(edges, (str, bytes)) or not isinstance(edges, Iterable):
        raise ValueError(f"{what} edges must be an iterable of (a, b) pairs, got {edges!r}")
    out = []
    for k, e in enumerate(edges):
        if type(e) is not tuple:  # noqa: E721  (fast path below is for exact tuples of str)
            if isinstance(e, (str, bytes)) or not isinstance(e, Iterable):
                raise ValueError(f"{what} edge #{k} must be a pair of node names, got {e!r}")
            e = tuple(e)
        if len(e) != 2 or type(e[0]) is not str or type(e[1]) is not str or not e[0] or not e[1]:
            if len(e) != 2 or not all(isinstance(n, str) and n for n in e):
                raise ValueError(
                    f"{what} edge #{k} must be a pair of non-empty node names, got {e!r}"
                )
            e = (str(e[0]), str(e[1]))
        if e[0] == e[1]:
            raise ValueError(f"{what} edge #{k} is a self-loop on {e[0]!r}")
        out.append(e)
    return out


class CausalDiagram:
    """An acyclic directed mixed graph with explicit latent nodes, time steps and a reveal order.

    Args:
        directed: ``(a, b)`` pairs, one per edge ``a -> b``.
        bidirected: ``(a, b)`` pairs, one per unobserved confounder ``a <-> b``.
        latent: nodes the imitator never observes (explicit latent nodes are projected, never
            ignored, by the identification algorithms).
        time: node -> int time step, for every node (``None``: a single-step diagram).
        order: every node once, in the order in which the variables are revealed; it must be
            topological and, with ``time``, sorted by time. Default: by time, then
            topological, ties broken by name (deterministic).
        variables: node -> name of its per-step variable (set by :func:`unroll`).

    Nodes are the endpoints of ``directed`` plus the entries of ``order``; a node named only in
    ``bidirected``/``latent``/``time``/``variables`` is rejected as unknown.

    Raises:
        ValueError: malformed edges, self-loops, cycles, unknown or missing nodes, non-int
            (or bool) times, edges pointing back in time, an order that is not a permutation
            of the nodes or not topological.

    Examples:
        >>> g = CausalDiagram(
        ...     [("Z", "X"), ("X", "Y"), ("Z", "Y"), ("L", "X"), ("L", "W")],
        ...     bidirected=[("W", "Y")],
        ...     latent=["L", "Y"],
        ... )
        >>> g.order
        ('L', 'W', 'Z', 'X', 'Y')
        >>> sorted(g.parents("X")), sorted(g.observed)
        (['L', 'Z'], ['W', 'X', 'Z'])
        >>> g.m_separated("X", "Y", ["Z"]), g.mutilate(outgoing=["X"]).m_separated("X", "Y", ["Z"])
        (False, True)
        >>> g.mutilate(outgoing=["X"]).m_separated("X", "Y", ["Z", "W"])
        False
        >>> CausalDiagram.from_json(g.to_json()) == g
        True
    """

    __slots__ = (
        "_names",
        "_index",
        "_dag",
        "_latent",
        "_time",
        "_variables",
        "_edges",
        "_bi",
        "_hash",
    )

    def __init__(
        self,
        directed: Iterable[tuple[str, str]],
        bidirected: Iterable[tuple[str, str]] = (),
        latent: str | Iterable[str] = (),
        time: Mapping[str, int] | None = None,
        order: Iterable[str] | None = None,
        variables: Mapping[str, str] | None = None,
    ) -> None:
        edges = list(dict.fromkeys(_pairs(directed, "directed")))
        nodes: dict[str, None] = {}
        for a, b in edges:
            nodes[a] = nodes[b] = None
        order_list = None
        if order is not None:
            if not isinstance(order, (str, Iterable)):
                raise ValueError(f"order must be a list of node names, got {order!r}")
            raw = [order] if isinstance(order, str) else list(order)
            order_list = as_node_set(raw, "order")
            if len(raw) != len(order_list):
                seen: set[str] = set()
                dup = sorted({n for n in raw if n in seen or seen.add(n)})
                raise ValueError(f"order lists node(s) more than once: {dup}")
            for n in order_list:
                nodes[n] = None

        def check_known(names: Iterable[str], what: str) -> None:
            unknown = sorted(n for n in names if n not in nodes)
            if unknown:
                raise ValueError(
                    f"unknown node(s) {unknown} in {what} (nodes are the endpoints of directed "
                    "edges plus the entries of `order`)"
                )

        def check_node_map(value: object, what: str, values: str) -> Mapping[str, object]:
            if not isinstance(value, Mapping):
                raise ValueError(f"{what} must map nodes to {values}, got {type(value).__name__}")
            check_known(list(value), what)
            return value

        bi_pairs = _pairs(bidirected, "bidirected")
        check_known([n for e in bi_pairs for n in e], "bidirected")
        latent_list = as_node_set(latent, "latent")
        check_known(latent_list, "latent")

        time_map: dict[str, int] | None = None
        if time is not None:
            for n, t in check_node_map(time, "time", "int time steps").items():
                if isinstance(t, bool) or not isinstance(t, int):
                    raise ValueError(
                        f"time of {n!r} must be an int, got {t!r} ({type(t).__name__})"
                    )
            missing = [n for n in nodes if n not in time]
            if missing:
                raise ValueError(
                    f"time is missing node(s) {sorted(missing)}; give every node a time step"
                )
            time_map = {n: int(time[n]) for n in nodes}
            for a, b in edges:
                if time_map[a] > time_map[b]:
                    raise ValueError(
                        f"edge {a} -> {b} points back in time ({a} at t={time_map[a]}, {b} at "
                        f"t={time_map[b]})"
                    )

        var_map: dict[str, str] | None = None
        if variables is not None:
            for n, v in check_node_map(variables, "variables", "variable names").items():
                if not isinstance(v, str) or not v:
                    raise ValueError(f"variable name of {n!r} must be a non-empty str, got {v!r}")
            var_map = dict(variables)

        if order_list is not None and len(order_list) < len(nodes):
            listed = set(order_list)
            raise ValueError(
                f"order is missing node(s) {sorted(n for n in nodes if n not in listed)}"
            )
        names = self._resolve_order(list(nodes), edges, time_map, order_list)
        index = {n: i for i, n in enumerate(names)}
        id_edges = sorted({(index[a], index[b]) for a, b in edges})
        bi = sorted({tuple(sorted((index[a], index[b]))) for a, b in bi_pairs})
        latent_set = frozenset(latent_list)
        self._names = tuple(names)
        self._index = index
        self._latent = latent_set
        self._time = None if time_map is None else MappingProxyType({n: time_map[n] for n in names})
        self._variables = (
            None
            if var_map is None
            else MappingProxyType({n: var_map[n] for n in names if n in var_map})
        )
        self._edges = tuple((names[a], names[b]) for a, b in id_edges)
        self._bi = tuple((names[a], names[b]) for a, b in bi)
        taken = set(names)
        root_names = []
        for a, b in self._bi:
            name = f"U[{a}<->{b}]"
            while name in taken:
                name += "'"
            taken.add(name)
            root_names.append(name)
        self._dag = Dag.from_edges(
            names, [n in latent_set for n in names], id_edges, bi, root_names
        )
        self._hash = None

    @staticmethod
    def _resolve_order(
        nodes: list[str],
        edges: list[tuple[str, str]],
        time: dict[str, int] | None,
        order: list[str] | None,
    ) -> list[str]:
        """Checks acyclicity and returns the node order (given or default)."""
        if order is not None:
            pos = {n: i for i, n in enumerate(order)}
            for a, b in edges:  # every edge forward in a total order: acyclic and topological
                if pos[a] > pos[b]:
                    cycle = _find_cycle(nodes, edges)
                    if cycle:
                        raise ValueError(
                            f"the directed edges contain a cycle: {' -> '.join(cycle)}"
                        )
                    raise ValueError(
                        f"order is not topological: it reveals {b} before its parent {a}"
                    )
            if time is not None:
                for a, b in pairwise(order):
                    if time[a] > time[b]:
                        raise ValueError(
                            f"order is not sorted by time: {a} (t={time[a]}) comes before {b} "
                            f"(t={time[b]})"
                        )
            return order
        indeg = dict.fromkeys(nodes, 0)
        succ: dict[str, list[str]] = {n: [] for n in nodes}
        for a, b in edges:
            succ[a].append(b)
            indeg[b] += 1
        t_of = time or {}
        heap = [(t_of.get(n, 0), n) for n in nodes if indeg[n] == 0]
        heapq.heapify(heap)
        default = []
        while heap:
            _, n = heapq.heappop(heap)
            default.append(n)
            for c in succ[n]:
                indeg[c] -= 1
                if indeg[c] == 0:
                    heapq.heappush(heap, (t_of.get(c, 0), c))
        if len(default) < len(nodes):
            raise ValueError(
                f"the directed edges contain a cycle: {' -> '.join(_find_cycle(nodes, edges))}"
            )
        return default

    # ------------------------------------------------------------------ basic accessors
    @property
    def nodes(self) -> tuple[str, ...]:
        """All nodes, in :attr:`order`."""
        return self._names

    @property
    def order(self) -> tuple[str, ...]:
        """The total order in which variables are revealed (topological)."""
        return self._names

    @property
    def directed(self) -> tuple[tuple[str, str], ...]:
        """Directed edges ``(a, b)``, sorted by the order of ``a`` then ``b``."""
        return self._edges

    @property
    def bidirected(self) -> tuple[tuple[str, str], ...]:
        """Bidirected edges ``(a, b)`` with ``a`` before ``b``, sorted."""
        return self._bi

    @property
    def latent(self) -> frozenset[str]:
        """Nodes the imitator never observes."""
        return self._latent

    @property
    def observed(self) -> frozenset[str]:
        """Nodes the imitator observes."""
        return frozenset(n for n in self._names if n not in self._latent)

    @property
    def time(self) -> Mapping[str, int] | None:
        """Node -> time step, or ``None`` for a single-step diagram."""
        return self._time

    @property
    def variables(self) -> Mapping[str, str] | None:
        """Node -> per-step variable name, if given."""
        return self._variables

    def __len__(self) -> int:
        return len(self._names)

    def __iter__(self):
        return iter(self._names)

    def __contains__(self, node: object) -> bool:
        return node in self._index

    def _key(self) -> tuple:
        return (
            self._names,
            self._edges,
            self._bi,
            tuple(sorted(self._latent)),
            None if self._time is None else tuple(self._time.items()),
            None if self._variables is None else tuple(self._variables.items()),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CausalDiagram):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        if self._hash is None:
            self._hash = hash(self._key())
        return self._hash

    def __repr__(self) -> str:
        return (
            f"CausalDiagram({len(self._names)} nodes, {len(self._edges)} directed, "
            f"{len(self._bi)} bidirected, {len(self._latent)} latent)"
        )

    def index(self, node: str) -> int:
        """Position of ``node`` in :attr:`order`."""
        try:
            return self._index[node]
        except KeyError:
            raise ValueError(f"unknown node {node!r}") from None

    def ids(self, nodes: str | Iterable[str], what: str = "nodes") -> list[int]:
        """Positions of a node or collection of nodes (validated, duplicates dropped)."""
        names = as_node_set(nodes, what)
        unknown = [n for n in names if n not in self._index]
        if unknown:
            raise ValueError(f"unknown node(s) {sorted(unknown)} in {what}")
        return [self._index[n] for n in names]

    def _names_of(self, ids: Iterable[int]) -> frozenset[str]:
        names = self._names
        return frozenset(names[i] for i in ids)

    def time_of(self, node: str) -> int | None:
        """Time step of ``node`` (``None`` for a single-step diagram)."""
        self.index(node)
        return None if self._time is None else self._time[node]

    def variable_of(self, node: str) -> str:
        """Per-step variable of ``node``; the node itself when no ``variables`` map names it."""
        self.index(node)
        if self._variables is None:
            return node
        return self._variables.get(node, node)

    def before(self, node: str) -> frozenset[str]:
        """Nodes strictly before ``node`` in :attr:`order` (observed and latent)."""
        return frozenset(self._names[: self.index(node)])

    # ------------------------------------------------------------------ kinship
    def parents(self, node: str) -> frozenset[str]:
        """Directed parents of ``node``."""
        n = self._dag.n_nodes
        return self._names_of(p for p in self._dag.parents[self.index(node)] if p < n)

    def children(self, node: str) -> frozenset[str]:
        """Directed children of ``node``."""
        return self._names_of(self._dag.children[self.index(node)])

    def spouses(self, node: str) -> frozenset[str]:
        """Nodes sharing a bidirected edge with ``node``."""
        dag, v = self._dag, self.index(node)
        return self._names_of(
            m for r in dag.parents[v] if r >= dag.n_nodes for m in dag.children[r] if m != v
        )

    def ancestors(
        self, nodes: str | Iterable[str], *, include_self: bool = False
    ) -> frozenset[str]:
        """Nodes with a directed path into ``nodes`` (``include_self``: plus ``nodes``: ``An``)."""
        seeds = self.ids(nodes)
        dag = self._dag
        n = dag.n_nodes
        start = seeds if include_self else [p for s in seeds for p in dag.parents[s]]
        mask = ancestors_mask(dag, start)
        return self._names_of(i for i in range(n) if mask[i])

    def descendants(
        self, nodes: str | Iterable[str], *, include_self: bool = False
    ) -> frozenset[str]:
        """Nodes with a directed path from ``nodes`` (``include_self``: plus ``nodes``: ``De``)."""
        seeds = self.ids(nodes)
        dag = self._dag
        start = seeds if include_self else [c for s in seeds for c in dag.children[s]]
        mask = descendants_mask(dag, start)
        return self._names_of(i for i in range(dag.n_nodes) if mask[i])

    def districts(self) -> tuple[frozenset[str], ...]:
        """The c-components: maximal node sets connected by bidirected edges (every node is in one).

        They are taken on this diagram as given; project latent nodes away first
        (:meth:`latent_projection`) for the districts over the observed nodes.
        """
        comp = districts(self._dag)
        groups: dict[int, list[int]] = {}
        for v in range(self._dag.n_nodes):
            groups.setdefault(comp[v], []).append(v)
        return tuple(self._names_of(g) for g in groups.values())

    # ------------------------------------------------------------------ derived diagrams
    def _derived(
        self,
        keep: Iterable[str],
        directed: Iterable[tuple[str, str]],
        bidirected: Iterable[tuple[str, str]],
    ) -> CausalDiagram:
        keep_set = set(keep)
        names = [n for n in self._names if n in keep_set]
        return CausalDiagram(
            directed,
            bidirected=bidirected,
            latent=[n for n in names if n in self._latent],
            time=None if self._time is None else {n: self._time[n] for n in names},
            order=names,
            variables=None
            if self._variables is None
            else {n: v for n, v in self._variables.items() if n in keep_set},
        )

    def latent_projection(self, keep: str | Iterable[str] | None = None) -> CausalDiagram:
        """The latent projection onto ``keep`` (default: the observed nodes),
        ``docs/pi-backdoor.md`` §1.2.

        ``a -> b`` iff a directed path from ``a`` to ``b`` has no internal node in ``keep``;
        ``a <-> b`` iff some dropped node (or bidirected edge) reaches both through dropped nodes
        only. Kinship and m-separation among the kept nodes are preserved.
        """
        keep_ids = sorted(self.ids(self.observed if keep is None else keep, "keep"))
        dag = self._dag
        region = bytearray([1]) * dag.size
        h, _ = project(dag, region, keep_ids)
        directed, bidirected = h.named_edges()
        return self._derived(h.names[: h.n_nodes], directed, bidirected)

    def mutilate(
        self, incoming: str | Iterable[str] = (), outgoing: str | Iterable[str] = ()
    ) -> CausalDiagram:
        """Cuts the edges into ``incoming`` (bidirected edges at them count as incoming) and out of
        ``outgoing``."""
        cut_in = set(as_node_set(incoming, "incoming"))
        cut_out = set(as_node_set(outgoing, "outgoing"))
        self.ids(list(cut_in) + list(cut_out), "mutilate")
        directed = [(a, b) for a, b in self._edges if b not in cut_in and a not in cut_out]
        bidirected = [(a, b) for a, b in self._bi if a not in cut_in and b not in cut_in]
        return self._derived(self._names, directed, bidirected)

    def ancestral_subgraph(self, nodes: str | Iterable[str]) -> CausalDiagram:
        """The subgraph induced by ``An(nodes)`` (``nodes`` included), bidirected edges inside it
        kept."""
        keep = self.ancestors(nodes, include_self=True)
        directed = [(a, b) for a, b in self._edges if a in keep and b in keep]
        bidirected = [(a, b) for a, b in self._bi if a in keep and b in keep]
        return self._derived(keep, directed, bidirected)

    # ------------------------------------------------------------------ separation
    def m_separated(
        self, xs: str | Iterable[str], ys: str | Iterable[str], zs: str | Iterable[str] = ()
    ) -> bool:
        """Whether ``zs`` m-separates ``xs`` from ``ys`` (linear-time Bayes-ball on the persistent
        DAG).

        Raises:
            ValueError: unknown nodes, or overlapping sets.
        """
        x, y, z = self.ids(xs, "xs"), self.ids(ys, "ys"), self.ids(zs, "zs")
        sx, sy, sz = set(x), set(y), set(z)
        overlap = (sx & sy) | (sx & sz) | (sy & sz)
        if overlap:
            raise ValueError(
                f"xs, ys and zs must be disjoint; shared: {sorted(self._names_of(overlap))}"
            )
        dag = self._dag
        hit, _ = bayes_ball(x, sz, dag.parents.__getitem__, dag.children.__getitem__, sy)
        return hit is None

    # ------------------------------------------------------------------ conversion
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (the format :meth:`from_json` reads)."""
        return {
            "directed": [list(e) for e in self._edges],
            "bidirected": [list(e) for e in self._bi],
            "latent": [n for n in self._names if n in self._latent],
            "time": None if self._time is None else dict(self._time),
            "order": list(self._names),
            "variables": None if self._variables is None else dict(self._variables),
        }

    def to_json(self, indent: int | None = None) -> str:
        """The diagram as a JSON string."""
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_json(cls, data: str | bytes | Mapping[str, Any]) -> CausalDiagram:
        """Reads :meth:`to_json` output (a JSON string or an already-parsed dict).

        Raises:
            ValueError: malformed JSON, unknown keys, or an invalid diagram.
        """
        if isinstance(data, (str, bytes)):
            data = parse_json(data, "malformed diagram JSON")
        if not isinstance(data, Mapping):
            raise ValueError(f"diagram JSON must be an object, got {type(data).__name__}")
        unknown = sorted(set(data) - set(_JSON_KEYS))
        if unknown:
            raise ValueError(
                f"unknown key(s) {unknown} in diagram JSON; expected {list(_JSON_KEYS)}"
            )
        if "directed" not in data:
            raise ValueError("diagram JSON needs a 'directed' list")
        return cls(
            data["directed"],
            bidirected=data.get("bidirected") or (),
            latent=data.get("latent") or (),
            time=data.get("time"),
            order=data.get("order"),
            variables=data.get("variables"),
        )

    def to_networkx(self) -> nx.DiGraph:
        """The latent-root DAG as a ``networkx.DiGraph`` (``docs/pi-backdoor.md`` §1.1).

        Each bidirected edge ``a <-> b`` becomes a root ``U[a<->b]`` with edges into ``a`` and
        ``b`` (node attribute ``kind="confounder"``); other nodes carry ``kind="node"``,
        ``latent``, ``time`` and ``variable``. d-separation there equals :meth:`m_separated`
        as long as no ``U[...]`` root is conditioned on.
        """
        import networkx as nx  # noqa: PLC0415

        g = nx.DiGraph()
        for n in self._names:
            g.add_node(
                n,
                kind="node",
                latent=n in self._latent,
                time=self.time_of(n),
                variable=self.variable_of(n),
            )
        g.add_edges_from(self._edges)
        dag = self._dag
        for r in range(dag.n_nodes, dag.size):
            root = dag.names[r]
            g.add_node(root, kind="confounder", latent=True, time=None, variable=None)
            g.add_edges_from((root, dag.names[m]) for m in dag.children[r])
        return g

    def draw(
        self, ax: Axes | None = None, *, pos: Mapping[str, tuple[float, float]] | None = None
    ) -> Axes:
        """Draws the diagram with matplotlib (imported lazily) and returns the axes.

        Directed edges are solid arrows, bidirected edges dashed curved double arrows, latent
        nodes shaded. Default layout: time (or topological depth) on x, variable on y.
        """
        from cil_torchrl.identify.drawing import draw_diagram  # noqa: PLC0415

        return draw_diagram(self, ax=ax, pos=pos)


def _find_cycle(nodes: list[str], edges: list[tuple[str, str]]) -> list[str]:
    """One directed cycle as a closed node list (``[]`` if the edges are acyclic).

    Peels sources off (Kahn); every node left has a parent that is also left, so walking
    parents from one of them must repeat a node.
    """
    indeg = dict.fromkeys(nodes, 0)
    succ: dict[str, list[str]] = {n: [] for n in nodes}
    for a, b in edges:
        succ[a].append(b)
        indeg[b] += 1
    stack = [n for n in nodes if indeg[n] == 0]
    while stack:
        for c in succ[stack.pop()]:
            indeg[c] -= 1
            if indeg[c] == 0:
                stack.append(c)
    left = {n for n, d in indeg.items() if d > 0}
    if not left:
        return []
    parent_of: dict[str, str] = {}
    for a, b in edges:
        if a in left and b in left:
            parent_of.setdefault(b, a)
    v = min(left)
    seen: dict[str, int] = {}
    walk = []
    while v not in seen:
        seen[v] = len(walk)
        walk.append(v)
        v = parent_of[v]
    cycle = walk[seen[v] :]
    cycle.reverse()
    return cycle + [cycle[0]]
