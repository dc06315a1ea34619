"""pool_seeds: runs over disjoint seeds give what one run over all of them reports."""

from __future__ import annotations

import pytest
import torch

from cil_torchrl.evaluation import aggregate_returns, paired_gap, pool_seeds

SEEDS = [0, 1, 2, 3, 4, 5, 6]


def _returns(seed: int, offset: float) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return offset + 3.0 * torch.randn(40, generator=g, dtype=torch.float64)


def _run(seeds: list[int], **config) -> dict:
    """A results dict as the pipeline writes it, from per-episode returns of each seed."""
    rows = {
        name: [_returns(10 * s + i, offset) for s in seeds]
        for i, (name, offset) in enumerate((("expert", 60.0), ("causal", 58.0), ("naive", 52.0)))
    }
    out = {
        name: aggregate_returns(r, over="episodes" if name == "expert" else "seeds")
        for name, r in rows.items()
    }
    gap = paired_gap(*([r.mean().item() for r in rows[v]] for v in ("causal", "naive")))
    base = {"env": "racetrack", "episodes": 40, "seeds": seeds, "out": f"/runs/{seeds[0]}"}
    return {"seeds": seeds, "config": {**base, **config}, "gap": gap, **out}


def test_pooled_halves_equal_one_run_over_all_seeds():
    whole = _run(SEEDS)
    pooled = pool_seeds([_run(SEEDS[:3], workers=1), _run(SEEDS[3:], workers=2)])
    assert pooled["seeds"] == SEEDS and pooled["n_seeds"] == 7
    for name in ("expert", "causal", "naive"):
        assert pooled[name]["per_seed"] == pytest.approx(whole[name]["per_seed"], abs=1e-12)
        assert pooled[name]["mean"] == pytest.approx(whole[name]["mean_return"], abs=1e-9)
        assert pooled[name]["ci"] == pytest.approx(whole[name]["ci95"], abs=1e-9)
    # the expert's interval is over its 280 episodes, the imitators' over the 7 seeds
    assert pooled["expert"]["n"] == 280 and pooled["causal"]["n"] == 7
    assert pooled["expert"]["std"] == pytest.approx(whole["expert"]["std"], abs=1e-9)
    assert pooled["gap"]["per_seed"] == pytest.approx(whole["gap"]["per_seed"], abs=1e-9)
    assert pooled["gap"]["ci"] == pytest.approx(whole["gap"]["ci95"], abs=1e-9)
    share = pooled["share_of_expert"]["causal"]
    causal, expert = whole["causal"]["per_seed"], whole["expert"]["per_seed"]
    expected = [c / e for c, e in zip(causal, expert, strict=True)]
    assert share["per_seed"] == pytest.approx(expected)
    assert share["ci"][0] < share["mean"] < share["ci"][1]


def test_a_stricter_confidence_widens_every_interval():
    runs = [_run(SEEDS[:3]), _run(SEEDS[3:])]
    loose, strict = pool_seeds(runs), pool_seeds(runs, confidence=0.975)
    assert strict["confidence"] == 0.975
    for name in ("expert", "causal", "naive", "gap"):
        assert strict[name]["mean"] == loose[name]["mean"]
        assert strict[name]["ci"][0] < loose[name]["ci"][0]
        assert strict[name]["ci"][1] > loose[name]["ci"][1]


@pytest.mark.parametrize(
    "runs,match",
    [
        (lambda: [_run([0, 1])], "at least 2 results"),
        (lambda: [_run([0, 1]), _run([1, 2])], r"repeats seeds \[1\]"),
        (lambda: [_run([0]), _run([1], episodes=80)], r"other settings .*\['episodes'\]"),
        (lambda: [_run([0]), _no_config([1])], "no config"),
    ],
)
def test_runs_that_cannot_be_pooled_are_refused(runs, match):
    with pytest.raises(ValueError, match=match):
        pool_seeds(runs())


def _no_config(seeds: list[int]) -> dict:
    run = _run(seeds)
    del run["config"]
    return run


def test_missing_per_seed_returns_and_bad_confidence_are_refused():
    broken = _run([2, 3])
    broken["naive"]["per_seed"] = broken["naive"]["per_seed"][:1]
    with pytest.raises(ValueError, match="naive has no per-seed return for every seed"):
        pool_seeds([_run([0, 1]), broken])
    with pytest.raises(ValueError, match="confidence"):
        pool_seeds([_run([0]), _run([1])], confidence=1.0)


def test_the_script_pools_two_result_folders_and_refuses_a_repeat(tmp_path):
    """experiments/diagnostics/pool_seeds.py on a committed run (seeds 0-2 of the methods study)
    and a copy relabelled to seeds 3-5."""
    import json
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    source = repo / "experiments" / "results" / "methods" / "highway"
    first, second = tmp_path / "a", tmp_path / "b"
    shutil.copytree(source, first)
    results = json.loads((source / "results.json").read_text())
    results["seeds"] = results["config"]["seeds"] = [3, 4, 5]
    results["eval_seeds"] = [s + 1_000_000 for s in results["seeds"]]
    second.mkdir()
    (second / "results.json").write_text(json.dumps(results))
    script = [sys.executable, str(repo / "experiments" / "diagnostics" / "pool_seeds.py")]
    out = tmp_path / "pooled"
    done = subprocess.run(
        [*script, str(first), str(second), "--looks", "2", "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    pooled = json.loads((out / "pooled.json").read_text())
    assert pooled["95"]["seeds"] == [0, 1, 2, 3, 4, 5]
    # the pipeline's gap is taken in float32, the pooled one in float64 from the per-seed means
    gaps = results["gap"]["per_seed"]
    assert pooled["95"]["gap"]["per_seed"] == pytest.approx(gaps + gaps, abs=1e-4)
    assert pooled["95"]["gap"]["mean"] == pytest.approx(results["gap"]["mean"], abs=1e-4)
    assert pooled["bonferroni_2_looks"]["confidence"] == 0.975
    assert pooled["command"].startswith("python experiments/diagnostics/pool_seeds.py")
    assert "6 seeds" in done.stdout
    again = subprocess.run(
        [*script, str(first), str(first), "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
    )
    assert again.returncode == 2 and "repeats seeds [0, 1, 2]" in again.stderr
    assert not (tmp_path / "x").exists()
