"""Imitation surrogates and identification formulas; MNIST's exact numbers (pi-backdoor.md §6.3)."""

from __future__ import annotations

from fractions import Fraction

import pytest

from cil_torchrl.identify import (
    BackDoorFormula,
    CausalDiagram,
    FrontDoorFormula,
    find_imitation_surrogate,
    find_pi_backdoor,
)

MNIST = CausalDiagram([("X", "W"), ("W", "S"), ("S", "Y")], bidirected=[("X", "S")], latent=["Y"])


def mnist_joint() -> dict[tuple[int, int, int], float]:
    """P(x, d, s) of the CausalGym MNIST SCM (the digit d stands for the image W), exact."""
    p_u = {1: Fraction(9, 10), 0: Fraction(1, 10)}
    p_x1 = {1: Fraction(9, 10), 0: Fraction(1, 10)}
    p_s1 = {
        (0, 0): Fraction(1, 10),
        (0, 1): Fraction(9, 10),
        (1, 0): Fraction(9, 10),
        (1, 1): Fraction(1, 10),
    }
    joint = {}
    for x in (0, 1):
        for d in (0, 1):
            for s in (0, 1):
                total = Fraction(0)
                for u in (0, 1):
                    px = p_x1[u] if x else 1 - p_x1[u]
                    pd = Fraction(9, 10) if d == x else Fraction(1, 10)
                    ps = p_s1[(u, d)] if s else 1 - p_s1[(u, d)]
                    total += p_u[u] * px * pd * ps
                joint[(x, d, s)] = total
    return joint


def test_mnist_surrogate_and_front_door_values():
    r = find_imitation_surrogate(MNIST, "X", "Y")
    assert r and r.surrogate == {"S"} and r.inputs == frozenset()
    assert isinstance(r.formula, FrontDoorFormula) and r.formula.mediators == ("W",)
    assert r.formula.variables == ("X", "W", "S")
    joint = mnist_joint()
    assert sum(joint.values()) == 1
    p = r.formula.evaluate({k: float(v) for k, v in joint.items()})
    assert p[0][1] == pytest.approx(189 / 250, abs=1e-12)
    assert p[1][1] == pytest.approx(61 / 250, abs=1e-12)
    assert p[0][0] + p[0][1] == pytest.approx(1.0)
    # the expert's P(S=1) = 61/250, so pi(X=1) = 1 solves q*61/250 + (1-q)*189/250 = 61/250
    p_s1 = sum(v for (x, d, s), v in joint.items() if s == 1)
    assert p_s1 == Fraction(61, 250)
    q = (p[0][1] - float(p_s1)) / (p[0][1] - p[1][1])
    assert q == pytest.approx(1.0)
    # behavioural cloning pi(X=1) = P(X=1) = 0.82 does not: P(S=1 | do(pi_BC)) = 2101/6250
    bc = 0.82 * p[1][1] + 0.18 * p[0][1]
    assert bc == pytest.approx(2101 / 6250)


def test_mnist_env_diagram_with_explicit_latents():
    """The env's diagram keeps U and the digit D as explicit latent nodes; W is still the
    mediator."""
    g = CausalDiagram(
        [("U", "X"), ("U", "S"), ("X", "D"), ("D", "W"), ("W", "S"), ("S", "Y")],
        latent=["U", "D", "Y"],
    )
    r = find_imitation_surrogate(g, "X", "Y")
    assert r and r.surrogate == {"S"} and r.formula == FrontDoorFormula("X", ("W",), ("S",))


def test_back_door_surrogate():
    # C is confounded with X and revealed only after it: no pi-backdoor set (the policy cannot see
    # C), yet P(S | do(X)) is identified by adjusting for C in the data
    g = CausalDiagram(
        [("X", "S"), ("C", "S"), ("S", "Y")],
        bidirected=[("X", "C")],
        latent=["Y"],
        order=["X", "C", "S", "Y"],
    )
    assert not find_pi_backdoor(g, "X", "Y")
    r = find_imitation_surrogate(g, "X", "Y")
    assert r and r.surrogate == {"S"} and r.formula == BackDoorFormula("X", ("S",), ("C",))
    joint = {(x, c, s): 0.0 for x in (0, 1) for c in (0, 1) for s in (0, 1)}
    for x in (0, 1):
        for c in (0, 1):
            px = 0.8 if x == c else 0.2
            for s in (0, 1):
                ps1 = 0.3 + 0.4 * x + 0.2 * c
                joint[(x, c, s)] = 0.5 * px * (ps1 if s else 1 - ps1)
    p = r.formula.evaluate(joint)
    assert p[1][1] == pytest.approx(0.5 * 0.7 + 0.5 * 0.9)
    assert str(r.formula) == "P(S | do(X)) = sum_{C} P(S | X, C) P(C)"


def test_no_surrogate():
    bow = CausalDiagram([("X", "Y")], bidirected=[("X", "Y")], latent=["Y"])
    r = find_imitation_surrogate(bow, "X", "Y")
    assert not r and r.formula is None and "X^ -> X -> Y" in r.reason
    # S is a surrogate but P(S | do(X)) is not identified (bow on X, S)
    unid = CausalDiagram([("X", "S"), ("S", "Y")], bidirected=[("X", "S")], latent=["Y"])
    r = find_imitation_surrogate(unid, "X", "Y")
    assert not r and r.surrogate == {"S"} and "neither" in r.reason


@pytest.mark.parametrize(
    "joint, message",
    [
        ({}, "non-empty mapping"),
        ({(0, 0): 1.0}, "tuples of 3 values"),
        ({(0, 0, 0): 0.5, (1, 1, 1): 0.4}, "sum to 1"),
        ({(0, 0, 0): 1.5, (1, 1, 1): -0.5}, ">= 0"),
        ({(0, 0, 0): float("nan"), (1, 1, 1): 1.0}, "finite"),
        ({(0, 0, 0): 0.5, (1, 1, 1): 0.5}, "positivity violated"),
    ],
)
def test_formula_input_errors(joint, message):
    with pytest.raises(ValueError) as err:
        FrontDoorFormula("X", ("W",), ("S",)).evaluate(joint)
    assert message in str(err.value)
