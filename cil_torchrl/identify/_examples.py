"""The diagrams of the papers' figures, shipped as JSON problem files under ``examples/``.

A problem file is ``{"name", "description", "source", "actions", "outcome", "diagram"}`` with
``diagram`` in :meth:`CausalDiagram.to_json` format; :func:`load_problem` also reads a bare
diagram file (then ``actions``/``outcome`` are ``None``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cil_torchrl.identify.diagram import CausalDiagram, parse_json

__all__ = ["Problem", "list_examples", "load_example", "load_problem", "EXAMPLES_DIR"]

#: folder of the shipped example problems
EXAMPLES_DIR = Path(__file__).with_name("examples")
_PROBLEM_KEYS = {"name", "description", "source", "actions", "outcome", "diagram"}


@dataclass(frozen=True)
class Problem:
    """A diagram with the actions and outcome of its identification problem.

    Examples:
        >>> p = load_example("k21_fig2c")
        >>> p.actions, p.outcome, len(p.diagram)
        (('X1', 'X2'), 'Y', 5)
    """

    name: str
    description: str
    diagram: CausalDiagram
    actions: tuple[str, ...] | None
    outcome: str | tuple[str, ...] | None


def list_examples() -> dict[str, str]:
    """Shipped example names -> one-line descriptions.

    Examples:
        >>> "mnist" in list_examples()
        True
    """
    return {p.stem: load_problem(p).description for p in sorted(EXAMPLES_DIR.glob("*.json"))}


def load_example(name: str) -> Problem:
    """A shipped example by name (see :func:`list_examples`).

    Examples:
        >>> p = load_example("mnist")
        >>> p.actions, p.outcome, p.diagram.bidirected
        (('X',), 'Y', (('X', 'S'),))
    """
    path = EXAMPLES_DIR / f"{name}.json"
    if not isinstance(name, str) or "/" in name or not path.is_file():
        raise ValueError(
            f"unknown example {name!r}; available: "
            f"{sorted(p.stem for p in EXAMPLES_DIR.glob('*.json'))}"
        )
    return load_problem(path)


def load_problem(path: str | Path) -> Problem:
    """Reads a problem file or a bare diagram file.

    Raises:
        FileNotFoundError: no such file.
        ValueError: malformed JSON or an invalid diagram.
    """
    path = Path(path)
    data = parse_json(path.read_text(encoding="utf-8"), f"{path}: malformed JSON")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    if "diagram" not in data:
        return Problem(path.stem, "", CausalDiagram.from_json(data), None, None)
    unknown = sorted(set(data) - _PROBLEM_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; expected {sorted(_PROBLEM_KEYS)}")
    actions = data.get("actions")
    if actions is not None and (
        not isinstance(actions, list) or not all(isinstance(a, str) for a in actions)
    ):
        raise ValueError(f"{path}: 'actions' must be a list of node names, got {actions!r}")
    outcome = data.get("outcome")
    if isinstance(outcome, list) and all(isinstance(o, str) for o in outcome):
        outcome = tuple(outcome)
    elif outcome is not None and not isinstance(outcome, str):
        raise ValueError(f"{path}: 'outcome' must be a node name or a list of node names")
    for key in ("name", "description"):
        if not isinstance(data.get(key, ""), str):
            raise ValueError(f"{path}: {key!r} must be a string, got {data[key]!r}")
    return Problem(
        data.get("name", path.stem),
        data.get("description", ""),
        CausalDiagram.from_json(data["diagram"]),
        None if actions is None else tuple(actions),
        outcome,
    )
