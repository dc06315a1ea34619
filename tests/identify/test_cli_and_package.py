"""The ``cil-torchrl identify`` subcommand, import purity, and the runnable docstring examples."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cil_torchrl.cli import main


def run(capsys, *args):
    code = main(["identify", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_list_examples(capsys):
    code, out, _ = run(capsys, "--list-examples")
    assert code == 0 and "mnist" in out and "highway_sequential" in out


def test_example_sequential_highway(capsys):
    code, out, _ = run(capsys, "--example", "highway_sequential")
    assert (
        code == 0
        and "Z[X1] = {D0, L0, A0, B0, X0, D1, L1, A1, B1}" in out
        and "W" not in out.split("reason")[0]
    )


def test_not_imitable_exit_one_with_reason_and_surrogate(capsys):
    code, out, _ = run(capsys, "--example", "mnist")
    assert code == 1 and "X <-> S -> Y" in out and "i-surrogate" in out


def test_graph_file_and_json(tmp_path, capsys):
    from cil_torchrl.identify import load_example

    path = tmp_path / "g.json"
    path.write_text(load_example("k21_fig2c").diagram.to_json())
    code, out, _ = run(
        capsys, "--graph", str(path), "--actions", "X1,X2", "--outcome", "Y", "--json"
    )
    doc = json.loads(out)
    assert code == 0 and doc["imitable"] and doc["z_sets"] == {"X1": [], "X2": ["Z"]}
    code, out, _ = run(capsys, "--graph", str(path), "--actions", "X1", "--outcome", "Y", "--json")
    assert code == 1 and json.loads(out)["surrogate"]["found"] is False


@pytest.mark.parametrize(
    "args, message",
    [
        (["--example", "nope"], "unknown example 'nope'"),
        (["--graph", "/no/such/file.json", "--actions", "X", "--outcome", "Y"], "No such file"),
        (["--example", "mnist", "--actions", "Q"], "unknown node(s) ['Q']"),
        (["--example", "k21_fig2c", "--mode", "single"], "exactly one action"),
        (["--example", "mnist", "--actions", ","], "comma-separated"),
    ],
)
def test_bad_input_exit_two(capsys, args, message):
    code, _, err = run(capsys, *args)
    assert code == 2 and message in err


def test_malformed_graph_file(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{oops")
    code, _, err = run(capsys, "--graph", str(bad), "--actions", "X", "--outcome", "Y")
    assert code == 2 and "malformed JSON" in err
    bare = tmp_path / "bare.json"
    bare.write_text('{"directed": [["X", "Y"]]}')
    code, _, err = run(capsys, "--graph", str(bare))
    assert code == 2 and "--actions and --outcome are required" in err


def test_identify_never_imports_torch():
    code = (
        "import sys, cil_torchrl.identify, cil_torchrl.cli.identify; print('torch' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "False"
