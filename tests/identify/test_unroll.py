"""unroll: node naming, times, variables, edges with lags, confounder and outcome modes."""

from __future__ import annotations

import pytest

from cil_torchrl.identify import Confounder, StepTemplate, unroll

from .test_sequential import HIGHWAY, RACETRACK


def test_highway_structure_matches_the_reference_diagram():
    """reference-environments.md §2.3: T=2 gives 15 nodes, 30 directed edges, 6 bidirected pairs
    once the explicit fog nodes U_t are projected into bidirected edges."""
    g = unroll(HIGHWAY, 2)
    assert len(g) == 17 and {"U0", "U1", "I0", "I1", "Y2"} <= g.latent
    h = g.latent_projection([n for n in g.order if g.variable_of(n) != "U"])
    assert (len(h), len(h.directed), len(h.bidirected)) == (15, 30, 6)
    assert set(h.bidirected) == {
        ("L0", "W0"),
        ("L0", "Y2"),
        ("W0", "Y2"),
        ("L1", "W1"),
        ("L1", "Y2"),
        ("W1", "Y2"),
    }
    assert g.parents("X1") == {"D1", "I1", "L1", "A1", "B1", "X0", "L0"}
    assert g.parents("D1") == {"D0", "X0"} and g.children("X1") == {"Y2"}
    assert g.order[:8] == ("U0", "D0", "L0", "I0", "A0", "B0", "W0", "X0") and g.order[-1] == "Y2"
    assert g.time_of("X1") == 1 and g.time_of("Y2") == 2 and g.variable_of("Y2") == "Y"


def test_racetrack_structure_matches_the_reference_diagram():
    """reference-environments.md §2.5: T=2 gives 10 nodes, 17 directed edges, 2 bidirected pairs."""
    g = unroll(RACETRACK, 2)
    assert (
        g.order[0] == "D0" and g.time_of("D0") == 0 and g.children("D0") == {"X0", "X1", "W0", "W1"}
    )
    h = g.latent_projection([n for n in g.order if g.variable_of(n) != "U"])
    assert (len(h), len(h.directed), len(h.bidirected)) == (10, 17, 2)


def test_markov_confounder_and_per_step_outcomes():
    t = StepTemplate(
        ["S", "X"],
        [("S", "X", 0), ("X", "S", 1)],
        outcome_parents=["X"],
        outcome_mode="per_step",
        confounders=[Confounder("U", ("S", "Y"), "markov")],
    )
    g = unroll(t, 3)
    assert g.order == ("U0", "S0", "X0", "Y0", "U1", "S1", "X1", "Y1", "U2", "S2", "X2", "Y2")
    assert g.parents("U2") == {"U1"} and g.children("U1") == {"U2", "S1", "Y1"}
    assert g.parents("Y1") == {"X1", "U1"} and g.latent == {"U0", "U1", "U2", "Y0", "Y1", "Y2"}


def test_lagged_edges_start_when_the_source_exists():
    t = StepTemplate(["A", "X"], [("A", "X", 0), ("A", "X", 2)], outcome_parents=["X"])
    g = unroll(t, 4)
    assert g.parents("X1") == {"A1"} and g.parents("X3") == {"A3", "A1"}
    assert g.parents("Y4") == {"X0", "X1", "X2", "X3"}


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: StepTemplate(["X", "X"]), "distinct"),
        (lambda: StepTemplate("XS"), "not a str"),
        (lambda: StepTemplate(["X"], [("X", "Q", 0)]), "unknown variable"),
        (lambda: StepTemplate(["X", "S"], [("X", "S", -1)]), "int >= 0"),
        (lambda: StepTemplate(["X", "S"], [("X", "S", True)]), "int >= 0"),
        (lambda: StepTemplate(["X", "S"], [("S", "X", 0)]), "contradicts the reveal order"),
        (lambda: StepTemplate(["X"], latent=["Q"]), "latent names unknown"),
        (lambda: StepTemplate(["X"], outcome="X"), "distinct from the variables"),
        (lambda: StepTemplate(["X"], outcome_mode="sometimes"), "outcome_mode"),
        (lambda: StepTemplate(["X"], confounders=[Confounder("X", ("X",))]), "clashes"),
        (lambda: StepTemplate(["X"], confounders=[Confounder("U", ("Q",))]), "unknown children"),
        (lambda: Confounder("U", ("X",), "hourly"), "mode of confounder"),
        (lambda: Confounder("U", "X"), "not a str"),
        (lambda: unroll(StepTemplate(["X"]), 0), "horizon must be an int >= 1"),
        (lambda: unroll(StepTemplate(["X", "X1"]), 12), "produced by both"),
        (lambda: unroll("template", 2), "must be a StepTemplate"),
    ],
)
def test_bad_templates(make, message):
    with pytest.raises(ValueError) as err:
        make()
    assert message in str(err.value)
