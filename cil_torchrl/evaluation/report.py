"""Experiment reports: ``results.json`` (validated), ``summary.md`` and a terminal table.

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

from cil_torchrl._io import (  # re-exported: their documented home before cil_torchrl._io
    atomic_write_text,
    temporary_sibling,
)

__all__ = [
    "REQUIRED_METHODS",
    "ROUTES",
    "CERTIFICATE_ESTIMATES",
    "PI_BACKDOOR",
    "NOT_PI_BACKDOOR",
    "labelled",
    "RESULTS_FILENAME",
    "SUMMARY_FILENAME",
    "to_jsonable",
    "validate_results",
    "method_names",
    "temporary_sibling",
    "atomic_write_text",
    "write_results",
    "load_results",
    "format_table",
    "write_summary",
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
SUMMARY_FILENAME = "summary.md"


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


# ---------------------------------------------------------------------------- rendering
def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _fmt_ci(ci: Sequence[Any]) -> str:
    if any(v is None or (isinstance(v, float) and math.isnan(v)) for v in ci):
        return "n/a"
    return f"[{_fmt(ci[0])}, {_fmt(ci[1])}]"


def labelled(method: str, entry: Mapping[str, Any]) -> str:
    """The method's display name: labelled when its learner is not a π-backdoor imitator.

    Examples:
        >>> (
        ...     labelled("causal", {"label": NOT_PI_BACKDOOR}),
        ...     labelled("causal", {"label": PI_BACKDOOR}),
        ... )
        ('causal (not a π-backdoor imitator)', 'causal')
    """
    return f"{method} ({NOT_PI_BACKDOOR})" if entry.get("label") == NOT_PI_BACKDOOR else method


def _rows(results: Mapping[str, Any]) -> list[list[str]]:
    header = ["method", "mean return", "95% CI", "seeds", "episodes", "L1", "TV"]
    rows = [header]
    for method in method_names(results):
        entry = results[method]
        rows.append(
            [
                labelled(method, entry),
                _fmt(entry["mean_return"]),
                _fmt_ci(entry["ci95"]),
                _fmt(entry.get("n_seeds")),
                _fmt(entry.get("n_episodes")),
                _fmt(entry.get("l1")),
                _fmt(entry.get("tv")),
            ]
        )
    return rows


def _gap_line(results: Mapping[str, Any]) -> str | None:
    gap = results.get("gap")
    if gap is None:
        return None
    seeds = len(results.get("seeds", ())) or "?"
    verdict = ""
    lo, hi = gap["ci95"]
    if lo is not None and hi is not None:
        verdict = (
            " (significant: the interval excludes 0)"
            if lo > 0 or hi < 0
            else " (not significant: the interval contains 0)"
        )
    interval = f"{_fmt(gap['mean'])} {_fmt_ci(gap['ci95'])}"
    return f"causal - naive (paired over {seeds} seeds): {interval}{verdict}"


def _certificate_lines(results: Mapping[str, Any]) -> list[str]:
    """The certificate's estimates, one line each (empty without a certificate)."""
    certificate = results.get("certificate")
    if not certificate:
        return []
    labels = {
        "oracle_causal": "oracle causal imitator",
        "oracle_naive": "oracle naive imitator",
        "oracle_gap": "oracle gap (causal - naive, paired over episodes)",
        "first_order": "first-order gap (causal - naive, importance-weighted)",
    }
    return [
        f"{label}: {_fmt(certificate[k]['mean'])} {_fmt_ci(certificate[k]['ci95'])}"
        for k, label in labels.items()
    ]


def format_table(results: Mapping[str, Any]) -> str:
    """The methods of ``results`` as an aligned plain-text table (for the terminal).

    Examples:
        >>> res = {
        ...     "expert": {"mean_return": 1.0, "ci95": [0.9, 1.1]},
        ...     "causal": {"mean_return": 0.95, "ci95": [0.9, 1.0], "tv": 0.05},
        ... }
        >>> print(format_table(res))
        method  mean return  95% CI      seeds  episodes  L1   TV
        expert  1            [0.9, 1.1]  n/a    n/a       n/a  n/a
        causal  0.95         [0.9, 1]    n/a    n/a       n/a  0.05
    """
    safe = to_jsonable(results)
    rows = _rows(safe)
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = [
        "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        for row in rows
    ]
    gap = _gap_line(safe)
    certificate = _certificate_lines(safe)
    if certificate:
        certificate = ["bias certificate (no training):", *(f"  {line}" for line in certificate)]
    return "\n".join(lines + ([gap] if gap else []) + certificate)


def _view_lines(results: Mapping[str, Any]) -> list[str]:
    """The summary's sets section: the causal view's verdict, then each received set (the
    surrogate route: the surrogate and its identification formula instead)."""
    identification = results.get("identification")
    if isinstance(identification, Mapping) and identification.get("route") == "surrogate":
        surrogate = ", ".join(identification.get("surrogate", ())) or "none"
        return [
            "## Identification: imitation surrogate (no π-backdoor set exists)",
            "",
            f"- surrogate S: {{{surrogate}}}",
            f"- P(s | do(x)) by the {identification.get('formula_kind', '')} formula: "
            f"`{identification.get('formula', '')}`",
            f"- {identification.get('reason', '')}",
        ]
    view = results.get("view")
    checks = view.get("actions", {}) if isinstance(view, Mapping) else {}
    lines = []
    if isinstance(view, Mapping):
        window = view.get("window")
        memory = "the full history" if window is None else f"a window of {window} step(s)"
        lines += [
            "## Causal view",
            "",
            f"- sets: {view.get('kind')}, over {memory} (the naive learner: the same)",
        ]
        if view.get("valid"):
            lines.append(
                "- verdict: a valid (sequential) π-backdoor — the causal learner is a "
                "π-backdoor imitator"
            )
        else:
            lines.append(
                f"- verdict: **not** a valid π-backdoor — the causal learner is {NOT_PI_BACKDOOR}: "
                f"{view.get('reason')}"
            )
        identified = results.get("identified_z_sets")
        if isinstance(identified, Mapping) and identified:
            sizes = [len(z) for z in identified.values()]
            lines.append(
                "- identified sets (`identified_z_sets` in results.json): "
                f"{min(sizes)}–{max(sizes)} nodes"
            )
        lines.append("")
    lines += ["## Adjustment sets (Z) the causal learner receives", ""]
    if not results["z_sets"]:
        return lines + ["- none"]
    for action, z in results["z_sets"].items():
        check = checks.get(action)
        tag = (
            ""
            if check is None
            else f" ({check['size']}, {'valid' if check['valid'] else 'NOT valid'})"
        )
        lines.append(f"- `{action}`{tag}: {{{', '.join(z)}}}")
    return lines


def write_summary(
    out_dir: str | os.PathLike,
    results: Mapping[str, Any],
    plots: Mapping[str, str | os.PathLike] | Sequence[str | os.PathLike] = (),
) -> Path:
    """Writes ``out_dir/summary.md``: settings, a table of methods, the Z sets and the plots.

    Args:
        out_dir: the experiment's folder.
        results: validated results (see the module docstring).
        plots: figure paths, optionally keyed by a caption; paths inside ``out_dir`` are
            written relative to it so the summary renders wherever the folder is moved.

    Returns:
        The path of ``summary.md``.
    """
    safe = to_jsonable(results)
    validate_results(safe)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = _rows(safe)
    lines = [
        f"# Causal vs naive imitation: {safe['env']}",
        "",
        f"- horizon: {safe['horizon']}",
        f"- expert episodes per seed: {safe['episodes']}",
        *(
            [f"- evaluation episodes per method and seed: {safe['eval_episodes']}"]
            if "eval_episodes" in safe
            else []
        ),
        f"- training seeds: {', '.join(map(str, safe['seeds']))}",
        *([f"- preset: {safe['preset']}"] if safe.get("preset") else []),
        *(
            [f"- confounding strength: {_fmt(safe['confounding_strength'])}"]
            if "confounding_strength" in safe
            else []
        ),
        "",
        "## Returns",
        "",
        "| " + " | ".join(rows[0]) + " |",
        "|" + "|".join("---" for _ in rows[0]) + "|",
        *("| " + " | ".join(row) + " |" for row in rows[1:]),
    ]
    gap = _gap_line(safe)
    if gap:
        lines += ["", gap]
    certificate = _certificate_lines(safe)
    if certificate:
        cert = safe["certificate"]
        lines += [
            "",
            "## Bias certificate (before training)",
            "",
            f"Perfectly fitted imitators inside the env (hidden cue `{cert.get('cue', '?')}` "
            f"resampled from its conditional), {cert.get('eval_episodes', '?')} held-out "
            f"episodes each; first-order estimate from {cert.get('episodes', '?')} expert "
            "episodes with latents. 95 % intervals over episodes.",
            "",
            *(f"- {line}" for line in certificate),
        ]
    lines += ["", *_view_lines(safe)]
    named = plots.items() if isinstance(plots, Mapping) else ((Path(p).stem, p) for p in plots)
    plot_lines = []
    for caption, plot in named:
        plot = Path(plot)
        try:
            shown = plot.resolve().relative_to(out_dir.resolve())
        except ValueError:
            shown = plot
        plot_lines += [f"### {caption}", "", f"![{caption}]({shown.as_posix()})", ""]
    if plot_lines:
        lines += ["", "## Plots", "", *plot_lines]
    path = out_dir / SUMMARY_FILENAME
    path.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return path
