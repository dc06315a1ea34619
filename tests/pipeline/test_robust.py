"""``robust-bc`` through the experiment, and the learner's state read back from a view."""

from __future__ import annotations

import json
import math

import pytest
import torch

from cil_torchrl.bounds import StateSpace
from cil_torchrl.cli import main
from cil_torchrl.envs import HighwayEnv
from cil_torchrl.pipeline import (
    TrainContext,
    TrainSettings,
    collect_episodes,
    get_method,
    learner_steps,
)
from cil_torchrl.transforms import AdjustmentSetTransform


def test_the_view_decodes_to_the_raw_state():
    env = HighwayEnv(horizon=4, batch_size=[8], backend="torch", seed=3)
    episodes = collect_episodes(env, env.expert_policy(), 16, progress=False)
    view = AdjustmentSetTransform.naive(env)
    space = StateSpace.from_env(env)
    steps = learner_steps(view, episodes)
    decoded = space.decode_view(view, steps["observation"], steps["step_count"].squeeze(-1))
    mask = episodes["collector", "mask"]
    assert torch.equal(decoded, space.encode(episodes.select("observed"))[mask])
    assert decoded.unique().numel() > 4


def test_robust_bc_refuses_without_episodes_or_reward_range():
    env = HighwayEnv(horizon=2, backend="torch", seed=0)
    view = AdjustmentSetTransform.naive(env)
    context = TrainContext(view, env.action, env.horizon, lambda: None)
    with pytest.raises(ValueError, match="robust-bc needs the expert's raw episodes"):
        get_method("robust-bc").train(context, None, TrainSettings(), 0)


def test_robust_bc_runs_through_the_experiment_and_records_its_certificate(tmp_path):
    out = tmp_path / "run"
    argv = ["experiment", "highway", "--horizon", "3", "--episodes", "32", "--eval-episodes"]
    argv += ["16", "--seeds", "2", "--epochs", "1", "--backend", "torch", "--logger", "none"]
    argv += ["--methods", "causal-bc,naive-bc,robust-bc", "--no-progress", "--no-certificate"]
    assert main([*argv, "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    robust = results["robust-bc"]
    assert robust["n_seeds"] == 2 and len(robust["budget"]) == 2
    for budget in robust["budget"]:
        cert = budget["certificate"]
        assert cert["gamma"] == "inf"
        assert cert["verdict"] == ("guaranteed" if cert["margin"] >= 0 else "cannot guarantee")
        assert cert["margin"] == pytest.approx(cert["worst_case"] - cert["expert_value"])
        # the expert's value in its own data is a mean of 3-step returns in [-60, 120]
        assert -60 <= cert["expert_value"] <= 120 and math.isfinite(cert["trajectory_lower"])
        # a worst case over three steps of rewards in [-20, 40]
        assert 3 * -20 <= cert["worst_case"] <= 3 * 40


def test_robust_gamma_reaches_the_certificate_and_is_checked(tmp_path, capsys):
    """``--robust-gamma`` is the Γ of robust-bc's fit and certificate; at Γ = 2 the worst case
    can only be as high as or higher than at Γ = ∞ (the uncertainty set shrinks with Γ)."""
    argv = ["experiment", "highway", "--horizon", "3", "--episodes", "32", "--eval-episodes"]
    argv += ["16", "--seeds", "1", "--epochs", "1", "--backend", "torch", "--logger", "none"]
    argv += ["--methods", "causal-bc,naive-bc,robust-bc", "--no-progress", "--no-certificate"]
    certs = {}
    for gamma in ("2", "inf"):
        out = tmp_path / gamma
        assert main([*argv, "--robust-gamma", gamma, "--out", str(out)]) == 0
        results = json.loads((out / "results.json").read_text())
        certs[gamma] = results["robust-bc"]["budget"][0]["certificate"]
    assert certs["2"]["gamma"] == 2.0 and certs["inf"]["gamma"] == "inf"
    assert certs["2"]["expert_value"] == certs["inf"]["expert_value"]  # the same data
    assert certs["2"]["worst_case"] >= certs["inf"]["worst_case"] - 1e-9
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:  # argparse refuses it
        main([*argv, "--robust-gamma", "0.5", "--out", str(tmp_path / "bad")])
    assert exit_info.value.code == 2
    assert "gamma must be a number >= 1" in capsys.readouterr().err
    argv[argv.index("causal-bc,naive-bc,robust-bc")] = "causal-bc,naive-bc"
    assert main([*argv, "--robust-gamma", "2", "--out", str(tmp_path / "bad")]) == 2
    assert "applies to robust-bc only" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()  # refused before any folder is claimed
