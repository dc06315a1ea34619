"""The 26 verified cases of docs/pi-backdoor.md §6 (tests/data/pi_backdoor_cases.json), asserted per
§6.4."""

from __future__ import annotations

import itertools
import json

import pytest

from cil_torchrl.identify import (
    CausalDiagram,
    check_sequential_pi_backdoor,
    find_ox,
    find_pi_backdoor,
    find_sequential_pi_backdoor,
)

from ..conftest import PI_BACKDOOR_CASES
from ._oracle import max_gap, nx_check_sequential, subsets


def _load(path):
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def cases(pi_backdoor_cases_path):
    return {c["name"]: c for c in _load(pi_backdoor_cases_path)}


def _diagram(c) -> CausalDiagram:
    return CausalDiagram(
        c["directed"], bidirected=c["bidirected"], latent=c["latent"], order=c["order"]
    )


def _names() -> list[str]:
    return [c["name"] for c in _load(PI_BACKDOOR_CASES)]


SINGLE = [n for n in _names() if n.startswith("T")]
SEQUENTIAL = [n for n in _names() if not n.startswith("T")]


def test_all_26_cases_present(cases):
    assert len(cases) == 26 and len(SINGLE) == 9 and len(SEQUENTIAL) == 17


@pytest.mark.parametrize("name", SINGLE)
@pytest.mark.parametrize("method", ["poly", "exhaustive"])
def test_single_step_case(cases, name, method):
    c = cases[name]
    g = _diagram(c)
    (x,) = c["X"]
    r = find_pi_backdoor(g, x, c["Y"], method=method)
    assert r.imitable == bool(c["imitable"])
    assert r.verify()
    if c["imitable"] == "trivial":
        assert r.non_ancestor_actions == {x} and r.z_sets[x] == frozenset()
        return
    if not r.imitable:
        assert r.z_sets == {} and r.failed_actions == (x,) and " is open given " in r.reason
        return
    z = r.z_sets[x]
    valid = [frozenset(s) for s in c["all_valid_sets"]]
    assert z in valid
    assert z in [frozenset(s) for s in c["inclusion_minimal_sets"]]
    assert not any(s < z for s in valid)
    if method == "poly":  # same algorithm as networkx's find_minimal_d_separator, same answer
        assert z == frozenset(c["networkx_find_minimal_d_separator"])
    else:  # minimum cardinality
        assert len(z) == min(len(s) for s in valid)


def test_fig1b_reason_names_the_path(cases):
    r = find_pi_backdoor(_diagram(cases["T2_fig1b_no_side"]), "X", "Y")
    assert "X <- H <- S -> Y" in r.reason and r.canonical_set == {"B", "F"}


@pytest.mark.parametrize("name", SEQUENTIAL)
def test_sequential_case(cases, name):
    c = cases[name]
    g = _diagram(c)
    r = find_sequential_pi_backdoor(g, c["X"], c["Y"])
    assert r.imitable == c["imitable"]
    assert r.verify()
    expected = c["findox_clarified"]
    assert dict(r.ox) == expected["OX"]
    assert find_ox(g, c["X"], c["Y"]) == expected["OX"]
    solutions = [{a: frozenset(z) for a, z in s.items()} for s in c["all_solutions_bruteforce"]]
    if not r.imitable:
        assert r.z_sets == {} and r.failed_actions and "cannot enter O^X" in r.reason
        return
    z = dict(r.z_sets)
    assert z == {a: frozenset(v) for a, v in expected["Z"].items()}
    assert z in solutions
    assert check_sequential_pi_backdoor(g, c["X"], c["Y"], z)
    shrunk = find_sequential_pi_backdoor(g, c["X"], c["Y"], shrink=True)
    assert dict(shrunk.z_sets) in solutions
    for a, za in shrunk.z_sets.items():  # coordinate-wise minimal
        for v in za:
            assert not nx_check_sequential(g, c["X"], c["Y"], {**shrunk.z_sets, a: za - {v}})


@pytest.mark.parametrize(
    "name",
    [
        "R1_needs_cut_own_out",
        "R2_needs_parents",
        "R3_needs_cut_future",
        "R4_needs_parents_even_with_cut",
    ],
)
def test_literal_hvc_failures_are_imitable(cases, name):
    c = cases[name]
    assert c["findox_literal_imitable"] is False
    assert find_sequential_pi_backdoor(_diagram(c), c["X"], c["Y"]).imitable


@pytest.mark.parametrize("name", SEQUENTIAL + SINGLE)
def test_oracle_agrees_with_ground_truth(cases, name):
    """Found sets imitate exactly; for non-imitable cases every admissible choice leaves a gap."""
    c = cases[name]
    g = _diagram(c)
    actions, y = c["X"], c["Y"]
    if c["imitable"]:
        r = find_sequential_pi_backdoor(g, actions, y)
        assert max_gap(g, r.z_sets, y, seeds=range(3)) < 1e-9
        return
    spaces = [
        list(subsets([v for v in g.order[: g.index(a)] if v not in g.latent])) for a in actions
    ]
    for combo in itertools.product(*spaces):
        assert max_gap(g, dict(zip(actions, combo, strict=True)), y, seeds=range(4)) > 1e-4
