"""Shared fixtures and environment settings for the test suite."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

# pytest-xdist runs one worker per core: one torch thread each (tiny ops slow down ~20x when
# two workers' thread pools fight over two cores).
torch.set_num_threads(1)

REPO_ROOT = Path(__file__).resolve().parents[1]
#: the repository's own test data (``tests/data/README.md``): MNIST t10k, the π-backdoor cases
DATA = Path(__file__).resolve().parent / "data"
MNIST_ROOT = DATA / "mnist"
PI_BACKDOOR_CASES = DATA / "pi_backdoor_cases.json"


@pytest.fixture(scope="session")
def mnist_root() -> Path:
    """Folder holding the real MNIST t10k IDX files (gzip)."""
    return MNIST_ROOT


@pytest.fixture(scope="session")
def pi_backdoor_cases_path() -> Path:
    """The machine-readable π-backdoor test cases of ``docs/pi-backdoor.md`` §6."""
    return PI_BACKDOOR_CASES
