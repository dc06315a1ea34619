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
#: ``shared/`` lies beside the repository (development machines and CI alike).
SHARED = Path(os.environ.get("CIL_SHARED_DIR", REPO_ROOT.parent / "shared"))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The project's shared folder (docs, MNIST t10k, π-backdoor cases)."""
    if not SHARED.is_dir():
        pytest.fail(f"shared folder not found at {SHARED}; set CIL_SHARED_DIR")
    return SHARED


@pytest.fixture(scope="session")
def mnist_root(shared_dir: Path) -> Path:
    """Folder holding the real MNIST t10k IDX files (gzip)."""
    return shared_dir / "data" / "mnist"


@pytest.fixture(scope="session")
def pi_backdoor_cases_path(shared_dir: Path) -> Path:
    """The machine-readable π-backdoor test cases."""
    return shared_dir / "data" / "pi_backdoor_cases.json"
