"""Session settings shared by the tests (``tests/``) and the package's ``>>>`` examples.

The suite collects both (``testpaths`` and ``--doctest-modules`` in ``pyproject.toml``);
``tests/test_doctests.py`` checks that every docstring with an example is collected.
"""

from __future__ import annotations

import os

import pytest
import torch
from _pytest.doctest import DoctestItem

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
os.environ.setdefault("RL_WARNINGS", "0")
os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

# pytest-xdist runs one worker per core: one torch thread each (tiny ops slow down ~20x when
# two workers' thread pools fight over two cores).
torch.set_num_threads(1)

#: examples that run an experiment, a certificate or an on-policy training loop: marked slow
#: (``-m "not slow"`` skips them; the default suite runs them)
SLOW_DOCTESTS = frozenset(
    {
        "cil_torchrl.baselines.common.BaselineResult",
        "cil_torchrl.baselines.gail.train_gail",
        "cil_torchrl.baselines.ppo.train_ppo_reward",
        "cil_torchrl.evaluation.certificate.certify",
        "cil_torchrl.pipeline.experiment.run_experiment",
        "cil_torchrl.pipeline.mnist.run_mnist_experiment",
    }
)

#: the names of the examples this session collected (read by ``tests/test_doctests.py``)
COLLECTED_DOCTESTS = pytest.StashKey[list]()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    doctests = [item for item in items if isinstance(item, DoctestItem)]
    config.stash[COLLECTED_DOCTESTS] = [item.name for item in doctests]
    for item in doctests:
        if item.name in SLOW_DOCTESTS:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(autouse=True)
def _restore_environ(request: pytest.FixtureRequest):
    """An example may set environment variables (``MINARI_DATASETS_PATH``); undo it after."""
    if not isinstance(request.node, DoctestItem):
        yield
        return
    saved = dict(os.environ)
    yield
    os.environ.clear()
    os.environ.update(saved)
