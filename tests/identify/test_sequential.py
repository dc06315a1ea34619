"""Sequential π-backdoor: oracle, brute force, networkx checker, helpers, reference-bug
regressions."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cil_torchrl.identify import (
    CausalDiagram,
    Confounder,
    PrefixZSets,
    StepTemplate,
    ancestral_graph,
    boundary_actions,
    ch_plus,
    check_sequential_pi_backdoor,
    construct_z_sets,
    find_ox,
    find_sequential_pi_backdoor,
    markov_boundary,
    pa_plus,
    sequential,
    shrink_z_sets,
    temporal_order,
    unroll,
)

from ._oracle import (
    BinaryScm,
    admissible,
    all_sequential_solutions,
    max_gap,
    n_combinations,
    nx_check_sequential,
    random_diagram,
)

FIG2C = dict(
    directed=[("X1", "W"), ("W", "X2"), ("X2", "Y"), ("Z", "Y")],
    bidirected=[("Z", "X1")],
    latent=["Y"],
)


def fig2c(order=("X1", "Z", "W", "X2", "Y")) -> CausalDiagram:
    return CausalDiagram(**FIG2C, order=list(order))


# ---------------------------------------------------------------------------- properties
@settings(max_examples=400, deadline=None, derandomize=True)
@given(st.integers(0, 10**9))
def test_imitable_answers_reproduce_the_outcome_exactly(seed):
    g, actions, y = random_diagram(random.Random(seed))
    r = find_sequential_pi_backdoor(g, actions, y)
    if not r.imitable:
        assert r.failed_actions and set(r.failed_actions) <= set(actions) - r.non_ancestor_actions
        assert r.verify()
        return
    assert r.verify() and nx_check_sequential(g, actions, y, r.z_sets)
    shrunk = find_sequential_pi_backdoor(g, actions, y, shrink=True)
    assert nx_check_sequential(g, actions, y, shrunk.z_sets)
    assert all(shrunk.z_sets[a] <= r.z_sets[a] for a in actions)
    for z in (r.z_sets, shrunk.z_sets):
        for s in range(2):
            assert BinaryScm(g, np.random.default_rng(seed + s)).imitation_gap(z, y) < 1e-9


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.integers(0, 10**9))
def test_verdict_matches_brute_force_on_tiny_diagrams(seed):
    rng = random.Random(seed)
    g, actions, y = random_diagram(rng, n_observed=(3, 5), n_latent=(0, 1))
    if n_combinations(g, actions, y) > 2**9:
        actions = actions[:1]
    solutions = all_sequential_solutions(g, actions, y)
    r = find_sequential_pi_backdoor(g, actions, y)
    assert r.imitable == bool(solutions)
    if r.imitable:
        assert {a: set(z) for a, z in r.z_sets.items()} in solutions


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.integers(0, 10**9))
def test_joint_outcomes_match_brute_force_and_oracle(seed):
    """Several outcome nodes (e.g. per-step rewards): their joint distribution is the target."""
    rng = random.Random(seed)
    g, actions, y = random_diagram(rng, n_observed=(3, 5), n_latent=(1, 2))
    extra = [v for v in g.latent if v != y]
    outcome = sorted([y, rng.choice(extra)], key=g.index)
    if n_combinations(g, actions, outcome) > 2**9:
        actions = actions[:1]
    r = find_sequential_pi_backdoor(g, actions, outcome)
    solutions = all_sequential_solutions(g, actions, outcome)
    assert r.imitable == bool(solutions)
    if r.imitable:
        assert {a: set(z) for a, z in r.z_sets.items()} in solutions
        assert max_gap(g, r.z_sets, outcome, seeds=[seed]) < 1e-9


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.integers(0, 10**9))
def test_checker_agrees_with_networkx_reference(seed):
    rng = random.Random(seed)
    g, actions, y = random_diagram(rng)
    for _ in range(4):
        z = {a: {v for v in admissible(g, a, y) if rng.random() < 0.5} for a in actions}
        assert check_sequential_pi_backdoor(g, actions, y, z) == nx_check_sequential(
            g, actions, y, z
        )


class _Everywhere(dict):
    """A latest-action map that puts a later action of O^X in every c-component."""

    def get(self, key, default=None):
        return sys.maxsize


class _RebuiltFindOX(sequential._FindOX):
    """FINDOX that rebuilds the c-factor of every HVC* test (the generic path)."""

    def __init__(self, p):
        super().__init__(p)
        self.latest_action = _Everywhere()


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.integers(0, 10**9))
def test_findox_shared_c_components_match_rebuilt_ones(seed):
    """HVC* reads its c-factor from the c-components found once unless the cut (c) matters:
    the same O^X, failures and witnesses as rebuilding it for every test."""
    rng = random.Random(seed)
    g, actions, y = random_diagram(
        rng,
        n_observed=(5, 10),
        n_latent=(0, 3),
        n_actions=(3, 6),
        p_bi=(0.3, 0.6),
        max_bidirected=10,
    )
    p = sequential._Problem(g, actions, y)
    fast, rebuilt = sequential._FindOX(p), _RebuiltFindOX(p)
    ox = fast.run()
    assert rebuilt.run() == ox and rebuilt.last_failure == fast.last_failure
    for a in p.actions:
        if a not in ox:
            xi = fast.last_failure[a]
            why = fast.c_factor_test(a, xi, explain=True)
            assert not why[0] and why == rebuilt.c_factor_test(a, xi, explain=True)


def test_results_do_not_depend_on_input_order():
    rng = random.Random(2)
    for _ in range(20):
        g, actions, y = random_diagram(rng)
        edges, bi = list(g.directed), list(g.bidirected)
        base = find_sequential_pi_backdoor(g, actions, y)
        for _ in range(3):
            rng.shuffle(edges)
            rng.shuffle(bi)
            h = CausalDiagram(
                edges,
                bidirected=[(b, a) for a, b in bi],
                latent=sorted(g.latent, reverse=True),
                order=g.order,
            )
            r = find_sequential_pi_backdoor(h, list(reversed(actions)), y)
            assert (r.imitable, dict(r.z_sets), r.reason, dict(r.ox)) == (
                base.imitable,
                dict(base.z_sets),
                base.reason,
                dict(base.ox),
            )


def test_results_do_not_depend_on_hash_seed(tmp_path):
    """Reference bug B5: nothing may depend on set iteration order (string hashing)."""
    script = (
        "import json, random\nfrom tests.identify._oracle import random_diagram\nfrom "
        "cil_torchrl.identify import find_sequential_pi_backdoor, find_pi_backdoor\nout = "
        "[]\nfor s in range(25):\n    g, a, y = random_diagram(random.Random(s))\n    r = "
        "find_sequential_pi_backdoor(g, a, y)\n    p = find_pi_backdoor(g, a[0], y)\n    "
        "out.append([r.reason, sorted((k, sorted(v)) for k, v in r.z_sets.items()), "
        "p.reason])\nprint(json.dumps(out))\n"
    )
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    runs = {
        subprocess.run(
            [sys.executable, "-c", script],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "PYTHONHASHSEED": str(h)},
        ).stdout
        for h in (0, 1, 12345)
    }
    assert len(runs) == 1 and json.loads(runs.pop())


# ---------------------------------------------------------------------------- the pieces
def test_helpers_compose_to_the_result():
    g = fig2c()
    r = find_sequential_pi_backdoor(g, ["X2", "X1"], "Y")
    assert r.actions == ("X1", "X2")
    assert find_ox(g, ["X1", "X2"], "Y") == dict(r.ox) == {"X1": "X2", "W": "X2", "X2": "X2"}
    assert markov_boundary(g, ["X1", "X2"], "Y") == r.markov_boundary == {"Z"}
    assert boundary_actions(g, ["X1", "X2"], "Y") == r.boundary_actions == {"X2"}
    assert construct_z_sets(g, ["X1", "X2"], "Y") == dict(r.z_sets) == {"X1": set(), "X2": {"Z"}}
    assert construct_z_sets(g, ["X1", "X2"], "Y", ox={"X2": "X2"}) == {"X1": set(), "X2": {"W"}}
    assert temporal_order(g) == g.order and temporal_order(g, ["Y", "Z"]) == ("Z", "Y")
    with pytest.raises(ValueError, match="not observed ancestors"):
        markov_boundary(g, ["X1", "X2"], "Y", ox={"Q": "X2"})


def test_ancestral_graph_projects_explicit_latents():
    g = CausalDiagram(
        [("U", "A"), ("U", "B"), ("A", "X"), ("X", "Y"), ("B", "Y"), ("X", "W")], latent=["U", "Y"]
    )
    h = ancestral_graph(g, "Y")
    assert h.nodes == ("A", "B", "X", "Y") and h.bidirected == (("A", "B"),) and h.latent == {"Y"}
    joint = ancestral_graph(
        CausalDiagram([("X", "Y1"), ("X", "Y2")], latent=["Y1", "Y2"]), ["Y1", "Y2"]
    )
    assert joint.nodes == ("X", "(Y1,Y2)") and joint.directed == (("X", "(Y1,Y2)"),)


def test_effective_kinship_walks_through_latents():
    g = CausalDiagram(
        [("A", "L"), ("L", "B"), ("L", "M"), ("M", "C"), ("A", "D")], latent=["L", "M"]
    )
    assert (
        ch_plus(g, "A") == {"B", "C", "D"}
        and pa_plus(g, "C") == {"A"}
        and pa_plus(g, ["B", "C"]) == {"A"}
    )


def test_prefix_sets_are_lazy_and_shared():
    t = StepTemplate(["S", "X"], [("S", "X", 0), ("X", "S", 1)], outcome_parents=["S", "X"])
    g = unroll(t, 50)
    r = find_sequential_pi_backdoor(g, [f"X{i}" for i in range(50)], "Y50")
    assert isinstance(r.z_sets, PrefixZSets)
    assert r.z_sets.ordered("X2") == ("S0", "X0", "S1", "X1", "S2")
    assert r.z_sets["X2"] == {"S0", "X0", "S1", "X1", "S2"} and len(r.z_sets) == 50
    assert r.to_dict()["z_sets"]["X1"] == ["S0", "X0", "S1"]


def test_shrink_z_sets_and_its_errors():
    fig2d = CausalDiagram(
        [("Z", "W"), ("W", "X2"), ("X2", "Y"), ("X1", "Y")],
        bidirected=[("X1", "Z"), ("W", "Y")],
        latent=["Y"],
        order=["Z", "X1", "W", "X2", "Y"],
    )
    full = {"X1": ["Z"], "X2": ["Z", "W", "X1"]}
    assert shrink_z_sets(fig2d, ["X1", "X2"], "Y", full) == {"X1": {"Z"}, "X2": {"W"}}
    with pytest.raises(
        ValueError, match="do not satisfy"
    ):  # X2 using X1 makes X1 matter, and X1 <-> Z -> Y
        shrink_z_sets(fig2c(), ["X1", "X2"], "Y", {"X1": [], "X2": ["Z", "X1"]})


@pytest.mark.parametrize(
    "z, message",
    [
        ({"X1": []}, "missing ['X2']"),
        ({"X1": [], "X2": [], "W": []}, "not actions ['W']"),
        ({"X1": [], "X2": ["Q"]}, "unknown node(s) ['Q']"),
        ([("X1", [])], "must map each action"),
    ],
)
def test_checker_rejects_malformed_sets(z, message):
    with pytest.raises(ValueError) as err:
        check_sequential_pi_backdoor(fig2c(), ["X1", "X2"], "Y", z)
    assert message in str(err.value)


def test_checker_rejects_inadmissible_sets():
    g = fig2c()
    assert check_sequential_pi_backdoor(g, ["X1", "X2"], "Y", {"X1": [], "X2": ["Z"]})
    assert not check_sequential_pi_backdoor(
        g, ["X1", "X2"], "Y", {"X1": ["Z"], "X2": ["Z"]}
    )  # Z is after X1
    assert not check_sequential_pi_backdoor(
        g, ["X1", "X2"], "Y", {"X1": [], "X2": ["Z", "Y"]}
    )  # Y latent


def test_not_imitable_reason_names_actions_and_paths():
    r = find_sequential_pi_backdoor(fig2c(("X1", "W", "X2", "Z", "Y")), ["X1", "X2"], "Y")
    assert not r and r.failed_actions == ("X1",)
    assert "X1 cannot enter O^X: X1 <-> Z is open given {}" in r.reason
    assert r.z_sets == {} and r.verify()


def test_long_not_imitable_reason_is_bounded():
    """highway-mdp: every action fails; the first eight are explained, long sets abbreviated."""
    from cil_torchrl.envs import make_env

    env = make_env("highway-mdp", horizon=40, backend="torch")
    g, actions, y = env.causal_diagram(), env.action_nodes(), env.outcome_node()
    r = find_sequential_pi_backdoor(g, actions, y)
    assert not r and r.failed_actions == tuple(actions)
    assert r.reason.count("cannot enter O^X: ") == 8 and len(r.reason) < 2000
    assert "X0 cannot enter O^X: X0 <- I0 <- S0 -> Y0 -> Y40 is open given {D0, L0, A0, B0} " in (
        r.reason
    )
    assert "is open given {D0, L0, A0, B0, …, D2, L2, A2, B2} (14 nodes)" in r.reason
    assert r.reason.endswith(
        "; and 32 more cannot enter O^X either (see failed_actions): "
        "{X8, X9, X10, X11, …, X36, X37, X38, X39} (32 actions)"
    )


def test_input_errors():
    g = fig2c()
    for call, message in [
        (lambda: find_sequential_pi_backdoor(g, [], "Y"), "at least one action"),
        (lambda: find_sequential_pi_backdoor(g, ["X1", "Q"], "Y"), "unknown node(s) ['Q']"),
        (lambda: find_sequential_pi_backdoor(g, ["X1", "Y"], "Y"), "must be observed"),
        (lambda: find_sequential_pi_backdoor(g, ["X1"], "X1"), "both an action and the outcome"),
    ]:
        with pytest.raises(ValueError) as err:
            call()
        assert message in str(err.value)


# ---------------------------------------------------------------------------- reference bugs
def test_explicit_latent_confounders_are_projected():
    """B1: a latent node L -> X2, L -> Y confounds X2 and Y; it must not be ignored."""
    g = CausalDiagram(
        [("Z", "X1"), ("X1", "X2"), ("X2", "Y"), ("L", "X2"), ("L", "Y")], latent=["L", "Y"]
    )
    r = find_sequential_pi_backdoor(g, ["X1", "X2"], "Y")
    assert (
        not r and r.failed_actions == ("X2",) and "X2 <- L -> Y is open" in r.reason
    )  # the path through L
    assert not all_sequential_solutions(g, ["X1", "X2"], "Y")
    # the same confounder through a latent chain and a bidirected edge to a latent node
    h = CausalDiagram(
        [("Z", "X1"), ("X1", "X2"), ("X2", "Y"), ("M", "L"), ("L", "X2")],
        bidirected=[("M", "Y")],
        latent=["L", "M", "Y"],
    )
    assert not find_sequential_pi_backdoor(h, ["X1", "X2"], "Y")


def test_actions_outside_the_outcome_ancestors_are_imitable():
    """B2: an action that cannot affect Y gets Z = {} instead of failing the problem."""
    g = CausalDiagram(
        [("Z", "X1"), ("X1", "Y"), ("Z", "Y")],
        bidirected=[("X2", "Y")],
        latent=["Y"],
        order=["Z", "X1", "X2", "Y"],
    )
    r = find_sequential_pi_backdoor(g, ["X1", "X2"], "Y")
    assert r and r.non_ancestor_actions == {"X2"} and dict(r.z_sets) == {"X1": {"Z"}, "X2": set()}
    assert max_gap(g, r.z_sets, "Y", seeds=range(3)) < 1e-12


def test_outcome_without_time_digits_is_last():
    """B3: an outcome named ``Y`` (no digits) must not sort before the actions (K21 Fig. 1d
    here)."""
    directed = [("Z1", "X1"), ("X1", "Y"), ("X0", "Y")]
    bidirected = [("X0", "Z1"), ("Z1", "Y")]
    g = CausalDiagram(directed, bidirected=bidirected, latent=["Y"])
    timed = CausalDiagram(
        directed, bidirected=bidirected, latent=["Y"], time={"X0": 0, "Z1": 1, "X1": 1, "Y": 2}
    )
    digits = CausalDiagram(
        [(a, "Y2" if b == "Y" else b) for a, b in directed],
        bidirected=[(a, "Y2" if b == "Y" else b) for a, b in bidirected],
        latent=["Y2"],
    )
    assert g.order == timed.order == ("X0", "Z1", "X1", "Y")
    verdicts = {
        find_sequential_pi_backdoor(d, ["X0", "X1"], y).imitable
        for d, y in [(g, "Y"), (timed, "Y"), (digits, "Y2")]
    }
    assert verdicts == {False} and not all_sequential_solutions(g, ["X0", "X1"], "Y")


def test_per_step_outcomes_are_imitated_jointly():
    """B4: intermediate outcome nodes stay latent everywhere; their joint distribution is
    matched."""
    t = StepTemplate(
        ["S", "X"],
        [("S", "X", 0), ("X", "S", 1)],
        outcome_parents=["S", "X"],
        outcome_mode="per_step",
        confounders=[Confounder("U", ("S", "Y"), "per_step")],
    )
    g = unroll(t, 2)
    outcomes = ["Y0", "Y1"]
    r = find_sequential_pi_backdoor(g, ["X0", "X1"], outcomes)
    assert r and all(not (z & {"Y0", "Y1"}) for z in r.z_sets.values())
    assert max_gap(g, r.z_sets, outcomes, seeds=range(3)) < 1e-9
    assert r.verify() and nx_check_sequential(g, ["X0", "X1"], outcomes, r.z_sets)
    # Y0 alone is a weaker target: it is imitable whenever the joint is
    assert find_sequential_pi_backdoor(g, ["X0", "X1"], "Y0")


# ---------------------------------------------------------------------------- benchmark families
HIGHWAY = StepTemplate(
    variables=["D", "L", "I", "A", "B", "W", "X"],
    edges=[
        ("D", "X", 0),
        ("I", "X", 0),
        ("L", "X", 0),
        ("L", "A", 0),
        ("L", "B", 0),
        ("A", "X", 0),
        ("B", "X", 0),
        ("I", "W", 0),
        ("D", "D", 1),
        ("X", "D", 1),
        ("L", "L", 1),
        ("X", "L", 1),
        ("X", "X", 1),
        ("L", "X", 1),
    ],
    latent=["I"],
    confounders=[Confounder("U", ("W", "L", "Y"), "per_step")],
    outcome="Y",
    outcome_parents=["D", "X", "A", "B"],
)
RACETRACK = StepTemplate(
    variables=["C", "H", "W", "X"],
    edges=[("C", "X", 0), ("H", "X", 0), ("X", "C", 1), ("H", "H", 1), ("X", "H", 1)],
    confounders=[Confounder("D", ("X", "W"), "episode"), Confounder("U", ("W", "Y"), "per_step")],
    outcome="Y",
    outcome_parents=["C", "H", "X"],
)


@pytest.mark.parametrize("horizon", [1, 2, 7])
def test_sequential_highway_sets(horizon):
    g = unroll(HIGHWAY, horizon)
    actions = [f"X{t}" for t in range(horizon)]
    r = find_sequential_pi_backdoor(g, actions, f"Y{horizon}")
    assert r
    for t in range(horizon):
        expected = {f"{v}{s}" for s in range(t + 1) for v in "DLAB"} | {f"X{s}" for s in range(t)}
        assert r.z_sets[f"X{t}"] == expected
    assert check_sequential_pi_backdoor(g, actions, f"Y{horizon}", r.z_sets)


@pytest.mark.parametrize("horizon", [1, 2, 7])
def test_racetrack_sets_never_use_w(horizon):
    g = unroll(RACETRACK, horizon)
    actions = [f"X{t}" for t in range(horizon)]
    r = find_sequential_pi_backdoor(g, actions, f"Y{horizon}")
    assert r
    for t in range(horizon):
        assert r.z_sets[f"X{t}"] == {f"{v}{s}" for s in range(t + 1) for v in "CH"} | {
            f"X{s}" for s in range(t)
        }
    assert check_sequential_pi_backdoor(g, actions, f"Y{horizon}", r.z_sets)
    naive = {a: {v for v in g.before(a) if v not in g.latent} for a in actions}
    assert not check_sequential_pi_backdoor(
        g, actions, f"Y{horizon}", naive
    )  # conditioning on W breaks it


def test_racetrack_two_steps_exact_oracle():
    g = unroll(RACETRACK, 2)
    r = find_sequential_pi_backdoor(g, ["X0", "X1"], "Y2")
    assert max_gap(g, r.z_sets, "Y2", seeds=range(2)) < 1e-9
    naive = {a: [v for v in g.before(a) if v not in g.latent] for a in ("X0", "X1")}
    assert max_gap(g, naive, "Y2", seeds=range(3)) > 1e-5


def test_examples_json_are_documented():
    from cil_torchrl.identify import list_examples, load_example

    names = list_examples()
    assert {
        "mnist",
        "highway_single_step",
        "highway_sequential",
        "highway_mdp",
        "racetrack",
    } <= set(names)
    for name in names:
        p = load_example(name)
        assert p.description and p.actions and p.outcome
        r = find_sequential_pi_backdoor(p.diagram, p.actions, p.outcome)
        assert r.verify()
    assert json.loads(load_example("mnist").diagram.to_json())["bidirected"] == [["X", "S"]]


def test_latent_state_chains_do_not_blow_up():
    """A latent Markov state (S_t -> S_{t+1}, X_t -> S_{t+1}) makes H quadratic; the search reads
    it through the latents, so the effective edges (X_0 -> every later D_t) are never built, and
    the answer is that of the projected diagram."""
    template = StepTemplate(
        ["S", "D", "X"],
        [("S", "D", 0), ("D", "X", 0), ("S", "S", 1), ("X", "S", 1)],
        latent=["S"],
        outcome_parents=["S", "X"],
    )
    g = unroll(template, 40)
    actions = [f"X{t}" for t in range(40)]
    r = find_sequential_pi_backdoor(g, actions, "Y40")
    projected = ancestral_graph(g, "Y40")
    assert ("X0", "D39") in projected.directed  # the quadratic edge set of H
    p = find_sequential_pi_backdoor(projected, actions, "Y40")
    assert (
        r.imitable and p.imitable and dict(r.z_sets) == dict(p.z_sets) and dict(r.ox) == dict(p.ox)
    )
    assert nx_check_sequential(g, actions, "Y40", r.z_sets)
