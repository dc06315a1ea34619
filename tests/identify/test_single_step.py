"""Single-step π-backdoor: poly vs exhaustive vs networkx vs brute force vs the exact oracle."""

from __future__ import annotations

import random

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cil_torchrl.identify import CausalDiagram, find_pi_backdoor

from ._oracle import BinaryScm, admissible, latent_root_dag, max_gap, random_diagram, subsets

HORN = [
    ("F", "H"),
    ("B", "H"),
    ("S", "H"),
    ("H", "X"),
    ("X", "Y"),
    ("F", "Y"),
    ("B", "Y"),
    ("S", "Y"),
]


def _valid(g: CausalDiagram, x: str, y: str, z: set) -> bool:
    """π-backdoor admissibility by networkx on the latent-root DAG with X's out-edges cut."""
    return nx.is_d_separator(latent_root_dag(g, cut_out=[x]), {x}, {y}, set(z))


def _single_problem(seed: int):
    rng = random.Random(seed)
    g, actions, y = random_diagram(rng, n_observed=(3, 7), n_actions=(1, 1))
    return g, actions[0], y


@settings(
    max_examples=250, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(st.integers(0, 10**9))
def test_poly_exhaustive_networkx_and_brute_force_agree(seed):
    g, x, y = _single_problem(seed)
    poly = find_pi_backdoor(g, x, y)
    exhaustive = find_pi_backdoor(g, x, y, method="exhaustive")
    assert poly.imitable == exhaustive.imitable
    if poly.non_ancestor_actions:
        assert x not in g.ancestors(y) and exhaustive.non_ancestor_actions == {x}
        return
    cands = admissible(g, x, y)
    valid = [z for z in subsets(cands) if _valid(g, x, y, z)]
    assert poly.imitable == bool(valid)
    d = latent_root_dag(g, cut_out=[x])
    nx_z = nx.find_minimal_d_separator(d, {x}, {y}, restricted=set(cands))
    assert (nx_z is not None) == poly.imitable
    if not poly.imitable:
        assert poly.verify() and exhaustive.verify()
        return
    z = set(poly.z_sets[x])
    assert z == nx_z  # same algorithm, same deterministic answer
    assert z in valid and not any(v < z for v in valid)  # valid and inclusion-minimal
    ze = set(exhaustive.z_sets[x])
    assert ze in valid and len(ze) == min(len(v) for v in valid)
    assert poly.verify() and exhaustive.verify()
    assert poly.canonical_set == {v for v in cands if v in g.ancestors([x, y])}


@settings(max_examples=120, deadline=None, derandomize=True)
@given(st.integers(0, 10**9))
def test_imitable_answers_reproduce_the_outcome_exactly(seed):
    g, x, y = _single_problem(seed)
    r = find_pi_backdoor(g, x, y)
    if not r.imitable:
        return
    for s in range(2):
        assert BinaryScm(g, np.random.default_rng(seed + s)).imitation_gap(r.z_sets, y) < 1e-9


def test_oracle_detects_a_bad_set():
    """Sanity of the oracle itself: {Z, W} in highD (W opens X <- L -> W <-> Y) does not imitate."""
    g = CausalDiagram(
        [("X", "Y"), ("Z", "X"), ("Z", "Y"), ("L", "X"), ("L", "W")],
        bidirected=[("W", "Y")],
        latent=["L", "Y"],
    )
    assert max_gap(g, {"X": ["Z"]}, "Y", seeds=range(3)) < 1e-12
    assert max_gap(g, {"X": ["Z", "W"]}, "Y", seeds=range(3)) > 1e-4
    assert max_gap(g, {"X": []}, "Y", seeds=range(3)) > 1e-4


def test_candidates_restrict_the_search():
    g = CausalDiagram([("B", "A"), ("A", "X"), ("B", "Y"), ("X", "Y")], latent=["Y"])
    assert find_pi_backdoor(g, "X", "Y").z_sets["X"] == {"A"}
    assert find_pi_backdoor(g, "X", "Y", candidates=["B"]).z_sets["X"] == {"B"}
    r = find_pi_backdoor(CausalDiagram(HORN, latent=["H", "Y"]), "X", "Y", candidates=["F", "B"])
    assert not r.imitable and r.candidates == {"F", "B"}
    with pytest.raises(ValueError, match=r"candidates \['Y'\] are not admissible"):
        find_pi_backdoor(g, "X", "Y", candidates=["Y"])


def test_explicit_latents_are_handled_not_ignored():
    """Reference bug B1: a latent common cause written as a node (L -> X, L -> Y)."""
    g = CausalDiagram([("Z", "X"), ("X", "Y"), ("L", "X"), ("L", "Y")], latent=["L", "Y"])
    r = find_pi_backdoor(g, "X", "Y")
    assert not r.imitable and "X <- L -> Y" in r.reason
    for z in ([], ["Z"]):
        assert max_gap(g, {"X": z}, "Y", seeds=range(3)) > 1e-4


def test_non_ancestor_action_is_trivially_imitable():
    g = CausalDiagram([("W", "Y")], bidirected=[("X", "Y")], latent=["Y"], order=["X", "W", "Y"])
    r = find_pi_backdoor(g, "X", "Y")
    assert r and r.z_sets == {"X": frozenset()} and "not an ancestor" in r.reason


def test_several_outcome_nodes_are_imitated_jointly():
    g = CausalDiagram(
        [("Z", "X"), ("X", "Y1"), ("Z", "Y2"), ("X", "Y2")],
        bidirected=[("Y1", "Y2")],
        latent=["Y1", "Y2"],
    )
    r = find_pi_backdoor(g, "X", ["Y1", "Y2"])
    assert r.z_sets["X"] == {"Z"} and r.outcome == ("Y1", "Y2")
    assert BinaryScm(g, np.random.default_rng(0)).imitation_gap(r.z_sets, ["Y1", "Y2"]) < 1e-12


def test_deterministic_across_insertion_orders():
    rng = random.Random(5)
    edges = [("B", "A"), ("A", "X"), ("B", "Y"), ("X", "Y"), ("C", "A"), ("C", "Y")]
    answers = set()
    for _ in range(8):
        rng.shuffle(edges)
        g = CausalDiagram(list(edges), latent=["Y"])
        r = find_pi_backdoor(g, "X", "Y")
        answers.add((r.z_sets["X"], r.reason))
    assert len(answers) == 1


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda g: find_pi_backdoor(g, "X", "Y", method="bfs"), "method must be one of"),
        (lambda g: find_pi_backdoor(g, "Q", "Y"), "unknown node(s) ['Q'] in actions"),
        (lambda g: find_pi_backdoor(g, "L", "Y"), "actions must be observed"),
        (lambda g: find_pi_backdoor(g, "X", "X"), "both an action and the outcome"),
        (lambda g: find_pi_backdoor(g, "X", []), "at least one outcome"),
        (lambda g: find_pi_backdoor("not a diagram", "X", "Y"), "must be a CausalDiagram"),
    ],
)
def test_bad_input(call, message):
    g = CausalDiagram([("L", "X"), ("X", "Y")], latent=["L", "Y"])
    with pytest.raises(ValueError) as err:
        call(g)
    assert message in str(err.value)
