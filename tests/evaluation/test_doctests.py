"""The ``>>>`` examples in the evaluation modules run and give the documented output."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["metrics", "report", "plots", "logging"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f"cil_torchrl.evaluation.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{module.__name__} has no examples"
    assert result.failed == 0
