"""End-to-end: the protocol separates causal from naive imitation where the theory says it must."""

from __future__ import annotations

import json

import pytest
import torch

from cil_torchrl.evaluation import load_results
from cil_torchrl.pipeline import ExperimentConfig, run_experiment
from tests._toy_env import ColliderToyEnv


@pytest.fixture(scope="module")
def collider_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("collider")
    config = ExperimentConfig(
        env="toy-collider",
        horizon=5,
        episodes=256,
        eval_episodes=500,
        seeds=(0, 1, 2),
        num_envs=250,
        epochs=15,
        logger="wandb",
        out=out,
        progress=False,
    )
    results = run_experiment(
        config, make_env=lambda seed: ColliderToyEnv(horizon=5, batch_size=[250], seed=seed)
    )
    return out, results


def test_causal_matches_the_expert_and_beats_naive(collider_run):
    _, results = collider_run
    # Z_t holds past actions only: the collider W never reaches the causal learner
    assert all(all(node.startswith("X") for node in z) for z in results["z_sets"].values())
    expert, causal, naive = (results[k]["mean_return"] for k in ("expert", "causal", "naive"))
    # exact values: expert = causal = 5 * 0.2 = 1.0 per episode, naive ~= 5 * 0.076 = 0.38
    assert abs(expert - 1.0) < 0.15
    assert abs(causal - expert) < 0.2
    assert naive < 0.65
    gap = results["gap"]
    # a margin well outside the noise: every seed's gap is large and the paired 95% CI excludes 0
    assert min(gap["per_seed"]) > 0.3, gap
    assert gap["ci95"][0] > 0.1, gap
    # Fig. 10: the naive imitator turns W into a cause of its actions; the causal one ignores it
    assert abs(results["causal"]["w_variation"]["variation"][1]) < 0.05
    assert results["naive"]["w_variation"]["variation"][1] > 0.3
    assert results["causal"]["confusion"]["n"] == 3 * 500 * 5


def test_outputs_are_written(collider_run):
    out, results = collider_run
    loaded = load_results(out / "results.json")
    assert loaded["seeds"] == [0, 1, 2] and not set(loaded["eval_seeds"]) & set(loaded["seeds"])
    assert loaded["causal"]["method"] == "causal-bc" and loaded["naive"]["method"] == "naive-bc"
    summary = (out / "summary.md").read_text()
    assert "causal" in summary and "returns.png" in summary
    for name in (
        "returns",
        "confusion",
        "actions",
        "w_variation",
        "learning_curves",
        "causal_diagram",
    ):
        assert (out / f"{name}.png").stat().st_size > 5_000, name
    # the wandb offline run holds the logged metrics
    runs = list((out / "logs").rglob("*.wandb"))
    assert runs and runs[0].stat().st_size > 1_000
    assert b"causal-bc" in runs[0].read_bytes()


def test_config_rejects_bad_settings():
    with pytest.raises(ValueError, match="episodes"):
        ExperimentConfig(env="highway", episodes=0)
    with pytest.raises(ValueError, match="seeds"):
        ExperimentConfig(env="highway", seeds=(1, 1))
    with pytest.raises(ValueError, match="unknown method"):
        ExperimentConfig(env="highway", methods=("causal-bc", "magic"))
    with pytest.raises(ValueError, match="one causal and one naive"):
        ExperimentConfig(env="highway", methods=("causal-bc",))
    with pytest.raises(ValueError, match="unknown environment"):
        ExperimentConfig(env="nope").env_arguments()
    with pytest.raises(ValueError, match="does not take"):
        ExperimentConfig(
            env="racetrack", backend="torch", env_kwargs={"brake_light": "physical"}
        ).env_arguments()
    with pytest.raises(ValueError, match="surrogate|run_mnist_experiment"):
        ExperimentConfig(env="mnist")


def _tiny_highway(out, **settings) -> ExperimentConfig:
    """A two-step, two-episode highway run: for the checks that stop before any training."""
    return ExperimentConfig(
        env="highway",
        horizon=2,
        episodes=2,
        eval_episodes=2,
        seeds=(0,),
        num_envs=2,
        logger="none",
        out=out,
        progress=False,
        **settings,
    )


def test_non_imitable_env_is_refused(tmp_path):
    from cil_torchrl.envs import HighwayEnv

    config = _tiny_highway(tmp_path)
    with pytest.raises(ValueError, match="not imitable.*X0"):
        run_experiment(
            config,
            make_env=lambda seed: HighwayEnv(
                horizon=2, batch_size=[2], seed=seed, backend="torch", brake_light="physical"
            ),
        )


def test_mnist_surrogate_route(mnist_root, tmp_path):
    from cil_torchrl.pipeline import run_mnist_experiment

    results = run_mnist_experiment(
        mnist_root, episodes=4000, eval_episodes=4000, seeds=(0, 1), out=tmp_path, progress=False
    )
    identification = results["identification"]
    assert identification["route"] == "surrogate" and identification["surrogate"] == ["S"]
    assert identification["formula_kind"] == "front-door" and "z_sets" not in results
    exact = results["exact"]
    assert exact["p_s1_do_x"] == pytest.approx([189 / 250, 61 / 250])
    assert exact["imitating_pi_x1"] == pytest.approx(1.0) and exact["bc_l1_y"] == pytest.approx(
        0.18432
    )
    assert results["causal"]["pi_x1"] > 0.95
    assert results["causal"]["exact_l1_y"] < 0.03 < 0.15 < results["naive"]["exact_l1_y"]
    assert abs(results["causal"]["mean_return"] - 0.756) < 0.03
    assert abs(results["naive"]["mean_return"] - 0.664) < 0.03
    assert results["gap"]["ci95"][0] > 0
    assert json.loads((tmp_path / "results.json").read_text())["env"] == "mnist"


@pytest.mark.parametrize("distribution", [None, "mixture"])
def test_continuous_actions_end_to_end(tmp_path, distribution):
    """Racetrack (continuous steering): histograms on bins, W-variation of the mean action."""
    config = ExperimentConfig(
        env="racetrack",
        horizon=3,
        episodes=4,
        eval_episodes=4,
        seeds=(0,),
        num_envs=4,
        epochs=1,
        logger="none",
        out=tmp_path,
        progress=False,
        distribution=distribution,
    )
    results = run_experiment(config)
    assert results["config"]["distribution"] == distribution
    for key in ("expert", "causal", "naive"):
        hist = results[key]["action_histogram"]
        assert len(hist) == 20 and abs(sum(hist) - 1) < 1e-9
    assert 0 <= results["causal"]["l1"] <= 2 and "confusion" not in results["causal"]
    assert not any(node.startswith("W") for z in results["z_sets"].values() for node in z)
    assert (tmp_path / "returns.png").exists()


def _toy_collider(seed: int) -> ColliderToyEnv:
    return ColliderToyEnv(horizon=3, batch_size=[32], seed=seed)


def _small_collider_run(out, **settings) -> dict:
    """Two training seeds of three-step collider episodes, three epochs each."""
    config = ExperimentConfig(
        env="toy-collider",
        horizon=3,
        episodes=32,
        eval_episodes=32,
        seeds=(0, 1),
        num_envs=32,
        epochs=3,
        logger="none",
        out=out,
        progress=False,
        **settings,
    )
    return run_experiment(config, make_env=_toy_collider)


def test_experiments_repeat_bit_for_bit(tmp_path):
    """Network initialisation and the imitators' action sampling are seeded from the training
    seed."""
    first, second = _small_collider_run(tmp_path / "a"), _small_collider_run(tmp_path / "b")
    for key in ("expert", "causal", "naive"):
        assert first[key]["per_seed"] == second[key]["per_seed"]
    assert first["causal"]["confusion"]["counts"] == second["causal"]["confusion"]["counts"]


def test_saved_policies_replay_the_evaluation(tmp_path):
    """``save_policies`` changes no number, and each saved policy, rolled out again on its
    seed's evaluation envs with the same torch seed, earns its recorded return.

    Like ``save_data`` it is part of the folder's config hash: a finished run without policies
    is not taken for one with them."""
    from torchrl.envs import TransformedEnv

    from cil_torchrl.pipeline import collect_episodes, episode_returns
    from cil_torchrl.pipeline.experiment import EVAL_SEED_OFFSET, build_views, identify_env

    plain = _small_collider_run(tmp_path / "plain")
    saved = _small_collider_run(tmp_path / "saved", save_policies=True)
    assert plain["config_hash"] != saved["config_hash"]
    for key in ("expert", "causal", "naive"):
        assert plain[key]["per_seed"] == saved[key]["per_seed"]
    assert not (tmp_path / "plain" / "policies").exists()
    env = _toy_collider(0)
    views = build_views(env, identify_env(env), view="minimal", window=None)
    for seed in (0, 1):
        for method, view in (("causal-bc", "causal"), ("naive-bc", "naive")):
            path = tmp_path / "saved" / "policies" / f"seed{seed}" / f"{method}.pt"
            policy = torch.load(path, weights_only=False)
            eval_env = TransformedEnv(_toy_collider(EVAL_SEED_OFFSET + seed), views[view].clone())
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(EVAL_SEED_OFFSET + seed)
                episodes = collect_episodes(eval_env, policy, 32, progress=False)
            replayed = episode_returns(episodes).mean().item()
            assert replayed == pytest.approx(saved[view]["per_seed"][seed], abs=1e-6)
    assert not list((tmp_path / "saved" / "policies").rglob("*.tmp"))


def test_sequence_imitator_end_to_end(tmp_path):
    """--imitator gru: both views read step by step, the causal GRU matches the expert, the naive
    one copies the collider (exact per-episode values: expert = causal = 1.0, naive ≈ 0.38)."""
    config = ExperimentConfig(
        env="toy-collider",
        horizon=5,
        episodes=256,
        eval_episodes=300,
        seeds=(0, 1),
        num_envs=150,
        epochs=10,
        logger="none",
        out=tmp_path,
        progress=False,
        imitator="gru",
    )
    results = run_experiment(
        config, make_env=lambda seed: ColliderToyEnv(horizon=5, batch_size=[150], seed=seed)
    )
    expert, causal, naive = (results[k]["mean_return"] for k in ("expert", "causal", "naive"))
    assert abs(causal - expert) < 0.2 and naive < causal - 0.25, (expert, causal, naive)
    assert [b["imitator"] for b in results["causal"]["budget"]] == ["gru", "gru"]
    assert results["config"]["imitator"] == "gru"
    assert (
        results["causal"]["confusion"]["n"] == 2 * 300 * 5
    )  # every real step of the held-out expert episodes


def test_config_rejects_bad_imitators():
    assert ExperimentConfig(env="highway").imitator == "mlp"
    assert ExperimentConfig(env="highway", imitator="transformer").imitator == "transformer"
    with pytest.raises(ValueError, match="unknown imitator 'mamba'"):
        ExperimentConfig(env="highway", imitator="mamba")
    with pytest.raises(ValueError, match="takes no window"):
        ExperimentConfig(env="highway", imitator="gru", window=2)
    with pytest.raises(ValueError, match=r"BC methods only, not to \['gail'\]"):
        ExperimentConfig(env="highway", imitator="lstm", methods=("causal-bc", "gail"))
    with pytest.raises(ValueError, match="sequence_batch_size"):
        ExperimentConfig(env="highway", sequence_batch_size=0)


def test_config_rejects_bad_distributions(tmp_path):
    with pytest.raises(ValueError, match="unknown distribution 'beta'; choose one of categorical"):
        ExperimentConfig(env="racetrack", distribution="beta")
    with pytest.raises(ValueError, match=r"fit BC's actor only .* not to \['naive-gan'\]"):
        ExperimentConfig(
            env="racetrack", distribution="mixture", methods=("causal-bc", "naive-gan")
        )
    # DAgger fits BC's actor, so it takes the distribution; GAIL and PPO train their own
    methods = ("causal-bc", "causal-dagger", "naive-dagger", "gail", "causal-gail", "ppo-reward")
    config = ExperimentConfig(env="racetrack", distribution="mixture", methods=methods)
    assert config.train_settings().distribution == "mixture"
    # a distribution the env's action cannot take fails before anything is collected or written
    out = tmp_path / "run"
    with pytest.raises(ValueError, match="does not fit highway's discrete action 'X'"):
        run_experiment(_tiny_highway(out, distribution="mixture"))
    assert not out.exists()


def test_a_bad_baseline_budget_fails_before_anything_is_collected(tmp_path):
    """Every baseline's budget is built when the config is: a budget its trainer would refuse
    after the expert's data were collected is refused first, naming the method."""
    out = tmp_path / "run"
    dagger = ("naive-bc", "causal-dagger")
    with pytest.raises(ValueError, match=r"causal-dagger: frames \(40\) must be >= frames_per"):
        _tiny_highway(out, methods=dagger, baseline_options={"frames": 40})
    with pytest.raises(ValueError, match=r"naive-dagger: unknown training options \['ppo_epochs'"):
        _tiny_highway(
            out, methods=("causal-gail", "naive-dagger"), baseline_options={"ppo_epochs": 2}
        )
    with pytest.raises(ValueError, match="causal-dagger: refit_epochs must be an integer >= 1"):
        _tiny_highway(out, methods=dagger, baseline_options={"refit_epochs": 0})
    assert not out.exists() and not any(tmp_path.iterdir())
    # what the trainers take passes: GAIL's own options, DAgger's refit budget
    _tiny_highway(
        out, methods=("causal-gail", "gail"), baseline_options={"frames": 2000, "ppo_epochs": 2}
    )
    assert _tiny_highway(out, methods=dagger, dagger_refit_epochs=3).dagger_refit_epochs == 3
