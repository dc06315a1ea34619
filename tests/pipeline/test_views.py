"""The learners' views the pipeline builds: minimal, verified, refused when invalid, fair naive."""

from __future__ import annotations

import json

import pytest

import cil_torchrl.envs as envs
from cil_torchrl.cli import main
from cil_torchrl.evaluation import NOT_PI_BACKDOOR, PI_BACKDOOR, format_table
from cil_torchrl.pipeline import ExperimentConfig, build_views, identify_env, run_experiment
from tests.identify._oracle import nx_check_sequential

#: the command line's defaults per env (``--brake-light exogenous`` for the highway envs)
CLI_DEFAULTS = {
    "highway": {"brake_light": "exogenous"},
    "highway-mdp": {"brake_light": "exogenous"},
}
ENVS = [
    name for name in envs.ENVIRONMENTS if name != "mnist"
]  # MNIST has no π-backdoor set (surrogate route)


def _env(name: str, horizon: int = 5):
    horizon = None if name == "single-step-highway" else horizon
    config = ExperimentConfig(
        env=name, horizon=horizon, env_kwargs=CLI_DEFAULTS.get(name, {}), logger="none"
    )
    return getattr(envs, envs.ENVIRONMENTS[name])(seed=0, **config.env_arguments())


@pytest.mark.parametrize("name", ENVS)
def test_every_default_view_is_valid(name):
    """The causal view the CLI builds by default is a valid π-backdoor (own check and networkx
    reference)."""
    env = _env(name)
    views = build_views(env, identify_env(env))
    causal, naive = views["causal"], views["naive"]
    received = causal.received_z_sets
    assert causal.is_pi_backdoor and not causal.dropped
    g, actions, y = env.causal_diagram(), env.action_nodes(), env.outcome_node()
    assert nx_check_sequential(g, actions, y, received)
    # fair naive: the causal covariates plus every other observed node, over the same history length
    assert naive.window == causal.window
    observed = {v.name for v in (*env.variables, env.action) if v.observed}
    for a in actions:
        assert received[a] <= naive.received_z_sets[a]
        assert all(
            g.variable_of(n) in observed and n not in g.latent for n in naive.received_z_sets[a]
        )
    if any(
        v.name == "W" for v in env.variables
    ):  # the warning light: naive sees it, causal never does
        assert any(g.variable_of(n) == "W" for n in naive.received_z_sets[actions[-1]])
        assert not any(g.variable_of(n) == "W" for z in received.values() for n in z)


def test_identified_view_is_the_full_history():
    env = _env("highway", 4)
    result = identify_env(env)
    views = build_views(env, result, view="identified")
    assert views["causal"].window is None and views["naive"].window is None
    assert views["causal"].received_z_sets == {a: frozenset(z) for a, z in result.z_sets.items()}
    assert views["causal"].is_pi_backdoor


def test_invalid_window_is_refused_with_the_open_path():
    env = _env("highway", 4)
    with pytest.raises(
        ValueError,
        match=r"not a valid π-backdoor set: X1: X1 <- X0 -> Y4 is open given \{D1, L1, A1, B1\}",
    ):
        build_views(env, identify_env(env), window=1)
    views = build_views(env, identify_env(env), window=1, allow_invalid=True)
    assert (
        views["causal"].is_pi_backdoor is False and views["causal"].validity.first_failure == "X1"
    )
    with pytest.raises(ValueError, match="view must be one of"):
        build_views(env, identify_env(env), view="everything")


@pytest.fixture(scope="module")
def invalid_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("invalid")
    config = ExperimentConfig(
        env="highway",
        horizon=3,
        episodes=8,
        eval_episodes=8,
        seeds=(0,),
        num_envs=8,
        epochs=1,
        window=1,
        allow_invalid_view=True,
        logger="csv",
        out=out,
        progress=False,
        env_kwargs={"brake_light": "exogenous"},
    )
    return out, run_experiment(config)


def test_an_allowed_invalid_view_is_labelled_everywhere(invalid_run):
    out, results = invalid_run
    view = results["view"]
    assert (
        view["valid"] is False
        and view["label"] == NOT_PI_BACKDOOR
        and view["first_failure"] == "X1"
    )
    assert view["actions"]["X0"] == {"size": 4, "valid": True} and view["actions"]["X1"] == {
        "size": 4,
        "valid": False,
    }
    assert results["z_sets"]["X1"] == [
        "D1",
        "L1",
        "A1",
        "B1",
    ]  # what the learner receives: one step
    assert "L0" in results["identified_z_sets"]["X1"]
    assert results["causal"]["label"] == NOT_PI_BACKDOOR and "label" not in results["naive"]
    assert json.loads((out / "results.json").read_text())["view"]["valid"] is False
    summary = (out / "summary.md").read_text()
    assert f"causal ({NOT_PI_BACKDOOR})" in summary and "X1 <- X0 -> Y3 is open" in summary
    assert "`X1` (4, NOT valid)" in summary
    assert f"causal ({NOT_PI_BACKDOOR})" in format_table(results)
    tables = {p.stem: p.read_text() for p in (out / "logs").rglob("*.csv")}
    assert any(f"causal ({NOT_PI_BACKDOOR})" in text for text in tables.values())
    assert any("X1,4,False" in text for text in tables.values())


def test_default_run_records_the_received_minimal_sets(tmp_path):
    config = ExperimentConfig(
        env="highway",
        horizon=3,
        episodes=8,
        eval_episodes=8,
        seeds=(0,),
        num_envs=8,
        epochs=1,
        logger="none",
        out=tmp_path,
        progress=False,
        env_kwargs={"brake_light": "exogenous"},
    )
    results = run_experiment(config)
    assert results["z_sets"] == {
        "X0": ["D0", "L0", "A0", "B0"],
        "X1": ["L0", "X0", "D1", "L1", "A1", "B1"],
        "X2": ["L1", "X1", "D2", "L2", "A2", "B2"],
    }
    assert (
        results["view"]["kind"] == "minimal"
        and results["view"]["window"] == 2
        and results["view"]["valid"]
    )
    assert results["causal"]["label"] == PI_BACKDOOR
    assert all(
        c == {"size": len(results["z_sets"][a]), "valid": True}
        for a, c in results["view"]["actions"].items()
    )
    assert len(results["identified_z_sets"]["X2"]) > len(results["z_sets"]["X2"])
    assert "not a π-backdoor" not in (tmp_path / "summary.md").read_text()


def test_cli_refuses_an_invalid_window_unless_allowed(tmp_path, capsys):
    argv = [
        "experiment",
        "highway",
        "--horizon",
        "3",
        "--episodes",
        "8",
        "--eval-episodes",
        "8",
        "--seeds",
        "1",
        "--num-envs",
        "8",
        "--epochs",
        "1",
        "--logger",
        "none",
        "--no-progress",
        "--window",
        "1",
    ]
    assert main([*argv, "--out", str(tmp_path / "refused")]) == 2
    err = capsys.readouterr().err
    assert "not a valid π-backdoor set: X1: X1 <- X0 -> Y3" in err and "--allow-invalid-view" in err
    assert main([*argv, "--out", str(tmp_path / "allowed"), "--allow-invalid-view"]) == 0
    printed = capsys.readouterr().out
    assert f"causal ({NOT_PI_BACKDOOR})" in printed
    assert (
        json.loads((tmp_path / "allowed" / "results.json").read_text())["causal"]["label"]
        == NOT_PI_BACKDOOR
    )
