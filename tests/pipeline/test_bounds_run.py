"""``cil-torchrl bounds``: the XOR bandit's verdict, a tiny highway run, and refused inputs."""

from __future__ import annotations

import json

import pytest
import torch

from cil_torchrl.cli import main
from cil_torchrl.envs import HighwayEnv, HighwayMDPEnv
from cil_torchrl.pipeline import collect_episodes
from cil_torchrl.pipeline.bounds import BoundsConfig, run_bounds


def test_xor_bandit_through_the_cli(tmp_path, capsys):
    out = tmp_path / "xor"
    argv = ["bounds", "xor-bandit", "--episodes", "400", "--seeds", "5", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    record = json.loads((out / "bounds.json").read_text())
    assert {r["certificate"]["verdict"] for r in record["runs"]} == {"cannot guarantee"}
    assert record["summary"]["true_gamma"] == "inf"  # Γ = ∞ is written as a string
    assert record["summary"]["robust-bc"]["truth"]["mean"] == pytest.approx(0.5)
    assert record["summary"]["expert"]["truth"]["mean"] == 1.0
    # the exact natural bounds of every policy are [1/2, 1]; the estimates sit within noise
    for name in ("naive-bc", "robust-bc", "random"):
        lo, hi = record["summary"][name]["dp"]["inf"]
        assert lo == pytest.approx(0.5, abs=0.05) and hi == pytest.approx(1.0)
        assert record["summary"][name]["trajectory_covered_2se"] == 5
    assert (out / "bounds.png").stat().st_size > 0
    assert "cannot guarantee" in (out / "summary.md").read_text()
    # a second run does not overwrite the first without --force
    before = (out / "bounds.json").read_text()
    assert main([*argv, "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert (out / "bounds.json").read_text() == before


@pytest.mark.parametrize(
    "argv",
    [
        ["bounds", "xor-bandit", "--gammas", "0.5,2"],
        ["bounds", "nowhere"],
        ["bounds", "highway", "--gammas", ","],
    ],
)
def test_bad_arguments_are_refused_by_the_parser(argv, tmp_path):
    with pytest.raises(SystemExit) as err:
        main([*argv, "--out", str(tmp_path / "x")])
    assert err.value.code == 2
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"env": "xor-bandit", "horizon": 3}, "one decision"),
        ({"episodes": 0}, "episodes must be"),
        ({"seeds": (1, 1)}, "seeds must be distinct"),
        ({"robust_gamma": 0.9}, "gamma must be"),
        ({"confidence": 1.0}, "confidence must be"),
        ({"bootstrap": 1}, "bootstrap must be 0"),
    ],
)
def test_bad_configs_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BoundsConfig(**kwargs)


def test_tiny_highway_run_covers_and_is_monotone():
    config = BoundsConfig(env="highway", horizon=3, episodes=64, eval_episodes=32, seeds=(0, 1))
    record = run_bounds(config, log=None)
    assert not record["identification"]["imitable"]  # the physical brake light
    assert record["causal-bc"].startswith("does not exist")
    assert record["summary"]["true_gamma"] == "inf"  # a deterministic expert reading I
    for run in record["runs"]:
        for name in ("naive-bc", "robust-bc", "random"):
            entry = run["policies"][name]
            slack = 2 * (max(entry["trajectory_se"]) + entry["truth_se"])
            lo, hi = entry["trajectory"]
            assert lo - slack <= entry["truth"] <= hi + slack
            lows = [entry["dp"][g][0] for g in record["gammas"]]
            highs = [entry["dp"][g][1] for g in record["gammas"]]
            assert lows == sorted(lows, reverse=True) and highs == sorted(highs)
            assert 3 * -20 <= lows[-1] <= highs[-1] <= 3 * 40
            # the finite-sample intervals contain the plug-in bounds at every Γ
            ci_lo, ci_hi = entry["trajectory_ci"]
            assert ci_lo <= lo and hi <= ci_hi
            for g in record["gammas"]:
                assert entry["dp_ci"][g][0] <= entry["dp"][g][0]
                assert entry["dp"][g][1] <= entry["dp_ci"][g][1]


def test_a_persistent_fog_reaches_the_env(tmp_path):
    out = tmp_path / "fog"
    argv = ["bounds", "highway", "--horizon", "3", "--episodes", "16", "--eval-episodes", "8"]
    argv += ["--seeds", "1", "--fog", "episode", "--bootstrap", "0", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    record = json.loads((out / "bounds.json").read_text())
    assert record["config"]["env_kwargs"] == {"fog": "episode", "brake_light": "physical"}
    assert "dp_ci" not in record["runs"][0]["policies"]["naive-bc"]  # no bootstrap asked


def test_highway_and_highway_mdp_share_their_episodes():
    """Same mechanisms, another diagram: the bounds and the truth of one are the other's."""
    runs = []
    for cls in (HighwayEnv, HighwayMDPEnv):
        env = cls(horizon=4, batch_size=[8], backend="torch", seed=5, brake_light="physical")
        runs.append(collect_episodes(env, env.expert_policy(), 8, progress=False))
    for key in (("observed", "L"), ("observed", "W"), "action", ("next", "reward")):
        assert torch.equal(runs[0][key], runs[1][key])


def test_a_trembling_expert_has_a_finite_true_gamma_and_bounds_at_it(tmp_path):
    """ε = 0.3: Γ* is finite and at most odds(1 - ε + ε/5) / odds(ε/5); the DP bounds at each
    seed's Γ* lie between the grid's neighbours (monotone in Γ)."""
    out = tmp_path / "shaky"
    argv = ["bounds", "highway", "--horizon", "4", "--episodes", "64", "--eval-episodes", "16"]
    argv += ["--seeds", "2", "--expert-noise", "0.3", "--gammas", "1,5,100,inf"]
    assert main([*argv, "--bootstrap", "4", "--no-progress", "--out", str(out)]) == 0
    record = json.loads((out / "bounds.json").read_text())
    assert record["config"]["env_kwargs"]["expert_noise"] == 0.3
    cap = (0.76 / 0.24) / (0.06 / 0.94)
    for run in record["runs"]:
        gamma = float(run["true_gamma"])
        assert 5 < gamma <= cap
        for name in ("naive-bc", "robust-bc", "random"):
            entry = run["policies"][name]
            lo, hi = entry["dp_true_gamma"]
            assert entry["dp"]["100"][0] <= lo <= entry["dp"]["5"][0]
            assert entry["dp"]["5"][1] <= hi <= entry["dp"]["100"][1]
            ci_lo, ci_hi = entry["dp_ci_true_gamma"]
            assert ci_lo <= lo and hi <= ci_hi
    summary = (out / "summary.md").read_text()
    assert "DP at the true Γ" in summary and "= natural" not in summary


def test_a_malformed_record_is_refused_before_anything_is_written(tmp_path):
    from cil_torchrl.pipeline.bounds import write_bounds

    record = run_bounds(BoundsConfig(env="xor-bandit", episodes=50, seeds=(0,)), log=None)
    broken = {**record, "summary": {**record["summary"], "naive-bc": {"dp": "wide"}}}
    with pytest.raises(ValueError, match=r"bounds\['summary'\]\['naive-bc'\]"):
        write_bounds(broken, tmp_path / "out")
    with pytest.raises(ValueError, match="missing 'seeds'"):
        write_bounds({k: v for k, v in record.items() if k != "seeds"}, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert set(write_bounds(record, tmp_path / "out")) == {"bounds", "summary", "plot"}


def test_an_interrupted_write_leaves_nothing_that_looks_finished(tmp_path, monkeypatch):
    from cil_torchrl.evaluation import bounds_plot
    from cil_torchrl.pipeline.bounds import write_bounds

    record = run_bounds(BoundsConfig(env="xor-bandit", episodes=50, seeds=(0,)), log=None)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(bounds_plot, "plot_bounds", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_bounds(record, tmp_path / "out")
    assert not (tmp_path / "out" / "bounds.json").exists()  # the marker of a finished run
