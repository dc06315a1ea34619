"""Small env settings shared by the interop tests (torch traffic, short horizons)."""

from __future__ import annotations

import pytest

#: gymnasium id -> constructor arguments that keep each env fast and π-backdoor imitable
FAST_KWARGS = {
    "cil_torchrl/SingleStepHighway-v0": {"backend": "torch"},
    "cil_torchrl/Highway-v0": {"horizon": 3, "backend": "torch", "brake_light": "exogenous"},
    "cil_torchrl/HighwayMDP-v0": {"horizon": 3, "backend": "torch", "brake_light": "exogenous"},
    "cil_torchrl/Racetrack-v0": {"horizon": 3},
    "cil_torchrl/LunarLander-v0": {"horizon": 4},
    "cil_torchrl/LunarLanderContinuous-v0": {"horizon": 4},
    "cil_torchrl/CopycatHighway-v0": {"horizon": 3},
    "cil_torchrl/Merge-v0": {"horizon": 3},
    "cil_torchrl/Roundabout-v0": {"horizon": 3},
}


@pytest.fixture
def env_kwargs(mnist_root):
    """``gym_id -> kwargs`` for every registered env (MNIST reads the shipped t10k files)."""
    return {**FAST_KWARGS, "cil_torchrl/MNISTDigits-v0": {"root": str(mnist_root)}}
