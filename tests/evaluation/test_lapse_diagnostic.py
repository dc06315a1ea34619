"""experiments/diagnostics/diag_racetrack_lapse.py end to end, on a tiny racetrack run with saved
policies."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cil_torchrl.pipeline import ExperimentConfig, run_experiment

SCRIPT = (
    Path(__file__).resolve().parents[2] / "experiments" / "diagnostics" / "diag_racetrack_lapse.py"
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("racetrack")
    config = ExperimentConfig(
        env="racetrack",
        horizon=6,
        episodes=8,
        eval_episodes=8,
        seeds=(0, 1),
        num_envs=8,
        epochs=2,
        window=1,
        distribution="mixture",
        certificate=False,
        save_policies=True,
        logger="none",
        out=out,
        progress=False,
    )
    return out, run_experiment(config)


def _diagnose(run: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), str(run), "--samples", "4", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_the_diagnostic_decomposes_every_policy(tiny_run, tmp_path):
    run, results = tiny_run
    done = _diagnose(run, tmp_path / "diag")
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "diag" / "results.json").read_text())
    assert sorted(report["per_seed"]) == ["0", "1"]
    for i, seed_out in enumerate(report["per_seed"].values()):
        for terms in seed_out["terms"].values():
            total = sum(terms[w][t] for w in ("clear", "fog") for t in terms[w])
            assert total == pytest.approx(terms["return"], abs=1e-6)
        # the saved imitators' replays earn the run's recorded returns (the script checks it too)
        for name in ("causal", "naive"):
            recorded = results[name]["per_seed"][i]
            assert seed_out["terms"][name]["return"] == pytest.approx(recorded, abs=1e-4)
        # clear weather and a dark lamp: the driver is sober, so are the expert and the naive
        # oracle; the causal oracle lapses there at P(D) (estimated)
        for name in ("expert", "oracle_naive"):
            assert seed_out["cells"][name]["clear_dark"]["lapse_rate"] == 0.0
        assert seed_out["oracle_p_lapse"]["naive"]["clear_dark"] == 0.0
        assert 0 < seed_out["oracle_p_lapse"]["causal"]["clear_dark"] < 1
        # at s = 1 the lamp is lit in every foggy step
        assert seed_out["cells"]["expert"]["fog_dark"] == {"share": 0.0}
    gap = report["summary"]["gap_by_term"]["trained"]
    recorded = sum(results["causal"]["per_seed"]) - sum(results["naive"]["per_seed"])
    assert gap["return"] == pytest.approx(recorded / 2, abs=1e-4)
    assert sum(gap[w][t] for w in ("clear", "fog") for t in gap[w]) == pytest.approx(
        gap["return"], abs=1e-6
    )
    assert json.loads((tmp_path / "diag" / "run.json").read_text())["command"].startswith(
        "python experiments/diagnostics/diag_racetrack_lapse.py"
    )


def test_policies_of_another_run_are_refused(tiny_run, tmp_path):
    run, _ = tiny_run
    swapped = tmp_path / "swapped"
    shutil.copytree(run, swapped, ignore=shutil.ignore_patterns("cache"))
    policies = swapped / "policies"  # seed 1's imitators filed as seed 0's
    shutil.rmtree(policies / "seed0")
    shutil.copytree(policies / "seed1", policies / "seed0")
    done = _diagnose(swapped, tmp_path / "diag")
    assert done.returncode != 0
    assert "these are not the run's policies" in done.stderr
    assert not (tmp_path / "diag" / "results.json").exists()


def test_a_run_without_policies_is_refused(tiny_run, tmp_path):
    run, _ = tiny_run
    bare = tmp_path / "bare"
    shutil.copytree(run, bare, ignore=shutil.ignore_patterns("cache", "policies"))
    done = _diagnose(bare, tmp_path / "diag")
    assert done.returncode == 2
    assert "holds no policies/" in done.stderr
