"""``benchmark run`` / ``report`` end to end on two tiny tasks, on a local Ray cluster."""

from __future__ import annotations

import dataclasses
import json

import pytest

from cil_torchrl.benchmark import Protocol, Task
from cil_torchrl.benchmark.run import report_folder, run_benchmark
from cil_torchrl.pipeline.runs import RunConflictError

SEEDS = (0, 1, 2, 3, 4)
TINY = dict(episodes=8, eval_episodes=8, seeds=SEEDS, protocol=Protocol(epochs=1), num_envs=8)
HIGHWAY = Task(
    id="highway/tiny-h3-v1",
    env="highway",
    description="",
    strength=1.0,
    preset="confounded",
    horizon=3,
    backend="torch",
    env_kwargs={"brake_light": "exogenous"},
    methods=("causal-bc", "naive-bc", "random"),
    **TINY,
)
RACETRACK = Task(
    id="racetrack/tiny-h3-v1",
    env="racetrack",
    description="",
    strength=0.0,
    preset="confounded",
    horizon=3,
    methods=("causal-bc", "naive-bc", "random"),
    **TINY,
)


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


@pytest.mark.slow  # Ray's start and two tiny tasks, three times
def test_run_resumes_to_the_same_leaderboard_and_refuses_other_settings(tmp_path, ray_cluster):
    out = tmp_path / "bench"
    record = run_benchmark([HIGHWAY, RACETRACK], out, progress=False)
    assert [c["status"] for c in record["cells"]] == ["done", "done"]
    board = json.loads((out / "leaderboard.json").read_text())
    assert [row["task"] for row in board["rows"]] == [HIGHWAY.id, RACETRACK.id]
    assert board["rows"][0]["spec_hash"] == HIGHWAY.spec_hash()
    assert {m["method"] for m in board["rows"][0]["methods"]} == {"causal-bc", "naive-bc"}
    assert board["rows"][0]["random"] is not None and board["rows"][0]["seeds"] == 5
    assert (out / "leaderboard.png").stat().st_size > 5_000
    markdown = (out / "leaderboard.md").read_text()

    # an interrupted task: its results.json never landed; the same command completes only it
    (out / "tasks" / RACETRACK.folder_name() / "results.json").unlink()
    stamp = (out / "tasks" / HIGHWAY.folder_name() / "results.json").stat().st_mtime_ns
    again = run_benchmark([HIGHWAY, RACETRACK], out, progress=False)
    assert [c["status"] for c in again["cells"]] == ["skipped", "done"]
    assert (out / "tasks" / HIGHWAY.folder_name() / "results.json").stat().st_mtime_ns == stamp
    assert json.loads((out / "leaderboard.json").read_text()) == board
    assert (out / "leaderboard.md").read_text() == markdown

    # one task again, alone: the folder's record keeps both tasks (a board accumulates rows).
    # These tiny tasks are not in the registry, so the one this run does not name cannot be
    # checked against its spec: it is listed as missing rather than rendered unchecked (a
    # registered task keeps its row)
    alone = run_benchmark([RACETRACK], out, progress=False)
    assert [c["status"] for c in alone["cells"]] == ["skipped"]
    assert [t["id"] for t in json.loads((out / "benchmark.json").read_text())["tasks"]] == [
        HIGHWAY.id,
        RACETRACK.id,
    ]
    assert json.loads((out / "leaderboard.json").read_text())["rows"] == board["rows"][1:]
    assert "highway/tiny-h3-v1 (not a registered task" in (out / "leaderboard.md").read_text()

    # another spec under the same id: refused without force, never silently overwritten
    changed = dataclasses.replace(HIGHWAY, episodes=9)
    refused = run_benchmark([changed], out, progress=False)
    assert refused["cells"][0]["status"] == "failed"
    assert "force" in refused["cells"][0]["error"]
    forced = run_benchmark([changed], out, force=True, progress=False)
    assert forced["cells"][0]["status"] == "done"
    assert [row["task"] for row in json.loads((out / "leaderboard.json").read_text())["rows"]] == [
        HIGHWAY.id
    ]
    assert "racetrack/tiny-h3-v1 (not a registered task" in (out / "leaderboard.md").read_text()


def test_a_folder_the_benchmark_did_not_write_is_refused(tmp_path):
    pytest.importorskip("ray")
    (tmp_path / "thesis.tex").write_text("mine")
    with pytest.raises(RunConflictError, match="not empty"):
        run_benchmark([HIGHWAY], tmp_path, progress=False)
    assert (tmp_path / "thesis.tex").read_text() == "mine"


def test_bad_methods_are_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match="unknown method 'causal-bcc'"):
        run_benchmark([HIGHWAY], tmp_path / "b", methods=["causal-bcc", "naive-bc"])
    with pytest.raises(ValueError, match="named twice"):
        run_benchmark([HIGHWAY], tmp_path / "b", methods=["causal-bc", "causal-bc"])
    assert not (tmp_path / "b").exists()


def test_report_needs_a_benchmark_folder(tmp_path):
    with pytest.raises(ValueError, match="holds no benchmark.json"):
        report_folder(tmp_path)


def test_rows_follow_the_registry_whatever_order_the_record_holds(tmp_path):
    from cil_torchrl.benchmark import get_task
    from cil_torchrl.benchmark.run import write_report
    from tests.benchmark.test_leaderboard import _results

    ids = ["lunar-lander-continuous/confounded-h300-v1", "highway/confounded-h20-v1"]
    tasks = [get_task(task_id) for task_id in ids]  # a superseded task first, a core task last
    record = {
        "tasks": [{"id": t.id, "spec_hash": t.spec_hash()} for t in tasks],
        "cells": [
            {"name": t.folder_name(), "results": _results(t, [90.0] * 5, [80.0] * 5)} for t in tasks
        ],
    }
    write_report(tmp_path, record)
    rows = json.loads((tmp_path / "leaderboard.json").read_text())["rows"]
    assert [row["task"] for row in rows] == ids[::-1]


def test_report_on_a_base_keeps_its_other_rows_and_replaces_the_rerun_ones(tmp_path):
    from cil_torchrl.benchmark import get_task
    from cil_torchrl.benchmark.leaderboard import build_leaderboard, build_row
    from cil_torchrl.benchmark.registry import SUPERSEDED
    from cil_torchrl.benchmark.run import write_report
    from tests.benchmark.test_leaderboard import _results

    highway, mdp, v2 = (
        get_task(t)
        for t in (
            "highway/confounded-h20-v1",
            "highway-mdp/confounded-h100-v1",
            "lunar-lander-continuous/confounded-h300-v2",
        )
    )
    old_v2 = build_row(v2, _results(v2, [90.0] * 5, [80.0] * 5))
    old_v2["check"] = old_v2["check"].split(";")[0]  # built before a later version replaced it
    stale = {**build_row(mdp, _results(mdp, [90.0] * 5, [80.0] * 5)), "spec_hash": "0" * 64}
    base = build_leaderboard(
        [build_row(highway, _results(highway, [70.0] * 5, [60.0] * 5)), stale, old_v2]
    )
    new = _results(highway, [95.0, 96, 97, 98, 99], [80.0] * 5)
    record = {
        "tasks": [{"id": t.id, "spec_hash": t.spec_hash()} for t in (highway, v2)],
        "cells": [  # -v2 re-run, but failed: its base row stands in, and the report says so
            {"name": highway.folder_name(), "results": new},
            {"name": v2.folder_name(), "status": "failed"},
        ],
    }
    write_report(tmp_path, record, base=base)
    rows = json.loads((tmp_path / "leaderboard.json").read_text())["rows"]
    assert [row["task"] for row in rows] == [highway.id, v2.id]  # registry order
    assert rows[0] == build_row(highway, new)  # the re-run row, not the base's
    assert rows[1]["check"].endswith("; superseded by " + SUPERSEDED[v2.id])
    markdown = (tmp_path / "leaderboard.md").read_text()
    assert f"{mdp.id} (a --base row of another spec" in markdown
    assert f"{v2.id} (failed), its --base row shown" in markdown


def test_report_base_is_checked_before_anything_is_written(tmp_path, capsys):
    from cil_torchrl.cli import main

    out = tmp_path / "bench"
    out.mkdir()
    (out / "benchmark.json").write_text(json.dumps({"tasks": [], "cells": []}))
    (tmp_path / "bad.json").write_text("{not json")
    cases = [(tmp_path / "none.json", "no such file"), (tmp_path / "bad.json", "not JSON")]
    for base, message in cases:
        assert main(["benchmark", "report", "--out", str(out), "--base", str(base)]) == 2
        assert message in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["benchmark.json"]
