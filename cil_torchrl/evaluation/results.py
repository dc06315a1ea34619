"""The results schema: one typed definition, the validation read from it, and its one builder.

Every experiment route writes ``results.json`` through :func:`build_results`: the π-backdoor
route (:func:`~cil_torchrl.pipeline.run_experiment`, which also runs the TorchRL baselines) and
the surrogate route (:func:`~cil_torchrl.pipeline.run_mnist_experiment`). The builder takes
typed parts, assembles them in one fixed layout and validates the whole once
(:func:`validate_results`), so a route cannot forget a required entry or write a placeholder
for one it does not have.

The layout (``TypedDict`` s, so the files stay plain JSON) is the schema, and the only one:
:func:`validate_results` walks these types (:func:`check_typed`), and the constraints a type
cannot say (an interval that contains its mean, distinct seeds, a distance in ``[0, 2]``) are
checks attached to the fields with ``Annotated``:

* :class:`Results` — the settings (``env``, ``horizon``, ``episodes``, ``seeds``, ...), the
  :class:`Identification` (which route identified what), for the π-backdoor route the sets the
  causal learner receives (``z_sets``, ``identified_z_sets``, :class:`ViewRecord`), one
  :class:`MethodResult` per method (``expert``, ``causal``, ``naive`` and any others: a method
  is any top-level entry holding a ``"mean_return"``), the paired ``gap`` (:class:`Interval`)
  and, where the env supports it, the bias ``certificate``. Other entries are allowed.

A value of an ``int`` field is an int (not a bool), of a ``float`` field any real number (NaN
included: :func:`~cil_torchrl.evaluation.to_jsonable` writes it as ``null``), of a ``list`` any
sequence or set (the builder's parts may hold tuples and frozensets before they are written).
"""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, Literal, NotRequired, Required, TypedDict

__all__ = [
    "REQUIRED_METHODS",
    "ROUTES",
    "CERTIFICATE_ESTIMATES",
    "PI_BACKDOOR",
    "NOT_PI_BACKDOOR",
    "Interval",
    "MethodResult",
    "ViewRecord",
    "Identification",
    "Results",
    "check_typed",
    "method_names",
    "validate_results",
    "PolicyBounds",
    "BoundsResults",
    "validate_bounds",
    "build_results",
]

#: the methods every experiment reports, in display order
REQUIRED_METHODS = ("expert", "causal", "naive")
#: the estimates a ``results["certificate"]`` holds (each ``{"mean", "ci95"}``)
CERTIFICATE_ESTIMATES = ("first_order", "oracle_causal", "oracle_naive", "oracle_gap")
#: labels of a causal-view learner whose received sets are (not) a valid π-backdoor
PI_BACKDOOR = "π-backdoor imitator"
NOT_PI_BACKDOOR = "not a π-backdoor imitator"
#: the identification routes (``results["identification"]["route"]``)
ROUTES = ("pi-backdoor", "surrogate")
Route = Literal["pi-backdoor", "surrogate"]

#: a check attached to a field: ``(value, where)``, raising ``ValueError`` naming ``where``
Check = Callable[[Any, str], None]


# ---------------------------------------------------------------------------- field checks
def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _at_least(minimum: int) -> Check:
    def check(value: Any, where: str) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ValueError(f"{where} must be an int >= {minimum}, got {value!r}")

    return check


def _non_empty(value: Any, where: str) -> None:
    if not isinstance(value, str) or not value:
        raise ValueError(f"{where} must be a non-empty string, got {value!r}")


def _training_seeds(value: Any, where: str) -> None:
    if (
        not _is_collection(value)
        or not value
        or not all(isinstance(s, int) and not isinstance(s, bool) for s in value)
    ):
        raise ValueError(f"{where} must be a non-empty list of int training seeds, got {value!r}")
    if len(set(value)) != len(value):
        raise ValueError(f"{where} has repeated seeds: {list(value)!r}")


def _sets_of_nodes(value: Any, where: str) -> None:
    if not isinstance(value, Mapping):
        raise ValueError(
            f"{where} must map action nodes to sets of nodes, got {type(value).__name__}"
        )


def _node_names(value: Any, where: str) -> None:
    if not _is_collection(value) or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{where} must be a collection of node names, got {value!r}")


def _within(upper: float) -> Check:
    def check(value: Any, where: str) -> None:
        if value is not None and (not _is_number(value) or not 0.0 <= value <= upper + 1e-9):
            raise ValueError(f"{where} must lie in [0, {upper:g}], got {value!r}")

    return check


def _interval(centre_key: str) -> Check:
    """The entry's ``centre_key`` is finite and its ``ci95`` a pair containing it (or nulls)."""

    def check(entry: Any, where: str) -> None:
        centre = entry.get(centre_key)
        if not _is_number(centre) or not math.isfinite(centre):
            raise ValueError(f"{where}[{centre_key!r}] must be a finite number, got {centre!r}")
        ci = entry.get("ci95")
        if not isinstance(ci, Sequence) or isinstance(ci, str) or len(ci) != 2:
            raise ValueError(f"{where}['ci95'] must be a pair [lo, hi], got {ci!r}")
        lo, hi = (math.nan if v is None else v for v in ci)
        if not (_is_number(lo) and _is_number(hi)):
            raise ValueError(
                f"{where}['ci95'] must hold numbers (or null when not estimable), got {ci!r}"
            )
        if math.isnan(lo) != math.isnan(hi):
            raise ValueError(f"{where}['ci95'] has one end missing: {ci!r}")
        if not math.isnan(lo) and not lo <= centre <= hi:
            raise ValueError(f"{where}['ci95'] = {ci!r} does not contain {centre_key} = {centre!r}")

    return check


def _estimates(certificate: Any, where: str) -> None:
    for key in CERTIFICATE_ESTIMATES:
        if not isinstance(certificate.get(key), Mapping):
            raise ValueError(f"{where} is missing the estimate {key!r}")
        _interval("mean")(certificate[key], f"{where}[{key!r}]")


# ---------------------------------------------------------------------------- the layout
class _IntervalFields(TypedDict):
    mean: float
    ci95: list[float | None]


#: a mean and its 95 % interval (``[null, null]`` when not estimable, e.g. one seed)
Interval = Annotated[_IntervalFields, _interval("mean")]


class _MethodFields(TypedDict, total=False):
    """One method's evaluation (``aggregate_returns`` plus what the route measures).

    ``mean_return`` and ``ci95`` are required; the π-backdoor route adds action histograms,
    distances to the expert (``l1``, ``tv``), confusion matrices and budgets, the surrogate route
    the outcome histogram and the fitted policy (``y_histogram``, ``pi_x1``).
    """

    mean_return: Required[float]
    ci95: Required[list[float | None]]
    std: float
    n_episodes: int
    n_seeds: int
    per_seed: list[float]
    method: str
    view: str
    label: str
    l1: Annotated[float | None, _within(2.0)]
    tv: Annotated[float | None, _within(1.0)]
    budget: list[dict[str, Any]]
    action_histogram: list[float]
    confusion: dict[str, Any]
    w_variation: Any
    y_histogram: list[float]
    pi_x1: float
    exact_l1_y: float


#: one method's evaluation: its fields, its return's interval containing its mean
MethodResult = Annotated[_MethodFields, _interval("mean_return")]


class ViewRecord(TypedDict, total=False):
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

    route: Required[Route]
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
    ``"1"``, ..., ``"inf"``); the ``*_covered`` counts say on how many seeds the truth was inside,
    the ``*_ci_covered`` ones the same of the bounds widened by their finite-sample error
    (:mod:`cil_torchrl.bounds.confidence`; ``dp_ci`` only with a bootstrap).
    ``dp_true_gamma`` is the mean of the DP bounds at each seed's own Γ*, where every seed's is
    finite (the ``*_at_true_gamma`` counts use those, or the natural bounds where Γ* = ∞).
    The expert's entry has ``truth`` and ``identified`` (its mean return in the data) only.
    """

    truth: Any
    identified: float
    trajectory: list[float]
    trajectory_covered: int
    trajectory_covered_2se: int
    trajectory_ci_covered: int
    trajectory_width: float
    dp: dict[str, list[float]]
    dp_covered: dict[str, int]
    dp_covered_at_true_gamma: int
    dp_ci_covered: dict[str, int]
    dp_ci_covered_at_true_gamma: int
    dp_true_gamma: list[float]


class BoundsResults(TypedDict, total=False):
    """``bounds.json`` of ``cil-torchrl bounds`` (``docs/bounds.md``): the results' run fields
    (``env``, ``horizon``, ``episodes``, ``eval_episodes``, ``seeds``, ``eval_seeds``,
    ``identification``, ``config``, ``wall_time_s``) plus the Γ grid, per-seed ``runs`` (each with
    its robust imitator's ``certificate``) and the ``summary`` (a :class:`PolicyBounds` per policy,
    the paired ``gaps`` of the robust imitator's true return and the ``true_gamma``)."""

    env: Required[Annotated[str, _non_empty]]
    horizon: Required[Annotated[int, _at_least(1)]]
    episodes: Required[Annotated[int, _at_least(1)]]
    eval_episodes: int
    seeds: Required[Annotated[list[int], _training_seeds]]
    eval_seeds: list[int | None]
    identification: Required[Identification]
    config: dict[str, Any]
    gammas: Required[list[str]]
    runs: Required[list[dict[str, Any]]]
    summary: Required[dict[str, Any]]
    wall_time_s: float


class Results(TypedDict, total=False):
    """``results.json`` (see the module docstring); methods are top-level entries.

    ``z_sets`` is required on the π-backdoor route (files written before routes were recorded
    are π-backdoor ones); the surrogate route hands no adjustment set to a learner.
    """

    env: Required[Annotated[str, _non_empty]]
    horizon: Required[Annotated[int, _at_least(1)]]
    episodes: Required[Annotated[int, _at_least(1)]]
    eval_episodes: int
    seeds: Required[Annotated[list[int], _training_seeds]]
    eval_seeds: list[int]
    confounding_strength: float
    preset: str | None
    identification: Identification
    z_sets: NotRequired[Annotated[dict[str, Annotated[list[str], _node_names]], _sets_of_nodes]]
    identified_z_sets: dict[str, list[str]]
    view: ViewRecord
    config: dict[str, Any]
    config_hash: str
    wall_time_s: float
    gap: Interval
    certificate: Annotated[dict[str, Any], _estimates]


# ---------------------------------------------------------------------------- the walk
def _is_collection(value: Any) -> bool:
    return isinstance(value, (Sequence, set, frozenset)) and not isinstance(value, (str, bytes))


def _is_typed_dict(hint: Any) -> bool:
    return isinstance(hint, type) and issubclass(hint, dict) and hasattr(hint, "__total__")


_SCALARS: dict[Any, tuple[Callable[[Any], bool], str]] = {
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an int"),
    float: (_is_number, "a number"),
    str: (lambda v: isinstance(v, str), "a string"),
    bool: (lambda v: isinstance(v, bool), "a bool"),
    type(None): (lambda v: v is None, "null"),
}


def _required_keys(typed_dict: type) -> list[str]:
    """The keys ``typed_dict`` requires, in declaration order (read from the hints themselves:
    under postponed annotations the class's own ``__required_keys__`` misses ``Required[...]``)."""
    required = []
    for key, hint in typing.get_type_hints(typed_dict, include_extras=True).items():
        origin = typing.get_origin(hint)
        if origin is Required or (typed_dict.__total__ and origin is not NotRequired):
            required.append(key)
    return required


def _matches(value: Any, hint: Any, where: str) -> bool:
    try:
        check_typed(value, hint, where)
    except ValueError:
        return False
    return True


def check_typed(value: Any, hint: Any, where: str = "results") -> None:
    """Checks ``value`` against the type ``hint``: a ``TypedDict`` (its required keys, and each
    key it declares), ``list[X]``, ``dict[str, X]``, ``X | Y``, a ``Literal``, a scalar, ``Any``,
    and the checks of an ``Annotated[X, check, ...]`` (each ``check(value, where)``; for a
    mapping type they run once the value is known to be a mapping, before its keys).

    Raises:
        ValueError: naming the first entry (``where`` and its keys) that does not fit.

    Examples:
        >>> check_typed({"mean": 1.0, "ci95": [0.5, 1.5]}, Interval, "gap")
        >>> check_typed({"mean": 1.0, "ci95": [1.5, 2.5]}, Interval, "gap")
        Traceback (most recent call last):
        ...
        ValueError: gap['ci95'] = [1.5, 2.5] does not contain mean = 1.0
        >>> check_typed({"route": "other"}, Identification, "identification")
        Traceback (most recent call last):
        ...
        ValueError: identification['route'] must be one of ('pi-backdoor', 'surrogate'), got 'other'
    """
    origin = typing.get_origin(hint)
    if origin is Annotated:
        base, *checks = typing.get_args(hint)
        if (_is_typed_dict(base) or typing.get_origin(base) is dict) and not isinstance(
            value, Mapping
        ):
            raise ValueError(f"{where} must be a mapping, got {type(value).__name__}")
        for check in checks:
            check(value, where)
        check_typed(value, base, where)
    elif origin in (Required, NotRequired):
        check_typed(value, typing.get_args(hint)[0], where)
    elif hint is Any:
        return
    elif _is_typed_dict(hint):
        if not isinstance(value, Mapping):
            raise ValueError(f"{where} must be a mapping, got {type(value).__name__}")
        fields = typing.get_type_hints(hint, include_extras=True)
        missing = [key for key in _required_keys(hint) if key not in value]
        if missing:
            raise ValueError(f"{where} is missing {', '.join(map(repr, missing))}")
        for key, field in fields.items():
            if key in value:
                check_typed(value[key], field, f"{where}[{key!r}]")
    elif origin is Literal:
        if value not in typing.get_args(hint):
            raise ValueError(f"{where} must be one of {typing.get_args(hint)}, got {value!r}")
    elif origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if not any(_matches(value, option, where) for option in options):
            for option in options:  # the error of the first non-null alternative
                if option is not type(None):
                    check_typed(value, option, where)
    elif origin is list:
        if not _is_collection(value):
            raise ValueError(f"{where} must be a list, got {type(value).__name__}")
        (item,) = typing.get_args(hint)
        for i, v in enumerate(value):
            check_typed(v, item, f"{where}[{i}]")
    elif origin is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{where} must be a mapping, got {type(value).__name__}")
        _, item = typing.get_args(hint)
        for key, v in value.items():
            check_typed(v, item, f"{where}[{key!r}]")
    elif hint in _SCALARS:
        test, name = _SCALARS[hint]
        if not test(value):
            raise ValueError(f"{where} must be {name}, got {value!r}")
    else:
        raise TypeError(f"the schema has a type check_typed cannot read: {hint!r}")


def method_names(results: Mapping[str, Any]) -> list[str]:
    """The methods of ``results``: the required ones first, then extra ones in insertion order.

    Examples:
        >>> method_names(
        ...     {
        ...         "naive": {"mean_return": 1},
        ...         "gan": {"mean_return": 2},
        ...         "expert": {"mean_return": 3},
        ...         "causal": {"mean_return": 2},
        ...     }
        ... )
        ['expert', 'causal', 'naive', 'gan']
    """
    extra = [
        key
        for key, value in results.items()
        if key not in REQUIRED_METHODS and isinstance(value, Mapping) and "mean_return" in value
    ]
    return [m for m in REQUIRED_METHODS if m in results] + extra


def validate_results(results: Mapping[str, Any]) -> None:
    """Checks ``results`` against the schema (:class:`Results`, each method a
    :class:`MethodResult`; see the module docstring).

    Raises:
        ValueError: naming the first missing or malformed entry.

    Examples:
        >>> validate_results({"env": "toy"})
        Traceback (most recent call last):
        ...
        ValueError: results is missing 'horizon', 'episodes', 'seeds', 'z_sets', ...
    """
    if not isinstance(results, Mapping):
        raise ValueError(f"results must be a mapping, got {type(results).__name__}")
    identification = results.get("identification")
    if isinstance(identification, Mapping) and "route" in identification:
        check_typed(
            identification["route"], Route, "results['identification']['route']"
        )  # first: the route decides what else is required
        route = identification["route"]
    else:
        route = None
    fields = typing.get_type_hints(Results)
    sets = () if route == "surrogate" else ("z_sets",)
    required = [k for k in fields if k in _required_keys(Results) or k in sets]
    missing = [key for key in (*required, *REQUIRED_METHODS) if key not in results]
    if missing:
        raise ValueError(f"results is missing {', '.join(map(repr, missing))}")
    check_typed(results, Results)
    for method in method_names(results):
        check_typed(results[method], MethodResult, f"results[{method!r}]")


def validate_bounds(record: Mapping[str, Any]) -> None:
    """Checks a ``bounds.json`` record against the schema (:class:`BoundsResults`, each policy
    of its ``summary`` a :class:`PolicyBounds`, its ``gaps`` :class:`Interval` s).

    Raises:
        ValueError: naming the first missing or malformed entry.

    Examples:
        >>> validate_bounds({"env": "xor-bandit"})
        Traceback (most recent call last):
        ...
        ValueError: bounds is missing 'horizon', 'episodes', 'seeds', 'identification', ...
    """
    check_typed(record, BoundsResults, "bounds")
    for name, entry in record["summary"].items():
        where = f"bounds['summary'][{name!r}]"
        if name == "gaps":
            check_typed(entry, dict[str, Interval], where)
        elif name == "true_gamma":
            check_typed(entry, str, where)
        else:
            check_typed(entry, Required[PolicyBounds], where)
            if "truth" not in entry:
                raise ValueError(f"{where} is missing 'truth'")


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
