"""``results.json`` on disk: its JSON form, written validated and atomically, read back checked.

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

The schema, and the validation read from it, is :mod:`cil_torchrl.evaluation.results`;
rendering (``summary.md``, the terminal table) is :mod:`cil_torchrl.evaluation.report`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cil_torchrl._io import atomic_write_text
from cil_torchrl.evaluation.results import validate_results

__all__ = ["RESULTS_FILENAME", "to_jsonable", "write_results", "load_results"]

RESULTS_FILENAME = "results.json"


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
