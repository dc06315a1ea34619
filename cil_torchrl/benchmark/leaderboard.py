"""The leaderboard: one typed row per task, its markdown and its figure.

Each row holds, over the task's training seeds:

* every method's mean return and its **normalised score**, as Atari and D4RL report it,
  ``100 · (R − R_random) / (R_expert − R_random)``, with the task's mean random and expert
  returns as references (measured on the same evaluation seeds as every method) and each seed's
  return normalised, then averaged with a 95 % Student-t interval: 0 is the random policy and
  100 the expert (no score where the expert does not beat random);
* the paired causal − naive gap with its interval and seed count, and the bias certificate's
  oracle gap (the gap of perfectly fitted imitators, computed before any training);
* two checks, reported as measured and never tuned: an ``s = 1`` task's trained gap agrees in
  sign with its oracle gap (where both are significant), and an ``s = 0`` control's gap
  interval contains 0.

:func:`build_leaderboard` makes the rows from each task's ``results.json``;
:func:`render_markdown` and :func:`render_compact` write the tables (the README's is the compact
one), :func:`plot_leaderboard` the figure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypedDict

from cil_torchrl.benchmark.tasks import Task
from cil_torchrl.evaluation import mean_ci95, paired_gap
from cil_torchrl.evaluation.results import check_typed

__all__ = [
    "LEADERBOARD_VERSION",
    "Interval",
    "MethodScore",
    "Row",
    "Leaderboard",
    "normalised_scores",
    "build_row",
    "build_leaderboard",
    "validate_leaderboard",
    "with_superseded_note",
    "render_markdown",
    "render_compact",
    "best_method",
    "README_BEGIN",
    "README_END",
    "readme_block",
    "update_readme",
    "plot_leaderboard",
]

#: the layout version of ``leaderboard.json``
LEADERBOARD_VERSION = 2


class Interval(TypedDict):
    """A mean over training seeds, its 95 % interval (``None`` bounds: one seed) and ``n``."""

    mean: float
    ci95: list[float | None]
    n: int


class MethodScore(TypedDict):
    """One method on one task: its return and normalised score."""

    method: str
    view: str
    label: str
    mean_return: Interval
    score: Interval | None


class Row(TypedDict):
    """One task of the leaderboard."""

    task: str
    spec_hash: str
    env: str
    strength: float
    control_of: str | None
    route: str
    seeds: int
    expert: Interval
    random: Interval | None
    methods: list[MethodScore]
    gap: Interval
    oracle_gap: Interval | None
    winner: str
    runner_up: str | None
    lead: Interval | None
    check: str


class Leaderboard(TypedDict):
    """``leaderboard.json``."""

    version: int
    rows: list[Row]


def normalised_scores(returns: Sequence[float], random: float, expert: float) -> list[float]:
    """``100 · (R − R_random) / (R_expert − R_random)`` of each seed's return ``R``.

    As in D4RL, the references are the task's mean random and expert returns (over its seeds,
    on its evaluation seeds), constants of the task; the interval of the scores is then the
    method's own variation over seeds.

    Raises:
        ValueError: where the expert does not beat the random policy (no score is defined).

    Examples:
        >>> normalised_scores([5.0, 8.0], random=0.0, expert=10.0)
        [50.0, 80.0]
    """
    if not expert > random:
        raise ValueError(f"the expert ({expert}) does not beat the random policy ({random})")
    return [100.0 * (r - random) / (expert - random) for r in returns]


def _interval(values: Sequence[float]) -> Interval:
    ci = mean_ci95(list(values))
    return {"mean": float(ci["mean"]), "ci95": list(ci["ci95"]), "n": len(values)}


def _from_results(entry: Mapping[str, Any]) -> Interval:
    """A results.json interval (``{"mean", "ci95", "n"}`` or a method's ``mean_return``)."""
    mean = entry["mean"] if "mean" in entry else entry["mean_return"]
    n = entry.get("n", entry.get("n_seeds", len(entry.get("per_seed", ()))))
    return {"mean": float(mean), "ci95": list(entry["ci95"]), "n": int(n)}


def _excludes_zero(interval: Interval | None) -> bool | None:
    if interval is None or None in interval["ci95"]:
        return None
    lo, hi = interval["ci95"]
    return lo > 0 or hi < 0


def _check(task: Task, gap: Interval, oracle: Interval | None) -> str:
    """The row's check in words (an ``s = 0`` control, or an ``s = 1`` task's sign)."""
    significant = _excludes_zero(gap)
    if task.strength == 0:
        if significant is None:
            return "control: interval not estimable"
        return "control: gap contains 0" if not significant else "control: GAP EXCLUDES 0"
    if oracle is None:
        return "no certificate for this env"
    if not significant:
        return "trained gap not significant"
    if not _excludes_zero(oracle):
        return "oracle gap not significant"
    agree = (gap["mean"] > 0) == (oracle["mean"] > 0)
    return "sign agrees with the oracle gap" if agree else "SIGN DISAGREES with the oracle gap"


def build_row(task: Task, results: Mapping[str, Any]) -> Row:
    """The leaderboard row of ``task`` from its ``results.json``.

    Every method entry of the results (``causal``, ``naive`` and the others by name) becomes a
    :class:`MethodScore`; the random policy is the normaliser (scores are ``None`` without it,
    as on the surrogate route).

    Raises:
        ValueError: results of another task (their config does not match the task's spec).
    """
    if results.get("seeds") is not None and list(results["seeds"]) != list(task.seeds):
        raise ValueError(f"these results ran seeds {results['seeds']}, {task.id} runs {task.seeds}")
    expert = results["expert"]["per_seed"]
    methods = {
        key: entry
        for key, entry in results.items()
        if isinstance(entry, Mapping) and "mean_return" in entry and key != "expert"
    }
    random = next((e for e in methods.values() if e.get("method") == "random"), None)
    random_seeds = random["per_seed"] if random is not None else None
    expert_mean = sum(expert) / len(expert)
    random_mean = sum(random_seeds) / len(random_seeds) if random_seeds is not None else None
    scorable = random_mean is not None and expert_mean > random_mean
    scores: list[MethodScore] = []
    for key, entry in methods.items():
        name = entry.get("method", key)
        if name == "random":
            continue
        score = None
        if scorable:
            score = _interval(normalised_scores(entry["per_seed"], random_mean, expert_mean))
        scores.append(
            {
                "method": name,
                "view": entry.get("view", key),
                "label": entry.get("label", ""),
                "mean_return": _from_results(entry),
                "score": score,
            }
        )
    gap = _from_results(results["gap"])
    certificate = results.get("certificate") or {}
    oracle = certificate.get("oracle_gap")
    oracle_gap = None
    if oracle is not None:
        oracle_gap = {
            "mean": float(oracle["mean"]),
            "ci95": list(oracle["ci95"]),
            "n": int(oracle.get("n", len(task.seeds))),
        }
    ranked = sorted(scores, key=lambda s: s["mean_return"]["mean"], reverse=True)
    best, second = ranked[0], (ranked[1] if len(ranked) > 1 else None)
    lead = None
    if second is not None:  # paired over the training seeds: every method ran on each seed
        per_seed = {e.get("method", k): e["per_seed"] for k, e in methods.items()}
        difference = paired_gap(per_seed[best["method"]], per_seed[second["method"]])
        lead = {
            "mean": float(difference["mean"]),
            "ci95": list(difference["ci95"]),
            "n": int(difference["n"]),
        }
    return {
        "task": task.id,
        "spec_hash": task.spec_hash(),
        "env": task.env,
        "strength": task.strength,
        "control_of": task.control_of,
        "route": task.route,
        "seeds": len(task.seeds),
        "expert": _interval(expert),
        "random": _interval(random_seeds) if random_seeds is not None else None,
        "methods": scores,
        "gap": gap,
        "oracle_gap": oracle_gap,
        "winner": best["method"],
        "runner_up": second["method"] if second is not None else None,
        "lead": lead,
        "check": _check(task, gap, oracle_gap)
        + ("" if scorable or random_mean is None else "; the expert does not beat random: no score")
        + _superseded_note(task.id),
    }


def build_leaderboard(rows: Sequence[Row]) -> Leaderboard:
    """The validated leaderboard of ``rows`` (in the order given)."""
    board: Leaderboard = {"version": LEADERBOARD_VERSION, "rows": list(rows)}
    validate_leaderboard(board)
    return board


def validate_leaderboard(board: Any) -> Leaderboard:
    """Checks ``board`` against :class:`Leaderboard` (the results schema's own validator,
    :func:`~cil_torchrl.evaluation.results.check_typed`, over the TypedDicts above: the one
    definition of the layout) and that task ids are unique.

    Raises:
        ValueError: naming the first entry that does not fit.
    """
    check_typed(board, Leaderboard, "leaderboard")
    ids = [row["task"] for row in board["rows"]]
    if len(set(ids)) != len(ids):
        raise ValueError(f"a task appears twice on the leaderboard: {ids}")
    return board


def _fmt(interval: Interval | None, digits: int = 1) -> str:
    if interval is None:
        return "—"
    mean, (lo, hi) = interval["mean"], interval["ci95"]
    if lo is None or hi is None:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _digits(row: Row) -> int:
    scale = abs(row["expert"]["mean"]) or 1.0
    return max(1, min(4, 2 - math.floor(math.log10(scale)))) if scale < 10 else 1


def _score(row: Row, method: str) -> str:
    entry = next((m for m in row["methods"] if m["method"] == method), None)
    if entry is None:
        return "—"
    if entry["score"] is None:
        return _fmt(entry["mean_return"], _digits(row))
    return f"{entry['score']['mean']:.1f}"


def _methods(board: Leaderboard) -> list[str]:
    names: list[str] = []
    for row in board["rows"]:
        for entry in row["methods"]:
            if entry["method"] not in names:
                names.append(entry["method"])
    return names


def render_markdown(board: Leaderboard, command: str = "cil-torchrl benchmark run") -> str:
    """The full leaderboard: every task, every method's normalised score, the gaps, the check.

    Scores are ``100 · (R − R_random) / (R_expert − R_random)`` (mean over seeds); where a
    route has no random policy (MNIST) the method's mean return is shown instead.
    """
    methods = _methods(board)
    head = ["task", "s", "seeds", "expert return", *methods, "causal − naive gap", "oracle gap"]
    lines = [
        "| " + " | ".join(head) + " | check |",
        "|" + "---|" * (len(head) + 1),
    ]
    for row in board["rows"]:
        digits = _digits(row)
        cells = [
            f"`{row['task']}`",
            f"{row['strength']:g}",
            str(row["seeds"]),
            _fmt(row["expert"], digits),
            *(_score(row, m) for m in methods),
            _fmt(row["gap"], digits),
            _fmt(row["oracle_gap"], digits),
            row["check"],
        ]
        lines.append("| " + " | ".join(cells) + " |")
    notes = [
        "",
        "Scores: `100 · (R − R_random) / (R_expert − R_random)`, mean over training seeds "
        "(0 = uniformly random actions, 100 = the expert); returns where no random policy runs. "
        "Gaps: paired causal − naive returns with 95 % intervals over seeds; the oracle gap is "
        "the bias certificate's (perfectly fitted imitators).",
        f"Re-run a row: `{command} --tasks TASK_ID`.",
    ]
    return "\n".join([*lines, *notes]) + "\n"


def _no_control(task_id: str) -> str:
    """The control cell of a row whose control is not on the board: "not run" where the
    registry defines one, "—" where the task has none (the ``paper`` suite's)."""
    from cil_torchrl.benchmark.registry import TASKS

    has_control = any(task.control_of == task_id for task in TASKS.values())
    return "not run" if has_control else "—"


def best_method(row: Row) -> str:
    """The row's best method in words: named only when its paired lead over the runner-up
    excludes 0 over the seeds, a tie otherwise.

    Examples:
        >>> row = {
        ...     "winner": "causal-bc",
        ...     "runner_up": "naive-bc",
        ...     "lead": {"mean": 2.0, "ci95": [0.5, 3.5], "n": 5},
        ... }
        >>> best_method(row)
        'causal-bc'
        >>> best_method(row | {"lead": {"mean": 2.0, "ci95": [-0.5, 4.5], "n": 5}})
        'tie: causal-bc ≈ naive-bc'
    """
    if row["runner_up"] is None or _excludes_zero(row["lead"]):
        return row["winner"]
    return f"tie: {row['winner']} ≈ {row['runner_up']}"


def _superseded_note(task_id: str) -> str:
    """``"; superseded by <id>"`` for a task a later version replaced (else ``""``)."""
    from cil_torchrl.benchmark.registry import SUPERSEDED

    return f"; superseded by {SUPERSEDED[task_id]}" if task_id in SUPERSEDED else ""


def with_superseded_note(row: Row) -> Row:
    """``row`` with its check's superseded note as the registry has it now (a row built before
    its task was replaced says so once it is).

    Examples:
        >>> old = {"task": "lunar-lander-continuous/confounded-h300-v1", "check": "control"}
        >>> with_superseded_note(old)["check"]
        'control; superseded by lunar-lander-continuous/confounded-h300-v4'
        >>> with_superseded_note(with_superseded_note(old)) == with_superseded_note(old)
        True
    """
    check = row["check"].split("; superseded by ", 1)[0]
    return {**row, "check": check + _superseded_note(row["task"])}


def _current_rows(board: Leaderboard) -> list[Row]:
    """The board's rows less those of superseded tasks whose successor is on the board."""
    from cil_torchrl.benchmark.registry import SUPERSEDED

    on_board = {row["task"] for row in board["rows"]}
    return [row for row in board["rows"] if SUPERSEDED.get(row["task"]) not in on_board]


def render_compact(board: Leaderboard) -> str:
    """The README's table: one row per ``s = 1`` task, with the causal and naive scores, the gap,
    the oracle gap, its ``s = 0`` control's gap (when on the board) and the best method (a tie
    where its paired lead over the runner-up is not significant). A superseded task's row is
    left out where its successor is on the board."""
    controls = {row["control_of"]: row for row in board["rows"] if row["control_of"]}
    lines = [
        "| task | causal | naive | causal − naive gap | oracle gap | s = 0 control gap | best |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in _current_rows(board):
        if row["strength"] == 0:
            continue
        causal = next((m for m in row["methods"] if m["view"] == "causal"), None)
        naive = next((m for m in row["methods"] if m["view"] == "naive"), None)
        digits = _digits(row)
        control = controls.get(row["task"])
        cells = [
            f"`{row['task']}`",
            _score(row, causal["method"]) if causal else "—",
            _score(row, naive["method"]) if naive else "—",
            _fmt(row["gap"], digits),
            _fmt(row["oracle_gap"], digits),
            _fmt(control["gap"], digits) if control else _no_control(row["task"]),
            best_method(row),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


#: the markers around the README's generated table
README_BEGIN = "<!-- leaderboard:begin (cil-torchrl benchmark report --readme README.md) -->"
README_END = "<!-- leaderboard:end -->"


def readme_block(text: str) -> str:
    """The generated table between the README's markers.

    Raises:
        ValueError: ``text`` has no marked block.
    """
    if README_BEGIN not in text or README_END not in text:
        raise ValueError(f"no {README_BEGIN} ... {README_END} block")
    return text.split(README_BEGIN, 1)[1].split(README_END, 1)[0].strip("\n") + "\n"


def update_readme(path: str | Path, board: Leaderboard) -> bool:
    """Replaces the marked block of the README at ``path`` with :func:`render_compact`; only the
    block changes, and a file without the markers is refused untouched. Returns whether the
    file changed."""
    from cil_torchrl._io import atomic_write_text

    path = Path(path)
    text = path.read_text(encoding="utf-8")
    readme_block(text)  # refuses a file without the block before anything is written
    head, rest = text.split(README_BEGIN, 1)
    tail = rest.split(README_END, 1)[1]
    new = f"{head}{README_BEGIN}\n{render_compact(board)}{README_END}{tail}"
    if new == text:
        return False
    atomic_write_text(path, new)
    return True


def plot_leaderboard(board: Leaderboard, path: str | Path) -> Path:
    """One figure: normalised score per task with intervals, methods side by side; the gap
    panel marks the certificate's oracle gap, in score units (``100 · gap / (R_expert −
    R_random)``). Like the README's table, it leaves out a superseded task whose successor is on
    the board (the full markdown table keeps every row)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cil_torchrl.evaluation import method_color

    rows = [row for row in _current_rows(board) if row["random"] is not None]
    methods = _methods({"version": LEADERBOARD_VERSION, "rows": rows})
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(12, 0.45 * max(len(rows), 4) + 1.5), sharey=True, width_ratios=(3, 2)
    )
    width = 0.8 / max(len(methods), 1)
    views = {m["method"]: m["view"] for row in rows for m in row["methods"]}
    # the first causal and naive methods get the house's causal / naive colours
    firsts = {v: next(n for n in methods if views[n] == v) for v in set(views.values())}
    extra = [n for n in methods if n not in firsts.values()]

    def color(method: str) -> str:
        if method == firsts.get(views[method]):
            return method_color(views[method])
        return method_color(method, extra.index(method))

    for j, method in enumerate(methods):
        ys, xs, errs = [], [], []
        for i, row in enumerate(rows):
            entry = next((m for m in row["methods"] if m["method"] == method), None)
            if entry is None or entry["score"] is None:
                continue
            lo, hi = entry["score"]["ci95"]
            mean = entry["score"]["mean"]
            ys.append(i + (j - (len(methods) - 1) / 2) * width)
            xs.append(mean)
            errs.append([mean - lo if lo is not None else 0, hi - mean if hi is not None else 0])
        if xs:
            err = list(zip(*errs, strict=True))
            left.errorbar(xs, ys, xerr=err, fmt="o", label=method, color=color(method))
    for x, style in ((0, ":"), (100, "--")):
        left.axvline(x, color="grey", linestyle=style, linewidth=1)
    left.set_xlabel("normalised score (0 = random, 100 = expert)")
    left.set_yticks(range(len(rows)), [row["task"] for row in rows])
    left.invert_yaxis()
    left.legend(loc="lower left", fontsize="small")
    for i, row in enumerate(rows):
        span = row["expert"]["mean"] - row["random"]["mean"]
        for interval, marker, label in (
            (row["gap"], "o", "trained"),
            (row["oracle_gap"], "x", "oracle"),
        ):
            if interval is None or span <= 0:
                continue
            mean = 100 * interval["mean"] / span
            lo, hi = (100 * b / span if b is not None else mean for b in interval["ci95"])
            offset = -0.15 if label == "trained" else 0.15
            right.errorbar(
                [mean],
                [i + offset],
                xerr=[[mean - lo], [hi - mean]],
                fmt=marker,
                color="black" if label == "trained" else "tab:red",
                label=(label if label == "trained" else "oracle (certificate)") if i == 0 else None,
            )
    right.axvline(0, color="grey", linewidth=1)
    right.set_xlabel("causal − naive gap (score points)")
    right.legend(loc="lower right", fontsize="small")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
