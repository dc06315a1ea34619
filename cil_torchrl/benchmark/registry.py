"""The frozen tasks and suites of the cil_torchrl benchmark.

Suites:

* ``core`` — every env of the library at ``confounding_strength = 1`` and its ``s = 0``
  control (the same protocol: the causal imitator must not move, the gap must vanish);
* ``paper`` — the paper's experiments at its scale and with its presets: sequential highway
  (H = 100, 1000 expert / 1000 evaluation episodes, the paper's SCM and the confounded preset),
  racetrack (H = 200), single-step highway (the conditional GANs on the paper's 128 samples) and
  MNIST digits (the surrogate route);
* ``all`` — both.

Each task's protocol is the one the earlier runs of ``docs/results.md`` showed it needs; for
example racetrack's mixture steering head is fitted for its whole budget (``patience = epochs``),
since BC's default early stop halves its gap. Sizes are chosen so that the ``core`` suite runs on
a 2-core machine; merge and roundabout step real highway-env (about 143 and 71 frames/s), so
theirs are the smallest.
"""

from __future__ import annotations

from collections.abc import Iterable
from types import MappingProxyType

from cil_torchrl.benchmark.tasks import Protocol, Task

__all__ = ["TASKS", "SUITES", "SUPERSEDED", "get_task", "get_suite", "resolve_tasks"]

_SEEDS = (0, 1, 2, 3, 4)
_SINGLE_STEP_SEEDS = tuple(range(10))


def _pair(setting: str, description: str, version: int = 1, **spec) -> tuple[Task, Task]:
    """The ``s = 1`` task ``<env>/<setting>-v<version>`` and its control
    ``<env>/<setting>-s0-v<version>``."""
    env = spec["env"]
    confounded = Task(
        id=f"{env}/{setting}-v{version}",
        description=description,
        strength=1.0,
        seeds=_SEEDS,
        **spec,
    )
    control = Task(
        id=f"{env}/{setting}-s0-v{version}",
        description=f"{description}; s = 0 control",
        strength=0.0,
        seeds=_SEEDS,
        control_of=confounded.id,
        **spec,
    )
    return confounded, control


#: racetrack's shared settings (every version)
_RACETRACK = dict(
    env="racetrack",
    preset="confounded",
    horizon=200,
    episodes=150,
    eval_episodes=150,
    num_envs=150,
)

#: merge's and roundabout's settings (every version): highway-env steps them at about 143 and
#: 71 frames/s, so their sizes are the suite's smallest
_MERGE = dict(env="merge", preset="confounded", horizon=20, episodes=40, eval_episodes=40,
              num_envs=8, workers=2)  # fmt: skip
_ROUNDABOUT = {**_MERGE, "env": "roundabout", "horizon": 11}
#: their interactive budget: the suite's 20,000 frames scaled by their 40 episodes against
#: highway's 300, rounded up to whole 1,000-frame iterations
_ROAD_FRAMES = 3_000

#: the landers' shared settings (both envs, every version)
_LANDER = dict(preset="confounded", horizon=300, episodes=300, eval_episodes=300, num_envs=100)

_CORE = (
    *_pair(
        "confounded-h20",
        "sequential highway, confounded preset, per-step fog, torch backend",
        env="highway",
        preset="confounded",
        horizon=20,
        episodes=300,
        eval_episodes=300,
        backend="torch",
        env_kwargs={"brake_light": "exogenous"},
        num_envs=300,
    ),
    *_pair(
        "confounded-h100",
        "MDP highway (a reward per step), confounded preset, torch backend",
        env="highway-mdp",
        preset="confounded",
        horizon=100,
        episodes=200,
        eval_episodes=200,
        backend="torch",
        env_kwargs={"brake_light": "exogenous"},
        num_envs=200,
    ),
    *_pair(
        "confounded",
        "single-step highway, confounded preset, BC on 4096 samples",
        env="single-step-highway",
        preset="confounded",
        horizon=1,
        episodes=4096,
        eval_episodes=4096,
        backend="torch",
        num_envs=512,
    ),
    *_pair(
        "confounded-h200",
        "racetrack, confounded preset, mixture steering head fitted for its whole budget; "
        "DAgger's refits between its first and last at a twentieth of it",
        version=2,
        protocol=Protocol(epochs=200, patience=200, distribution="mixture", dagger_refit_epochs=10),
        **_RACETRACK,
    ),
    *_pair(
        "confounded-h300",
        "lunar lander (discrete), confounded preset, the valid current-step view",
        env="lunar-lander",
        **_LANDER,
    ),
    *_pair(
        "confounded-h300",
        "lunar lander (continuous thrust), confounded preset, the valid current-step view, "
        "the Gaussian head fitted for its whole budget; DAgger's refits between its first and "
        "last at a twentieth of it",
        version=4,
        env="lunar-lander-continuous",
        protocol=Protocol(epochs=100, patience=100, dagger_refit_epochs=5),
        **_LANDER,
    ),
    *_pair(
        "copycat-h40",
        "copycat highway (causal confusion through the ABS light), torch traffic",
        env="copycat",
        preset="copycat",
        horizon=40,
        episodes=300,
        eval_episodes=300,
        num_envs=300,
    ),
    *_pair(
        "confounded-h20",
        "merge (highway-env merge-v0), confounded preset; DAgger, the GAIL family and PPO on "
        "3,000 frames, the suite's budget scaled with the task's episodes",
        version=2,
        protocol=Protocol(baseline_frames=_ROAD_FRAMES),
        **_MERGE,
    ),
    *_pair(
        "confounded-h11",
        "roundabout (highway-env roundabout-v0), confounded preset; DAgger, the GAIL family and "
        "PPO on 3,000 frames, the suite's budget scaled with the task's episodes",
        version=2,
        protocol=Protocol(baseline_frames=_ROAD_FRAMES),
        **_ROUNDABOUT,
    ),
    *_pair(
        "confounded",
        "MNIST digits: no π-backdoor set, the surrogate route against naive BC",
        env="mnist",
        preset=None,
        horizon=1,
        episodes=5000,
        eval_episodes=5000,
        route="surrogate",
        methods=("surrogate", "naive-bc"),
    ),
)

_PAPER = (
    Task(
        id="highway/paper-h100-v1",
        env="highway",
        description="sequential highway at the paper's scale and SCM (exogenous brake light)",
        strength=1.0,
        preset="paper",
        horizon=100,
        episodes=1000,
        eval_episodes=1000,
        seeds=_SEEDS,
        backend="torch",
        env_kwargs={"brake_light": "exogenous"},
        num_envs=500,
    ),
    Task(
        id="highway/confounded-h100-v1",
        env="highway",
        description="sequential highway at the paper's scale, confounded preset",
        strength=1.0,
        preset="confounded",
        horizon=100,
        episodes=1000,
        eval_episodes=1000,
        seeds=_SEEDS,
        backend="torch",
        env_kwargs={"brake_light": "exogenous"},
        num_envs=500,
    ),
    Task(
        id="racetrack/paper-h200-v1",
        env="racetrack",
        description=(
            "racetrack at the paper's horizon and preset (a drunk driver for the episode: exact "
            "histories, read by a GRU)"
        ),
        strength=1.0,
        preset="paper",
        horizon=200,
        episodes=150,
        eval_episodes=150,
        seeds=_SEEDS,
        protocol=Protocol(epochs=200, patience=200, imitator="gru", distribution="mixture"),
        num_envs=150,
    ),
    Task(
        id="single-step-highway/paper-v1",
        env="single-step-highway",
        description="single-step highway, the paper's preset: conditional GANs on 128 samples",
        strength=1.0,
        preset="paper",
        horizon=1,
        episodes=128,
        eval_episodes=4096,
        seeds=_SINGLE_STEP_SEEDS,
        backend="torch",
        methods=("causal-gan", "naive-gan", "random"),
        num_envs=512,
    ),
    Task(
        id="mnist/paper-v1",
        env="mnist",
        description="MNIST digits at the paper's scale: the surrogate route against naive BC",
        strength=1.0,
        preset=None,
        horizon=1,
        episodes=5000,
        eval_episodes=5000,
        seeds=_SEEDS,
        route="surrogate",
        methods=("surrogate", "naive-bc"),
    ),
)

#: tasks a later version replaced in their suite: still frozen and runnable by id, so their rows
#: can be re-derived, but in no suite
_SUPERSEDED = (
    *_pair(
        "confounded-h200",
        "racetrack, confounded preset, mixture steering head fitted for its whole budget; "
        "superseded: DAgger refits it for the whole budget after each of its 20 roll-ins",
        protocol=Protocol(epochs=200, patience=200, distribution="mixture"),
        **_RACETRACK,
    ),
    *_pair(
        "confounded-h300",
        "lunar lander (continuous thrust), confounded preset, the valid current-step view; "
        "superseded: its early stop (patience 10) under-fits the Gaussian head",
        env="lunar-lander-continuous",
        **_LANDER,
    ),
    *_pair(
        "confounded-h300",
        "lunar lander (continuous thrust), confounded preset, the valid current-step view, "
        "a mixture head fitted for its whole budget; superseded: the mixture fits worse than "
        "the Gaussian head fitted as long",
        version=2,
        env="lunar-lander-continuous",
        protocol=Protocol(epochs=100, patience=100, distribution="mixture"),
        **_LANDER,
    ),
    *_pair(
        "confounded-h300",
        "lunar lander (continuous thrust), confounded preset, the valid current-step view, "
        "the Gaussian head fitted for its whole budget; superseded: DAgger refits it for the "
        "whole budget after each of its 20 roll-ins",
        version=3,
        env="lunar-lander-continuous",
        protocol=Protocol(epochs=100, patience=100),
        **_LANDER,
    ),
    *_pair(
        "confounded-h20",
        "merge (highway-env merge-v0), confounded preset; superseded: the suite's 20,000 "
        "interactive frames cost about 1.5 h a task at highway-env's speed",
        **_MERGE,
    ),
    *_pair(
        "confounded-h11",
        "roundabout (highway-env roundabout-v0), confounded preset; superseded: the suite's "
        "20,000 interactive frames cost about 2.5 h a task at highway-env's speed",
        **_ROUNDABOUT,
    ),
)

#: task id -> :class:`~cil_torchrl.benchmark.Task`
TASKS = MappingProxyType({task.id: task for task in (*_CORE, *_PAPER, *_SUPERSEDED)})
if len(TASKS) != len(_CORE) + len(_PAPER) + len(_SUPERSEDED):  # a registry typo
    raise RuntimeError("two benchmark tasks share an id")
#: suite name -> its task ids, in order
SUITES = MappingProxyType(
    {
        "core": tuple(task.id for task in _CORE),
        "paper": tuple(task.id for task in _PAPER),
        "all": tuple(task.id for task in (*_CORE, *_PAPER)),
    }
)


def _unversioned(task_id: str) -> str:
    """``task_id`` less its ``-v<N>``: what a superseded task shares with its successor."""
    return task_id.rsplit("-v", 1)[0]


#: each suite task's unversioned id -> its id
_CURRENT = {_unversioned(task.id): task.id for task in (*_CORE, *_PAPER)}
if len(_CURRENT) != len(_CORE) + len(_PAPER):  # a registry typo
    raise RuntimeError("two suite tasks differ only in their version")
if any(_unversioned(task.id) not in _CURRENT for task in _SUPERSEDED):
    raise RuntimeError("a superseded task without its successor")
#: superseded task id -> the id of the task that replaced it in its suite
SUPERSEDED = MappingProxyType({task.id: _CURRENT[_unversioned(task.id)] for task in _SUPERSEDED})


def get_task(task_id: str) -> Task:
    """The task called ``task_id`` (a clear error listing the valid ids otherwise).

    Examples:
        >>> get_task("racetrack/confounded-h200-v2").protocol.patience
        200
        >>> get_task("racetrack/v9")
        Traceback (most recent call last):
        ...
        ValueError: unknown task 'racetrack/v9'; the tasks are: highway/confounded-h20-v1, ...
    """
    if task_id not in TASKS:
        raise ValueError(f"unknown task {task_id!r}; the tasks are: {', '.join(TASKS)}")
    return TASKS[task_id]


def get_suite(name: str) -> tuple[Task, ...]:
    """The tasks of suite ``name`` (a clear error listing the suites otherwise).

    Examples:
        >>> len(get_suite("core")), len(get_suite("all")) == len(TASKS) - len(SUPERSEDED)
        (20, True)
    """
    if name not in SUITES:
        raise ValueError(f"unknown suite {name!r}; the suites are: {', '.join(SUITES)}")
    return tuple(TASKS[task_id] for task_id in SUITES[name])


def resolve_tasks(
    suite: str | None = None, task_ids: Iterable[str] | None = None
) -> tuple[Task, ...]:
    """The tasks a command names: a suite, explicit ids, or both (the suite's, restricted to
    the ids); at least one task.

    Examples:
        >>> [t.id for t in resolve_tasks("core", ["highway/confounded-h20-s0-v1"])]
        ['highway/confounded-h20-s0-v1']
    """
    tasks = get_suite(suite) if suite is not None else tuple(TASKS.values())
    if task_ids is None:
        if suite is None:
            raise ValueError("name a suite or at least one task")
        return tasks
    wanted = [get_task(task_id) for task_id in task_ids]
    if not wanted:
        raise ValueError("the task list is empty")
    if len({t.id for t in wanted}) != len(wanted):
        raise ValueError(f"a task is named twice: {[t.id for t in wanted]}")
    outside = [t.id for t in wanted if t not in tasks]
    if outside:
        raise ValueError(
            f"{outside} are not in the suite {suite!r}: {', '.join(t.id for t in tasks)}"
        )
    return tuple(wanted)
