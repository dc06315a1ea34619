"""Experiment reports: ``summary.md`` and a terminal table, rendered from validated results.

The results themselves (their schema, validation, JSON form and files) are
:mod:`cil_torchrl.evaluation.results_io`, whose names this module re-exports where they were
documented before.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cil_torchrl._io import (  # re-exported: their documented home before cil_torchrl._io
    atomic_write_text,
    temporary_sibling,
)
from cil_torchrl.evaluation.results import (  # re-exported: their documented home
    CERTIFICATE_ESTIMATES,
    NOT_PI_BACKDOOR,
    PI_BACKDOOR,
    REQUIRED_METHODS,
    ROUTES,
    method_names,
    validate_results,
)
from cil_torchrl.evaluation.results_io import (  # re-exported: their documented home
    RESULTS_FILENAME,
    load_results,
    to_jsonable,
    write_results,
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

SUMMARY_FILENAME = "summary.md"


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
