"""Causal diagrams and the (sequential) π-backdoor criteria of causal imitation learning.

Pure Python: every algorithm runs on the diagram's own integer adjacency lists (``networkx`` and
``matplotlib`` are imported only by :meth:`CausalDiagram.to_networkx` and
:meth:`CausalDiagram.draw`); this package never imports torch.

* :class:`CausalDiagram` — immutable ADMG with explicit latents, times and a reveal order;
* :func:`find_pi_backdoor` — single action (Zhang, Kumor & Bareinboim 2020), polynomial;
* :func:`find_sequential_pi_backdoor` — several actions (Kumor, Zhang & Bareinboim 2021);
* :func:`find_imitation_surrogate` — the data-dependent route when no π-backdoor set exists;
* :func:`unroll` — time-unrolled diagrams from a per-step template;
* :func:`load_example` / :func:`list_examples` — the diagrams of the papers' figures.
"""

from cil_torchrl.identify._examples import Problem, list_examples, load_example, load_problem
from cil_torchrl.identify.check import check_sequential_pi_backdoor, check_z_sets, shrink_z_sets
from cil_torchrl.identify.diagram import CausalDiagram
from cil_torchrl.identify.hints import BOUNDS_COMMAND, not_imitable_hint
from cil_torchrl.identify.result import ImitationResult, PrefixZSets, SetCheck
from cil_torchrl.identify.sequential import (
    ancestral_graph,
    boundary_actions,
    ch_plus,
    construct_z_sets,
    find_ox,
    find_sequential_pi_backdoor,
    markov_boundary,
    pa_plus,
    temporal_order,
)
from cil_torchrl.identify.single_step import find_pi_backdoor
from cil_torchrl.identify.surrogate import (
    BackDoorFormula,
    FrontDoorFormula,
    SurrogateResult,
    find_imitation_surrogate,
)
from cil_torchrl.identify.unroll import Confounder, StepTemplate, unroll

__all__ = [
    "BOUNDS_COMMAND",
    "not_imitable_hint",
    "CausalDiagram",
    "ImitationResult",
    "PrefixZSets",
    "find_pi_backdoor",
    "find_sequential_pi_backdoor",
    "check_sequential_pi_backdoor",
    "check_z_sets",
    "SetCheck",
    "shrink_z_sets",
    "temporal_order",
    "ancestral_graph",
    "ch_plus",
    "pa_plus",
    "find_ox",
    "markov_boundary",
    "boundary_actions",
    "construct_z_sets",
    "find_imitation_surrogate",
    "SurrogateResult",
    "BackDoorFormula",
    "FrontDoorFormula",
    "StepTemplate",
    "Confounder",
    "unroll",
    "list_examples",
    "load_example",
    "load_problem",
    "Problem",
]
