"""The ``>>>`` examples of the pipeline's run-folder and sweep modules run and give the documented output."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["runs", "sweep"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f"cil_torchrl.pipeline.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{module.__name__} has no examples"
    assert result.failed == 0
