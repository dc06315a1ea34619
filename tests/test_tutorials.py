"""The tutorials of the documentation site run as written (docs/tutorials/*.md, doctest format).

Each tutorial's ``>>>`` blocks are executed in order in one namespace, so a tutorial that drifts
from the code fails the suite instead of misleading its reader.
"""

from __future__ import annotations

import doctest
from pathlib import Path

import pytest

TUTORIALS = sorted((Path(__file__).resolve().parents[1] / "docs" / "tutorials").glob("*.md"))


def test_there_are_tutorials():
    assert {path.stem for path in TUTORIALS} >= {"quickstart", "own_diagram", "bounds"}


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda path: path.stem)
def test_tutorial_runs_as_written(path: Path):
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testfile(str(path), module_relative=False, optionflags=flags, verbose=False)
    assert result.attempted > 0, f"{path.name} has no >>> examples"
    failed = f"{result.failed} of {result.attempted} examples of {path.name} failed (output above)"
    assert result.failed == 0, failed
