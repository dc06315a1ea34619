"""Sweep grid files: a safe, alias-limited loader and typed options with clear errors."""

from __future__ import annotations

import json
import re
import time

import pytest

from cil_torchrl.cli import main
from cil_torchrl.pipeline.grid_file import MAX_NODES, load_grid_file
from cil_torchrl.pipeline.runs import RunConflictError
from cil_torchrl.pipeline.sweep import SweepGrid, _claim


def _alias_bomb(levels: int = 9) -> str:
    """The probe's YAML alias bomb: each level repeats the previous one nine times."""
    lines = ["envs: [highway]", "traffic_config:", "  a: &a [" + ",".join(['"lol"'] * 9) + "]"]
    previous = "a"
    for name in "bcdefghijk"[: levels - 1]:
        lines.append(f"  {name}: &{name} [" + ",".join([f"*{previous}"] * 9) + "]")
        previous = name
    return "\n".join(lines) + "\n"


def test_an_alias_bomb_is_refused_fast(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(_alias_bomb())
    assert len(path.read_bytes()) < 400  # 9**9 = 387 million strings once expanded
    start = time.process_time()
    with pytest.raises(ValueError, match=f"expand to more than {MAX_NODES:,} values"):
        load_grid_file(path)
    assert time.process_time() - start < 2.0  # linear in the file, not in the expansion


def test_aliases_that_stay_small_still_load(tmp_path):
    path = tmp_path / "grid.yaml"
    path.write_text(_alias_bomb(levels=3))  # 9**3 = 729 strings
    data = load_grid_file(path)
    assert len(data["traffic_config"]["c"]) == 9 and data["traffic_config"]["c"][0][0][0] == "lol"


@pytest.mark.parametrize(
    "text, message",
    [
        ("envs: [highway]\nseeds: [0\n", "not a valid grid file at line 3, column 1"),
        ("envs: !!python/object/apply:os.system [echo hi]\n", "could not determine a constructor"),
        ("a: &a [*a]\nenvs: [highway]\n", "refers to itself"),
        ("envs: {a: 1}\n", "the sweep axis 'envs' takes names, got {'a': 1} (a mapping)"),
        ("envs: [highway]\nstrengths: [[1]]\n", "'strengths' takes numbers, got [1] (a list)"),
        ("envs: [highway]\nstrengths: [.nan]\n", "'strengths' takes numbers, got nan"),
        ("envs: [highway]\nepisodes: '100'\n", "'episodes' takes int, got '100' (a string)"),
        ("envs: [highway]\nmethods: causal-bc\n", "'methods' takes Sequence[str] | None"),
        ("envs: [highway]\nseeds: 0\n", "'seeds' as a count must be >= 1, got 0"),
        ("- highway\n", "must hold a mapping of axes and options, got list"),
        ("envs: [highway]\n1: x\n", "keys must be names, got [1]"),
    ],
)
def test_bad_grid_files_are_clear_errors(tmp_path, text, message):
    path = tmp_path / "grid.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=re.escape(message)):
        SweepGrid.from_file(path)


def test_a_toml_syntax_error_is_a_clear_error(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text("envs = [highway]\n")
    with pytest.raises(ValueError, match="not a valid grid file: Invalid value"):
        SweepGrid.from_file(path)


def test_seeds_as_a_count_reads_like_the_command_line(tmp_path):
    path = tmp_path / "grid.yaml"
    path.write_text("envs: [highway]\nseeds: 2\n")
    assert SweepGrid.from_file(path).cells(tmp_path)[0].config.seeds == (0, 1)


def test_a_sweep_claim_without_an_id_is_refused(tmp_path):
    (tmp_path / ".cil-sweep.json").write_text("{}")
    with pytest.raises(RunConflictError, match="not a sweep's claim"):
        _claim(tmp_path)
    assert json.loads((tmp_path / ".cil-sweep.json").read_text()) == {}


def test_the_cli_reports_a_bad_grid_file_in_one_line(tmp_path, capsys):
    path = tmp_path / "grid.yaml"
    path.write_text("envs: [highway]\nseeds: [0\n")
    assert main(["sweep", "--grid", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a valid grid file at line 3" in err
    assert not (tmp_path / "out").exists()
