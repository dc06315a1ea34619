"""validate_results reads the TypedDicts of evaluation/results.py: a field those types declare
is checked with its declared type, with no second, hand-written copy of the schema."""

from __future__ import annotations

import contextlib
import typing

import pytest

from cil_torchrl.evaluation import results as schema
from cil_torchrl.evaluation import validate_results


def _results(**overrides):
    stats = {"mean_return": 1.0, "ci95": [0.5, 1.5]}
    return {
        "env": "toy",
        "horizon": 2,
        "episodes": 10,
        "seeds": [0, 1],
        "z_sets": {"X0": []},
        "expert": dict(stats),
        "causal": dict(stats),
        "naive": dict(stats),
        **overrides,
    }


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"eval_seeds": ["a"]}, r"results\['eval_seeds'\]\[0\] must be an int"),
        ({"preset": 3}, r"results\['preset'\] must be a string"),
        ({"wall_time_s": "fast"}, r"results\['wall_time_s'\] must be a number"),
        ({"identification": {"route": "surrogate", "formula": 1}}, r"\['formula'\] must be a str"),
        ({"view": {"valid": "yes"}}, r"results\['view'\]\['valid'\] must be a bool"),
        ({"causal": {"mean_return": 1.0, "ci95": [0.5, 1.5], "n_seeds": 2.5}}, r"n_seeds"),
        ({"naive": {"mean_return": 1.0, "ci95": [0.5, 1.5], "per_seed": [None]}}, "per_seed"),
    ],
)
def test_declared_fields_are_checked_with_their_declared_types(overrides, match):
    validate_results(_results())
    with pytest.raises(ValueError, match=match):
        validate_results(_results(**overrides))


def test_every_type_of_the_schema_is_readable():
    """check_typed knows every hint the schema uses (an unknown one is a TypeError)."""
    for typed_dict in (schema.Results, schema._MethodFields, schema.ViewRecord):
        for key, hint in typing.get_type_hints(typed_dict, include_extras=True).items():
            with contextlib.suppress(ValueError):  # refused, as an object() should be, or Any
                schema.check_typed(object(), hint, key)


def test_required_keys_come_from_the_types():
    assert schema._required_keys(schema.Results) == ["env", "horizon", "episodes", "seeds"]
    assert schema._required_keys(schema._MethodFields) == ["mean_return", "ci95"]
    assert schema._required_keys(schema.Identification) == ["route"]
