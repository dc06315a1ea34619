"""Racetrack's certificate hooks through the bias certificate: oracle imitators and the s = 0
case."""

from __future__ import annotations

import pytest
import torch

from cil_torchrl.envs import RacetrackEnv
from cil_torchrl.evaluation.certificate import OracleImitator, certify


@pytest.mark.parametrize("preset", ["paper", "confounded"])
def test_oracle_handed_the_true_cue_is_the_expert(preset):
    a = RacetrackEnv(horizon=25, batch_size=(4,), seed=8, preset=preset)
    b = RacetrackEnv(horizon=25, batch_size=(4,), seed=8, preset=preset)
    oracle, expert = a.rollout(25, OracleImitator(a, "expert")), b.rollout(25, b.expert_policy())
    assert torch.equal(oracle["action"], oracle["expert_action"])
    assert torch.equal(oracle["next", "reward"], expert["next", "reward"])


def make(preset: str, strength: float, horizon: int, n: int):
    def make_env(seed: int) -> RacetrackEnv:
        return RacetrackEnv(
            horizon=horizon,
            batch_size=(n,),
            seed=seed,
            preset=preset,
            confounding_strength=strength,
        )

    return make_env


def test_strength_zero_certificate_is_zero():
    """At s = 0 the lamp is noise: both oracles draw the cue from (estimates of) the same law."""
    cert = certify(make("confounded", 0.0, 20, 32), episodes=64, eval_episodes=64)
    for name in ("oracle_gap", "first_order"):
        low, high = getattr(cert, name)["ci95"]
        assert low <= 0.0 <= high, (name, getattr(cert, name))
    assert abs(cert.oracle_gap["mean"]) < 0.5


@pytest.mark.slow
def test_oracle_gap_grows_with_strength():
    """Derived: +0.06 s² per step (docs/environments.md); measured over s in {0, 0.5, 1}."""
    gaps = [
        certify(make("confounded", s, 40, 64), episodes=128, eval_episodes=128).oracle_gap
        for s in (0.0, 0.5, 1.0)
    ]
    assert gaps[0]["ci95"][0] <= 0.0 <= gaps[0]["ci95"][1]
    assert gaps[2]["ci95"][0] > 0.0 and gaps[0]["mean"] < gaps[1]["mean"] < gaps[2]["mean"]
