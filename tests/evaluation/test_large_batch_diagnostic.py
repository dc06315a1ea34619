"""experiments/diagnostics/diag_large_batch.py: a tiny task fitted at its batch size and at a
multiple of it, and the refusals that come before anything runs."""

from __future__ import annotations

import dataclasses
import math
import sys

import pytest

from cil_torchrl.benchmark.tasks import Protocol
from tests.benchmark.test_run import HIGHWAY
from tests.conftest import REPO_ROOT, load_script

SCRIPT = REPO_ROOT / "experiments/diagnostics/diag_large_batch.py"


def _script():
    return load_script(SCRIPT)


def test_large_batch_changes_only_batch_and_lr_and_pairs_the_seeds(tmp_path):
    task = dataclasses.replace(
        HIGHWAY,
        episodes=24,
        eval_episodes=16,
        num_envs=16,
        protocol=Protocol(epochs=3, patience=3, batch_size=8),
    )
    record = _script().compare(task, tmp_path, 4, progress=False)
    frozen, large = record["frozen"], record["large_batch"]
    assert (frozen["batch_size"], large["batch_size"]) == (8, 32)
    assert large["lr"] == pytest.approx(frozen["lr"] * math.sqrt(4))
    assert frozen["patience"] == large["patience"] == 3
    for view in ("causal", "naive"):
        assert frozen["epochs"][view] == large["epochs"][view] == [3] * 5
    # the expert data and evaluation seeds are shared: the expert's returns are the same, and
    # the paired difference is the mean of the per-seed differences
    diffs = [b - a for a, b in zip(frozen["gap"], large["gap"], strict=True)]
    assert record["large_batch_minus_frozen"]["gap"]["mean"] == pytest.approx(sum(diffs) / 5)
    assert any(d != 0 for d in diffs)  # another fit: not the same policies
    folder = tmp_path / task.folder_name()
    assert (folder / "frozen" / "results.json").is_file()
    assert (folder / "large_batch" / "results.json").is_file()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--tasks", "mnist/confounded-v1"], "surrogate route"),
        (["--tasks", "highway/nope-v9"], "unknown task 'highway/nope-v9'"),
        (["--factor", "1"], "--factor must be >= 2"),
    ],
)
def test_refused_before_any_output(tmp_path, monkeypatch, capsys, argv, message):
    out = tmp_path / "out"
    monkeypatch.setattr(sys, "argv", [str(SCRIPT), *argv, "--out", str(out)])
    with pytest.raises(SystemExit) as exit_info:
        _script().main()
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()
