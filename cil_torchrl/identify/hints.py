"""Where a user goes when the π-backdoor criterion fails: one sentence for every refusal."""

from __future__ import annotations

__all__ = ["BOUNDS_COMMAND", "not_imitable_hint"]

#: the command that answers a non-imitable env with bounds and a robust imitator
BOUNDS_COMMAND = "cil-torchrl bounds"


def not_imitable_hint(env: str = "ENV") -> str:
    """The sentence a "not imitable" error ends with.

    Args:
        env: the env's command-line name (``"highway"``), or ``"ENV"``.

    Examples:
        >>> not_imitable_hint("highway").split("run ")[1]
        '`cil-torchrl bounds highway` (docs/bounds.md)'
    """
    return (
        "for bounds on what imitation can reach and a robust imitator with its certificate, "
        f"run `{BOUNDS_COMMAND} {env}` (docs/bounds.md)"
    )
