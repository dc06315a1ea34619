"""Time-unrolled causal diagrams from a per-step template.

A :class:`StepTemplate` lists the per-step variables in the order the environment reveals them,
intra-step (lag 0) and inter-step (lag >= 1) edges, latent per-step variables, confounders and
the outcome. :func:`unroll` names node ``v`` at step ``t`` ``f"{v}{t}"``; a terminal outcome is
``f"{outcome}{horizon}"``. Times and variables are recorded on the diagram, so nothing later has
to parse names.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from cil_torchrl.identify.diagram import CausalDiagram

__all__ = ["Confounder", "StepTemplate", "unroll", "CONFOUNDER_MODES", "OUTCOME_MODES"]

#: how often a confounder is drawn
CONFOUNDER_MODES = ("episode", "per_step", "markov")
#: one outcome at the end of the episode, or one per step
OUTCOME_MODES = ("terminal", "per_step")


@dataclass(frozen=True)
class Confounder:
    """An unobserved common cause of per-step variables (and possibly the outcome).

    Args:
        name: its variable name (nodes ``f"{name}{t}"``; ``f"{name}0"`` for ``"episode"``).
        children: the per-step variables it affects at its own step (every step for
            ``"episode"``); the outcome's name points it at the outcome node(s).
        mode: ``"episode"`` (drawn once, one latent node), ``"per_step"`` (a fresh latent node
            each step) or ``"markov"`` (a latent chain ``U{t-1} -> U{t}``).

    Examples:
        >>> Confounder("U", ("W", "Y"), "per_step").mode
        'per_step'
    """

    name: str
    children: tuple[str, ...]
    mode: str = "per_step"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"confounder name must be a non-empty str, got {self.name!r}")
        if isinstance(self.children, str):
            raise ValueError(
                f"children of confounder {self.name!r} must be a collection of names, not a str"
            )
        object.__setattr__(self, "children", tuple(self.children))
        if not self.children:
            raise ValueError(f"confounder {self.name!r} needs at least one child")
        if self.mode not in CONFOUNDER_MODES:
            raise ValueError(
                f"mode of confounder {self.name!r} must be one of {CONFOUNDER_MODES}, got "
                f"{self.mode!r}"
            )


@dataclass(frozen=True)
class StepTemplate:
    """The per-step structure of a sequential decision problem.

    Args:
        variables: per-step variables in the order they are revealed within a step.
        edges: ``(src, dst, lag)``: ``src`` at step ``t - lag`` causes ``dst`` at step ``t``.
        latent: per-step variables the imitator never sees.
        confounders: unobserved common causes (see :class:`Confounder`).
        outcome: name of the outcome variable (always latent).
        outcome_parents: variables whose value at every step causes the outcome
            (``"terminal"``: the single ``f"{outcome}{horizon}"``; ``"per_step"``: the outcome of
            the same step).
        outcome_mode: ``"terminal"`` or ``"per_step"``.

    Examples:
        >>> t = StepTemplate(["S", "X"], [("S", "X", 0), ("X", "S", 1)], outcome_parents=["S", "X"])
        >>> unroll(t, 2).order
        ('S0', 'X0', 'S1', 'X1', 'Y2')
    """

    variables: Sequence[str]
    edges: Sequence[tuple[str, str, int]] = ()
    latent: Sequence[str] = ()
    confounders: Sequence[Confounder] = ()
    outcome: str = "Y"
    outcome_parents: Sequence[str] = ()
    outcome_mode: str = "terminal"

    def __post_init__(self) -> None:
        for attr in ("variables", "latent", "outcome_parents"):
            value = getattr(self, attr)
            if isinstance(value, str):
                raise ValueError(f"{attr} must be a collection of variable names, not a str")
            object.__setattr__(self, attr, tuple(value))
        object.__setattr__(self, "edges", tuple(tuple(e) for e in self.edges))
        object.__setattr__(self, "confounders", tuple(self.confounders))
        names = self.variables
        if not names or not all(isinstance(v, str) and v for v in names):
            raise ValueError(f"variables must be non-empty names, got {names!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"variables must be distinct, got {names!r}")
        known = set(names)
        if not isinstance(self.outcome, str) or not self.outcome or self.outcome in known:
            raise ValueError(
                "outcome must be a non-empty name distinct from the variables, got "
                f"{self.outcome!r}"
            )
        if self.outcome_mode not in OUTCOME_MODES:
            raise ValueError(
                f"outcome_mode must be one of {OUTCOME_MODES}, got {self.outcome_mode!r}"
            )
        for e in self.edges:
            if len(e) != 3:
                raise ValueError(f"edge {e!r} must be (src, dst, lag)")
            src, dst, lag = e
            if src not in known or dst not in known:
                raise ValueError(f"edge {e!r} names an unknown variable (variables: {list(names)})")
            if isinstance(lag, bool) or not isinstance(lag, int) or lag < 0:
                raise ValueError(f"lag of edge {e!r} must be an int >= 0")
        pos = {v: i for i, v in enumerate(names)}
        for src, dst, lag in self.edges:
            if lag == 0 and pos[src] >= pos[dst]:
                raise ValueError(
                    f"intra-step edge {src} -> {dst} contradicts the reveal order of `variables` "
                    f"({list(names)})"
                )
        for what, vs in (("latent", self.latent), ("outcome_parents", self.outcome_parents)):
            bad = [v for v in vs if v not in known]
            if bad:
                raise ValueError(f"{what} names unknown variables {bad}")
        seen = set(known) | {self.outcome}
        for c in self.confounders:
            if not isinstance(c, Confounder):
                raise ValueError(f"confounders must be Confounder objects, got {c!r}")
            if c.name in seen:
                raise ValueError(f"confounder name {c.name!r} clashes with another variable")
            seen.add(c.name)
            bad = [v for v in c.children if v not in known and v != self.outcome]
            if bad:
                raise ValueError(f"confounder {c.name!r} has unknown children {bad}")


def unroll(template: StepTemplate, horizon: int) -> CausalDiagram:
    """Unrolls ``template`` over ``horizon`` steps into a :class:`CausalDiagram`.

    Steps are ``0 .. horizon - 1``. Within a step the order is: the step's confounder nodes,
    then ``variables`` in template order, then a per-step outcome; a terminal outcome comes last
    at time ``horizon``. ``latent`` holds the template's latent variables, every confounder node
    and the outcome node(s).

    Raises:
        ValueError: a non-positive or non-int horizon, or node names that collide once the step
            index is appended (e.g. variables ``"X"`` and ``"X1"``).

    Examples:
        >>> t = StepTemplate(
        ...     ["C", "X"],
        ...     [("C", "X", 0), ("X", "C", 1)],
        ...     confounders=[Confounder("D", ("X",), "episode")],
        ...     outcome_parents=["C", "X"],
        ... )
        >>> g = unroll(t, 2)
        >>> g.order, sorted(g.latent)
        (('D0', 'C0', 'X0', 'C1', 'X1', 'Y2'), ['D0', 'Y2'])
        >>> g.variable_of("X1"), g.time_of("X1"), g.time_of("Y2")
        ('X', 1, 2)
    """
    if not isinstance(template, StepTemplate):
        raise ValueError(f"template must be a StepTemplate, got {type(template).__name__}")
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be an int >= 1, got {horizon!r}")
    y = template.outcome
    terminal = template.outcome_mode == "terminal"
    order: list[str] = []
    time: dict[str, int] = {}
    variables: dict[str, str] = {}
    latent: list[str] = []
    directed: list[tuple[str, str]] = []

    def add(var: str, t: int, hidden: bool) -> str:
        node = f"{var}{t}"
        if node in time:
            other = variables[node]
            raise ValueError(
                f"node name {node!r} is produced by both {other!r} and {var!r}; rename a variable"
            )
        order.append(node)
        time[node] = t
        variables[node] = var
        if hidden:
            latent.append(node)
        return node

    def outcome_nodes(t: int) -> list[str]:
        return [f"{y}{horizon}"] if terminal else [f"{y}{t}"]

    hidden = set(template.latent)
    for t in range(horizon):
        for c in template.confounders:
            if c.mode != "episode" or t == 0:
                add(c.name, t, True)
        for v in template.variables:
            add(v, t, v in hidden)
        if not terminal:
            add(y, t, True)
    if terminal:
        add(y, horizon, True)
    for t in range(horizon):
        for src, dst, lag in template.edges:
            if t - lag >= 0:
                directed.append((f"{src}{t - lag}", f"{dst}{t}"))
        for v in template.outcome_parents:
            directed.extend((f"{v}{t}", o) for o in outcome_nodes(t))
        for c in template.confounders:
            u = f"{c.name}0" if c.mode == "episode" else f"{c.name}{t}"
            for child in c.children:
                if child == y:
                    targets = outcome_nodes(t)
                else:
                    targets = [f"{child}{t}"]
                directed.extend((u, w) for w in targets)
            if c.mode == "markov" and t > 0:
                directed.append((f"{c.name}{t - 1}", u))
    return CausalDiagram(directed, latent=latent, time=time, order=order, variables=variables)
