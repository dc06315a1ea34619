"""The cil_torchrl benchmark: frozen, versioned tasks, suites and one leaderboard.

* :mod:`~cil_torchrl.benchmark.tasks` — :class:`Task` and its fitting :class:`Protocol`, each
  task's spec hash;
* :mod:`~cil_torchrl.benchmark.registry` — the tasks and the ``core``, ``paper`` and ``all``
  suites;
* :mod:`~cil_torchrl.benchmark.run` — :func:`run_benchmark`, the tasks as cells of the sweep
  engine (Ray; resumable, atomic, Ctrl-C-safe);
* :mod:`~cil_torchrl.benchmark.leaderboard` — the normalised score, the leaderboard's typed
  rows, its markdown and its figure.
"""

from cil_torchrl.benchmark.registry import (
    SUITES,
    SUPERSEDED,
    TASKS,
    get_suite,
    get_task,
    resolve_tasks,
)
from cil_torchrl.benchmark.tasks import BC_METHODS, TASK_ID, Protocol, Task

__all__ = [
    "BC_METHODS",
    "TASK_ID",
    "Protocol",
    "Task",
    "TASKS",
    "SUITES",
    "SUPERSEDED",
    "get_task",
    "get_suite",
    "resolve_tasks",
]
