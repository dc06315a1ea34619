"""DAgger: it matches an unconfounded expert, keeps the naive view's bias under confounding, and
matches causal BC in the causal view (the derivations are in docs/dagger.md)."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from torchrl.envs import ExcludeTransform, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cil_torchrl.baselines import (
    BASELINE_METHODS,
    DAggerConfig,
    expert_steps_from_episodes,
    train_dagger,
)
from cil_torchrl.cli import main
from cil_torchrl.envs.common import Variable
from cil_torchrl.pipeline.collect import collect_episodes
from cil_torchrl.pipeline.methods import TrainSettings
from cil_torchrl.transforms import AdjustmentSetTransform
from tests._toy_env import ColliderToyEnv, ProxyToyEnv, ToyEnv
from tests.baselines.conftest import expert_steps, make_view

SMALL = dict(hidden=(32, 32), progress=False)


class DriftToyEnv(ToyEnv):
    """Lane keeping without confounding: an observed position ``P_t`` in ``0..4`` starts at 2 and
    moves by the action ``X_t - 1`` plus a gust ``G_t`` (``-1, 0, +1`` w.p. 0.2, 0.6, 0.2),
    clamped; the expert steers towards 2 (``X = 1 + sign(2 - P)``), the reward is ``1[P_t = 2]``.
    The expert reads only ``P_t``, so ``{P_t}`` holds all it knows; the gusts are drawn alike
    whatever the actions, so two policies that agree everywhere have bit-identical rollouts."""

    variables = (Variable("P", "discrete", observed=True, n=5),)
    action = Variable("X", "discrete", observed=True, n=3)
    edges = (("P", "X"), ("P", "Y"))
    lagged_edges = (("P", "P"), ("X", "P"))

    @staticmethod
    def _expert(p: torch.Tensor) -> torch.Tensor:
        return 1 + torch.sign(2 - p).long()

    def _scm_reset(self, mask):
        p = torch.full(self.batch_size, 2, dtype=torch.int64)
        if self._values:
            p = torch.where(mask, p, self._values["P"])
        self._values = {"P": p, "expert_action": self._expert(p)}
        return dict(self._values)

    def _sample(self, prev_action):
        gust = torch.multinomial(
            torch.tensor([0.2, 0.6, 0.2]), self.batch_size.numel(), True, generator=self.generator
        ).reshape(self.batch_size)
        p = (self._values["P"] + prev_action - 1 + gust - 1).clamp(0, 4)
        return {"P": p, "expert_action": self._expert(p)}

    def _reward(self, action):
        return (self._values["P"] == 2).float()


def _view(env_cls, z_sets, horizon: int, envs: int, seed: int) -> TransformedEnv:
    base = env_cls(horizon=horizon, batch_size=[envs], seed=seed)
    variables = (*env_cls.variables, env_cls.action)
    return TransformedEnv(
        base, AdjustmentSetTransform(z_sets, env_cls.node_index(horizon), variables, horizon)
    )


def _fit(env_cls, z_sets, horizon: int, **options):
    env = _view(env_cls, z_sets, horizon, 8, seed=0)
    base = env.base_env
    raw = collect_episodes(base, base.expert_policy(), 256, progress=False)
    steps = expert_steps_from_episodes(raw, env.transform.clone())
    return train_dagger(env, steps, **SMALL, **options)


def test_config_defaults_are_the_bc_methods_and_bad_values_are_refused():
    bc, dagger = TrainSettings(), DAggerConfig()
    for name in ("epochs", "batch_size", "lr", "patience", "hidden", "shared", "distribution"):
        assert getattr(dagger, name) == getattr(bc, name), name
    assert DAggerConfig(frames=300, frames_per_batch=100).betas == (0.0, 0.0, 0.0)  # β_1 = 1 only
    assert DAggerConfig(frames=200, frames_per_batch=100, beta_decay=0.5).betas == (0.5, 0.25)
    for options, match in [
        ({"frames": 10, "frames_per_batch": 20}, "frames"),
        ({"beta_decay": 1.5}, "beta_decay"),
        ({"beta_decay": float("nan")}, "beta_decay"),
        ({"patience": 0}, "patience"),
        ({"refit_epochs": 0}, "refit_epochs"),
        ({"hidden": ()}, "hidden"),
        ({"ppo_epochs": 2}, "unknown training options"),
    ]:
        with pytest.raises(ValueError, match=match):
            DAggerConfig.from_options(options)


def test_an_env_without_expert_action_or_a_view_is_refused():
    env = make_view(ProxyToyEnv, "causal")
    steps = expert_steps(env, 4)
    hidden = make_view(ProxyToyEnv, "causal").append_transform(ExcludeTransform("expert_action"))
    with pytest.raises(ValueError, match="expert_action"):
        train_dagger(hidden, steps, progress=False)
    with pytest.raises(ValueError, match="TransformedEnv"):
        train_dagger(env.base_env, steps, progress=False)
    with pytest.raises(ValueError, match="expert_steps"):
        train_dagger(env, steps.reshape(2, -1), progress=False)


def test_unconfounded_dagger_matches_the_expert_exactly():
    """Derived: with no hidden cue, DAgger's fixed point is the expert's rule at every state the
    learner reaches; in mode, it must take the expert's action at every step of fresh episodes,
    and so (common gusts) earn exactly the expert's return."""
    horizon = 6
    z_sets = {f"X{t}": {f"P{t}"} for t in range(horizon)}
    result = _fit(
        DriftToyEnv,
        z_sets,
        horizon,
        frames=512,
        frames_per_batch=256,
        epochs=20,
        lr=3e-3,
    )
    assert result.history["frames"].tolist() == [0.0, 256.0, 512.0]
    assert result.history["beta"].tolist() == [1.0, 0.0, 0.0]
    evaluation = _view(DriftToyEnv, z_sets, horizon, 500, seed=7)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = evaluation.rollout(horizon, result.policy, break_when_any_done=False)
    assert torch.equal(rollout["action"], rollout["expert_action"])
    assert (rollout["observed", "P"] != 2).any()  # the gusts took it off the centre, and back
    evaluation.set_seed(7)
    with torch.no_grad():
        expert = evaluation.rollout(
            horizon, evaluation.base_env.expert_policy(), break_when_any_done=False
        )
    assert torch.equal(rollout["next", "reward"], expert["next", "reward"])


#: ColliderToyEnv per step (I ~ Bern(0.5) the expert's cue, U ~ Bern(0.3) fog, W = I and U):
#: expert and causal policies earn E[I (1 - 2U)] = 0.2; the naive policy P(X=1 | W) has
#: P(X=1 | W=1) = 1 and P(X=1 | W=0) = 0.35 / 0.85, and earns -0.15 + 0.85 * (0.35 / 0.85) *
#: (1 - 2 * 0.15 / 0.85) = 0.0765 (docs/dagger.md)
COLLIDER_HORIZON = 4
EXPERT_STEP, NAIVE_STEP, NAIVE_W0 = 0.2, -0.15 + 0.35 * (1 - 2 * 0.15 / 0.85), 0.35 / 0.85


def _collider_rollout(result, z_sets):
    evaluation = _view(ColliderToyEnv, z_sets, COLLIDER_HORIZON, 2000, seed=123)
    with torch.no_grad():
        rollout = evaluation.rollout(COLLIDER_HORIZON, result.policy, break_when_any_done=False)
    return rollout, float(rollout["next", "reward"].sum((1, 2)).mean())


def test_naive_dagger_keeps_the_naive_views_bias():
    """Derived: the cue is fresh each step, so P_π(I | view) is P(I | W) under any roll-in and
    DAgger's fixed point is naive BC's policy, with naive BC's gap to the expert
    (4 * (0.2 - 0.0765) = 0.49 per episode)."""
    z_sets = ColliderToyEnv.naive_z_sets(COLLIDER_HORIZON)
    result = _fit(ColliderToyEnv, z_sets, COLLIDER_HORIZON, frames=2048, frames_per_batch=1024)
    rollout, ret = _collider_rollout(result, z_sets)
    w, x = rollout["observed", "W"], rollout["action"].float()
    assert x[w == 1].mean() > 0.95
    assert x[w == 0].mean() == pytest.approx(NAIVE_W0, abs=0.05)
    assert ret == pytest.approx(COLLIDER_HORIZON * NAIVE_STEP, abs=0.1)
    gap = COLLIDER_HORIZON * EXPERT_STEP - ret
    assert gap == pytest.approx(COLLIDER_HORIZON * (EXPERT_STEP - NAIVE_STEP), abs=0.1)
    assert gap > 0.35  # the bias stays: interaction did not close it


def test_causal_dagger_matches_causal_bc_and_the_expert():
    """Derived: in the (empty) π-backdoor view, the label's average is P(X = 1) = 0.5 under any
    roll-in, causal BC's policy, which earns the expert's 0.2 per step."""
    z_sets = {f"X{t}": set() for t in range(COLLIDER_HORIZON)}
    result = _fit(ColliderToyEnv, z_sets, COLLIDER_HORIZON, frames=1024, frames_per_batch=1024)
    rollout, ret = _collider_rollout(result, z_sets)
    assert rollout["action"].float().mean() == pytest.approx(0.5, abs=0.05)
    assert ret == pytest.approx(COLLIDER_HORIZON * EXPERT_STEP, abs=0.1)


def test_dagger_is_seeded_and_records_its_budget():
    env = make_view(ProxyToyEnv, "naive")
    steps = expert_steps(env, 16)
    options = dict(frames=64, frames_per_batch=32, epochs=3, seed=4, **SMALL)
    first = BASELINE_METHODS["naive-dagger"].fit(make_view(ProxyToyEnv, "naive"), steps, **options)
    second = BASELINE_METHODS["naive-dagger"].fit(make_view(ProxyToyEnv, "naive"), steps, **options)
    assert first.method == "naive-dagger"
    for key, value in first.history.items():
        assert torch.equal(value.nan_to_num(-1), second.history[key].nan_to_num(-1)), key
    for a, b in zip(first.policy.parameters(), second.policy.parameters(), strict=True):
        assert torch.equal(a, b)
    expected = dataclasses.asdict(
        DAggerConfig(frames=64, frames_per_batch=32, epochs=3, seed=4, hidden=(32, 32))
    )
    assert first.budget == expected | {
        "iterations": 2,
        "expert_steps": steps.shape[0],
        "aggregate_steps": steps.shape[0] + 64,
    }


@pytest.mark.slow  # about 50 s on a shared 2-core machine: the CLI cannot shrink DAgger's fits
def test_dagger_runs_through_the_experiment_command_and_records_its_budget(tmp_path, capsys):
    out = tmp_path / "run"
    methods = ["causal-bc", "naive-bc", "causal-dagger", "naive-dagger"]
    argv = ["experiment", "highway", "--horizon", "2", "--episodes", "8", "--eval-episodes", "8"]
    argv += ["--seeds", "1", "--num-envs", "8", "--epochs", "2", "--frames", "1000"]
    argv += ["--methods", ",".join(methods), "--logger", "none", "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0
    assert "naive-dagger" in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert results["config"]["methods"] == methods
    for name in ("causal-dagger", "naive-dagger"):
        (budget,) = results[name]["budget"]
        assert budget["frames"] == 1000 and budget["iterations"] == 1
        assert budget["aggregate_steps"] == budget["expert_steps"] + 1000 == 16 + 1000
        assert results[name]["view"] == name.split("-")[0]
        assert results[name]["n_seeds"] == 1


def test_beta_one_rolls_in_the_expert_alone_and_beta_decays():
    """With ``beta_decay = 1`` every roll-in step is the expert's (agreement 1); with 0.5 the
    expert's share of the first roll-in is about 0.5 plus the learner's own agreement."""
    env = make_view(ProxyToyEnv, "naive")
    steps = expert_steps(env, 16)
    options = dict(frames=512, frames_per_batch=256, epochs=2, **SMALL)
    expert = train_dagger(make_view(ProxyToyEnv, "naive"), steps, beta_decay=1.0, **options)
    assert expert.history["beta"].tolist() == [1.0, 1.0, 1.0]
    assert expert.history["agreement"][1:].tolist() == [1.0, 1.0]
    learner = train_dagger(make_view(ProxyToyEnv, "naive"), steps, beta_decay=0.0, **options)
    mixed = train_dagger(make_view(ProxyToyEnv, "naive"), steps, beta_decay=0.5, **options)
    assert mixed.history["beta"].tolist() == [1.0, 0.5, 0.25]
    own, share = float(learner.history["agreement"][1]), float(mixed.history["agreement"][1])
    assert own < 0.9  # two epochs: the learner still errs, so the expert's share shows
    assert share == pytest.approx(0.5 + 0.5 * own, abs=0.1)


def test_the_experiments_bc_settings_reach_dagger_through_the_method_registry():
    """`cil-torchrl experiment --epochs/--hidden/...` fit DAgger's BC as they fit causal-bc's."""
    from cil_torchrl.pipeline.methods import TrainContext, get_method

    env = make_view(ProxyToyEnv, "naive")
    steps = expert_steps(env, 16)
    view = env.transform
    context = TrainContext(view, ProxyToyEnv.action, 4, lambda: make_view(ProxyToyEnv, "naive"))
    settings = TrainSettings(
        epochs=3,
        hidden=(16,),
        lr=3e-3,
        progress=False,
        baseline={"frames": 64, "frames_per_batch": 32},
    )
    trained = get_method("naive-dagger").train(context, steps, settings, 4)
    budget = trained.budget
    assert (budget["epochs"], budget["hidden"], budget["lr"]) == (3, (16,), 3e-3)
    assert budget["frames"] == 64 and budget["seed"] == 4 and budget["refit_epochs"] is None
    settings = dataclasses.replace(settings, dagger_refit_epochs=1)
    assert get_method("naive-dagger").train(context, steps, settings, 4).budget["refit_epochs"] == 1


def test_refits_between_the_first_fit_and_the_last_take_their_own_budget():
    """``refit_epochs`` shortens the middle refits only: the first fit (BC) and the last refit
    (the result) keep ``epochs``; without early stopping each fit runs its whole budget."""
    env = make_view(ProxyToyEnv, "naive")
    steps = expert_steps(env, 16)
    options = dict(frames=128, frames_per_batch=32, epochs=6, patience=None, **SMALL)
    full = train_dagger(make_view(ProxyToyEnv, "naive"), steps, **options)
    short = train_dagger(make_view(ProxyToyEnv, "naive"), steps, refit_epochs=2, **options)
    assert full.history["fit_epochs"].tolist() == [6.0] * 5
    assert short.history["fit_epochs"].tolist() == [6.0, 2.0, 2.0, 2.0, 6.0]
    assert short.budget["refit_epochs"] == 2 and full.budget["refit_epochs"] is None
    assert short.history["steps"].tolist() == full.history["steps"].tolist()  # the same data
    assert torch.equal(short.history["val"][0], full.history["val"][0])  # the same first fit
