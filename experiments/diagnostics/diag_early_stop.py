"""Does BC's early stop under-fit? Each task's frozen protocol against the same protocol fitted
for its whole budget (``patience = epochs``), on the same seeds and data.

Racetrack showed that patience 10 stops its mixture head at half the oracle gap
(``diag_racetrack_lapse.py``), so its task fits to the end. This script asks the same of the
tasks whose protocol still stops early: for each task it runs causal and naive BC twice, once as
frozen and once with the early stop removed (the best held-out epoch is kept either way), and
reports per training seed the epochs each fit ran and the paired differences fixed − early of
the causal and naive returns and of the causal − naive gap (95 % t-intervals over the seeds).
Both runs see the same expert data and evaluation seeds (each folder collects its own copy; the
expert's episodes do not depend on the protocol). The frozen run's gap
is held against the committed leaderboard row (``leaderboard/leaderboard.json``): on the machine
that produced the row it must be equal.

Writes ``results.json`` and ``run.json`` under ``--out``; the two experiment folders per task stay
under ``--out/<task>/`` (their bulk pruned).

Usage::

    python experiments/diagnostics/diag_early_stop.py \\
        --tasks highway/confounded-h20-v1,highway-mdp/confounded-h100-v1
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: _study

from _study import OUTPUTS, REPO, prune_outputs, run_fresh, setup, write_json, write_run_record

#: the cheap core tasks whose frozen protocol stops early (racetrack and the continuous lander
#: fit to the end already; the discrete lander is ~20 min a run on two cores)
DEFAULT_TASKS = (
    "highway/confounded-h20-v1",
    "highway-mdp/confounded-h100-v1",
    "single-step-highway/confounded-v1",
    "copycat/copycat-h40-v1",
)
METHODS = ("causal-bc", "naive-bc")
LEADERBOARD = REPO / "leaderboard" / "leaderboard.json"


def bc_tasks(parser: argparse.ArgumentParser, ids: str) -> list[Any]:
    """The tasks named, refused through ``parser`` before anything runs when one trains no BC."""
    from cil_torchrl.benchmark import get_task

    tasks = []
    for task_id in filter(None, (part.strip() for part in ids.split(","))):
        try:
            task = get_task(task_id)
        except (KeyError, ValueError) as err:
            parser.error(str(err))
        if task.route != "pi-backdoor":
            parser.error(f"{task_id}: the surrogate route trains no BC")
        tasks.append(task)
    if not tasks:
        parser.error("--tasks names no task")
    return tasks


def _tasks(parser: argparse.ArgumentParser, ids: str) -> list[Any]:
    """:func:`bc_tasks`, refusing those whose protocol fits the whole budget already."""
    tasks = bc_tasks(parser, ids)
    for task in tasks:
        if task.protocol.patience >= task.protocol.epochs:
            parser.error(
                f"{task.id}: its protocol already fits the whole budget "
                f"(patience {task.protocol.patience} >= epochs {task.protocol.epochs})"
            )
    return tasks


def _per_seed(results: dict[str, Any]) -> dict[str, Any]:
    """Per-seed causal and naive returns, gap, and the epochs each fit ran."""
    return {
        "causal": results["causal"]["per_seed"],
        "naive": results["naive"]["per_seed"],
        "gap": results["gap"]["per_seed"],
        "epochs": {
            view: [budget["epochs"] for budget in results[view]["budget"]]
            for view in ("causal", "naive")
        },
        "best_epoch": {
            view: [budget["best_epoch"] for budget in results[view]["budget"]]
            for view in ("causal", "naive")
        },
    }


def _committed_gap(task_id: str) -> float | None:
    rows = json.loads(LEADERBOARD.read_text())["rows"] if LEADERBOARD.is_file() else []
    return next((row["gap"]["mean"] for row in rows if row["task"] == task_id), None)


def compare_protocols(
    task: Any,
    out: Path,
    variant: Callable[[Any], Any],
    labels: tuple[str, str],
    *,
    progress: bool,
) -> dict[str, Any]:
    """Runs causal and naive BC of ``task`` frozen (``labels[0]``) and with the protocol
    ``variant`` makes of its config (``labels[1]``); their per-seed records, the paired
    differences ``labels[1]`` − ``labels[0]``, and whether the frozen gap is the leaderboard's."""
    import torch

    from cil_torchrl.evaluation.metrics import mean_ci95

    folder = out / task.folder_name()
    frozen = dataclasses.replace(
        task.config(folder / labels[0], METHODS, progress=progress), certificate=False
    )
    changed = dataclasses.replace(variant(frozen), out=folder / labels[1])
    record: dict[str, Any] = {"task": task.id, "spec_hash": task.spec_hash()}
    for label, config in zip(labels, (frozen, changed), strict=True):
        results, seconds = run_fresh(config)
        prune_outputs(Path(config.out))
        protocol = {key: getattr(config, key) for key in ("patience", "batch_size", "lr")}
        record[label] = {**protocol, "seconds": seconds, **_per_seed(results)}
        print(f"{task.id} [{label}, {protocol}]: {seconds:.0f} s", flush=True)
    record[f"{labels[1]}_minus_{labels[0]}"] = {
        key: mean_ci95(
            torch.tensor(record[labels[1]][key], dtype=torch.float64)
            - torch.tensor(record[labels[0]][key], dtype=torch.float64)
        )
        for key in ("causal", "naive", "gap")
    }
    committed = _committed_gap(task.id)
    frozen_gap = float(torch.tensor(record[labels[0]]["gap"], dtype=torch.float64).mean())
    record["leaderboard_gap"] = committed
    record["reproduces_leaderboard"] = committed is not None and abs(frozen_gap - committed) < 1e-9
    return record


def compare(task: Any, out: Path, *, progress: bool) -> dict[str, Any]:
    """Runs ``task`` frozen (``"early"``) and with ``patience = epochs`` (``"fixed"``)."""
    return compare_protocols(
        task,
        out,
        lambda config: dataclasses.replace(config, patience=config.epochs),
        ("early", "fixed"),
        progress=progress,
    )


def print_record(record: dict[str, Any], labels: tuple[str, str]) -> None:
    """The epochs of each fit and the paired differences of one task's record."""
    print(
        f"\n{record['task']}  (frozen gap reproduces the leaderboard: "
        f"{record['reproduces_leaderboard']})"
    )
    for label in labels:
        r = record[label]
        print(f"  {label:11s} epochs causal {r['epochs']['causal']} naive {r['epochs']['naive']}")
    for key, stats in record[f"{labels[1]}_minus_{labels[0]}"].items():
        low, high = stats["ci95"]
        difference = f"{labels[1]} - {labels[0]}"
        print(f"  {difference} {key:6s} {stats['mean']:+10.4f}  [{low:+.4f}, {high:+.4f}]")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--tasks", default=",".join(DEFAULT_TASKS), help="comma list of task ids")
    parser.add_argument("--out", type=Path, default=OUTPUTS / "early_stop", help="output folder")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--progress", action="store_true", help="progress bars")
    args = parser.parse_args()
    tasks = _tasks(parser, args.tasks)
    setup(args.threads)
    records, total = [], 0.0
    for task in tasks:
        record = compare(task, args.out, progress=args.progress)
        total += record["early"]["seconds"] + record["fixed"]["seconds"]
        records.append(record)
        print_record(record, ("early", "fixed"))
        write_json(args.out / "results.json", {"tasks": records})  # complete tasks so far
    write_run_record(args.out, "task", total, {"tasks": [t.id for t in tasks], "methods": METHODS})
    print(f"wrote {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
