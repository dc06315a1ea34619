"""Validation of the (actions, outcome) arguments shared by the identification functions."""

from __future__ import annotations

from collections.abc import Iterable

from cil_torchrl.identify.diagram import CausalDiagram

__all__ = ["resolve_problem"]


def resolve_problem(
    diagram: CausalDiagram, actions: str | Iterable[str], outcome: str | Iterable[str]
) -> tuple[list[int], list[int]]:
    """Validated ``(action ids, outcome ids)``, each sorted by the diagram's order.

    Raises:
        ValueError: not a diagram, no actions, unknown nodes, latent actions, or an outcome that
            is also an action.
    """
    if not isinstance(diagram, CausalDiagram):
        raise ValueError(f"diagram must be a CausalDiagram, got {type(diagram).__name__}")
    act = sorted(diagram.ids(actions, "actions"))
    out = sorted(diagram.ids(outcome, "outcome"))
    if not act:
        raise ValueError("at least one action is required")
    if not out:
        raise ValueError("at least one outcome node is required")
    names = diagram.nodes
    hidden = [names[a] for a in act if names[a] in diagram.latent]
    if hidden:
        raise ValueError(f"actions must be observed nodes; latent: {hidden}")
    both = sorted(set(act) & set(out))
    if both:
        raise ValueError(
            f"node(s) {[names[b] for b in both]} cannot be both an action and the outcome"
        )
    return act, out
