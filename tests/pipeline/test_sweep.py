"""Sweeps: the grid, cells on a local Ray cluster (resume, per-cell failures), merged outputs."""

from __future__ import annotations

import json
import sys

import pytest

from cil_torchrl.cli import main
from cil_torchrl.pipeline.sweep import SweepGrid, run_sweep

TINY = {
    "episodes": 8,
    "eval_episodes": 8,
    "seeds": [0, 1],
    "num_envs": 8,
    "epochs": 1,
    "logger": "none",
}


# ---------------------------------------------------------------------------- the grid
def test_cells_span_the_axes_and_fog_only_where_an_env_has_it():
    grid = SweepGrid(
        envs=["highway", "single-step-highway"],
        strengths=[0.0, 1.0],
        fogs=["per_step", "markov"],
        horizons=[3],
        options={"brake_light": "exogenous", **TINY},
    )
    names = [cell.name for cell in grid.cells("out")]
    assert names == [
        "highway-fog_per_step-h3-s0",
        "highway-fog_per_step-h3-s1",
        "highway-fog_markov-h3-s0",
        "highway-fog_markov-h3-s1",
        "single-step-highway-h3-s0",
        "single-step-highway-h3-s1",
    ]
    highway, single = grid.cells("out")[2].config, grid.cells("out")[4].config
    assert (
        highway.env_kwargs == {"brake_light": "exogenous", "fog": "markov"} and highway.horizon == 3
    )
    assert (
        "brake_light" not in single.env_kwargs and "fog" not in single.env_kwargs
    )  # arguments it does not take
    assert highway.seeds == (0, 1) and highway.episodes == 8 and not highway.progress
    assert str(highway.out) == "out/cells/highway-fog_markov-h3-s0"


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"envs": ["mnist"]}, "surrogate"),
        ({"envs": ["nope"]}, "unknown environment"),
        ({"envs": ["highway"], "strengths": [0.5, 0.5]}, "repeats"),
        ({"envs": ["highway"], "options": {"strength": 0.5}}, "set by the grid"),
        ({"envs": ["highway"], "options": {"colour": "red"}}, "unknown sweep options"),
    ],
)
def test_bad_grids_are_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        SweepGrid(**bad)


@pytest.mark.parametrize(
    "suffix, text",
    [
        (
            ".yaml",
            "envs: [highway, racetrack]\nstrengths: [0.0, 0.5]\nseeds: [0, 1, 2]\nepisodes: 16\n",
        ),
        (
            ".toml",
            'envs = ["highway", "racetrack"]\nstrengths = [0.0, 0.5]\nseeds = [0, 1, 2]\nepisodes '
            "= 16\n",
        ),
    ],
)
def test_grid_files(tmp_path, suffix, text):
    path = tmp_path / f"grid{suffix}"
    path.write_text(text)
    grid = SweepGrid.from_file(path, overrides={"episodes": 32})
    assert grid.envs == ("highway", "racetrack") and grid.strengths == (0.0, 0.5)
    assert grid.options == {"seeds": [0, 1, 2], "episodes": 32}
    assert len(grid.cells(tmp_path)) == 4


def test_without_ray_the_command_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    code = main(
        [
            "sweep",
            "--envs",
            "highway",
            "--horizon",
            "2",
            "--out",
            str(tmp_path / "s"),
            "--no-progress",
        ]
    )
    assert code == 2
    assert "pip install 'cil-torchrl[ray]'" in capsys.readouterr().err


# ---------------------------------------------------------------------------- on Ray
@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


@pytest.mark.slow  # ~50 s on two shared cores: Ray's start and two cells, twice
def test_sweep_on_a_local_cluster_resumes_and_reports_failures(tmp_path, ray_cluster):
    # the physical brake light makes highway not π-backdoor imitable: that cell fails, the other
    # runs
    grid = SweepGrid(
        envs=["highway", "racetrack"],
        strengths=[0.5],
        horizons=[3],
        options={"brake_light": "physical", **TINY},
    )
    out = tmp_path / "sweep"
    record = run_sweep(grid, out, progress=False)
    status = {cell["name"]: cell["status"] for cell in record["cells"]}
    assert status == {"highway-h3-s0.5": "failed", "racetrack-h3-s0.5": "done"}
    failed = record["cells"][0]
    assert "not imitable" in failed["error"] and "results" not in failed
    done = record["cells"][1]
    results_file = out / "cells" / "racetrack-h3-s0.5" / "results.json"
    assert done["results"] == json.loads(results_file.read_text())
    assert done["config_hash"] == done["results"]["config_hash"]
    on_disk = json.loads((out / "sweep.json").read_text())
    assert (
        on_disk["engine"]["name"] == "ray"
        and on_disk["engine"]["ray_version"] == ray_cluster.__version__
    )
    assert on_disk["engine"]["address"] == "local" and on_disk["engine"]["cluster_cpus"] == 2
    assert on_disk["cells"][1]["results"]["gap"] == done["results"]["gap"]
    summary = (out / "summary.md").read_text()
    assert "racetrack-h3-s0.5 | done" in summary and "failed: ValueError" in summary
    plots = list(
        out.glob("gap_vs_strength_racetrack_*H3.png")
    )  # the key names the cell's preset (paper)
    assert len(plots) == 1 and plots[0].stat().st_size > 5_000
    stamp = results_file.stat().st_mtime_ns
    again = run_sweep(grid, out, progress=False)
    assert [cell["status"] for cell in again["cells"]] == ["failed", "skipped"]
    assert results_file.stat().st_mtime_ns == stamp  # the finished cell was not recomputed
    assert again["cells"][1]["results"] == done["results"]


def test_the_documented_grid_file_is_a_valid_grid(tmp_path):
    """docs/sweeps.md's example YAML reads as the grid the page describes."""
    import re
    from pathlib import Path

    page = Path(__file__).resolve().parents[2] / "docs" / "sweeps.md"
    (block,) = re.findall(r"```yaml\n(.*?)```", page.read_text(), flags=re.S)
    (tmp_path / "sweep.yaml").write_text(block)
    grid = SweepGrid.from_file(tmp_path / "sweep.yaml", overrides={"episodes": 100})
    cells = grid.cells(tmp_path / "out")
    assert len(cells) == 2 * 2 * 3  # envs x fogs x strengths, one horizon
    assert cells[0].name == "highway-fog_per_step-h20-s0"
    config = cells[0].config
    assert config.episodes == 100 and config.seeds == (0, 1, 2, 3, 4) and config.horizon == 20
    assert config.methods == ("causal-bc", "naive-bc") and config.logger == "wandb"


# ---------------------------------------------------------------------------- guard rails
def test_an_unreachable_address_fails_fast_before_out_is_touched(tmp_path, capsys):
    import time

    out = tmp_path / "sweep"
    argv = ["sweep", "--envs", "highway", "--address", "127.0.0.1:1", "--out", str(out)]
    start = time.monotonic()
    assert main([*argv, "--no-progress", "--horizon", "3"]) == 2
    assert time.monotonic() - start < 30  # it hung for > 300 s before
    assert "no Ray cluster answers at 127.0.0.1:1" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow  # Ray's start on two shared cores
def test_impossible_cpus_per_cell_are_refused_before_out_is_claimed(tmp_path, ray_cluster):
    grid = SweepGrid(envs=["highway"], horizons=[3], options=TINY)
    with pytest.raises(ValueError, match="more than the cluster's 2 CPUs: no cell could ever"):
        run_sweep(grid, tmp_path / "sweep", cpus_per_cell=1e12, progress=False)
    assert not (tmp_path / "sweep").exists()


@pytest.mark.slow  # Ray's start on two shared cores
def test_sigterm_marks_the_cells_interrupted_not_running(tmp_path, ray_cluster, monkeypatch):
    import os
    import signal

    from cil_torchrl._signals import Terminated

    real_wait = ray_cluster.wait

    def killed_while_waiting(*args, **kwargs):
        if kwargs.get("timeout") is None:  # the sweep's wait for a cell, not the cancel's
            os.kill(os.getpid(), signal.SIGTERM)
        return real_wait(*args, **kwargs)

    monkeypatch.setattr(ray_cluster, "wait", killed_while_waiting)
    grid = SweepGrid(envs=["highway"], strengths=[0.0, 1.0], horizons=[3], options=TINY)
    out = tmp_path / "sweep"
    with pytest.raises(Terminated, match=r"running cell\(s\) cancelled, 0 of 2 complete"):
        run_sweep(grid, out, max_concurrent=1, progress=False)
    statuses = [cell["status"] for cell in json.loads((out / "sweep.json").read_text())["cells"]]
    assert statuses == ["interrupted", "interrupted"]
    from cil_torchrl._signals import sigterm_received

    assert sigterm_received()  # what the command line reads for its exit status 143
