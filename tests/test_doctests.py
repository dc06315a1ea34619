"""The suite runs every ``>>>`` example of the package: none can be added and silently skipped."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from conftest import COLLECTED_DOCTESTS, SLOW_DOCTESTS
from tests.conftest import REPO_ROOT

PACKAGE = REPO_ROOT / "cil_torchrl"
_PROMPT = re.compile(r"^\s*>>>", re.M)


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO_ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _documented(body: list[ast.stmt], prefix: str):
    """Dotted names of the functions and classes in ``body`` whose docstring has an example
    (classes recursively, as :class:`doctest.DocTestFinder` walks them)."""
    for node in body:
        if isinstance(node, ast.If | ast.Try):
            blocks = [node.body, node.orelse] + (
                [h.body for h in node.handlers] + [node.finalbody]
                if isinstance(node, ast.Try)
                else []
            )
            for block in blocks:
                yield from _documented(block, prefix)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            name = f"{prefix}.{node.name}"
            if _PROMPT.search(ast.get_docstring(node, clean=False) or ""):
                yield name
            if isinstance(node, ast.ClassDef):
                yield from _documented(node.body, name)


def docstrings_with_examples() -> list[str]:
    """Every docstring of the package holding a ``>>>`` line, as pytest names its doctest."""
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "__main__.py":  # pytest never imports a __main__ for its examples
            assert not _PROMPT.search(path.read_text()), f"{path}: examples pytest cannot collect"
            continue
        tree = ast.parse(path.read_text())
        module = _module_name(path)
        if _PROMPT.search(ast.get_docstring(tree, clean=False) or ""):
            names.append(module)
        names += _documented(tree.body, module)
    return names


def test_the_default_suite_collects_the_package_examples(pytestconfig):
    assert "cil_torchrl" in pytestconfig.getini("testpaths")
    assert pytestconfig.getoption("doctestmodules")


def test_every_docstring_example_is_collected(pytestconfig):
    expected = docstrings_with_examples()
    assert len(expected) == len(set(expected)) > 100
    whole = (pytestconfig.rootpath / arg.split("::")[0] for arg in pytestconfig.args)
    if PACKAGE not in {path.resolve() for path in whole}:
        pytest.skip("this session did not collect the whole package (the default suite does)")
    collected = [n for n in pytestconfig.stash[COLLECTED_DOCTESTS] if n.startswith("cil_torchrl")]
    assert sorted(collected) == sorted(expected)


def test_the_slow_examples_exist():
    assert SLOW_DOCTESTS.issubset(docstrings_with_examples())
