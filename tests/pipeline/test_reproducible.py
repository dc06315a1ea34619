"""An experiment's results are a function of its settings: two runs in one process, with torch's
global generator left in different states between them, write the same ``results.json``."""

from __future__ import annotations

import json

import torch

from cil_torchrl.pipeline import ExperimentConfig, run_experiment


def _results(out) -> dict:
    config = ExperimentConfig(
        env="highway",
        horizon=3,
        episodes=24,
        eval_episodes=16,
        seeds=(0,),
        epochs=1,
        num_envs=8,
        methods=("causal-bc", "naive-bc", "random"),
        certificate=False,
        logger="none",
        out=out,
        progress=False,
    )
    run_experiment(config)
    written = json.loads((out / "results.json").read_text())  # NaN written as null: comparable
    return {k: v for k, v in written.items() if k not in ("config", "wall_time_s")}


def test_two_runs_write_the_same_results_whatever_the_global_generator(tmp_path):
    torch.manual_seed(1)
    first = _results(tmp_path / "a")
    torch.rand(1000)  # another state of torch's global generator
    second = _results(tmp_path / "b")
    # the random policy's actions on the held-out expert steps included: it samples in any mode
    assert first["random"]["confusion"] == second["random"]["confusion"]
    assert first == second
