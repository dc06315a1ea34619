"""docs/architecture.md's layer table is the code's import graph, and no import runs upward
(scripts/architecture.py; there are no exemptions)."""

from __future__ import annotations

from tests.conftest import REPO_ROOT, load_script

architecture = load_script("scripts/architecture.py")


def test_the_document_is_current():
    text = architecture.DOC.read_text()
    assert architecture.render(text, architecture.imports()) == text, (
        "docs/architecture.md is stale: run python scripts/architecture.py --write"
    )


def test_no_upward_imports():
    assert architecture.upward(architecture.imports()) == {}


def test_the_check_catches_an_upward_import():
    graph = {("identify", "envs"): ["cil_torchrl/identify/x"], ("envs", "identify"): ["y"]}
    assert architecture.upward(graph) == {("identify", "envs"): ["cil_torchrl/identify/x"]}
    assert "NOT ALLOWED" in architecture.diagram(graph)


def test_identify_never_imports_torch():
    for path in (REPO_ROOT / "cil_torchrl" / "identify").rglob("*.py"):
        text = path.read_text()
        assert "import torch" not in text and "from torch" not in text, path
