"""The benchmark's task registry: frozen specs, unique ids, buildable envs and valid views."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from cil_torchrl.benchmark import (
    SUITES,
    SUPERSEDED,
    TASKS,
    Protocol,
    Task,
    get_suite,
    get_task,
    resolve_tasks,
)
from cil_torchrl.envs import HighwayEnv, make_env
from cil_torchrl.pipeline import build_views, identify_env

FROZEN = json.loads((Path(__file__).parent / "frozen_specs.json").read_text())


def test_every_spec_is_frozen():
    """A spec that changes must get a new version: its hash is pinned in frozen_specs.json."""
    assert {task_id: task.spec_hash() for task_id, task in TASKS.items()} == FROZEN


def test_a_changed_spec_changes_its_hash_but_not_speed_settings():
    task = get_task("highway/confounded-h20-v1")
    assert dataclasses.replace(task, episodes=301).spec_hash() != task.spec_hash()
    assert dataclasses.replace(task, protocol=Protocol(patience=11)).spec_hash() != task.spec_hash()
    assert dataclasses.replace(task, num_envs=7).spec_hash() != task.spec_hash()
    assert dataclasses.replace(task, workers=3).spec_hash() == task.spec_hash()
    assert dataclasses.replace(task, description="x").spec_hash() == task.spec_hash()


def test_num_envs_is_in_the_spec_because_it_changes_the_episodes():
    """The SCM's noise comes from one stream per env shared by its batch: the same seed at
    another batch size gives other episodes. Should episodes ever become a function of their own
    seed alone, ``num_envs`` may leave the spec (and every hash changes once)."""
    from cil_torchrl.data import collect_episodes, episode_returns

    returns = []
    for n in (4, 8):
        env = HighwayEnv(horizon=5, batch_size=[n], backend="torch", preset="confounded", seed=5)
        returns.append(
            episode_returns(collect_episodes(env, env.expert_policy(), 8, progress=False))
        )
    assert not torch.equal(*returns)


def test_ids_are_unique_versioned_and_suites_cover_every_task():
    assert len(set(TASKS)) == len(TASKS)
    assert set(SUITES["all"]) == set(SUITES["core"]) | set(SUITES["paper"])
    assert set(TASKS) == set(SUITES["all"]) | set(SUPERSEDED)  # every task: in a suite, or replaced
    assert not set(SUPERSEDED) & set(SUITES["all"])
    for old, new in SUPERSEDED.items():  # the successor: the suite's, later version, same setting
        assert new in SUITES["all"] and TASKS[new].version > TASKS[old].version
        assert new.rsplit("-v", 1)[0] == old.rsplit("-v", 1)[0]
    for task_id, task in TASKS.items():  # versions count up from 1 without a gap
        setting = task_id.rsplit("-v", 1)[0]
        assert all(f"{setting}-v{v}" in TASKS for v in range(1, task.version))
    core = get_suite("core")
    assert {t.env for t in core} == {
        "highway",
        "highway-mdp",
        "single-step-highway",
        "racetrack",
        "lunar-lander",
        "lunar-lander-continuous",
        "copycat",
        "merge",
        "roundabout",
        "mnist",
    }
    # every s = 1 core task has its s = 0 control, with the same spec otherwise
    for task in core:
        assert len(task.seeds) >= 5
        if task.strength == 0:
            twin = get_task(task.control_of)
            assert (
                dataclasses.replace(
                    task, id=twin.id, strength=1.0, control_of=None, description=twin.description
                )
                == twin
            )
    assert sum(t.strength == 0 for t in core) == sum(t.strength == 1 for t in core) == 10


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="unknown task 'highway/x-v1'; the tasks are: highway/"):
        get_task("highway/x-v1")
    with pytest.raises(ValueError, match="unknown suite 'cor'; the suites are: core, paper, all"):
        get_suite("cor")
    with pytest.raises(ValueError, match="not in the suite 'paper'"):
        resolve_tasks("paper", ["highway/confounded-h20-v1"])
    with pytest.raises(ValueError, match="named twice"):
        resolve_tasks(None, ["highway/confounded-h20-v1"] * 2)
    with pytest.raises(ValueError, match="name a suite"):
        resolve_tasks()


def test_a_task_refuses_fewer_than_five_seeds_and_a_malformed_id():
    spec = dict(
        env="highway",
        description="",
        strength=1.0,
        preset=None,
        horizon=3,
        episodes=4,
        eval_episodes=4,
    )
    with pytest.raises(ValueError, match="at least five"):
        Task(id="highway/x-v1", seeds=(0, 1, 2), **spec)
    with pytest.raises(ValueError, match="<env>/<setting>-v<version>"):
        Task(id="highway/x", seeds=(0, 1, 2, 3, 4), **spec)
    with pytest.raises(ValueError, match="does not start with its env"):
        Task(id="racetrack/x-v1", seeds=(0, 1, 2, 3, 4), **spec)


@pytest.mark.parametrize("task_id", [t for t in TASKS if TASKS[t].route == "pi-backdoor"])
def test_every_task_builds_its_env_and_a_valid_causal_view(task_id):
    task = TASKS[task_id]
    config = task.config("unused")
    env = make_env(task.env, batch_size=[1], seed=0, **config.env_arguments())
    assert env.horizon == task.horizon
    views = build_views(
        env,
        identify_env(env),
        view=task.view,
        window=task.window,
        sequence=task.protocol.imitator != "mlp",
    )
    assert views["causal"].is_pi_backdoor
    assert views["naive"].window == views["causal"].window
