"""Pools experiment folders of one protocol run over disjoint training seeds.

Each folder holds a ``results.json`` (e.g. ``experiments/run_racetrack.py --seeds 5 6 7 8 9``
next to an earlier run over seeds 0-4). The script checks that they ran the same settings over
disjoint seeds and writes ``pooled.json``: what one run over all the seeds would report
(:func:`cil_torchrl.evaluation.pool_seeds`), at the 95 % intervals and, with ``--looks K``, at the
Bonferroni-split ``1 - 0.05 / K`` too, for seeds added after ``K - 1`` earlier looks.

Usage::

    python experiments/diagnostics/pool_seeds.py RUN_A RUN_B --looks 2 \
        --out outputs/experiments/racetrack/pooled
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: _study

from _study import REPO, write_json


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("runs", type=Path, nargs="+", help="experiment folders (results.json)")
    parser.add_argument("--out", type=Path, required=True, help="folder of pooled.json")
    parser.add_argument(
        "--looks",
        type=int,
        default=1,
        help="how many times the pooled result has been looked at, this one included: the "
        "intervals at 1 - 0.05 / looks are written too",
    )
    args = parser.parse_args()
    if args.looks < 1:
        parser.error(f"--looks must be >= 1, got {args.looks}")
    from cil_torchrl.evaluation import load_results, pool_seeds

    try:
        runs = [load_results(path) for path in args.runs]
        record = {"95": pool_seeds(runs)}
        if args.looks > 1:
            record[f"bonferroni_{args.looks}_looks"] = pool_seeds(
                runs, confidence=1 - 0.05 / args.looks
            )
    except (FileNotFoundError, ValueError) as err:
        parser.error(str(err))
    command = "python " + " ".join([os.path.relpath(sys.argv[0], REPO), *sys.argv[1:]])
    sources = [os.path.relpath(path.resolve(), REPO) for path in args.runs]
    write_json(args.out / "pooled.json", {"command": command, "sources": sources, **record})
    for label, pooled in record.items():
        print(f"{label}: {pooled['n_seeds']} seeds {pooled['seeds']}")
        rows = {key: pooled[key] for key in ("expert", "causal", "naive", "gap")}
        rows.update({f"{k} / expert": v for k, v in pooled["share_of_expert"].items()})
        for key, stats in rows.items():
            low, high = stats["ci"]
            print(f"  {key:16s} {stats['mean']:9.3f}  [{low:.3f}, {high:.3f}]")
    print(f"wrote {args.out / 'pooled.json'}")


if __name__ == "__main__":
    main()
