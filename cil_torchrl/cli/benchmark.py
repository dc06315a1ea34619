"""``cil-torchrl benchmark list | run | report``: the frozen tasks and their leaderboard."""

from __future__ import annotations

import argparse
from pathlib import Path

from cil_torchrl.cli._common import add_command, add_mnist_root_argument, comma_values

__all__ = ["add_parser", "run"]

_EPILOG = """\
examples:
  cil-torchrl benchmark list                               # every task, its suite and spec hash
  cil-torchrl benchmark run --suite core --out outputs/benchmark
  cil-torchrl benchmark run --tasks highway/confounded-h20-v1 --out outputs/benchmark
  cil-torchrl benchmark run --suite paper --address auto  # on an existing Ray cluster
  cil-torchrl benchmark report --out outputs/benchmark     # re-render the leaderboard
  cil-torchrl benchmark report --out outputs/benchmark --base leaderboard/leaderboard.json
                                       # its rows replace theirs in the committed leaderboard

A task fixes its env, preset, strength, horizon, episodes, seeds, view and fitting protocol; its
spec hash is written into every result. `run` is resumable and Ctrl-C-safe like `sweep`: the same
command again skips finished tasks and completes the others. Outputs under --out: tasks/<task>/
(one experiment folder each), benchmark.json, leaderboard.json, leaderboard.md, leaderboard.png.
"""


def _ids(text: str) -> list[str]:
    return comma_values(
        text, str, f"expected a comma list of task ids, got {text!r}", "expected a task id"
    )


def _list(args: argparse.Namespace) -> int:
    from cil_torchrl.benchmark import SUITES, TASKS

    suites = {
        task_id: [s for s, ids in SUITES.items() if task_id in ids and s != "all"]
        for task_id in TASKS
    }
    width = max(len(task_id) for task_id in TASKS)
    for task in TASKS.values():
        print(
            f"{task.id:<{width}}  {','.join(suites[task.id]):<5}  s={task.strength:g}  "
            f"seeds={len(task.seeds)}  {task.spec_hash()[:12]}  {task.description}"
        )
    return 0


def _run(args: argparse.Namespace) -> int:
    from cil_torchrl.benchmark import resolve_tasks
    from cil_torchrl.benchmark.run import run_benchmark

    if args.suite is None and args.tasks is None:
        raise ValueError("name a suite (--suite core|paper|all) or tasks (--tasks ID,...)")
    tasks = resolve_tasks(args.suite, args.tasks)
    record = run_benchmark(
        tasks,
        args.out,
        methods=args.methods,
        mnist_root=args.mnist_root,
        address=args.address,
        cpus_per_cell=args.cpus_per_cell,
        max_concurrent=args.max_concurrent,
        threads=args.threads,
        force=args.force,
        progress=args.progress,
    )
    failed = [c["name"] for c in record["cells"] if c["status"] == "failed"]
    print((Path(args.out) / "leaderboard.md").read_text(encoding="utf-8"))
    if failed:
        print(f"failed: {', '.join(failed)} (see {args.out}/benchmark.json)")
        return 1
    return 0


def _report(args: argparse.Namespace) -> int:
    import json

    from cil_torchrl.benchmark.leaderboard import update_readme, validate_leaderboard
    from cil_torchrl.benchmark.run import report_folder

    out = Path(args.out)
    base = None
    if args.base is not None:  # read and checked before anything is written
        path = Path(args.base)
        if not path.is_file():
            raise ValueError(f"--base {path}: no such file")
        try:
            base = validate_leaderboard(json.loads(path.read_text(encoding="utf-8")))
        except json.JSONDecodeError as err:
            raise ValueError(f"--base {path} is not JSON: {err}") from err
        if not (out / "benchmark.json").is_file():
            raise ValueError(f"--base needs a benchmark folder; {out} holds no benchmark.json")
    if (out / "benchmark.json").is_file():
        written = report_folder(out, base)
    elif (out / "leaderboard.json").is_file():  # a committed leaderboard, without its runs
        written = {
            "leaderboard.json": out / "leaderboard.json",
            "leaderboard.md": out / "leaderboard.md",
        }
    else:
        raise ValueError(f"{out} holds neither benchmark.json nor leaderboard.json")
    print(written["leaderboard.md"].read_text(encoding="utf-8"))
    if args.readme is not None:
        board = validate_leaderboard(json.loads(written["leaderboard.json"].read_text()))
        changed = update_readme(args.readme, board)
        print(f"{args.readme}: {'table updated' if changed else 'table already current'}")
    return 0


def run(args: argparse.Namespace) -> int:
    return {"list": _list, "run": _run, "report": _report}[args.action](args)


def add_parser(subparsers) -> None:
    parser = add_command(
        subparsers,
        "benchmark",
        run,
        "the benchmark: frozen tasks, one command, one leaderboard",
        "List the frozen benchmark tasks, run a suite of them on Ray (resumable), or render the "
        "leaderboard of a finished run.",
        _EPILOG,
        interrupted="the running tasks were cancelled; the same command completes the missing ones",
    )
    parser.add_argument("action", choices=("list", "run", "report"), help="what to do")
    parser.add_argument("--suite", default=None, help="core, paper or all (run)")
    parser.add_argument("--tasks", type=_ids, default=None, help="comma list of task ids (run)")
    parser.add_argument(
        "--methods",
        type=lambda text: comma_values(
            text, str, f"expected a comma list of methods, got {text!r}", "expected a method"
        ),
        default=None,
        help="methods of the π-backdoor tasks (default: each task's; random is always added)",
    )
    parser.add_argument(
        "--out",
        default="outputs/benchmark",
        help="the benchmark folder (default: outputs/benchmark)",
    )
    add_mnist_root_argument(parser)
    parser.add_argument(
        "--address",
        default=None,
        help="an existing Ray cluster: 'auto' or ray://HOST:PORT (default: a local one)",
    )
    parser.add_argument(
        "--cpus-per-cell", type=float, default=1, help="Ray CPUs each task reserves (default: 1)"
    )
    parser.add_argument(
        "--max-concurrent", type=int, default=None, help="at most this many tasks at once"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads per task")
    parser.add_argument(
        "--readme",
        default=None,
        help="report: rewrite the leaderboard table between this file's markers (README.md)",
    )
    parser.add_argument(
        "--base",
        default=None,
        help="report: an earlier leaderboard.json whose rows stand for the tasks --out has not "
        "run (rows of another spec are dropped and listed as missing)",
    )
    parser.add_argument(
        "--force", action="store_true", help="clear a task folder holding other settings"
    )
    parser.add_argument(
        "--no-progress", dest="progress", action="store_false", help="no progress bar"
    )
