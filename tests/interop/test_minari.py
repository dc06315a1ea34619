"""Minari export / import: minari.load_dataset and TorchRL's MinariExperienceReplay read the export,
from_minari round-trips bit-exactly, and nothing in a dataset is ever unpickled."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from cil_torchrl.envs import HighwayEnv, RacetrackEnv
from cil_torchrl.interop import make_view
from cil_torchrl.interop.gym import view_features
from cil_torchrl.interop.minari import from_minari, to_minari
from cil_torchrl.pipeline import DatasetError, ExpertDataset, collect_episodes

minari = pytest.importorskip("minari")
pytest.importorskip("h5py", reason="Minari's HDF5 storage needs h5py (the minari[hdf5] extra)")

KWARGS = {"horizon": 4, "backend": "torch", "preset": "confounded"}  # the benchmark regime


@pytest.fixture(autouse=True)
def minari_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


@pytest.fixture(scope="module")
def highway():
    """Expert episodes of the highway, a few of them ended early by a crash."""
    env = HighwayEnv(batch_size=[8], seed=0, **KWARGS)
    return env, ExpertDataset(
        collect_episodes(env, env.expert_policy(), 12, progress=False),
        {"env": "highway", "seed": 0},
    )


def _assert_same_steps(a, b):
    mask = a["collector", "mask"]
    assert torch.equal(mask, b["collector", "mask"])
    keys = set(a.keys(True, True)) - {("collector", "traj_ids")}
    assert keys == set(b.keys(True, True)) - {("collector", "traj_ids")}
    for key in keys:
        x, y = a.get(key)[mask], b.get(key)[mask]
        assert x.dtype == y.dtype and torch.equal(x, y), key


def test_round_trip_is_bit_exact(highway):
    env, data = highway
    to_minari(data, "cil_torchrl/highway-expert-v0", env=env, author="tests")
    back = from_minari("cil_torchrl/highway-expert-v0")
    assert back.metadata == data.metadata and back.num_steps == data.num_steps
    _assert_same_steps(data.episodes, back.episodes)
    ids = back.episodes["collector", "traj_ids"]
    assert torch.equal(ids[back.episodes["collector", "mask"]].unique(), torch.arange(12))


def _hdf5_paths(root) -> set[str]:
    """Every group and dataset name in the HDF5 files under ``root`` (episode prefix dropped)."""
    import h5py

    names: list[str] = []
    for path in root.rglob("*.hdf5"):
        with h5py.File(path) as f:
            f.visit(names.append)
    return {n.split("/", 1)[1] for n in names if "/" in n}


def test_a_causal_export_holds_only_the_causal_nodes(highway, minari_root):
    """No W anywhere: a learner that flattens the observations gets the causal view's inputs."""
    env, data = highway
    exported = to_minari(data, "cil_torchrl/highway-causal-v0", env=env, view="causal")
    assert sorted(exported.observation_space["observed"]) == ["A", "B", "D", "L"]
    paths = _hdf5_paths(minari_root / "cil_torchrl" / "highway-causal-v0")
    assert "observations/observed/L" in paths and not any(p.endswith("/W") for p in paths)
    assert exported.observation_space["view"].shape == (38,)  # compact: a 2-step window
    back = from_minari("cil_torchrl/highway-causal-v0")
    assert sorted(back.episodes["observed"].keys()) == ["A", "B", "D", "L"]
    mask = data.episodes["collector", "mask"]
    for key in [("observed", "L"), ("next", "observed", "D"), "action", ("latent", "U")]:
        assert torch.equal(back.episodes[key][mask], data.episodes[key][mask]), key
    naive = to_minari(data, "cil_torchrl/highway-naive-v0", env=env, view="naive")
    assert sorted(naive.observation_space["observed"]) == ["A", "B", "D", "L", "W"]


def test_latents_can_be_left_out(highway, minari_root):
    env, data = highway
    to_minari(data, "cil_torchrl/highway-bare-v0", env=env, view="causal", latent=False)
    paths = _hdf5_paths(minari_root / "cil_torchrl" / "highway-bare-v0")
    assert "infos/expert_action" in paths and not any("latent" in p for p in paths)
    back = from_minari("cil_torchrl/highway-bare-v0")
    assert list(back.episodes["latent"].keys()) == [] and back.num_steps == data.num_steps
    mask = data.episodes["collector", "mask"]
    assert torch.equal(back.episodes["action"][mask], data.episodes["action"][mask])


@pytest.mark.parametrize(
    "dataset_id", ["../../../x-v0", "/abs/x-v0", "a//b-v0", "ns/x", "ns/.x-v0", "", 3]
)
def test_bad_ids_are_refused_before_anything_is_written(highway, minari_root, dataset_id):
    env, data = highway
    with pytest.raises(ValueError, match="Minari dataset id"):
        to_minari(data, dataset_id, env=env)
    with pytest.raises((ValueError, TypeError), match="Minari dataset"):
        from_minari(dataset_id)
    assert not minari_root.exists()  # nothing created, not even the datasets folder


def test_round_trip_continuous_actions():
    env = RacetrackEnv(horizon=3, batch_size=[2], seed=1)
    data = ExpertDataset(collect_episodes(env, env.expert_policy(), 2, progress=False))
    exported = to_minari(data, "cil_torchrl/racetrack-expert-v0", env=env)
    assert (
        exported.action_space.shape == (1,)
        and exported.observation_space["observed"]["C"].high == 1.0
    )
    _assert_same_steps(data.episodes, from_minari(exported).episodes)


def test_minari_load_dataset_layout(highway):
    env, data = highway
    to_minari(data, "cil_torchrl/highway-expert-v0", env=env, view="causal")
    loaded = minari.load_dataset("cil_torchrl/highway-expert-v0")
    assert loaded.total_episodes == 12 and loaded.total_steps == data.num_steps
    assert set(loaded.observation_space.keys()) == {
        "observed",
        "view",
    }  # no latent among observations
    assert loaded.observation_space["observed"]["L"].n == 4 and loaded.action_space.n == 5
    episodes = data.episodes
    view = make_view(env, "causal")
    features = view_features(view, view(episodes.clone()))
    for e, episode in enumerate(loaded.iterate_episodes()):
        n = int(episodes["collector", "mask"][e].sum())
        np.testing.assert_array_equal(episode.actions, episodes["action"][e, :n].numpy())
        np.testing.assert_array_equal(
            episode.observations["observed"]["L"][:n], episodes["observed", "L"][e, :n].numpy()
        )
        np.testing.assert_array_equal(
            episode.observations["observed"]["L"][n],
            episodes["next", "observed", "L"][e, n - 1].numpy(),
        )
        np.testing.assert_array_equal(episode.observations["view"][:n], features[e, :n].numpy())
        np.testing.assert_array_equal(
            episode.infos["latent"]["U"][:n], episodes["latent", "U"][e, :n].numpy()
        )
        np.testing.assert_array_equal(episode.rewards, episodes["next", "reward"][e, :n, 0].numpy())
        assert bool(episode.terminations[-1] or episode.truncations[-1])
        assert episode.observations["view"][n] in loaded.observation_space["view"]


def test_final_view_matches_the_live_env():
    """The view of the state after the last action: all-absent at the horizon, Z_t after a crash."""
    import gymnasium

    import cil_torchrl  # noqa: F401

    env = HighwayEnv(batch_size=[1], seed=4, **KWARGS)
    episode = env.rollout(KWARGS["horizon"], env.expert_policy(), break_when_any_done=False)
    episode.set(("collector", "mask"), torch.ones(1, KWARGS["horizon"], dtype=torch.bool))
    data = ExpertDataset(episode)
    exported = to_minari(data, "cil_torchrl/one-v0", env=env, view="naive")
    assert exported.total_steps == 4 and not next(exported.iterate_episodes()).terminations.any()
    episode = next(exported.iterate_episodes())
    live = gymnasium.make("cil_torchrl/Highway-v0", view="naive", **KWARGS)
    observations = [
        live.reset(seed=4)[0]
    ]  # a batch of one draws the same stream as the unbatched env
    for action in episode.actions:
        observations.append(live.step(int(action))[0])
    np.testing.assert_array_equal(np.stack(observations), episode.observations["view"])


def _torchrl_replay(highway, root):
    from torchrl.data.datasets import MinariExperienceReplay

    env, data = highway
    to_minari(data, "cil_torchrl/highway-expert-v0", env=env, view="causal")
    return MinariExperienceReplay(
        "cil_torchrl/highway-expert-v0", batch_size=5, root=root, load_from_local_minari=True
    )


def test_torchrl_minari_experience_replay_loads_the_layout(highway, tmp_path):
    from torchrl.data import Categorical

    env, data = highway
    replay = _torchrl_replay(highway, tmp_path / "torchrl")
    assert len(replay) == data.num_steps
    steps = replay[: len(replay)]
    keys = set(steps.keys(True, True))
    for key in [
        ("observation", "observed", "D"),
        ("next", "observation", "observed", "L"),
        ("info", "latent", "U"),
        ("info", "expert_action"),
        "action",
        ("next", "reward"),
        ("next", "terminated"),
    ]:
        assert key in keys, key
    assert (
        steps["observation", "observed", "D"].dtype == torch.int64
        and steps["action"].dtype == torch.int64
    )
    assert steps["observation", "view"].shape == (
        data.num_steps,
        2 * make_view(env, "causal").observation_size,
    )
    assert set(steps["observation"].keys()) == {"observed", "view"}  # latents only under "info"
    assert isinstance(replay.metadata["observation_space"]["observed"]["L"], Categorical)
    assert replay.sample().batch_size == (5,)


@pytest.mark.xfail(
    strict=True,
    reason="torchrl 0.14.1 MinariExperienceReplay fills the steps in memory, then returns "
    "td_data.memmap_like(...), a contentless copy: every value reads 0 (any Minari "
    "dataset). Read the data with from_minari.",
)
def test_torchrl_minari_experience_replay_values(highway, tmp_path):
    _, data = highway
    steps = _torchrl_replay(highway, tmp_path / "torchrl")[:]
    mask = data.episodes["collector", "mask"]
    assert torch.equal(steps["action"], data.episodes["action"][mask])


def test_import_refuses_foreign_and_non_numeric_data(tmp_path):
    from gymnasium import spaces
    from minari.data_collector import EpisodeBuffer

    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    def write(dataset_id, latent_u, metadata=True):
        space = spaces.Dict({"observed": spaces.Dict({"D": spaces.Discrete(2)})})
        buffer = EpisodeBuffer(
            id=0,
            observations={"observed": {"D": np.zeros(2, dtype=np.int64)}},
            actions=np.zeros(1, dtype=np.int64),
            rewards=np.zeros(1),
            terminations=np.array([True]),
            truncations=np.array([False]),
            infos={
                "latent": {"U": latent_u},
                "expert_action": np.zeros(2, dtype=np.int64),
                "step_count": np.arange(2),
            },
        )
        out = minari.create_dataset_from_buffers(
            dataset_id, [buffer], observation_space=space, action_space=spaces.Discrete(2)
        )
        if metadata:
            layout = (
                '{"format": "cil_torchrl.minari/1", "metadata": {}, "observed": ["D"], '
                '"latent": ["U"], "view": false}'
            )
            out.storage.update_metadata({"cil_torchrl": layout})
        return out

    with pytest.raises(DatasetError, match="not written by cil_torchrl"):
        from_minari(write("other/plain-v0", np.zeros(2, dtype=np.int64), metadata=False))
    payload = np.array([pickle.dumps(Payload())] * 2)  # bytes: a pickle that would create `marker`
    with pytest.raises(DatasetError, match="not a numeric array"):
        from_minari(write("other/payload-v0", payload))
    assert not marker.exists()
    ok = from_minari(write("other/ok-v0", np.ones(2, dtype=np.int64)))
    assert ok.episodes["next", "latent", "U"].tolist() == [[1]]


def test_round_trip_image_nodes(mnist_root):
    """MNIST's image node W (float32 [1, 28, 28]) is stored raw (no JPEG) and comes back
    bit-exact."""
    from cil_torchrl.envs import MNISTDigitsEnv

    env = MNISTDigitsEnv(mnist_root, batch_size=(6,), seed=2)
    data = ExpertDataset(collect_episodes(env, env.expert_policy(), 6, progress=False))
    exported = to_minari(data, "cil_torchrl/mnist-expert-v0", env=env)
    assert exported.observation_space["observed"]["W"].shape == (1, 28, 28)
    back = from_minari("cil_torchrl/mnist-expert-v0")
    _assert_same_steps(data.episodes, back.episodes)
    assert back.episodes["next", "observed", "W"].abs().sum() > 0  # real images, not zeros
