"""Small env settings shared by the interop tests (torch traffic, short horizons)."""

from __future__ import annotations

import pytest

#: gymnasium id -> constructor arguments that keep each env fast (on top of the id's regime)
FAST_KWARGS = {
    "cil_torchrl/SingleStepHighway-v0": {},
    "cil_torchrl/Highway-v0": {"horizon": 3},
    "cil_torchrl/HighwayMDP-v0": {"horizon": 3},
    "cil_torchrl/Racetrack-v0": {"horizon": 3},
    "cil_torchrl/LunarLander-v0": {"horizon": 4},
    "cil_torchrl/LunarLanderContinuous-v0": {"horizon": 4},
    "cil_torchrl/CopycatHighway-v0": {"horizon": 3},
    "cil_torchrl/Merge-v0": {"horizon": 3},
    "cil_torchrl/Roundabout-v0": {"horizon": 3},
    # the paper's SCM, on the torch traffic backend to keep it fast
    "cil_torchrl/SingleStepHighway-paper-v0": {"backend": "torch"},
    "cil_torchrl/Highway-paper-v0": {"horizon": 3, "backend": "torch"},
    "cil_torchrl/HighwayMDP-paper-v0": {"horizon": 3, "backend": "torch"},
    "cil_torchrl/Racetrack-paper-v0": {"horizon": 3},
}

#: the ids whose regime has no π-backdoor set (their causal view is refused)
NOT_IMITABLE = (
    "cil_torchrl/MNISTDigits-v0",
    "cil_torchrl/Highway-paper-v0",
    "cil_torchrl/HighwayMDP-paper-v0",
)


@pytest.fixture
def env_kwargs(mnist_root):
    """``gym_id -> kwargs`` for every registered env (MNIST reads the shipped t10k files)."""
    return {**FAST_KWARGS, "cil_torchrl/MNISTDigits-v0": {"root": str(mnist_root)}}
