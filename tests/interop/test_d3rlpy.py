"""A third-party learner on the exports: d3rlpy's own DiscreteBC, trained on the Minari export of
each view, orders the causal and the naive imitator as the library's own BC does on the same
expert data (confounded highway, the benchmark regime)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv

import cil_torchrl  # noqa: F401  (registers the ids)
from cil_torchrl.envs import make_env
from cil_torchrl.interop import make_view
from cil_torchrl.interop.minari import to_minari
from cil_torchrl.interop.registration import regime_arguments
from cil_torchrl.pipeline import ExpertDataset, collect_episodes, learner_steps
from cil_torchrl.policies import fit_bc, make_bc_actor

d3rlpy = pytest.importorskip("d3rlpy")
minari = pytest.importorskip("minari")
pytest.importorskip("h5py", reason="Minari's HDF5 storage needs h5py (the minari[hdf5] extra)")

ENV_ID = "cil_torchrl/Highway-v0"
KWARGS = {**regime_arguments(ENV_ID), "horizon": 10}
EPISODES, EVAL_ENVS, STEPS = 128, 256, 400


def _d3rlpy_dataset(dataset_id: str):
    """The Minari export as d3rlpy's MDPDataset: the view's features as observations."""
    observations, actions, rewards, terminals, timeouts = [], [], [], [], []
    for episode in minari.load_dataset(dataset_id).iterate_episodes():
        n = len(episode.actions)
        observations.append(episode.observations["view"][:n])
        actions.append(episode.actions)
        rewards.append(episode.rewards)
        end = np.zeros(n)
        end[-1] = 1.0
        crashed = bool(episode.terminations[-1])
        terminals.append(end * crashed)
        timeouts.append(end * (not crashed))
    return d3rlpy.dataset.MDPDataset(
        np.concatenate(observations),
        np.concatenate(actions)[:, None],
        np.concatenate(rewards),
        np.concatenate(terminals),
        timeouts=np.concatenate(timeouts),
        action_space=d3rlpy.constants.ActionSpace.DISCRETE,
        action_size=5,
    )


def _d3rlpy_return(dataset_id: str, view: str, seed: int) -> float:
    """Mean return of d3rlpy's DiscreteBC (beta = 0), acting by sampling its softmax policy."""
    import gymnasium

    d3rlpy.seed(seed)
    bc = d3rlpy.algos.DiscreteBCConfig(beta=0.0, batch_size=256).create(device="cpu:0")
    bc.fit(
        _d3rlpy_dataset(dataset_id),
        n_steps=STEPS,
        n_steps_per_epoch=STEPS,
        show_progress=False,
        save_interval=STEPS + 1,
        logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
    )
    venv = gymnasium.make_vec(ENV_ID, num_envs=EVAL_ENVS, view=view, **KWARGS)
    obs, _ = venv.reset(seed=1000 + seed)
    generator = torch.Generator().manual_seed(seed)
    total, alive = np.zeros(EVAL_ENVS), np.ones(EVAL_ENVS, dtype=bool)
    for _ in range(KWARGS["horizon"]):
        with torch.no_grad():  # d3rlpy's predict / sample_action are the argmax for BC
            logits = bc.impl.modules.imitator(torch.as_tensor(obs)).logits
        actions = torch.multinomial(logits.softmax(-1), 1, generator=generator)[:, 0]
        obs, reward, terminated, truncated, _ = venv.step(actions.numpy())
        total += reward * alive
        alive &= ~(terminated | truncated)
    venv.close()
    return float(total.mean())


def _library_return(env, data: ExpertDataset, view, seed: int) -> float:
    """Mean return of the library's own BC on the same data and view (the README's route)."""
    actor = make_bc_actor(view.observation_size, env.action, env.horizon)
    fit_bc(actor, learner_steps(view, data.episodes), progress=False, seed=seed)
    imitator_env = TransformedEnv(
        make_env("highway", batch_size=[EVAL_ENVS], seed=1000 + seed, **KWARGS), view.clone()
    )
    rollouts = collect_episodes(imitator_env, actor, EVAL_ENVS, progress=False)
    rewards = rollouts["next", "reward"][..., 0] * rollouts["collector", "mask"]
    return float(rewards.sum(-1).mean())


def returns(seed: int) -> tuple[dict[str, float], dict[str, float]]:
    """``(d3rlpy, library)`` mean returns per view for training seed ``seed`` (expert data,
    training and evaluation seeded by it); ``MINARI_DATASETS_PATH`` must be set. Also run by
    ``experiments/run_d3rlpy.py`` over five seeds."""
    torch.manual_seed(seed)
    env = make_env("highway", batch_size=[64], seed=seed, **KWARGS)
    data = ExpertDataset(collect_episodes(env, env.expert_policy(), EPISODES, progress=False))
    d3, library = {}, {}
    for view in ("causal", "naive"):
        dataset_id = f"cil_torchrl/d3rlpy-{view}-s{seed}-v0"
        to_minari(data, dataset_id, env=env, view=view)
        d3[view] = _d3rlpy_return(dataset_id, view, seed)
        library[view] = _library_return(env, data, make_view(env, view), seed)
    env.close()
    return d3, library


@pytest.mark.slow
def test_d3rlpy_bc_on_each_export_orders_causal_above_naive(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    d3, library = returns(0)
    # one training seed: the ordering, not a significance claim (experiments/run_d3rlpy.py
    # measures the gap over five seeds)
    assert library["causal"] > library["naive"], library
    assert d3["causal"] > d3["naive"], d3
