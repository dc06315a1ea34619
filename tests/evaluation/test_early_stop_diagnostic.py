"""experiments/diagnostics/diag_early_stop.py: a tiny task fitted with and without its early
stop, and the refusals that come before anything runs."""

from __future__ import annotations

import dataclasses
import sys

import pytest

from cil_torchrl.benchmark.tasks import Protocol
from tests.benchmark.test_run import HIGHWAY
from tests.conftest import REPO_ROOT, load_script

SCRIPT = REPO_ROOT / "experiments/diagnostics/diag_early_stop.py"


def _script():
    return load_script(SCRIPT)


def test_fixed_budget_runs_every_epoch_and_agrees_where_early_did_too(tmp_path):
    task = dataclasses.replace(  # test_run's tiny highway, fitted long enough to stop early
        HIGHWAY,
        episodes=24,
        eval_episodes=16,
        num_envs=16,
        protocol=Protocol(epochs=6, patience=1, batch_size=16),
    )
    record = _script().compare(task, tmp_path, progress=False)
    early, fixed = record["early"], record["fixed"]
    assert (early["patience"], fixed["patience"]) == (1, 6)
    for view in ("causal", "naive"):
        assert fixed["epochs"][view] == [6] * 5  # no early stop: the whole budget
        assert all(1 <= e <= 6 for e in early["epochs"][view])
        for seed, epochs in enumerate(early["epochs"][view]):
            if epochs == 6:  # the same fit, epoch for epoch: the same policy and returns
                assert early[view][seed] == fixed[view][seed]
    assert any(e < 6 for v in ("causal", "naive") for e in early["epochs"][v])
    diffs = [f - e for f, e in zip(fixed["gap"], early["gap"], strict=True)]
    assert record["fixed_minus_early"]["gap"]["mean"] == pytest.approx(sum(diffs) / 5)
    assert record["leaderboard_gap"] is None and record["reproduces_leaderboard"] is False
    # the bulk of both runs is pruned; their small records stay
    folder = tmp_path / task.folder_name()
    assert (folder / "early" / "results.json").is_file()
    assert (folder / "fixed" / "results.json").is_file()


@pytest.mark.parametrize(
    ("tasks", "message"),
    [
        ("racetrack/confounded-h200-v1", "already fits the whole budget"),
        ("mnist/confounded-v1", "surrogate route"),
        ("highway/nope-v9", "unknown task 'highway/nope-v9'"),
        (" , ", "names no task"),
    ],
)
def test_refused_before_any_output(tmp_path, monkeypatch, capsys, tasks, message):
    out = tmp_path / "out"
    monkeypatch.setattr(sys, "argv", [str(SCRIPT), "--tasks", tasks, "--out", str(out)])
    with pytest.raises(SystemExit) as exit_info:
        _script().main()
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()
