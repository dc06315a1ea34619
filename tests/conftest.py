"""Shared fixtures of the test suite."""

from __future__ import annotations

from pathlib import Path

import pytest

# the environment settings (headless SDL, offline wandb, one torch thread) are in the root
# conftest.py, shared with the package's examples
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
