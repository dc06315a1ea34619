"""The learner-view keys live in one object: no module spells them out, a custom key flows
through."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv

import cil_torchrl
from cil_torchrl.baselines import LearnerView, make_actor
from cil_torchrl.envs import HighwayEnv
from cil_torchrl.pipeline.collect import collect_episodes
from cil_torchrl.policies import fit_bc, make_bc_actor
from cil_torchrl.transforms import VIEW_KEYS, AdjustmentSetTransform, ViewKeys, learner_steps

PACKAGE = Path(cil_torchrl.__file__).parent
#: the keys the view owns (the env's own "step_count" and "action" are the env layer's)
OWNED = {
    VIEW_KEYS.observation,
    VIEW_KEYS.mask,
    VIEW_KEYS.is_init,
    VIEW_KEYS.episode_mask,
}


def _docstrings(tree: ast.AST) -> set[int]:
    """ids of the string constants that are docstrings or keys of dict literals (a simulator's
    config, e.g. highway-env's ``"observation"`` setting, is not a view key)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            out |= {id(k) for k in node.keys if isinstance(k, ast.Constant)}
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def _literal_keys(path: Path) -> list[tuple[int, object]]:
    tree = ast.parse(path.read_text())
    skip = _docstrings(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and id(node) not in skip and node.value in OWNED:
            found.append((node.lineno, node.value))
        elif isinstance(node, ast.Tuple) and all(isinstance(e, ast.Constant) for e in node.elts):
            value = tuple(e.value for e in node.elts)
            if value in OWNED:
                found.append((node.lineno, value))
    return found


def test_no_view_key_literal_outside_the_keys_object():
    offenders = {
        str(path.relative_to(PACKAGE)): hits
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.name != "keys.py" and (hits := _literal_keys(path))
    }
    assert offenders == {}


def test_the_grep_finds_a_literal(tmp_path):
    """The check above can fail: a module spelling a key out is caught."""
    module = tmp_path / "m.py"
    module.write_text(
        '"""doc "observation_mask"."""\nKEY = ("collector", "mask")\nX = "observation"\n'
    )
    assert _literal_keys(module) == [(2, ("collector", "mask")), (3, "observation")]


def test_view_keys_of_env_and_conflicts():
    base = HighwayEnv(horizon=3, backend="torch", seed=0)
    assert ViewKeys.of(base) == VIEW_KEYS
    view = AdjustmentSetTransform.naive(base, out_key="z", mask_key="z_mask")
    assert view.keys == ViewKeys(observation="z", mask="z_mask")
    assert ViewKeys.of(TransformedEnv(base, view)).observation == "z"
    two = TransformedEnv(base, Compose(view, AdjustmentSetTransform.naive(base)))
    with pytest.raises(ValueError, match="different keys"):
        ViewKeys.of(two)


def test_a_custom_key_flows_through_bc_and_the_baselines():
    """A non-default observation key: collection, offline view, BC fit, rollout, baseline actor."""
    env = HighwayEnv(horizon=4, batch_size=[8], backend="torch", seed=0)
    view = AdjustmentSetTransform.naive(env, out_key=("learner", "z"), mask_key=("learner", "m"))
    keys = view.keys
    episodes = collect_episodes(env, env.expert_policy(), 16, progress=False)
    steps = learner_steps(view, episodes)
    assert set(steps.keys(True, True)) == set(keys.step_keys)
    actor = make_bc_actor(view.observation_size, env.action, env.horizon, keys=keys)
    fit = fit_bc(actor, steps, epochs=2, progress=False, keys=keys)
    assert len(fit.history["train"]) == 2
    rollout = TransformedEnv(env, view.clone()).rollout(4, actor)
    assert rollout.get(keys.observation).shape[-1] == view.observation_size
    assert "observation" not in rollout
    learner = TransformedEnv(env, view.clone())
    assert LearnerView.of(learner).keys == keys
    rollout = learner.rollout(4, make_actor(learner), break_when_any_done=False)
    assert rollout["action"].shape == torch.Size([8, 4])
