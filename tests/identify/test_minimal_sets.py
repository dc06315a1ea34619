"""Minimal views and per-action verdicts, against the networkx reference and the exact oracle."""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cil_torchrl.identify.check as check
from cil_torchrl.identify import (
    CausalDiagram,
    check_z_sets,
    find_sequential_pi_backdoor,
    shrink_z_sets,
)
from cil_torchrl.identify._inputs import resolve_problem
from tests.identify._oracle import (
    BinaryScm,
    admissible,
    nx_check_sequential,
    nx_sequential_holds,
    random_diagram,
)


def _assert_minimal(g, actions, y, z, seed):
    """Valid by the networkx reference, exact by the oracle, and no covariate can be dropped."""
    assert nx_check_sequential(g, actions, y, z)
    for a, za in z.items():
        for v in za:
            assert not nx_check_sequential(g, actions, y, {**z, a: za - {v}}), (a, v, z)
    for s in range(2):
        assert BinaryScm(g, np.random.default_rng(seed + s)).imitation_gap(z, y) < 1e-9


@pytest.mark.parametrize("large", [check._LARGE_SET, 0], ids=["tests", "minimal-separator"])
@settings(max_examples=250, deadline=None, derandomize=True)
@given(st.integers(0, 10**9))
def test_shrunk_sets_are_minimal(large, seed):
    """Both pruning routes (single tests for small sets, the linear separator for large) are
    minimal."""
    g, actions, y = random_diagram(random.Random(seed))
    r = find_sequential_pi_backdoor(g, actions, y)
    if not r.imitable:
        return
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(check, "_LARGE_SET", large)
        from_prefix = shrink_z_sets(
            g, actions, y, r.z_sets
        )  # the result's PrefixZSets, never materialised
        from_dict = shrink_z_sets(g, actions, y, {a: set(z) for a, z in r.z_sets.items()})
    assert from_prefix == from_dict
    assert all(from_prefix[a] <= r.z_sets[a] for a in actions)
    _assert_minimal(g, actions, y, from_prefix, seed)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.integers(0, 10**9))
def test_check_z_sets_matches_networkx_action_by_action(seed):
    rng = random.Random(seed)
    g, actions, y = random_diagram(rng)
    for _ in range(4):
        z = {a: {v for v in admissible(g, a, y) if rng.random() < 0.5} for a in actions}
        expected = nx_sequential_holds(g, actions, y, z)
        check = check_z_sets(g, actions, y, z)
        assert dict(check.holds) == expected
        failing = [a for a in sorted(actions, key=g.index) if not expected[a]]
        assert check.valid == (not failing) and check.first_failure == (
            failing[0] if failing else None
        )
        if failing:
            assert (
                check.reason.startswith(f"{failing[0]}: {failing[0]} ")
                and "is open given" in check.reason
            )


def _first_failure_of_prefix(g, actions, y, base, cuts):
    """The grown check's first failing action on the sets ``base[:cuts[r]]``."""
    act, ys = resolve_problem(g, actions, y)
    checker = check._Checker(g._dag, act, set(ys))
    failure = checker.first_failure(checker.prefix(sorted(g.ids(base)), cuts))
    return None if failure is None else g.nodes[act[failure]]


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.integers(0, 10**9))
def test_grown_check_of_prefix_sets_matches_networkx(seed):
    """One ball grown across the actions gives the first failure of the per-action tests, for
    prefix sets valid or not: cuts growing, random, or reset to empty for some actions."""
    rng = random.Random(seed)
    g, actions, y = random_diagram(rng)
    actions = sorted(actions, key=g.index)
    observed = [v for v in g.order if v not in g.latent and v != y]
    r = find_sequential_pi_backdoor(g, actions, y)
    trials = [list(r.z_sets.base)] if r.imitable else []
    trials += [[v for v in observed if rng.random() < p] for p in (0.3, 0.6, 0.9)]
    for base in trials:
        reach = [sum(g.index(v) < g.index(a) for v in base) for a in actions]
        for cuts in (
            reach,
            [rng.randint(0, c) for c in reach],
            [c if rng.random() < 0.7 else 0 for c in reach],
        ):
            z = {a: set(base[:c]) for a, c in zip(actions, cuts, strict=True)}
            expected = nx_sequential_holds(g, actions, y, z)
            failing = [a for a in actions if not expected[a]]
            got = _first_failure_of_prefix(g, actions, y, base, cuts)
            assert got == (failing[0] if failing else None), (seed, base, cuts)


def test_check_z_sets_names_inadmissible_nodes():
    g = CausalDiagram(
        [("X1", "W"), ("W", "X2"), ("X2", "Y"), ("Z", "Y")],
        bidirected=[("Z", "X1")],
        latent=["Y"],
        order=["X1", "Z", "W", "X2", "Y"],
    )
    check = check_z_sets(g, ["X1", "X2"], "Y", {"X1": ["Z"], "X2": ["Z", "Y"]})
    assert dict(check.holds) == {"X1": False, "X2": False}
    assert check.reason == "X1: its set contains Z, which is not before it"
    assert check_z_sets(g, ["X1", "X2"], "Y", {"X1": [], "X2": ["Z", "Y"]}).reason == (
        "X2: its set contains the latent node Y"
    )
    assert check_z_sets(g, ["X1", "X2"], "Y", {"X1": [], "X2": ["Z"]}).to_dict() == {
        "valid": True,
        "first_failure": None,
        "reason": "",
        "holds": {"X1": True, "X2": True},
    }


def test_shrink_refuses_invalid_sets_with_the_open_path():
    g = CausalDiagram(
        [("X1", "W"), ("W", "X2"), ("X2", "Y"), ("Z", "Y")],
        bidirected=[("Z", "X1")],
        latent=["Y"],
        order=["X1", "Z", "W", "X2", "Y"],
    )
    with pytest.raises(ValueError, match=r"X2: X2 <- W <- X1 <-> Z -> Y is open given \{\}"):
        shrink_z_sets(g, ["X1", "X2"], "Y", {"X1": [], "X2": []})


def test_minimal_highway_view_is_the_two_step_window():
    """The env's own diagram: every Z_t shrinks to {L_{t-1}, X_{t-1}, D_t, L_t, A_t, B_t}."""
    from cil_torchrl.envs import HighwayEnv

    env = HighwayEnv(horizon=12, backend="torch", seed=0, brake_light="exogenous")
    g, actions, y = env.causal_diagram(), env.action_nodes(), env.outcome_node()
    z = shrink_z_sets(g, actions, y, find_sequential_pi_backdoor(g, actions, y).z_sets)
    assert z["X0"] == {"D0", "L0", "A0", "B0"}
    for t in range(1, 12):
        assert z[f"X{t}"] == {f"L{t - 1}", f"X{t - 1}", f"D{t}", f"L{t}", f"A{t}", f"B{t}"}
    assert nx_check_sequential(g, actions, y, z)
    for a, za in z.items():  # minimal on the env's diagram too (networkx reference)
        for v in za:
            assert not nx_sequential_holds(g, actions, y, {**z, a: za - {v}})[a]


@pytest.mark.parametrize("seed", range(40))
def test_nested_later_sets_share_their_wires(seed):
    """Growing histories cost their union in every test (not the sum of the set sizes); sets
    that stop nesting get their own wire; the verdicts are those of the networkx reference."""
    rng = random.Random(seed)
    g, actions, y = random_diagram(rng, n_observed=(7, 10), n_actions=(3, 4))
    act = sorted(g.ids(actions))
    checker = check._Checker(g._dag, act, {g.index(y)})
    observed = [v for v in range(len(g)) if g.nodes[v] not in g.latent]
    sets = [{v for v in observed if v < a and rng.random() < 0.8} for a in act]
    for r in range(1, len(act)):  # nested: every set holds the previous one
        sets[r] |= sets[r - 1]
    wires = checker.sets(sets)
    assert sum(len(own) for own in wires.own) == len(set().union(*sets))
    assert all(wires.up[r][-1] == checker.wires + r - 1 for r in range(1, len(act)))
    for trial in (sets, [sets[0], *(s - {min(s, default=-1)} for s in sets[1:])]):
        for r, s in enumerate(trial):
            wires.replace(r, s)
        named = {g.nodes[a]: {g.nodes[v] for v in s} for a, s in zip(act, trial, strict=True)}
        expected = nx_sequential_holds(g, actions, y, named)
        assert {
            g.nodes[a]: checker.holds(r, trial[r], wires) for r, a in enumerate(act)
        } == expected
