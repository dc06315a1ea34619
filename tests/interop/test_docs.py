"""The Python examples of docs/interop.md run as written (the SB3-free policy loop included)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "interop.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_page_has_examples():
    assert len(BLOCKS) >= 4


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_example_runs(index, tmp_path, monkeypatch, capsys):
    code = BLOCKS[index]
    if "minari" in code and importlib.util.find_spec("h5py") is None:
        pytest.skip("Minari's HDF5 storage needs h5py (the minari[hdf5] extra)")
    if "stable_baselines3" in code:
        pytest.importorskip("stable_baselines3")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    exec(compile(code, f"{DOC.name}[{index}]", "exec"), {"__name__": f"docs_example_{index}"})
    if "imitator return" in code:
        assert "imitator return" in capsys.readouterr().out
