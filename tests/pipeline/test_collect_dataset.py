from __future__ import annotations

import pytest
import torch

from cil_torchrl.pipeline import DatasetError, ExpertDataset, collect_episodes, episode_returns
from tests._toy_env import CrashToyEnv


@pytest.fixture
def episodes():
    env = CrashToyEnv(horizon=6, batch_size=[4], seed=3, crash_prob=0.25)
    return collect_episodes(env, env.expert_policy(), 10, progress=False)


def test_collect_returns_whole_episodes_from_reset(episodes):
    assert episodes.batch_size == torch.Size([10, 6])
    mask = episodes.get(("collector", "mask"))
    steps = episodes.get("step_count")[..., 0]
    # every episode starts at step 0 and its own steps are consecutive
    assert (steps[:, 0] == 0).all()
    assert (steps[mask] == torch.arange(6).expand(10, 6)[mask]).all()
    # the mask ends exactly where the episode terminates or at the horizon
    done = episodes.get(("next", "done"))[..., 0]
    length = mask.sum(-1)
    assert (done[torch.arange(10), length - 1]).all()
    assert (mask[:, 0]).all() and (length < 6).any(), "expected some crashed episodes"
    # the expert earns reward 1 at each of its steps
    assert torch.equal(episode_returns(episodes), length.float())


def test_collect_is_seeded(episodes):
    env = CrashToyEnv(horizon=6, batch_size=[4], seed=3, crash_prob=0.25)
    again = collect_episodes(env, env.expert_policy(), 10, progress=False)
    assert (again.exclude("collector") == episodes.exclude("collector")).all()


def test_collect_rejects_bad_input():
    env = CrashToyEnv(horizon=3, seed=0)
    with pytest.raises(ValueError, match="batched env"):
        collect_episodes(env, env.expert_policy(), 2, progress=False)
    env = CrashToyEnv(horizon=3, batch_size=[2], seed=0)
    with pytest.raises(ValueError, match="num_episodes"):
        collect_episodes(env, env.expert_policy(), 0, progress=False)


def test_dataset_round_trip_is_lossless(episodes, tmp_path):
    data = ExpertDataset(episodes, {"env": "toy", "seed": 3})
    path = data.save(tmp_path / "ds")
    loaded = ExpertDataset.load(path)
    assert loaded.metadata == {"env": "toy", "seed": 3}
    assert loaded.num_episodes == 10
    assert loaded.num_steps == int(episodes.get(("collector", "mask")).sum())
    assert (loaded.episodes == episodes).all()
    with pytest.raises(ValueError, match="non-empty"):
        data.save(path)


def test_dataset_memmap_storage(episodes, tmp_path):
    data = ExpertDataset(episodes, scratch_dir=tmp_path / "scratch")
    assert (data.episodes == episodes).all()


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete", "manifest"])
def test_damaged_dataset_gives_a_clear_error(episodes, tmp_path, damage):
    path = ExpertDataset(episodes).save(tmp_path / "ds")
    target = path / "episodes" / "action.memmap"
    if damage == "truncate":
        target.write_bytes(target.read_bytes()[:-5])
        match = "truncated"
    elif damage == "flip":
        raw = bytearray(target.read_bytes())
        raw[3] ^= 0xFF
        target.write_bytes(bytes(raw))
        match = "corrupted"
    elif damage == "delete":
        target.unlink()
        match = "missing"
    else:
        (path / "manifest.json").write_text("{not json")
        match = "corrupted"
    with pytest.raises(DatasetError, match=match):
        ExpertDataset.load(path)


def test_dataset_rejects_non_episode_input(episodes):
    with pytest.raises(ValueError, match=r"\[E, T\]"):
        ExpertDataset(episodes[0])
    with pytest.raises(ValueError, match="mask"):
        ExpertDataset(episodes.exclude("collector"))
    with pytest.raises(DatasetError, match="not an expert dataset"):
        ExpertDataset.load("/nonexistent/folder")
