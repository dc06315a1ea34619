"""The results schema, typed, and its one builder.

Every experiment route writes ``results.json`` through :func:`build_results`: the π-backdoor
route (:func:`~cil_torchrl.pipeline.run_experiment`, which also runs the TorchRL baselines) and
the surrogate route (:func:`~cil_torchrl.pipeline.run_mnist_experiment`). The builder takes
typed parts, assembles them in one fixed layout and validates the whole once
(:func:`~cil_torchrl.evaluation.validate_results`), so a route cannot forget a required entry
or write a placeholder for one it does not have.

The layout (``TypedDict`` s, so the files stay plain JSON):

* :class:`Results` — the settings (``env``, ``horizon``, ``episodes``, ``seeds``, ...), the
  :class:`Identification` (which route identified what), for the π-backdoor route the sets the
  causal learner receives (``z_sets``, ``identified_z_sets``, :class:`ViewRecord`), one
  :class:`MethodResult` per method (``expert``, ``causal``, ``naive`` and any others), the
  paired ``gap`` (:class:`Interval`) and, where the env supports it, the bias ``certificate``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Literal, TypedDict

from cil_torchrl.evaluation.report import REQUIRED_METHODS, ROUTES, validate_results

__all__ = [
    "Interval",
    "MethodResult",
    "ViewRecord",
    "Identification",
    "Results",
    "PolicyBounds",
    "BoundsResults",
    "build_results",
]

Route = Literal["pi-backdoor", "surrogate"]


class Interval(TypedDict):
    """A mean and its 95 % interval (``[null, null]`` when not estimable, e.g. one seed)."""

    mean: float
    ci95: list[float | None]


class _MethodRequired(TypedDict):
    mean_return: float
    ci95: list[float | None]


class MethodResult(_MethodRequired, total=False):
    """One method's evaluation (``aggregate_returns`` plus what the route measures).

    ``mean_return`` and ``ci95`` are required; the π-backdoor route adds action histograms,
    distances to the expert (``l1``, ``tv``), confusion matrices and budgets, the surrogate route
    the outcome histogram and the fitted policy (``y_histogram``, ``pi_x1``).
    """

    std: float
    n_episodes: int
    n_seeds: int
    per_seed: list[float]
    method: str
    view: str
    label: str
    l1: float
    tv: float
    budget: list[dict[str, Any]]
    action_histogram: list[float]
    confusion: list[list[float]]
    w_variation: Any
    y_histogram: list[float]
    pi_x1: float
    exact_l1_y: float


class ViewRecord(TypedDict):
    """The causal learner's view: its kind, window and the Def. 2.3 verdict per action."""

    kind: str
    window: int | None
    valid: bool
    label: str
    first_failure: str | None
    reason: str
    actions: dict[str, dict[str, Any]]


class Identification(TypedDict, total=False):
    """What the route identified.

    ``route`` is required. The π-backdoor route records the criterion it used (single-step or
    sequential) and the result's reason; the surrogate route the surrogate set ``S``, the
    identification formula of ``P(s | do(x))`` (back-door or front-door) and its kind.
    """

    route: Route
    criterion: str
    imitable: bool
    reason: str
    surrogate: list[str]
    formula: str
    formula_kind: str


class PolicyBounds(TypedDict, total=False):
    """One policy's entry of ``bounds.json``'s ``summary`` (means over seeds).

    ``truth`` is the rollout value (``{"mean", "ci95"}`` over seeds); ``trajectory`` the
    assumption-free natural bounds ``[lo, hi]``; ``dp`` the worst-case DP bounds per Γ (keys
    ``"1"``, ..., ``"inf"``); the ``*_covered`` counts say on how many seeds the truth was inside.
    The expert's entry has ``truth`` and ``identified`` (its mean return in the data) only.
    """

    truth: Any
    identified: float
    trajectory: list[float]
    trajectory_covered: int
    trajectory_covered_2se: int
    trajectory_width: float
    dp: dict[str, list[float]]
    dp_covered: dict[str, int]
    dp_covered_at_true_gamma: int


class BoundsResults(TypedDict, total=False):
    """``bounds.json`` of ``cil-torchrl bounds`` (``docs/bounds.md``): the results' run fields
    (``env``, ``horizon``, ``episodes``, ``eval_episodes``, ``seeds``, ``eval_seeds``,
    ``identification``, ``config``, ``wall_time_s``) plus the Γ grid, per-seed ``runs`` (each with
    its robust imitator's ``certificate``) and the ``summary`` (a :class:`PolicyBounds` per policy,
    the paired ``gaps`` of the robust imitator's true return and the ``true_gamma``)."""

    env: str
    horizon: int
    episodes: int
    eval_episodes: int
    seeds: list[int]
    eval_seeds: list[int | None]
    identification: Identification
    config: dict[str, Any]
    gammas: list[str]
    runs: list[dict[str, Any]]
    summary: dict[str, Any]
    wall_time_s: float


class Results(TypedDict, total=False):
    """``results.json`` (see the module docstring); methods are top-level entries."""

    env: str
    horizon: int
    episodes: int
    eval_episodes: int
    seeds: list[int]
    eval_seeds: list[int]
    confounding_strength: float
    preset: str | None
    identification: Identification
    z_sets: dict[str, list[str]]
    identified_z_sets: dict[str, list[str]]
    view: ViewRecord
    config: dict[str, Any]
    config_hash: str
    wall_time_s: float
    gap: Interval
    certificate: dict[str, Any]


def build_results(
    *,
    env: str,
    horizon: int,
    episodes: int,
    eval_episodes: int,
    seeds: Sequence[int],
    eval_seeds: Sequence[int],
    strength: float,
    identification: Identification,
    methods: Mapping[str, MethodResult],
    gap: Interval,
    preset: str | None = None,
    view: Mapping[str, Any] | None = None,
    certificate: Mapping[str, Any] | None = None,
    config: Mapping[str, Any] | None = None,
    wall_time_s: float | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Results:
    """Assembles and validates one experiment's results.

    Args:
        env, horizon, episodes, eval_episodes, seeds, eval_seeds, strength, preset: the
            settings (``strength`` is written as ``confounding_strength``).
        identification: what the route identified (``route`` in :data:`ROUTES`).
        methods: method key -> its :class:`MethodResult`; ``expert``, ``causal`` and
            ``naive`` are required, in any order (they are written first).
        gap: the paired causal − naive gap over the training seeds.
        view: the π-backdoor route's view record: ``{"z_sets", "identified_z_sets", "view"}``
            (:func:`~cil_torchrl.pipeline.view_record`); required for that route, refused for
            the surrogate route (which hands no adjustment set to a learner).
        certificate: the env's bias certificate (``Certificate.to_dict()``), where it has one.
        config: the run's settings (``ExperimentConfig.to_dict()``).
        wall_time_s: how long the run took.
        extra: route-specific entries that are not methods (e.g. MNIST's ``exact`` values and
            per-seed ``estimates``); they may not shadow an entry above.

    Raises:
        ValueError: an unknown route, a π-backdoor result without its view record (or a
            surrogate one with one), a missing required method, an ``extra`` entry that shadows
            a built one, or anything :func:`~cil_torchrl.evaluation.validate_results` refuses.

    Examples:
        >>> stats = lambda m: {"mean_return": m, "ci95": [m - 1, m + 1]}
        >>> r = build_results(
        ...     env="toy",
        ...     horizon=1,
        ...     episodes=10,
        ...     eval_episodes=10,
        ...     seeds=[0, 1],
        ...     eval_seeds=[100, 101],
        ...     strength=1.0,
        ...     identification={"route": "surrogate", "surrogate": ["S"]},
        ...     methods={"expert": stats(1.0), "causal": stats(0.9), "naive": stats(0.5)},
        ...     gap={"mean": 0.4, "ci95": [0.1, 0.7]},
        ... )
        >>> r["identification"]["route"], [k for k in r if k in ("expert", "causal", "naive")]
        ('surrogate', ['expert', 'causal', 'naive'])
        >>> build_results(
        ...     env="toy",
        ...     horizon=1,
        ...     episodes=10,
        ...     eval_episodes=10,
        ...     seeds=[0],
        ...     eval_seeds=[100],
        ...     strength=1.0,
        ...     identification={"route": "pi-backdoor"},
        ...     methods={},
        ...     gap={"mean": 0.0, "ci95": [None, None]},
        ... )
        Traceback (most recent call last):
        ...
        ValueError: a pi-backdoor result needs its view record (z_sets, identified_z_sets, view)
    """
    route = identification.get("route")
    if route not in ROUTES:
        raise ValueError(f"identification['route'] must be one of {ROUTES}, got {route!r}")
    if route == "pi-backdoor" and view is None:
        raise ValueError(
            "a pi-backdoor result needs its view record (z_sets, identified_z_sets, view)"
        )
    if route == "surrogate" and view is not None:
        raise ValueError("the surrogate route hands no adjustment set to a learner: no view record")
    missing = [m for m in REQUIRED_METHODS if m not in methods]
    if missing:
        raise ValueError(f"results need the methods {list(REQUIRED_METHODS)}; missing {missing}")
    results: dict[str, Any] = {
        "env": env,
        "horizon": horizon,
        "episodes": episodes,
        "eval_episodes": eval_episodes,
        "seeds": list(seeds),
        "eval_seeds": list(eval_seeds),
        "confounding_strength": strength,
        "preset": preset,
        "identification": dict(identification),
        **(dict(view) if view is not None else {}),
    }
    if config is not None:
        results["config"] = dict(config)
    if wall_time_s is not None:
        results["wall_time_s"] = wall_time_s
    ordered = [*REQUIRED_METHODS, *(m for m in methods if m not in REQUIRED_METHODS)]
    results.update({name: dict(methods[name]) for name in ordered})
    results["gap"] = dict(gap)
    if certificate is not None:
        results["certificate"] = dict(certificate)
    for key, value in (extra or {}).items():
        if key in results:
            raise ValueError(f"extra entry {key!r} would overwrite a built entry")
        results[key] = value
    validate_results(results)
    return results  # type: ignore[return-value]
