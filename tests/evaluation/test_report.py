"""results.json round trip, schema errors, corrupt files, the summary and the terminal table."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from cil_torchrl.evaluation.metrics import aggregate_returns, paired_gap
from cil_torchrl.evaluation.report import (
    format_table,
    load_results,
    method_names,
    to_jsonable,
    validate_results,
    write_results,
    write_summary,
)


def _strict_loads(text: str):
    def reject(constant):
        raise AssertionError(f"non-strict JSON constant {constant}")

    return json.loads(text, parse_constant=reject)


@pytest.fixture
def results() -> dict:
    causal = torch.tensor([[960.0, 980.0], [965.0, 973.0], [970.0, 970.0]])
    naive = torch.tensor([[780.0, 770.0], [790.0, 776.0], [770.0, 780.0]])
    return {
        "env": "highway",
        "horizon": 100,
        "episodes": 2,
        "seeds": [0, 1, 2],
        "z_sets": {"X0": frozenset({"D0"}), "X1": frozenset({"X0", "D1", "D0"})},
        "expert": {**aggregate_returns(torch.tensor([[1356.0, 1356.4]]), over="episodes")},
        "causal": {**aggregate_returns(causal), "tv": 0.1016, "l1": 0.2032},
        "naive": {**aggregate_returns(naive), "tv": np.float32(0.1328), "l1": 0.2656},
        "gan": {"mean_return": 800.0, "ci95": [float("nan"), float("nan")]},
        "gap": paired_gap(causal, naive),
        "config": {"lr": 1e-3, "hidden": (64, 64), "out": Path("/tmp/x")},
    }


class TestToJsonable:
    def test_conversions(self):
        @dataclasses.dataclass
        class Result:
            imitable: bool
            z_sets: dict

        obj = {
            "t0": torch.tensor(2.5),
            "t": torch.tensor([[1, 2]]),
            "np": np.arange(3, dtype=np.int16),
            "np_scalar": np.float64(0.25),
            "np_int": np.int64(4),
            "np_bool": np.bool_(True),
            "set": frozenset({"b", "a", "c"}),
            "tuple": (1, 2.0),
            "path": Path("/a/b"),
            "nan": float("nan"),
            "inf": -float("inf"),
            "dataclass": Result(True, {"X": frozenset({"Z"})}),
            3: "int key",
        }
        out = to_jsonable(obj)
        assert out == {
            "t0": 2.5,
            "t": [[1, 2]],
            "np": [0, 1, 2],
            "np_scalar": 0.25,
            "np_int": 4,
            "np_bool": True,
            "set": ["a", "b", "c"],
            "tuple": [1, 2.0],
            "path": "/a/b",
            "nan": None,
            "inf": None,
            "dataclass": {"imitable": True, "z_sets": {"X": ["Z"]}},
            "3": "int key",
        }
        assert type(out["np_int"]) is int and type(out["np_bool"]) is bool
        _strict_loads(json.dumps(out, allow_nan=False))

    def test_unsupported_values_are_named(self):
        with pytest.raises(ValueError, match=r"results\['causal'\]\['model'\] has type object"):
            to_jsonable({"causal": {"model": object()}})
        with pytest.raises(ValueError, match="keys must be strings"):
            to_jsonable({("a", "b"): 1})


class TestRoundTrip:
    def test_write_load(self, tmp_path, results):
        path = write_results(tmp_path / "run", results)
        assert path == tmp_path / "run" / "results.json"
        text = path.read_text()
        loaded = load_results(path)
        assert loaded == _strict_loads(text) == to_jsonable(results)
        assert loaded["z_sets"] == {"X0": ["D0"], "X1": ["D0", "D1", "X0"]}
        assert loaded["gan"]["ci95"] == [None, None]
        assert loaded["naive"]["tv"] == pytest.approx(0.1328, rel=1e-6)
        assert loaded["causal"]["per_seed"] == pytest.approx([970.0, 969.0, 970.0])
        assert load_results(tmp_path / "run") == loaded  # the folder works too
        assert [p.name for p in path.parent.iterdir()] == ["results.json"]  # no temp files left

    def test_rewrite_replaces(self, tmp_path, results):
        write_results(tmp_path, results)
        results["episodes"] = 5
        write_results(tmp_path, results)
        assert load_results(tmp_path)["episodes"] == 5

    def test_method_order(self, results):
        assert method_names(to_jsonable(results)) == ["expert", "causal", "naive", "gan"]


def _mutate(results, keys, value):
    broken = copy.deepcopy(results)
    target = broken
    for key in keys[:-1]:
        target = target[key]
    if value is _DELETE:
        del target[keys[-1]]
    else:
        target[keys[-1]] = value
    return broken


_DELETE = object()


@pytest.mark.parametrize(
    "keys, value, match",
    [
        (("env",), _DELETE, "missing 'env'"),
        (("naive",), _DELETE, "missing 'naive'"),
        (("env",), "", "env"),
        (("horizon",), 0, "horizon"),
        (("horizon",), True, "horizon"),
        (("episodes",), 2.5, "episodes"),
        (("seeds",), [], "seeds"),
        (("seeds",), [0, 0], "repeated"),
        (("seeds",), "012", "seeds"),
        (("z_sets",), ["D0"], "z_sets"),
        (("z_sets", "X0"), "D0", r"z_sets'\]\['X0'\]"),
        (("causal", "ci95"), _DELETE, r"\['causal'\]\['ci95'\]"),
        (("causal", "ci95"), [1.0], "pair"),
        (("causal", "ci95"), [1.0, 2.0], "does not contain"),
        (("causal", "ci95"), [None, 2000.0], "one end missing"),
        (("causal", "mean_return"), float("nan"), "finite"),
        (("causal", "mean_return"), "high", "finite"),
        (("naive", "tv"), 1.5, r"\['naive'\]\['tv'\]"),
        (("naive", "l1"), -0.1, "l1"),
        (("expert",), [1.0], "mapping"),
        (("gap", "ci95"), [1e6, 2e6], "gap"),
    ],
)
def test_schema_errors(tmp_path, results, keys, value, match):
    broken = _mutate(results, keys, value)
    with pytest.raises(ValueError, match=match):
        write_results(tmp_path, broken)
    assert not (tmp_path / "results.json").exists()  # nothing written on error


def test_validate_rejects_non_mapping():
    with pytest.raises(ValueError, match="mapping"):
        validate_results([1, 2])


class TestLoadErrors:
    def test_truncated(self, tmp_path, results):
        path = write_results(tmp_path, results)
        text = path.read_text()
        path.write_text(text[: len(text) // 2])
        with pytest.raises(ValueError, match=r"results\.json is truncated or corrupt .*line \d+"):
            load_results(path)

    def test_empty_and_binary(self, tmp_path):
        path = tmp_path / "results.json"
        path.write_text("  \n")
        with pytest.raises(ValueError, match="is empty"):
            load_results(path)
        path.write_bytes(b"\xff\xfe\x00garbage")
        with pytest.raises(ValueError, match="truncated or corrupt"):
            load_results(path)

    def test_valid_json_wrong_schema_names_the_file(self, tmp_path):
        path = tmp_path / "results.json"
        path.write_text(json.dumps({"env": "toy"}))
        with pytest.raises(ValueError, match=r"results\.json: results is missing 'horizon'"):
            load_results(path)

    def test_missing(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            load_results(tmp_path / "nope.json")


class TestCertificate:
    def test_rendered_and_validated(self, results, tmp_path):
        estimate = {"mean": 5.0, "ci95": [1.0, 9.0]}
        cert = {
            k: dict(estimate)
            for k in ("first_order", "oracle_causal", "oracle_naive", "oracle_gap")
        }
        with_cert = {
            **results,
            "certificate": {**cert, "cue": "I", "episodes": 4, "eval_episodes": 4},
        }
        assert "oracle gap (causal - naive, paired over episodes): 5 [1, 9]" in format_table(
            with_cert
        )
        text = write_summary(tmp_path, with_cert).read_text()
        assert "## Bias certificate (before training)" in text and "cue `I`" in text
        broken = {
            **with_cert,
            "certificate": {**cert, "oracle_gap": {"mean": 20.0, "ci95": [1.0, 9.0]}},
        }
        with pytest.raises(ValueError, match=r"results\['certificate'\]\['oracle_gap'\]"):
            validate_results(to_jsonable(broken))
        with pytest.raises(ValueError, match="missing the estimate 'first_order'"):
            validate_results(
                to_jsonable(
                    {
                        **results,
                        "certificate": {k: v for k, v in cert.items() if k != "first_order"},
                    }
                )
            )


class TestRendering:
    def test_format_table(self, results):
        table = format_table(results)
        lines = table.splitlines()
        assert lines[0].split() == [
            "method",
            "mean",
            "return",
            "95%",
            "CI",
            "seeds",
            "episodes",
            "L1",
            "TV",
        ]
        causal = next(line for line in lines if line.startswith("causal"))
        assert "969.7" in causal and "0.1016" in causal and "0.2032" in causal
        assert causal.split()[-4:-2] == ["3", "6"]  # seeds, episodes
        gan = next(line for line in lines if line.startswith("gan"))
        assert "800" in gan and gan.split()[2] == "n/a"  # no interval
        assert lines[-1].startswith(
            "causal - naive (paired over 3 seeds): 192 ["
        )  # diffs 195, 186, 195
        assert lines[-1].endswith("(significant: the interval excludes 0)")
        column = lines[0].index("mean return")  # columns are aligned
        assert all(line[column - 2 : column] == "  " and line[column] != " " for line in lines[1:5])

    def test_summary(self, tmp_path, results):
        plot = tmp_path / "plots" / "returns.png"
        plot.parent.mkdir()
        plot.write_bytes(b"png")
        outside = tmp_path.parent / "elsewhere.png"
        path = write_summary(tmp_path, results, {"Returns": plot, "Elsewhere": outside})
        assert path == tmp_path / "summary.md"
        text = path.read_text()
        assert text.startswith("# Causal vs naive imitation: highway\n")
        assert "- horizon: 100" in text and "- training seeds: 0, 1, 2" in text
        assert "| method | mean return | 95% CI | seeds | episodes | L1 | TV |" in text
        causal_row = next(line for line in text.splitlines() if line.startswith("| causal"))
        assert causal_row.split(" | ")[1] == "969.7"
        assert "| 0.2032 | 0.1016 |" in causal_row
        assert "- `X1`: {D0, D1, X0}" in text
        assert "![Returns](plots/returns.png)" in text  # relative inside the folder
        assert f"![Elsewhere]({outside.as_posix()})" in text
        assert "causal - naive (paired over 3 seeds)" in text

    def test_summary_from_plot_list_and_invalid_results(self, tmp_path, results):
        path = write_summary(tmp_path, results, [tmp_path / "confusion.png"])
        assert "### confusion" in path.read_text()
        with pytest.raises(ValueError, match="missing 'expert'"):
            write_summary(tmp_path, {k: v for k, v in results.items() if k != "expert"})

    def test_mean_ci_numbers_survive_round_trip(self, tmp_path, results):
        loaded = load_results(write_results(tmp_path, results))
        lo, hi = loaded["causal"]["ci95"]
        assert lo < loaded["causal"]["mean_return"] < hi
        assert math.isclose(loaded["gap"]["mean"], results["gap"]["mean"])
