"""The benchmark and experiment scripts import the package lazily, inside functions, so a renamed
name breaks them only when they run (hours into a run). This check resolves every such import
now."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: every script of the two rooms: benchmarks/, experiments/ and experiments/diagnostics/
SCRIPTS = sorted(
    [
        *REPO.glob("benchmarks/*.py"),
        *REPO.glob("experiments/*.py"),
        *REPO.glob("experiments/*/*.py"),
    ]
)


def _package_imports(path: Path) -> list[tuple[int, str, str]]:
    """``(line, module, name)`` of every ``from cil_torchrl... import name`` in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    return [
        (node.lineno, node.module, alias.name)
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("cil_torchrl")
        for alias in node.names
    ]


def _resolves(module: str, name: str) -> bool:
    """Whether ``from module import name`` works: an attribute, or a submodule of a package."""
    imported = importlib.import_module(module)
    if hasattr(imported, name):
        return True
    return (
        hasattr(imported, "__path__") and importlib.util.find_spec(f"{module}.{name}") is not None
    )


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: str(p.relative_to(REPO)))
def test_every_package_import_of_a_benchmark_resolves(path: Path):
    missing = [
        f"{path.name}:{line}: {module}.{name}"
        for line, module, name in _package_imports(path)
        if not _resolves(module, name)
    ]
    assert not missing, "imports that no longer resolve: " + ", ".join(missing)


def test_the_check_sees_lazy_imports_and_catches_a_removed_name(tmp_path):
    imports = _package_imports(REPO / "experiments" / "diagnostics" / "diag_horizon_gap.py")
    assert ("cil_torchrl.evaluation", "collect_cue_data") in {
        (module, name) for _, module, name in imports
    }
    # the regression this guards against: a key constant renamed under a lazy import
    script = tmp_path / "old.py"
    script.write_text("def main():\n    from cil_torchrl.pipeline.collect import MASK_KEY\n")
    ((_, module, name),) = _package_imports(script)
    assert not _resolves(module, name)
    assert _resolves("cil_torchrl", "pipeline") and _resolves("cil_torchrl.transforms", "VIEW_KEYS")
