"""``cil-torchrl identify``: π-backdoor sets of a causal diagram from the command line.

Exit status: 0 imitable, 1 not imitable, 2 bad input (mapped by the dispatcher).

Examples::

    cil-torchrl identify --list-examples
    cil-torchrl identify --example highway_sequential
    cil-torchrl identify --graph diagram.json --actions X0,X1 --outcome Y2 --json
"""

from __future__ import annotations

import argparse
import json

from cil_torchrl.identify import (
    find_imitation_surrogate,
    find_pi_backdoor,
    find_sequential_pi_backdoor,
    list_examples,
    load_example,
    load_problem,
)

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Registers the ``identify`` subcommand."""
    p = subparsers.add_parser(
        "identify",
        help="find (sequential) pi-backdoor conditioning sets of a causal diagram",
        description="Finds the sets Z_i that make imitation with pi_i(x_i | z_i) = P(x_i | z_i) "
        "exact, or explains why none exist. One action: single-step pi-backdoor "
        "(inclusion-minimal set); several: sequential pi-backdoor (Kumor et al. "
        "2021). Exit status 0 imitable, 1 not imitable, 2 bad input.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--graph", metavar="FILE.json", help="a diagram (CausalDiagram.to_json) or problem file"
    )
    src.add_argument(
        "--example", metavar="NAME", help="a shipped example diagram (see --list-examples)"
    )
    src.add_argument(
        "--list-examples", action="store_true", help="list the shipped examples and exit"
    )
    p.add_argument(
        "--actions",
        metavar="X0,X1",
        help="comma-separated action nodes (default: the problem file's)",
    )
    p.add_argument(
        "--outcome",
        metavar="Y",
        help="outcome node, or comma-separated nodes (default: the file's)",
    )
    p.add_argument(
        "--mode",
        choices=("auto", "single", "sequential"),
        default="auto",
        help="auto: single-step for one action, sequential otherwise",
    )
    p.add_argument(
        "--shrink",
        action="store_true",
        help="sequential: shrink the sets to coordinate-wise minimal ones",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)
    return p


def _split(text: str | None) -> list[str] | None:
    if text is None:
        return None
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ValueError(f"expected comma-separated node names, got {text!r}")
    return items


def run(args: argparse.Namespace) -> int:
    """Runs the subcommand; returns the exit status."""
    if args.list_examples:
        for name, description in list_examples().items():
            print(f"{name:22s} {description}")
        return 0
    problem = load_example(args.example) if args.example else load_problem(args.graph)
    actions = _split(args.actions) or (list(problem.actions) if problem.actions else None)
    outcome = _split(args.outcome) or problem.outcome
    if not actions or not outcome:
        raise ValueError("--actions and --outcome are required (the graph file does not name them)")
    g = problem.diagram
    sequential = args.mode == "sequential" or (args.mode == "auto" and len(actions) > 1)
    if not sequential and len(actions) > 1:
        raise ValueError("--mode single takes exactly one action")
    if sequential:
        result = find_sequential_pi_backdoor(g, actions, outcome, shrink=args.shrink)
    else:
        result = find_pi_backdoor(g, actions[0], outcome)
    surrogate = None if result or sequential else find_imitation_surrogate(g, actions[0], outcome)
    if args.json:
        doc = result.to_dict()
        if surrogate is not None:
            doc["surrogate"] = {
                "found": surrogate.found,
                "surrogate": sorted(surrogate.surrogate, key=g.index),
                "inputs": sorted(surrogate.inputs, key=g.index),
                "formula": None if surrogate.formula is None else str(surrogate.formula),
                "reason": surrogate.reason,
            }
        print(json.dumps(doc, indent=2))
    else:
        print(
            f"diagram: {problem.name} ({len(g)} nodes, {len(g.directed)} directed, "
            f"{len(g.bidirected)} bidirected edges)"
        )
        print(f"actions: {', '.join(result.actions)}    outcome: {', '.join(result.outcome)}")
        print(f"imitable: {'yes' if result else 'no'} ({result.criterion})")
        for action, z in result.z_sets.items():
            print(f"  Z[{action}] = {{{', '.join(sorted(z, key=g.index))}}}")
        print(f"reason: {result.reason}")
        if surrogate is not None:
            print(f"data-dependent route: {surrogate.reason}")
    return 0 if result else 1
