"""The typed results schema: one builder for every route, validated once."""

from __future__ import annotations

import pytest

from cil_torchrl.evaluation import ROUTES, build_results, validate_results


def _stats(mean: float) -> dict:
    return {"mean_return": mean, "ci95": [mean - 1.0, mean + 1.0]}


def _build(**overrides):
    parts = {
        "env": "toy",
        "horizon": 2,
        "episodes": 10,
        "eval_episodes": 10,
        "seeds": [0, 1],
        "eval_seeds": [100, 101],
        "strength": 1.0,
        "identification": {"route": "pi-backdoor", "criterion": "sequential π-backdoor"},
        "view": {
            "z_sets": {"X0": [], "X1": ["X0"]},
            "identified_z_sets": {"X0": [], "X1": ["X0"]},
            "view": {"kind": "minimal", "window": None, "valid": True},
        },
        "methods": {"naive": _stats(1.0), "expert": _stats(3.0), "causal": _stats(2.0)},
        "gap": {"mean": 1.0, "ci95": [0.5, 1.5]},
    }
    return build_results(**{**parts, **overrides})


def test_layout_is_fixed_whatever_the_order_of_methods():
    results = _build(methods={"gan": _stats(0.5), "naive": _stats(1.0), "expert": _stats(3.0),
                              "causal": _stats(2.0)})  # fmt: skip
    keys = list(results)
    assert keys[:8] == ["env", "horizon", "episodes", "eval_episodes", "seeds", "eval_seeds",
                        "confounding_strength", "preset"]  # fmt: skip
    assert keys.index("expert") < keys.index("causal") < keys.index("naive") < keys.index("gan")
    assert keys[-1] == "gap" and results["z_sets"] == {"X0": [], "X1": ["X0"]}


def test_surrogate_route_has_no_adjustment_sets():
    results = _build(identification={"route": "surrogate", "surrogate": ["S"]}, view=None)
    assert "z_sets" not in results
    validate_results(results)  # no placeholder needed


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"identification": {"route": "backdoor"}}, "route'\\] must be one of"),
        ({"identification": {}}, "route'\\] must be one of"),
        ({"view": None}, "needs its view record"),
        ({"identification": {"route": "surrogate"}}, "no view record"),
        ({"methods": {"expert": _stats(1.0), "causal": _stats(1.0)}}, "missing \\['naive'\\]"),
        ({"extra": {"gap": 1}}, "would overwrite"),
        ({"gap": {"mean": 5.0, "ci95": [0.0, 1.0]}}, "does not contain"),
    ],
)
def test_builder_refuses(overrides, message):
    with pytest.raises(ValueError, match=message):
        _build(**overrides)


def test_validator_routes():
    results = _build()
    assert ROUTES == ("pi-backdoor", "surrogate")
    bad = {**results, "identification": {"route": "front-door"}}
    with pytest.raises(ValueError, match="must be one of"):
        validate_results(bad)
    no_sets = {k: v for k, v in results.items() if k != "z_sets"}
    with pytest.raises(ValueError, match="missing 'z_sets'"):
        validate_results(no_sets)  # a π-backdoor result hands its sets to the learner
    legacy = {k: v for k, v in results.items() if k != "identification"}
    validate_results(legacy)  # files written before routes were recorded are π-backdoor ones
