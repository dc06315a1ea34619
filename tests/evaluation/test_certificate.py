"""The bias certificate: cue tables, the first-order estimator, the oracle imitators, and what the
certificate says at s = 0 and as s grows in the biting preset."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from cil_torchrl.envs import HighwayEnv, SingleStepHighwayEnv
from cil_torchrl.evaluation import (
    CueTables,
    OracleImitator,
    certify,
    estimate_cue_tables,
    first_order_gap,
)
from cil_torchrl.pipeline.collect import collect_episodes, episode_returns
from cil_torchrl.transforms import VIEW_KEYS


def test_cue_tables_count_and_fall_back_to_the_marginal():
    cue = torch.tensor([1, 1, 0, 1, 0, 0])
    tables = estimate_cue_tables(cue, {"naive": torch.tensor([0, 0, 0, 2, 2, 2])}, 2)
    assert tables.tables["naive"].tolist() == [
        [1 / 3, 2 / 3],
        [0.5, 0.5],
        [2 / 3, 1 / 3],
    ]  # cell 1 unseen
    probs = tables.probabilities("naive", torch.tensor([0, 1, 7]))
    assert probs.tolist() == [[1 / 3, 2 / 3], [0.5, 0.5], [0.5, 0.5]]  # 1 and 7: the marginal
    with pytest.raises(ValueError, match="non-negative"):
        estimate_cue_tables(cue, {"naive": -cue}, 2)


def test_cue_tables_prior_keeps_every_cue_possible():
    # cell 0 only ever saw cue 1: raw frequencies give cue 0 probability 0 there, so a step of
    # another collection with cue 0 in cell 0 would divide by zero in the first-order weight
    cue = torch.tensor([1, 1, 0, 0])
    cells = {"behaviour": torch.tensor([0, 0, 1, 1])}
    assert estimate_cue_tables(cue, cells, 2).tables["behaviour"][0].tolist() == [0.0, 1.0]
    smoothed = estimate_cue_tables(cue, cells, 2, prior=1.0).tables["behaviour"]
    # (count + marginal) / (total + 1) with marginal (0.5, 0.5)
    assert smoothed.tolist() == [[0.5 / 3, 2.5 / 3], [2.5 / 3, 0.5 / 3]]


def test_first_order_gap_by_hand():
    # two episodes of two steps; the cue changes the action only at step 0 of episode 0
    tables = CueTables(
        {
            "causal": torch.tensor([[0.5, 0.5]], dtype=torch.float64),
            "naive": torch.tensor([[0.8, 0.2], [0.2, 0.8]], dtype=torch.float64),
            "behaviour": torch.tensor([[0.9, 0.1], [0.5, 0.5]], dtype=torch.float64),
        },
        torch.tensor([0.5, 0.5], dtype=torch.float64),
    )
    episodes = TensorDict(
        {
            "cue_value": torch.tensor([[0, 1], [1, 0]]),
            "cue_actions": torch.tensor([[[3, 4], [2, 2]], [[1, 1], [0, 0]]]),
            ("cue_cell", "causal"): torch.zeros(2, 2, dtype=torch.long),
            ("cue_cell", "naive"): torch.tensor([[0, 1], [1, 0]]),
            ("cue_cell", "behaviour"): torch.tensor([[0, 1], [1, 0]]),
            ("next", "reward"): torch.tensor([[[10.0], [2.0]], [[4.0], [6.0]]]),
            VIEW_KEYS.episode_mask: torch.ones(2, 2, dtype=torch.bool),
        },
        batch_size=[2, 2],
    )
    # step (0, 0): cue 0 gives action 3 only; weight (0.5 - 0.8) / 0.9; centred return-to-go
    # 12 - mean(12, 10) = 1; every other step's action does not depend on the cue: weight 0
    expected = torch.tensor([(0.5 - 0.8) / 0.9 * 1.0, 0.0], dtype=torch.float64)
    assert torch.allclose(first_order_gap(episodes, tables), expected)


@pytest.mark.parametrize(
    "make",
    [
        lambda: HighwayEnv(
            horizon=6, batch_size=[16], backend="torch", seed=5, preset="confounded"
        ),
        lambda: SingleStepHighwayEnv(batch_size=[64], backend="torch", seed=5, preset="confounded"),
    ],
)
def test_oracle_with_the_true_cue_is_the_expert(make):
    env = make()
    expert = collect_episodes(
        env, env.expert_policy(), 32 if env.horizon > 1 else 64, progress=False
    )
    env = make()
    oracle = collect_episodes(
        env, OracleImitator(env, "expert"), 32 if env.horizon > 1 else 64, progress=False
    )
    assert torch.equal(oracle["action"], expert["action"])
    assert torch.equal(episode_returns(oracle), episode_returns(expert))


def test_oracle_rejects_bad_views():
    env = HighwayEnv(horizon=2, backend="torch", seed=0, preset="confounded")
    with pytest.raises(ValueError, match="unknown oracle view 'lucky'"):
        OracleImitator(env, "lucky")
    with pytest.raises(ValueError, match="needs the estimated cue tables"):
        OracleImitator(env, "naive")


def _certificate(strength: float, horizon: int = 6, episodes: int = 256):
    def make_env(seed: int):
        return HighwayEnv(
            horizon=horizon,
            batch_size=[128],
            backend="torch",
            seed=seed,
            preset="confounded",
            confounding_strength=strength,
        )

    return certify(make_env, episodes=episodes, eval_episodes=episodes)


@pytest.mark.slow
def test_certificate_is_zero_at_s0_and_grows_with_s():
    certs = {s: _certificate(s) for s in (0.0, 0.5, 1.0)}
    zero = certs[0.0]
    for key in ("first_order", "oracle_gap"):
        lo, hi = zero.__getattribute__(key)["ci95"]
        assert lo <= 0.0 <= hi, (key, zero)
    # the causal oracle never reads W: its return does not depend on s (same seeds, same draws)
    assert certs[0.0].oracle_causal == certs[1.0].oracle_causal
    gaps = [certs[s].oracle_gap["mean"] for s in (0.0, 0.5, 1.0)]
    assert gaps[0] < gaps[1] < gaps[2], gaps
    assert certs[1.0].oracle_gap["ci95"][0] > 0  # the biting preset bites


def test_an_env_without_a_cue_is_refused_by_collection_and_oracle():
    from cil_torchrl.evaluation import collect_cue_data
    from tests._toy_env import MockConfoundedEnv

    env = MockConfoundedEnv(horizon=2, batch_size=[2], seed=0)
    assert env.cue is None
    with pytest.raises(NotImplementedError, match="MockConfoundedEnv declares no cue"):
        collect_cue_data(env, 2)
    with pytest.raises(NotImplementedError, match="MockConfoundedEnv declares no cue"):
        OracleImitator(env, "causal", None)


def test_an_experiment_reuses_its_expert_evaluation_as_the_certificates_expert(tmp_path):
    """The experiment hands its first seed's expert evaluation to the certificate instead of
    rolling the expert out again: the certificate is the standalone one, bit for bit."""
    from cil_torchrl.pipeline import EVAL_SEED_OFFSET, ExperimentConfig, run_experiment
    from cil_torchrl.pipeline.config import CERTIFICATE_SEED_OFFSET

    config = ExperimentConfig(
        env="highway",
        horizon=4,
        episodes=48,
        eval_episodes=40,
        seeds=(3,),
        epochs=1,
        num_envs=16,
        logger="none",
        out=tmp_path / "run",
        progress=False,
    )
    results = run_experiment(config)

    def make_env(seed):  # the experiment's factory: num_envs side by side
        return HighwayEnv(
            horizon=4, batch_size=[16], backend="torch", seed=seed, preset="confounded"
        )

    alone = certify(
        make_env,
        episodes=48,
        eval_episodes=40,
        data_seed=CERTIFICATE_SEED_OFFSET + 3,
        eval_seed=EVAL_SEED_OFFSET + 3,
    ).to_dict()
    assert results["certificate"] == alone  # every number, exactly
    assert results["certificate"]["expert"]["mean"] == results["expert"]["per_seed"][0]
    with pytest.raises(ValueError, match="must hold the 40 evaluation episodes"):
        certify(make_env, episodes=8, eval_episodes=40, expert_returns=torch.zeros(39))
