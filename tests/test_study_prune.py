"""``experiments/_study.py``'s ``prune_outputs`` removes only the bulk a run wrote."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


@pytest.fixture
def study(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    yield importlib.import_module("_study")
    sys.modules.pop("_study", None)


def test_prune_keeps_the_small_records_and_every_file_the_run_did_not_write(tmp_path, study):
    written = [".cil-run.json", "cache", "logs", "data.pt", "summary.md", "returns.png", "policies"]
    (tmp_path / ".cil-run.json").write_text(
        json.dumps({"config_hash": "0123456789abcdef", "config": {}, "written": written})
    )
    for folder in ("cache", "logs", "policies", "notes"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "x.bin").write_bytes(b"x")
    for name in ("data.pt", "summary.md", "returns.png", "mine.pt"):
        (tmp_path / name).write_bytes(b"x")
    study.prune_outputs(tmp_path, keep=("policies",))
    left = sorted(p.name for p in tmp_path.iterdir())
    # the run's bulk went; its small records, the kept folder and the user's files stayed
    assert left == [".cil-run.json", "mine.pt", "notes", "policies", "returns.png", "summary.md"]
    assert (tmp_path / "notes" / "x.bin").exists()


def test_prune_deletes_inside_the_runs_folders_only_what_its_ledger_lists(tmp_path, study):
    from cil_torchrl.pipeline.runs import LEDGER_FILENAME, RunCache, RunFolder

    run = RunFolder(tmp_path, {"lr": 1})
    run.open()
    RunCache(tmp_path / "cache", run.ledger).seed_result("abc", lambda: {"x": 1})
    (tmp_path / "cache" / "notes.md").write_text("mine")
    study.prune_outputs(tmp_path)
    left = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*"))
    # the ledger stays: a later --force still tells the run's files from the user's
    assert left == [".cil-run.json", LEDGER_FILENAME, "cache", "cache/notes.md"]


def test_prune_refuses_a_folder_no_run_wrote(tmp_path, study):
    from cil_torchrl.pipeline.runs import RunConflictError

    (tmp_path / "thesis.tex").write_text("mine")
    with pytest.raises(RunConflictError, match="no claim file"):
        study.prune_outputs(tmp_path)
    assert (tmp_path / "thesis.tex").read_text() == "mine"
