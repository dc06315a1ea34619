"""Does large-batch BC fit as well, in fewer optimiser steps? Each task's frozen protocol against
the same protocol at ``--factor`` times its batch size, on the same seeds and data.

The speed issue asks for large-batch BC. A batch ``k`` times larger takes ``k`` times fewer Adam
steps per epoch, each over ``k`` times more rows, so on the CPU an epoch costs less (the
per-step overhead of autograd and the optimiser is paid ``k`` times less often) while the fit may
need more epochs. The learning rate follows Adam's square-root scaling rule (``lr · √k``; Malladi
et al., NeurIPS 2022, *On the SDEs and scaling rules for adaptive gradient algorithms*), chosen
before any run; everything else, the early stop included, stays the task's. Per training seed the
script reports the epochs each fit ran and the paired differences large − frozen of the causal
and naive returns and of the gap (95 % t-intervals over the seeds). The cost of an epoch at
either batch size is measured apart, by ``benchmarks/bench_fit.py --batch-size B`` (both sizes
one after the other on a quiet machine).

Writes ``results.json`` and ``run.json`` under ``--out``; the two experiment folders per task stay
under ``--out/<task>/`` (their bulk pruned).

Usage::

    python experiments/diagnostics/diag_large_batch.py --tasks highway/confounded-h20-v1
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: _study
sys.path.insert(0, str(Path(__file__).resolve().parent))  # its sibling diag_early_stop

from _study import OUTPUTS, setup, write_json, write_run_record
from diag_early_stop import METHODS, bc_tasks, compare_protocols, print_record

LABELS = ("frozen", "large_batch")


def compare(task: Any, out: Path, factor: int, *, progress: bool) -> dict[str, Any]:
    """Runs ``task`` frozen and at ``factor`` times its batch size (``lr · √factor``)."""

    def large(config: Any) -> Any:
        return dataclasses.replace(
            config, batch_size=config.batch_size * factor, lr=config.lr * math.sqrt(factor)
        )

    return compare_protocols(task, out, large, LABELS, progress=progress)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--tasks", default="highway/confounded-h20-v1", help="comma task ids")
    parser.add_argument("--factor", type=int, default=8, help="batch size multiple")
    parser.add_argument("--out", type=Path, default=OUTPUTS / "large_batch", help="output folder")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--progress", action="store_true", help="progress bars")
    args = parser.parse_args()
    if args.factor < 2:
        parser.error(f"--factor must be >= 2, got {args.factor}")
    tasks = bc_tasks(parser, args.tasks)
    setup(args.threads)
    records, total = [], 0.0
    for task in tasks:
        record = compare(task, args.out, args.factor, progress=args.progress)
        total += sum(record[label]["seconds"] for label in LABELS)
        records.append(record)
        print_record(record, LABELS)
        write_json(args.out / "results.json", {"factor": args.factor, "tasks": records})
    write_run_record(
        args.out,
        "task",
        total,
        {"tasks": [t.id for t in tasks], "methods": METHODS, "factor": args.factor},
    )
    print(f"wrote {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
