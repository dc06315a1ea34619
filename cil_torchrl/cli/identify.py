"""``cil-torchrl identify``: π-backdoor sets of a causal diagram from the command line.

Exit status: 0 imitable, 1 not imitable, 2 bad input (mapped by the dispatcher).

Examples::

    cil-torchrl identify --list-examples
    cil-torchrl identify --example highway_sequential
    cil-torchrl identify --graph diagram.json --actions X0,X1 --outcome Y2 --json
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json

from cil_torchrl.identify import (
    find_imitation_surrogate,
    find_pi_backdoor,
    find_sequential_pi_backdoor,
    list_examples,
    load_example,
    load_problem,
)
from cil_torchrl.identify.result import PrefixZSets

__all__ = ["MAX_PRINTED_CHARS", "add_parser", "format_size", "printable", "run"]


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


#: the most characters of conditioning sets printed in full; beyond it the sets are summarised
#: (text) or given in their prefix form (``--json``), never all held in memory at once
MAX_PRINTED_CHARS = 50_000_000


def printable(text: str) -> str:
    """``text`` with control characters (ANSI escapes, newlines, ...) shown escaped.

    Examples:
        >>> print(printable("evil" + chr(27) + "[31mRED" + chr(10)))
        evil\\x1b[31mRED\\n
    """
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _ordered(result, action: str, index) -> tuple[str, ...]:
    """The set of ``action`` in the diagram's order, built alone (a prefix form is sliced)."""
    z = result.z_sets
    if isinstance(z, PrefixZSets):
        return z.ordered(action)
    return tuple(sorted(z[action], key=index))


def _printed_chars(result) -> int:
    """Characters the conditioning sets take printed in full (``", "`` between names)."""
    z = result.z_sets
    if isinstance(z, PrefixZSets):
        lengths = list(itertools.accumulate((len(n) + 2 for n in z.base), initial=0))
        return sum(lengths[z.cut(a)] for a in z)
    return sum(len(n) + 2 for nodes in z.values() for n in nodes)


def _summary(result, action: str, index, keep: int = 3) -> str:
    """``{first, ... (n more) ..., last}  (size nodes)``, in time independent of the set's size
    for a prefix form (the sets of a long horizon)."""
    z = result.z_sets
    if isinstance(z, PrefixZSets):
        cut = z.cut(action)
        head, tail = z.base[: min(keep, cut)], z.base[max(keep, cut - keep) : cut]
    else:
        nodes = sorted(z[action], key=index)
        cut, head, tail = len(nodes), nodes[:keep], nodes[keep:][-keep:]
    middle = cut - len(head) - len(tail)
    parts = [*head, *([f"... ({middle} more) ..."] if middle else []), *tail]
    return f"{{{', '.join(map(printable, parts))}}}  ({cut} nodes)"


def _json_document(result, surrogate, index, large: bool) -> dict:
    """The ``--json`` document; a large sequential answer gives its sets as ``base`` + ``cuts``."""
    z = result.z_sets
    if large:
        if not isinstance(z, PrefixZSets):
            raise ValueError(
                f"the conditioning sets would print {format_size(_printed_chars(result))} of "
                "JSON; too large to hold in memory"
            )
        # every set is a prefix of one ordered list: linear in the horizon, not quadratic
        doc = dataclasses.replace(result, z_sets={}).to_dict()
        doc["z_sets"] = None
        doc["z_sets_prefix"] = {"base": list(z.base), "cuts": {a: z.cut(a) for a in z}}
    else:
        doc = result.to_dict()
    if surrogate is not None:
        doc["surrogate"] = {
            "found": surrogate.found,
            "surrogate": sorted(surrogate.surrogate, key=index),
            "inputs": sorted(surrogate.inputs, key=index),
            "formula": None if surrogate.formula is None else str(surrogate.formula),
            "reason": surrogate.reason,
        }
    return doc


def format_size(chars: int) -> str:
    """``chars`` characters as a size in MB or GB (one byte each: the names are ASCII)."""
    return f"{chars / 1e9:.1f} GB" if chars >= 1e9 else f"{chars / 1e6:.1f} MB"


def _load(args: argparse.Namespace):
    """The problem of ``--example`` / ``--graph``; any malformed content is a ValueError."""
    if args.example:
        return load_example(args.example)
    try:
        return load_problem(args.graph)
    except (TypeError, KeyError, AttributeError, RecursionError) as err:  # a shape unforeseen
        raise ValueError(
            f"{args.graph}: malformed problem file ({type(err).__name__}: {err})"
        ) from None


def run(args: argparse.Namespace) -> int:
    """Runs the subcommand; returns the exit status."""
    if args.list_examples:
        for name, description in list_examples().items():
            print(f"{name:22s} {description}")
        return 0
    problem = _load(args)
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
    large = _printed_chars(result) > MAX_PRINTED_CHARS
    if args.json:
        print(json.dumps(_json_document(result, surrogate, g.index, large), indent=2))
    else:
        print(
            f"diagram: {printable(problem.name)} ({len(g)} nodes, {len(g.directed)} directed, "
            f"{len(g.bidirected)} bidirected edges)"
        )
        names = ", ".join(map(printable, result.actions))
        print(f"actions: {names}    outcome: {', '.join(map(printable, result.outcome))}")
        print(f"imitable: {'yes' if result else 'no'} ({result.criterion})")
        if large:
            print(
                f"  (the sets would print {format_size(_printed_chars(result))}: each is shown "
                "by its size, first and last nodes; --json gives them all, as one ordered list "
                "and a cut per action)"
            )
        for action in result.z_sets:  # one set at a time: never all of them in memory
            if large:
                shown = _summary(result, action, g.index)
            else:
                shown = "{" + ", ".join(map(printable, _ordered(result, action, g.index))) + "}"
            print(f"  Z[{printable(action)}] = {shown}")
        print(f"reason: {printable(result.reason)}")
        if surrogate is not None:
            print(f"data-dependent route: {printable(surrogate.reason)}")
    return 0 if result else 1
