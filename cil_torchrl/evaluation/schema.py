"""``results.json``: its validation against the schema, its JSON form, writing and reading it.

The results of one experiment are a plain dict:

.. code-block:: python

    {
        "env": "highway", "horizon": 100, "episodes": 1000, "seeds": [0, 1, 2],
        "z_sets": {"X0": ["D0"], "X1": ["D0", "D1", "X0"], ...},
        "expert": {"mean_return": 1356.2, "ci95": [1340.1, 1372.3], ...},
        "causal": {"mean_return": 969.6, "ci95": [...], "tv": 0.10, ...},
        "naive":  {"mean_return": 777.6, "ci95": [...], "tv": 0.13, ...},
        "gap": {"mean": 192.0, "ci95": [...]},      # optional: causal - naive (paired_gap)
        "certificate": {"first_order": {"mean": ..., "ci95": [...]}, "oracle_causal": {...},
                        "oracle_naive": {...}, "oracle_gap": {...}, ...},  # optional (certify)
        ...                                         # extra methods / keys are allowed
    }

A *method* is any top-level entry holding a ``"mean_return"``; ``expert``, ``causal`` and
``naive`` are required. Method entries may carry ``"l1"`` / ``"tv"`` (distance between the
method's and the expert's outcome histograms) and any extra statistics.

:func:`to_jsonable` converts tensors, numpy values, sets / frozensets (sorted), tuples, paths and
dataclasses; non-finite floats become ``null`` so the file is strict JSON that any reader accepts
(an interval that cannot be estimated, e.g. from one seed, is written as ``[null, null]``).
:func:`write_results` validates before writing and writes atomically, so a crash never leaves a
half-written file behind; :func:`load_results` names the file and position of a truncated or
corrupt one.

The schema's types are the ``TypedDict`` s of :mod:`cil_torchrl.evaluation.results`; rendering
(``summary.md``, the terminal table) is :mod:`cil_torchrl.evaluation.report`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cil_torchrl._io import atomic_write_text

__all__ = [
    "REQUIRED_METHODS",
    "ROUTES",
    "CERTIFICATE_ESTIMATES",
    "PI_BACKDOOR",
    "NOT_PI_BACKDOOR",
    "RESULTS_FILENAME",
    "to_jsonable",
    "validate_results",
    "method_names",
    "write_results",
    "load_results",
]

#: the methods every experiment reports, in display order
REQUIRED_METHODS = ("expert", "causal", "naive")
#: the estimates a ``results["certificate"]`` holds (each ``{"mean", "ci95"}``)
CERTIFICATE_ESTIMATES = ("first_order", "oracle_causal", "oracle_naive", "oracle_gap")
#: labels of a causal-view learner whose received sets are (not) a valid π-backdoor
PI_BACKDOOR = "π-backdoor imitator"
NOT_PI_BACKDOOR = "not a π-backdoor imitator"
RESULTS_FILENAME = "results.json"
#: the identification routes (``results["identification"]["route"]``)
ROUTES = ("pi-backdoor", "surrogate")


# ---------------------------------------------------------------------------- JSON conversion
def to_jsonable(obj: Any, _path: str = "results") -> Any:
    """A strict-JSON copy of ``obj`` (dicts, lists, str, finite floats, ints, bools, None).

    Tensors and numpy arrays become (nested) lists, 0-d ones scalars; sets and frozensets become
    sorted lists; tuples lists; paths strings; dataclasses dicts; NaN and infinities ``None``.
    Mapping keys must be strings (ints are converted).

    Raises:
        ValueError: naming the offending entry, for a value of any other type.

    Examples:
        >>> import torch
        >>> to_jsonable({"z": frozenset({"W0", "D0"}), "r": torch.tensor([1.5, float("nan")])})
        {'z': ['D0', 'W0'], 'r': [1.5, None]}
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)) and not isinstance(obj, np.bool_):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, torch.Tensor):
        obj = obj.detach().cpu().numpy()
    if isinstance(obj, np.ndarray):
        if obj.dtype == object or not (np.issubdtype(obj.dtype, np.number) or obj.dtype == bool):
            raise ValueError(f"{_path} is an array of dtype {obj.dtype}, which has no JSON form")
        return to_jsonable(obj.tolist(), _path)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        out = {}
        for key, value in obj.items():
            if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
                key = str(int(key))
            if not isinstance(key, str):
                raise ValueError(
                    f"{_path} has a key {key!r} of type {type(key).__name__}; keys must be strings"
                )
            out[key] = to_jsonable(value, f"{_path}[{key!r}]")
        return out
    if isinstance(obj, (set, frozenset)):
        items = [to_jsonable(v, f"{_path}{{...}}") for v in obj]
        return sorted(items, key=lambda v: (type(v).__name__, json.dumps(v)))
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, f"{_path}[{i}]") for i, v in enumerate(obj)]
    raise ValueError(f"{_path} has type {type(obj).__name__}, which has no JSON form")


# ---------------------------------------------------------------------------- schema
def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_int(results: Mapping[str, Any], key: str, minimum: int) -> None:
    value = results[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"results[{key!r}] must be an int >= {minimum}, got {value!r}")


def _check_interval(where: str, entry: Mapping[str, Any], centre_key: str) -> None:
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
    """Checks the results schema (see the module docstring).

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
    route = identification.get("route") if isinstance(identification, Mapping) else None
    if identification is not None and "route" in identification and route not in ROUTES:
        raise ValueError(
            f"results['identification']['route'] must be one of {ROUTES}, got {route!r}"
        )
    # z_sets: what a π-backdoor learner receives (files written before routes were recorded are
    # π-backdoor ones); the surrogate route hands no adjustment set to a learner
    sets = () if route == "surrogate" else ("z_sets",)
    required = ("env", "horizon", "episodes", "seeds", *sets, *REQUIRED_METHODS)
    missing = [key for key in required if key not in results]
    if missing:
        raise ValueError(f"results is missing {', '.join(map(repr, missing))}")
    if not isinstance(results["env"], str) or not results["env"]:
        raise ValueError(f"results['env'] must be a non-empty string, got {results['env']!r}")
    _check_int(results, "horizon", 1)
    _check_int(results, "episodes", 1)
    seeds = results["seeds"]
    if (
        not isinstance(seeds, Sequence)
        or isinstance(seeds, str)
        or not seeds
        or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)
    ):
        raise ValueError(
            f"results['seeds'] must be a non-empty list of int training seeds, got {seeds!r}"
        )
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"results['seeds'] has repeated seeds: {list(seeds)!r}")
    z_sets = results.get("z_sets", {})
    if not isinstance(z_sets, Mapping):
        raise ValueError(
            f"results['z_sets'] must map action nodes to sets of nodes, got {type(z_sets).__name__}"
        )
    for action, z in z_sets.items():
        collection = isinstance(z, (Sequence, set, frozenset)) and not isinstance(z, str)
        if not collection or not all(isinstance(v, str) for v in z):
            raise ValueError(
                f"results['z_sets'][{action!r}] must be a collection of node names, got {z!r}"
            )
    for method in method_names(results):
        entry = results[method]
        if not isinstance(entry, Mapping):
            raise ValueError(f"results[{method!r}] must be a mapping, got {type(entry).__name__}")
        _check_interval(f"results[{method!r}]", entry, "mean_return")
        for key, upper in (("l1", 2.0), ("tv", 1.0)):
            if key in entry and entry[key] is not None:
                value = entry[key]
                if not _is_number(value) or not 0.0 <= value <= upper + 1e-9:
                    raise ValueError(
                        f"results[{method!r}][{key!r}] must lie in [0, {upper:g}], got {value!r}"
                    )
    if "gap" in results:
        if not isinstance(results["gap"], Mapping):
            raise ValueError("results['gap'] must be a mapping with 'mean' and 'ci95'")
        _check_interval("results['gap']", results["gap"], "mean")
    if "certificate" in results:
        certificate = results["certificate"]
        if not isinstance(certificate, Mapping):
            raise ValueError("results['certificate'] must be a mapping of estimates")
        for key in CERTIFICATE_ESTIMATES:
            if not isinstance(certificate.get(key), Mapping):
                raise ValueError(f"results['certificate'] is missing the estimate {key!r}")
            _check_interval(f"results['certificate'][{key!r}]", certificate[key], "mean")


def write_results(out_dir: str | os.PathLike, results: Mapping[str, Any]) -> Path:
    """Validates ``results`` and writes ``out_dir/results.json`` atomically.

    Returns:
        The path of the written file.

    Examples:
        >>> import tempfile
        >>> res = {
        ...     "env": "toy",
        ...     "horizon": 1,
        ...     "episodes": 10,
        ...     "seeds": [0],
        ...     "z_sets": {"X": {"Z"}},
        ...     "expert": {"mean_return": 1.0, "ci95": [float("nan")] * 2},
        ...     "causal": {"mean_return": 0.9, "ci95": [0.8, 1.0]},
        ...     "naive": {"mean_return": 0.7, "ci95": [0.6, 0.8]},
        ... }
        >>> path = write_results(tempfile.mkdtemp(), res)
        >>> load_results(path)["expert"]["ci95"]
        [None, None]
    """
    safe = to_jsonable(results)
    validate_results(safe)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / RESULTS_FILENAME
    text = json.dumps(safe, indent=2, allow_nan=False) + "\n"
    return atomic_write_text(path, text)


def load_results(path: str | os.PathLike) -> dict[str, Any]:
    """Reads and validates a ``results.json`` (or the ``results.json`` inside a folder).

    Raises:
        FileNotFoundError: when there is no such file.
        ValueError: when the file is truncated, not JSON, or breaks the schema.
    """
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS_FILENAME
    raw = path.read_bytes()
    if not raw.strip():
        raise ValueError(f"{path} is empty; rerun the experiment to regenerate it")
    try:
        results = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        if isinstance(err, json.JSONDecodeError):
            reason = f"{err.msg} at line {err.lineno}, column {err.colno}"
        else:
            reason = str(err)
        raise ValueError(
            f"{path} is truncated or corrupt (not valid JSON: {reason}); "
            "rerun the experiment to regenerate it"
        ) from err
    try:
        validate_results(results)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err
    return results
