"""The ``>>>`` examples of the interop modules run and give the documented output."""

from __future__ import annotations

import doctest
import importlib
import importlib.util

import pytest

MODULES = ["registration", "gym", "pch", "minari"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name, tmp_path, monkeypatch):
    if name == "minari" and importlib.util.find_spec("h5py") is None:
        pytest.skip("Minari's HDF5 storage needs h5py (the minari[hdf5] extra)")
    monkeypatch.setenv(
        "MINARI_DATASETS_PATH", str(tmp_path)
    )  # the examples set their own; restored after
    module = importlib.import_module(f"cil_torchrl.interop.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{module.__name__} has no examples"
    assert result.failed == 0
