"""Shared fixtures of the test suite."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

# the environment settings (headless SDL, offline wandb, one torch thread) are in the root
# conftest.py, shared with the package's examples
REPO_ROOT = Path(__file__).resolve().parents[1]
#: the repository's own test data (``tests/data/README.md``): MNIST t10k, the π-backdoor cases
DATA = Path(__file__).resolve().parent / "data"
MNIST_ROOT = DATA / "mnist"
PI_BACKDOOR_CASES = DATA / "pi_backdoor_cases.json"


def load_script(relative: str | Path) -> ModuleType:
    """A fresh import of the repository's script ``relative`` (``benchmarks/``, ``experiments/``,
    ``scripts/``: folders that are no packages), registered under its file's stem so that its
    dataclasses and pickles resolve."""
    path = REPO_ROOT / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = sys.modules[path.stem] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def mnist_root() -> Path:
    """Folder holding the real MNIST t10k IDX files (gzip)."""
    return MNIST_ROOT


@pytest.fixture(scope="session")
def pi_backdoor_cases_path() -> Path:
    """The machine-readable π-backdoor test cases of ``docs/pi-backdoor.md`` §6."""
    return PI_BACKDOOR_CASES
