"""CausalDiagram: validation, kinship, districts, projection, surgery, m-separation, I/O."""

from __future__ import annotations

import json
import random

import networkx as nx
import pytest

from cil_torchrl.identify import CausalDiagram

from ._oracle import latent_root_dag, random_diagram

HIGHD = dict(
    directed=[("X", "Y"), ("Z", "X"), ("Z", "Y"), ("L", "X"), ("L", "W")],
    bidirected=[("W", "Y")],
    latent=["L", "Y"],
)


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(directed=[("a", "b"), ("b", "c"), ("c", "a")]), "cycle: "),
        (dict(directed=[("a", "b"), ("b", "a")], order=["a", "b"]), "cycle"),
        (dict(directed=[("a", "a")]), "self-loop on 'a'"),
        (dict(directed=[("a", "b")], bidirected=[("b", "b")]), "self-loop on 'b'"),
        (
            dict(directed=[("a", "b")], bidirected=[("a", "q")]),
            "unknown node(s) ['q'] in bidirected",
        ),
        (dict(directed=[("a", "b")], latent=["q"]), "unknown node(s) ['q'] in latent"),
        (
            dict(directed=[("a", "b")], time={"a": 0, "b": 1, "q": 2}),
            "unknown node(s) ['q'] in time",
        ),
        (dict(directed=[("a", "b")], time={"a": 0}), "time is missing node(s) ['b']"),
        (
            dict(directed=[("a", "b")], time={"a": 0, "b": True}),
            "time of 'b' must be an int, got True (bool)",
        ),
        (dict(directed=[("a", "b")], time={"a": 0, "b": 1.0}), "time of 'b' must be an int"),
        (dict(directed=[("a", "b")], time={"a": 1, "b": 0}), "points back in time"),
        (
            dict(directed=[("a", "b")], order=["b", "a"]),
            "not topological: it reveals b before its parent a",
        ),
        (dict(directed=[("a", "b")], order=["a", "b", "a"]), "more than once: ['a']"),
        (dict(directed=[("a", "b")], order=["a"]), "order is missing node(s) ['b']"),
        (
            dict(
                directed=[("a", "c"), ("b", "c")],
                time={"a": 1, "b": 0, "c": 1},
                order=["a", "b", "c"],
            ),
            "not sorted by time",
        ),
        (dict(directed=[("a", "b")], variables={"q": "Q"}), "unknown node(s) ['q'] in variables"),
        (dict(directed=[("a", "b")], variables={"a": ""}), "non-empty str"),
        (dict(directed=["ab"]), "must be a pair of node names"),
        (dict(directed=[("a", "b", "c")]), "pair of non-empty node names"),
        (dict(directed=[("a", 1)]), "pair of non-empty node names"),
        (dict(directed="ab"), "iterable of (a, b) pairs"),
    ],
)
def test_bad_diagrams_raise_naming_the_problem(kwargs, message):
    with pytest.raises(ValueError) as err:
        CausalDiagram(**kwargs)
    assert message in str(err.value)


def test_isolated_nodes_come_from_order():
    g = CausalDiagram([("W", "Y")], bidirected=[("X", "Y")], latent=["Y"], order=["X", "W", "Y"])
    assert g.nodes == ("X", "W", "Y") and g.spouses("X") == {"Y"} and g.children("X") == set()


def test_default_order_is_time_then_topological_then_name():
    g = CausalDiagram(
        [("b1", "a1"), ("c0", "b1"), ("z0", "a1")], time={"b1": 1, "a1": 1, "c0": 0, "z0": 0}
    )
    assert g.order == ("c0", "z0", "b1", "a1")
    h = CausalDiagram([("B", "A"), ("A", "X"), ("B", "Y"), ("X", "Y")])
    assert h.order == ("B", "A", "X", "Y")
    assert CausalDiagram(**HIGHD).order == ("L", "W", "Z", "X", "Y")


def test_result_is_independent_of_insertion_order():
    rng = random.Random(0)
    edges = list(HIGHD["directed"])
    orders = set()
    for _ in range(10):
        rng.shuffle(edges)
        g = CausalDiagram(list(edges), bidirected=[("Y", "W")], latent=["Y", "L"])
        orders.add((g.order, g.directed, g.bidirected))
    assert len(orders) == 1


def test_accessors():
    g = CausalDiagram(**HIGHD, variables={"X": "ego"})
    assert (
        g.parents("X") == {"Z", "L"} and g.children("L") == {"X", "W"} and g.spouses("W") == {"Y"}
    )
    assert g.latent == {"L", "Y"} and g.observed == {"W", "X", "Z"}
    assert g.before("X") == {"L", "W", "Z"} and g.index("X") == 3
    assert g.time_of("X") is None and g.variable_of("X") == "ego" and g.variable_of("Z") == "Z"
    assert len(g) == 5 and "X" in g and "Q" not in g and list(g) == list(g.order)
    with pytest.raises(ValueError, match="unknown node 'Q'"):
        g.parents("Q")
    assert g.ancestors("X") == {"Z", "L"} and g.ancestors("X", include_self=True) == {"Z", "L", "X"}
    assert g.descendants("L") == {"X", "W", "Y"} and g.descendants(["Z"], include_self=True) == {
        "Z",
        "X",
        "Y",
    }
    assert g.ancestors(["X", "Z"]) == {"Z", "L"}  # a seed that is an ancestor of another seed stays


def test_districts():
    g = CausalDiagram(
        [("a", "b"), ("c", "d")],
        bidirected=[("a", "c"), ("d", "e")],
        order=["a", "b", "c", "d", "e"],
    )
    assert g.districts() == (frozenset({"a", "c"}), frozenset({"b"}), frozenset({"d", "e"}))


# ---------------------------------------------------------------------------- derived diagrams
def test_latent_projection_of_explicit_latents():
    # U -> X, U -> S; X -> D -> W -> S -> Y with U, D, Y latent  ==>  X -> W -> S -> Y, X <-> S
    g = CausalDiagram(
        [("U", "X"), ("U", "S"), ("X", "D"), ("D", "W"), ("W", "S"), ("S", "Y")],
        latent=["U", "D", "Y"],
    )
    h = g.latent_projection(["X", "W", "S", "Y"])
    assert set(h.directed) == {("X", "W"), ("W", "S"), ("S", "Y")}
    assert h.bidirected == (("X", "S"),) and h.latent == {"Y"}
    assert g.latent_projection().nodes == ("X", "W", "S")


def test_projection_chains_and_hyperedges():
    # a latent chain L1 -> L2 with children a, b, c: one confounder reaching all three
    g = CausalDiagram(
        [("L1", "L2"), ("L1", "a"), ("L2", "b"), ("L2", "c"), ("a", "L3"), ("L3", "c")],
        bidirected=[("L2", "d")],
        latent=["L1", "L2", "L3"],
        order=["L1", "L2", "a", "b", "L3", "c", "d"],
    )
    h = g.latent_projection()
    assert set(h.directed) == {("a", "c")}
    assert set(h.bidirected) == {("a", "b"), ("a", "c"), ("b", "c"), ("b", "d"), ("c", "d")}


def test_projection_preserves_m_separation():
    rng = random.Random(7)
    checked = 0
    for _ in range(60):
        g, _, _ = random_diagram(rng, n_latent=(1, 3))
        h = g.latent_projection(sorted(g.observed | {"Y"}, key=g.index))
        kept = list(h.nodes)
        for _ in range(5):
            x, y = rng.sample(kept, 2)
            z = [v for v in kept if v not in (x, y) and rng.random() < 0.4]
            assert h.m_separated(x, y, z) == g.m_separated(x, y, z)
            checked += 1
    assert checked == 300


def test_mutilate_cuts_bidirected_as_incoming():
    g = CausalDiagram(**HIGHD)
    assert (
        g.mutilate(incoming=["W"]).bidirected == ()
        and g.mutilate(incoming=["W"]).parents("W") == set()
    )
    cut = g.mutilate(outgoing="X")
    assert cut.children("X") == set() and cut.bidirected == g.bidirected
    with pytest.raises(ValueError, match="unknown"):
        g.mutilate(incoming=["Q"])


def test_ancestral_subgraph():
    g = CausalDiagram(**HIGHD)
    a = g.ancestral_subgraph("X")
    assert a.nodes == ("L", "Z", "X") and a.latent == {"L"} and a.bidirected == ()


# ---------------------------------------------------------------------------- m-separation
def test_m_separation_agrees_with_networkx():
    rng = random.Random(3)
    for _ in range(120):
        g, _, _ = random_diagram(rng)
        d = latent_root_dag(g)
        nodes = list(g.nodes)
        for _ in range(5):
            k = rng.randint(2, min(5, len(nodes)))
            pick = rng.sample(nodes, k)
            cut1, cut2 = sorted(rng.sample(range(1, k), 2)) if k > 2 else (1, 2)
            xs, ys, zs = pick[:cut1], pick[cut1:cut2], pick[cut2:]
            assert g.m_separated(xs, ys, zs) == nx.is_d_separator(d, set(xs), set(ys), set(zs))


def test_m_separation_input_errors():
    g = CausalDiagram(**HIGHD)
    with pytest.raises(ValueError, match="disjoint; shared: \\['Z'\\]"):
        g.m_separated("X", "Z", "Z")
    with pytest.raises(ValueError, match="unknown node"):
        g.m_separated("X", "Q")
    assert not g.m_separated("X", "W")  # X <- L -> W
    assert g.m_separated("X", "W", ["L"])  # Y is a collider on X -> Y <-> W
    assert not g.m_separated("X", "W", ["L", "Y"])


# ---------------------------------------------------------------------------- conversion
def test_json_round_trip_random():
    rng = random.Random(11)
    for _ in range(50):
        g, _, _ = random_diagram(rng)
        assert CausalDiagram.from_json(g.to_json()) == g
        assert CausalDiagram.from_json(g.to_dict()) == g
        assert hash(CausalDiagram.from_json(g.to_json())) == hash(g)
    timed = CausalDiagram([("a0", "a1")], time={"a0": 0, "a1": 1}, variables={"a0": "a", "a1": "a"})
    back = CausalDiagram.from_json(json.loads(timed.to_json()))
    assert back == timed and back.time_of("a1") == 1 and back.variable_of("a1") == "a"


@pytest.mark.parametrize(
    "text, message",
    [
        ("{not json", "malformed diagram JSON"),
        ("[1, 2]", "must be an object"),
        ('{"directed": [], "edges": []}', "unknown key(s) ['edges']"),
        ('{"bidirected": []}', "needs a 'directed' list"),
        ('{"directed": [["a", "b"]], "time": {"a": 0, "b": "1"}}', "time of 'b' must be an int"),
    ],
)
def test_from_json_errors(text, message):
    with pytest.raises(ValueError) as err:
        CausalDiagram.from_json(text)
    assert message in str(err.value)


def test_to_networkx_is_the_latent_root_dag():
    g = CausalDiagram(**HIGHD)
    d = g.to_networkx()
    assert nx.is_directed_acyclic_graph(d)
    assert d.nodes["U[W<->Y]"]["kind"] == "confounder" and d.nodes["L"]["latent"]
    assert set(d.successors("U[W<->Y]")) == {"W", "Y"}
    assert not nx.is_d_separator(d, {"X"}, {"Y"}, {"Z"})


def test_draw_returns_axes_with_every_node_and_edge():
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = CausalDiagram(**HIGHD)
    ax = g.draw()
    patches = ax.patches
    assert len(patches) == len(g) + len(g.directed) + len(g.bidirected)
    dashed = [p for p in patches if p.get_linestyle() == "--"]
    assert len(dashed) == len(g.bidirected) + len(g.latent)
    shaded = [p for p in patches if getattr(p, "get_radius", None) and p.get_facecolor()[0] < 1.0]
    assert len(shaded) == len(g.latent)
    plt.close("all")
    with pytest.raises(ValueError, match="missing node"):
        g.draw(pos={"X": (0, 0)})


def test_large_diagram_is_built_in_linear_time_without_recursion():
    n = 20000
    chain = [(f"v{i}", f"v{i + 1}") for i in range(n)]
    g = CausalDiagram(chain)
    assert g.order[0] == "v0" and g.order[-1] == f"v{n}"
    assert len(g.ancestors(f"v{n}")) == n
    assert not g.m_separated("v0", f"v{n}") and g.m_separated("v0", f"v{n}", ["v5"])
