"""From per-seed runs to the methods' results: the one aggregation route of every experiment.

:func:`aggregate_methods` is what every experiment's results share: each method's returns
over the training seeds (the expert's pooled over episodes: it is not trained), plus the method's
own statistics, and the paired causal - naive gap over the seeds. The π-backdoor experiment adds
the action statistics of :func:`action_statistics` (histograms, confusion matrices, the variation
across ``W``) from each seed's :class:`SeedRun`; the MNIST experiment adds its outcome
histograms and fitted policies.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import torch

from cil_torchrl.evaluation.metrics import (
    action_histogram,
    action_variation,
    aggregate_returns,
    binned_histogram,
    confusion_matrix,
    continuous_action_variation,
    l1_distance,
    paired_gap,
    total_variation,
)
from cil_torchrl.evaluation.results import MethodResult

__all__ = [
    "CONTINUOUS_BINS",
    "ActionRecord",
    "PooledActions",
    "SeedRun",
    "result_keys",
    "action_frequencies",
    "aggregate_methods",
    "action_statistics",
]

#: bins of the continuous-action histogram (racetrack steering in [-1, 1])
CONTINUOUS_BINS = 20


class ActionRecord(NamedTuple):
    """One seed's actions of one method, on its evaluation episodes."""

    #: ``[E, T, ...]`` the actions taken
    actions: torch.Tensor
    #: ``[E, T]`` bool, each episode's own steps
    mask: torch.Tensor
    #: ``[E, T]`` the binary observed variable ``W`` whose influence is measured (``None``: none)
    split: torch.Tensor | None


class PooledActions(NamedTuple):
    """A method's actions pooled over the seeds (flat steps), ``W`` kept per seed."""

    #: ``[N, ...]`` every seed's actions, flattened over episodes and steps
    actions: torch.Tensor
    #: ``[N]`` bool, the steps that belong to an episode
    mask: torch.Tensor
    #: per seed, that seed's ``W`` (``[E, T]``) or ``None``
    split: list[torch.Tensor | None]

    @classmethod
    def pool(cls, records: Sequence[ActionRecord]) -> PooledActions:
        """The records of every seed, in seed order.

        Examples:
            >>> r = ActionRecord(torch.zeros(2, 3), torch.ones(2, 3, dtype=torch.bool), None)
            >>> pooled = PooledActions.pool([r, r])
            >>> pooled.actions.shape, pooled.mask.shape, pooled.split
            (torch.Size([12]), torch.Size([12]), [None, None])
        """
        actions = torch.cat([r.actions.reshape(-1, *r.actions.shape[2:]) for r in records])
        mask = torch.cat([r.mask.reshape(-1) for r in records])
        return cls(actions, mask, [r.split for r in records])


@dataclasses.dataclass
class SeedRun:
    """Everything one training seed of the π-backdoor experiment produces (and caches).

    Keyed by method name (``"expert"`` included): the evaluation returns ``[E]``, the actions
    (:class:`ActionRecord`), the ``[2, N]`` expert-vs-imitator action pairs on held-out expert
    data, the training curves and the budget spent. :meth:`to_cache` is its cached form (plain
    tuples, so ``torch.load(weights_only=True)`` reads it back).
    """

    returns: dict[str, torch.Tensor] = dataclasses.field(default_factory=dict)
    actions: dict[str, ActionRecord] = dataclasses.field(default_factory=dict)
    confusion: dict[str, torch.Tensor] = dataclasses.field(default_factory=dict)
    history: dict[str, dict[str, list[float]]] = dataclasses.field(default_factory=dict)
    budget: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        self.actions = {name: ActionRecord(*record) for name, record in self.actions.items()}

    def to_cache(self) -> dict[str, Any]:
        """The fields as plain containers (an :class:`ActionRecord` as a tuple)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        fields["actions"] = {name: tuple(record) for name, record in self.actions.items()}
        return fields


def result_keys(method_views: Mapping[str, str]) -> dict[str, str]:
    """Method name -> its key in the results: the first causal and the first naive method are
    ``"causal"`` and ``"naive"`` (the comparison the report leads with), others keep their name.

    Args:
        method_views: each method's view (``"causal"`` or ``"naive"``), in the run's order.

    Examples:
        >>> result_keys({"causal-bc": "causal", "naive-bc": "naive", "gail": "naive"})
        {'expert': 'expert', 'causal-bc': 'causal', 'naive-bc': 'naive', 'gail': 'gail'}
    """
    keys = {"expert": "expert"}
    for name, view in method_views.items():
        keys[name] = view if view not in keys.values() else name
    return keys


def action_frequencies(action_var, actions: torch.Tensor, mask: torch.Tensor) -> list[float]:
    """Action frequencies: per category (discrete) or on equal bins over the bounds (continuous).

    Examples:
        >>> from cil_torchrl.variables import Variable
        >>> x = Variable("X", "discrete", observed=True, n=3)
        >>> action_frequencies(x, torch.tensor([0, 2, 2, 1]), torch.tensor([1, 1, 1, 0]).bool())
        [0.3333333333333333, 0.0, 0.6666666666666666]
    """
    if action_var.kind == "discrete":
        return action_histogram(actions, action_var.n, mask=mask)
    scalar = actions.reshape(mask.shape[0], -1)[:, 0]
    return binned_histogram(scalar, CONTINUOUS_BINS, (action_var.low, action_var.high), mask=mask)[
        "probs"
    ]


def aggregate_methods(
    returns: Mapping[str, Sequence[torch.Tensor]],
    extra: Mapping[str, Mapping[str, Any]] | None = None,
) -> tuple[dict[str, MethodResult], dict[str, Any]]:
    """Each method's results and the paired causal - naive gap, from per-seed returns.

    Args:
        returns: result key (``"expert"``, ``"causal"``, ``"naive"``, others) -> one tensor of
            evaluation returns per training seed, in seed order.
        extra: result key -> statistics of its own, added to its entry.

    Returns:
        ``(methods, gap)``: the expert's returns pooled over episodes (it is not trained), the
        imitators' over training seeds (:func:`~cil_torchrl.evaluation.aggregate_returns`);
        the gap by :func:`~cil_torchrl.evaluation.paired_gap` on the seeds' mean returns.

    Examples:
        >>> runs = {
        ...     k: [torch.tensor([1.0, 2.0]), torch.tensor([2.0, 3.0])]
        ...     for k in ("expert", "causal")
        ... }
        >>> runs["naive"] = [torch.tensor([0.0, 1.0]), torch.tensor([1.0, 1.0])]
        >>> methods, gap = aggregate_methods(runs, {"causal": {"tv": 0.1}})
        >>> methods["causal"]["mean_return"], methods["causal"]["tv"], gap["mean"]
        (2.0, 0.1, 1.25)
    """
    extra = extra or {}
    methods: dict[str, MethodResult] = {}
    for key, per_seed in returns.items():
        stats = aggregate_returns(list(per_seed), over="episodes" if key == "expert" else "seeds")
        stats.update(extra.get(key, {}))
        methods[key] = stats
    gap = paired_gap(
        torch.stack([r.mean() for r in returns["causal"]]),
        torch.stack([r.mean() for r in returns["naive"]]),
    )
    return methods, gap


def action_statistics(
    runs: Sequence[SeedRun],
    keys: Mapping[str, str],
    method_views: Mapping[str, str],
    action_var,
    causal_label: str,
) -> dict[str, dict[str, Any]]:
    """Result key -> the action statistics of a method, pooled over ``runs``.

    Every method gets its ``action_histogram`` (:func:`action_frequencies`) and, where the env
    has a binary ``W``, its ``w_variation``; each imitator also its ``method`` and ``view``
    names, the ``l1`` / ``tv`` distance of its histogram to the expert's, each seed's ``budget``
    and, for a discrete action, its ``confusion`` against the expert on held-out expert data;
    the causal ones the view's ``label``.

    Args:
        runs: the training seeds' runs, in seed order.
        keys: method name -> result key (:func:`result_keys`).
        method_views: method name -> its view (``"causal"`` / ``"naive"``).
        action_var: the env's action :class:`~cil_torchrl.variables.Variable`.
        causal_label: the causal view's label (π-backdoor imitator or not).
    """
    pooled = {name: PooledActions.pool([r.actions[name] for r in runs]) for name in keys}
    expert_hist = action_frequencies(action_var, pooled["expert"].actions, pooled["expert"].mask)
    out: dict[str, dict[str, Any]] = {}
    for name, key in keys.items():
        actions, mask, split = pooled[name]
        hist = action_frequencies(action_var, actions, mask)
        stats: dict[str, Any] = {"action_histogram": hist}
        if name != "expert":
            if method_views[name] == "causal":
                stats["label"] = causal_label
            stats.update(
                method=name,
                view=method_views[name],
                l1=l1_distance(expert_hist, hist),
                tv=total_variation(expert_hist, hist),
                budget=[r.budget[name] for r in runs],
            )
            if action_var.kind == "discrete":
                pairs = torch.cat([r.confusion[name] for r in runs], 1)
                stats["confusion"] = confusion_matrix(pairs[0], pairs[1], action_var.n)
        if split[0] is not None:
            w = torch.cat([x.reshape(-1) for x in split])
            if action_var.kind == "discrete":
                stats["w_variation"] = action_variation(actions, w, action_var.n, mask=mask)
            else:
                stats["w_variation"] = continuous_action_variation(
                    actions.reshape(w.shape[0], -1)[:, 0], w, mask=mask
                )
        out[key] = stats
    return out
