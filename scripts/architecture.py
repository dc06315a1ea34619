"""The package's layer diagram, read from the code: which subpackage imports which.

``docs/architecture.md`` carries the diagram between two markers; this script regenerates it
(``--write``) or checks it (the default, and ``tests/test_architecture.py``). Every import
statement counts, module-level or inside a function (a deferred import is still a dependency).
The layers are ordered bottom to top in :data:`LAYERS`; an import from a lower layer into a
higher one is an *upward* import, and refused: there are no exemptions.

    python scripts/architecture.py           # exit 1 and a diff if the document is stale
    python scripts/architecture.py --write   # rewrite the diagram in docs/architecture.md
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "cil_torchrl"
DOC = ROOT / "docs" / "architecture.md"
BEGIN, END = "<!-- layers:begin (scripts/architecture.py) -->", "<!-- layers:end -->"

#: bottom to top: a layer may import any layer listed before it
LAYERS = (
    "_io",
    "_signals",
    "variables",
    "identify",
    "envs",
    "transforms",
    "data",
    "policies",
    "bounds",
    "baselines",
    "evaluation",
    "pipeline",
    "benchmark",
    "interop",
    "cli",
)
#: what each layer is for, one line
ROLES = {
    "_io": "atomic file primitives (temporary_sibling, atomic_write_text; standard library only)",
    "_signals": "SIGTERM unwinds like Ctrl-C (standard library only)",
    "variables": "Variable: the descriptor of one SCM node (torch specs only)",
    "identify": "causal diagrams -> π-backdoor / surrogate identification (no torch)",
    "envs": "confounded SCM environments as TorchRL EnvBases",
    "transforms": "the learner's view (AdjustmentSetTransform, StepSlotTransform) and ViewKeys",
    "data": "episode collection (collect_episodes, collect_shards, the worker map) and the "
    "ExpertDataset",
    "policies": "imitators (BC, sequence BC, conditional GAN), their losses and fitting",
    "bounds": "partial identification without a π-backdoor set: tabular estimates, natural and "
    "Γ-sensitivity bounds, the worst-case DP, the robust imitator and its certificate",
    "baselines": "TorchRL GAIL / PPO / DAgger in a learner's view",
    "evaluation": "metrics, plots, loggers, the results schema and reports, pooling runs over "
    "disjoint seeds, the certificate",
    "pipeline": "identify -> collect -> train -> evaluate -> report; runs, sweeps on Ray",
    "benchmark": "frozen, versioned tasks and suites; the leaderboard",
    "interop": "gymnasium views, CausalGym's PCH interface, Minari datasets",
    "cli": "one module per cil-torchrl subcommand",
}


def layer_of(module: str) -> str | None:
    """``"cil_torchrl.envs.highway"`` -> ``"envs"`` (``None`` outside the package's layers)."""
    parts = module.split(".")
    if parts[0] != "cil_torchrl" or len(parts) < 2:
        return None
    return parts[1] if parts[1] in LAYERS else None


def imports() -> dict[tuple[str, str], list[str]]:
    """(importer layer, imported layer) -> the files where it happens, for distinct layers."""
    found: dict[tuple[str, str], list[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        relative = path.relative_to(ROOT).with_suffix("")
        source = layer_of(".".join(relative.parts))
        if source is None:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            for name in names:
                target = layer_of(name)
                if target is not None and target != source:
                    files = found.setdefault((source, target), [])
                    if str(relative) not in files:
                        files.append(str(relative))
    return found


def upward(found: dict[tuple[str, str], list[str]]) -> dict[tuple[str, str], list[str]]:
    """The imports from a lower layer into a higher one."""
    rank = {layer: i for i, layer in enumerate(LAYERS)}
    return {edge: files for edge, files in found.items() if rank[edge[0]] < rank[edge[1]]}


def diagram(found: dict[tuple[str, str], list[str]]) -> str:
    """The markdown block between the markers."""
    lines = [BEGIN, "", "| layer | role | imports |", "| --- | --- | --- |"]
    for layer in reversed(LAYERS):
        targets = sorted((t for s, t in found if s == layer), key=LAYERS.index)
        lines.append(f"| `{layer}` | {ROLES[layer]} | {', '.join(targets) or '—'} |")
    refused = upward(found)
    lines += ["", "Upward imports: " + ("none." if not refused else "NOT ALLOWED:"), ""]
    for (source, target), files in sorted(refused.items()):
        lines.append(f"- `{source}` -> `{target}` ({', '.join(files)})")
    if refused:
        lines.append("")
    return "\n".join([*lines, END])


def render(text: str, found: dict[tuple[str, str], list[str]]) -> str:
    """``text`` with its diagram block replaced by the current one."""
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{DOC} has no {BEGIN} ... {END} block")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + diagram(found) + tail


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="rewrite docs/architecture.md")
    args = parser.parse_args(argv)
    found = imports()
    refused = upward(found)
    if refused:
        for (source, target), files in refused.items():
            print(f"upward import {source} -> {target} in {', '.join(files)}", file=sys.stderr)
        return 1
    text = DOC.read_text()
    fresh = render(text, found)
    if args.write:
        DOC.write_text(fresh)
        return 0
    if fresh != text:
        print(f"{DOC} is stale: run python scripts/architecture.py --write", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
