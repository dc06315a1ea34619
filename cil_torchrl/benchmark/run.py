"""Running benchmark tasks, and reporting a finished run.

:func:`run_benchmark` hands the π-backdoor tasks to the sweep engine
(:func:`~cil_torchrl.pipeline.sweep.run_cells`): one Ray task per benchmark task, each in its own
:class:`~cil_torchrl.pipeline.runs.RunFolder` under ``OUT/tasks/<env>__<setting>-v<n>``, so a
finished task is skipped, an interrupted one resumes from its cached seeds, nothing looks
finished before it is, and Ctrl-C cancels cleanly. The surrogate-route tasks (MNIST) have no
``ExperimentConfig`` cell; they run in the driver before the cells, in run folders of their own.
Every task's record carries its id and spec hash. The outputs — ``benchmark.json`` and the
leaderboard (``leaderboard.json``, ``leaderboard.md``, ``leaderboard.png``) — are written by
:func:`write_report`, which ``cil-torchrl benchmark report`` also calls on a finished folder.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cil_torchrl._io import atomic_write_text, temporary_sibling
from cil_torchrl.benchmark.leaderboard import (
    Leaderboard,
    Row,
    build_leaderboard,
    build_row,
    plot_leaderboard,
    render_markdown,
    with_superseded_note,
)
from cil_torchrl.benchmark.registry import TASKS, get_task
from cil_torchrl.benchmark.tasks import Task
from cil_torchrl.evaluation.results_io import load_results, to_jsonable
from cil_torchrl.pipeline import get_method
from cil_torchrl.pipeline.sweep import SweepCell, run_cells

__all__ = [
    "BENCHMARK_RECORD",
    "run_benchmark",
    "task_methods",
    "merge_records",
    "write_report",
    "report_folder",
]

#: the run's record, beside the leaderboard
BENCHMARK_RECORD = "benchmark.json"


def task_methods(task: Task, methods: Sequence[str] | None) -> tuple[str, ...]:
    """The methods ``task`` runs: its own, or ``methods`` with ``random`` added (the score's
    floor); checked before anything is claimed.

    Raises:
        ValueError: an unknown or repeated method, or methods for the surrogate route.

    Examples:
        >>> from cil_torchrl.benchmark import get_task
        >>> task_methods(get_task("highway/confounded-h20-v1"), ["causal-bc", "naive-bc"])
        ('causal-bc', 'naive-bc', 'random')
    """
    if methods is None:
        return task.methods
    if task.route != "pi-backdoor":
        raise ValueError(f"{task.id} runs the surrogate route; it takes no --methods")
    methods = tuple(methods)
    if len(set(methods)) != len(methods):
        raise ValueError(f"a method is named twice: {list(methods)}")
    for name in methods:
        get_method(name)
    return methods if "random" in methods else (*methods, "random")


def _mnist_root(root: str | os.PathLike | None) -> Path:
    if root is None:
        raise ValueError("the MNIST tasks need the MNIST IDX files: give mnist_root (--mnist-root)")
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"--mnist-root {root} is not a folder")
    return root


def _run_surrogate(task: Task, out: Path, root: Path, force: bool, progress: bool) -> dict:
    from cil_torchrl.pipeline import run_mnist_experiment
    from cil_torchrl.pipeline.mnist import mnist_run_folder

    settings = {
        "episodes": task.episodes,
        "eval_episodes": task.eval_episodes,
        "seeds": task.seeds,
        "strength": task.strength,
        "out": out / "tasks" / task.folder_name(),
    }
    finished = mnist_run_folder(root, **settings).state() == "complete"
    results = run_mnist_experiment(root, **settings, force=force, progress=progress)
    status = "skipped" if finished else "done"  # as the sweep engine says of a finished cell
    return {"name": task.folder_name(), "status": status, "results": results}


def run_benchmark(
    tasks: Sequence[Task],
    out: str | os.PathLike,
    *,
    methods: Sequence[str] | None = None,
    mnist_root: str | os.PathLike | None = None,
    address: str | None = None,
    cpus_per_cell: float = 1,
    max_concurrent: int | None = None,
    threads: int = 1,
    force: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Runs ``tasks`` into ``out``; writes ``benchmark.json`` and the leaderboard.

    Args:
        tasks: the tasks (:func:`~cil_torchrl.benchmark.resolve_tasks`).
        out: the benchmark folder (``tasks/``, ``cache/``, the record and the leaderboard).
        methods: the π-backdoor tasks' methods (``None``: each task's own; ``random`` is always
            added).
        mnist_root: the MNIST IDX files (MNIST tasks only).
        address, cpus_per_cell, max_concurrent, threads, progress: as for
            :func:`~cil_torchrl.pipeline.sweep.run_sweep`.
        force: clear a task folder that holds a run of other settings.

    Returns:
        The record written to ``out/benchmark.json``.

    Raises:
        ValueError: bad methods, a missing MNIST root (both before ``out`` is claimed).
        KeyboardInterrupt: after cancelling the running tasks and writing the record so far.
    """
    out = Path(out)
    chosen = {task.id: task_methods(task, methods) for task in tasks}
    surrogate = [task for task in tasks if task.route == "surrogate"]
    root = _mnist_root(mnist_root) if surrogate else None
    cells = [
        SweepCell(name, task.config(out / "tasks" / name, chosen[task.id]))
        for task, name in ((task, task.folder_name()) for task in tasks)
        if task.route == "pi-backdoor"
    ]
    done = [_run_surrogate(task, out, root, force, progress) for task in surrogate]
    describe = {"tasks": [{"id": t.id, "spec_hash": t.spec_hash()} for t in tasks]}

    by_id = {task.id: task for task in tasks}

    def write_outputs(folder: Path, record: Mapping[str, Any]) -> None:
        write_report(
            folder, merge_records(folder, {**record, "cells": [*done, *record["cells"]]}), by_id
        )

    return run_cells(
        cells,
        out,
        describe=describe,
        write_outputs=write_outputs,
        address=address,
        cpus_per_cell=cpus_per_cell,
        max_concurrent=max_concurrent,
        threads=threads,
        force=force,
        progress=progress,
        unit="task",
    )


def _with_results(out: Path, cell: Mapping[str, Any]) -> dict[str, Any]:
    """``cell`` with the results its task folder holds now (none: as recorded, without)."""
    cell = {k: v for k, v in cell.items() if k != "results"}
    path = out / "tasks" / cell["name"] / "results.json"
    if path.is_file():
        cell["results"] = load_results(path)
    return cell


def merge_records(out: str | os.PathLike, record: Mapping[str, Any]) -> dict[str, Any]:
    """``record`` (one ``benchmark run``) merged into the folder's earlier ``benchmark.json``.

    A benchmark folder accumulates rows: a task this run names takes the place of its earlier
    entry (or is appended), and a task run before and not now keeps its row, its results read
    again from its task folder. The run's own keys (its id, engine, ...) are this run's.

    Examples:
        >>> import tempfile
        >>> out = Path(tempfile.mkdtemp())
        >>> one = {"tasks": [{"id": "a/x-v1"}], "cells": [{"name": "a__x-v1"}]}
        >>> _ = (out / BENCHMARK_RECORD).write_text(json.dumps(one))
        >>> two = {"tasks": [{"id": "b/x-v1"}], "cells": [{"name": "b__x-v1"}]}
        >>> [t["id"] for t in merge_records(out, two)["tasks"]]
        ['a/x-v1', 'b/x-v1']
    """
    out = Path(out)
    path = out / BENCHMARK_RECORD
    if not path.is_file():
        return dict(record)
    earlier = json.loads(path.read_text(encoding="utf-8"))
    tasks = {t["id"]: t for t in earlier.get("tasks", [])}
    tasks.update({t["id"]: t for t in record["tasks"]})
    cells = {c["name"]: _with_results(out, c) for c in earlier.get("cells", [])}
    cells.update({c["name"]: c for c in record["cells"]})
    return {**record, "tasks": list(tasks.values()), "cells": list(cells.values())}


def _atomic_plot(board, path: Path) -> None:
    tmp = temporary_sibling(path).with_suffix(".png")  # matplotlib reads the format from it
    plot_leaderboard(board, tmp)
    os.replace(tmp, path)


def _base_rows(
    base: Leaderboard, ran: set[str], tasks: Mapping[str, Task] | None, missing: dict[str, str]
) -> dict[str, Row]:
    """The rows of ``base`` for tasks not in ``ran`` whose spec is the registry's (each with
    its superseded note brought up to date); the others go into ``missing`` (id -> reason)."""
    kept = {}
    for row in base["rows"]:
        if row["task"] in ran:
            continue
        task = (tasks or {}).get(row["task"]) or _registered(row["task"])
        if task is None or row["spec_hash"] != task.spec_hash():
            missing[row["task"]] = "a --base row of another spec or task: re-run it"
            continue
        kept[row["task"]] = with_superseded_note(row)
    return kept


def write_report(
    out: str | os.PathLike,
    record: Mapping[str, Any],
    tasks: Mapping[str, Task] | None = None,
    base: Leaderboard | None = None,
) -> dict[str, Path]:
    """Writes ``benchmark.json`` and, from the finished tasks, the leaderboard.

    Rows follow the registry's order (the ``core`` suite, the ``paper`` suite, then superseded
    tasks; tasks the registry does not know last, in the record's order); a task without results
    (failed, interrupted, pending)
    has no row, and ``leaderboard.md`` lists it as missing. ``tasks`` maps the record's task ids
    to their :class:`~cil_torchrl.benchmark.Task` (default: the registry's); a task whose spec
    hash is not the one the record ran, or that neither knows, has no row either: it is listed
    as missing, with the reason. ``base`` (an earlier leaderboard, e.g. the committed one) lends
    its rows to the tasks this folder has no row for, where their spec is still the registry's:
    re-running one task updates its row and keeps the others.

    Returns:
        Name -> path of every file written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    safe = to_jsonable(record, "benchmark")
    written = {BENCHMARK_RECORD: out / BENCHMARK_RECORD}
    atomic_write_text(written[BENCHMARK_RECORD], json.dumps(safe, indent=2) + "\n")
    by_name = {cell["name"]: cell for cell in safe["cells"]}
    rows: list[Row] = []
    missing: dict[str, str] = {}  # task id -> why it has no row
    order = {task_id: i for i, task_id in enumerate(TASKS)}

    def rank(task_id: str) -> int:  # the registry's order; unknown tasks last
        return order.get(task_id, len(order))

    for entry in sorted(safe["tasks"], key=lambda e: rank(e["id"])):
        task = (tasks or {}).get(entry["id"]) or _registered(entry["id"])
        if task is None:  # a custom task of an earlier run: its spec cannot be checked
            missing[entry["id"]] = "not a registered task, not in this run"
            continue
        if entry["spec_hash"] != task.spec_hash():  # results of another version: no row
            missing[task.id] = (
                f"ran spec {entry['spec_hash'][:12]}, the registry's is "
                f"{task.spec_hash()[:12]}: re-run it"
            )
            continue
        cell = by_name.get(task.folder_name(), {})
        if cell.get("results") is None:
            missing[task.id] = cell.get("status", "not run")
            continue
        rows.append(build_row(task, cell["results"]))
    lent = {} if base is None else _base_rows(base, {row["task"] for row in rows}, tasks, missing)
    rows = sorted([*rows, *lent.values()], key=lambda row: rank(row["task"]))
    notes = [  # a task this folder ran without results: its --base row stands in, said so
        f"{task_id} ({why})" + (", its --base row shown" if task_id in lent else "")
        for task_id, why in missing.items()
    ]
    board = build_leaderboard(rows)
    for name, text in (
        ("leaderboard.json", json.dumps(board, indent=2) + "\n"),
        (
            "leaderboard.md",
            render_markdown(board) + (f"\nMissing: {', '.join(notes)}.\n" if notes else ""),
        ),
    ):
        written[name] = out / name
        atomic_write_text(written[name], text)
    if rows:
        written["leaderboard.png"] = out / "leaderboard.png"
        _atomic_plot(board, written["leaderboard.png"])
    return written


def _registered(task_id: str) -> Task | None:
    try:
        return get_task(task_id)
    except ValueError:
        return None


def report_folder(out: str | os.PathLike, base: Leaderboard | None = None) -> dict[str, Path]:
    """Re-renders the leaderboard of a benchmark folder from its task folders' results (and
    ``base``'s rows for the tasks it has none for: :func:`write_report`).

    Raises:
        ValueError: ``out`` holds no benchmark record, or a task's results are of another spec.
    """
    out = Path(out)
    path = out / BENCHMARK_RECORD
    if not path.is_file():
        raise ValueError(f"{out} holds no {BENCHMARK_RECORD}: run cil-torchrl benchmark run first")
    record = json.loads(path.read_text(encoding="utf-8"))
    record["cells"] = [_with_results(out, cell) for cell in record["cells"]]
    return write_report(out, record, base=base)
