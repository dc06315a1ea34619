"""``cil-torchrl collect``: an ExpertDataset folder and a Minari dataset from the command line."""

from __future__ import annotations

import pytest
import torch

from cil_torchrl.cli import main
from cil_torchrl.interop.minari import from_minari
from cil_torchrl.pipeline import ExpertDataset

minari = pytest.importorskip("minari")
pytest.importorskip("h5py", reason="Minari's HDF5 storage needs h5py (the minari[hdf5] extra)")

ARGS = [
    "collect",
    "highway",
    "--episodes",
    "3",
    "--horizon",
    "3",
    "--num-envs",
    "2",
    "--no-progress",
]


@pytest.fixture(autouse=True)
def minari_root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


def test_collect_writes_both_and_they_agree(tmp_path, capsys):
    out = tmp_path / "data"
    assert (
        main([*ARGS, "--out", str(out), "--minari-id", "cil_torchrl/cli-v0", "--view", "causal"])
        == 0
    )
    assert "wrote Minari dataset cil_torchrl/cli-v0: 3 episodes" in capsys.readouterr().out
    saved = ExpertDataset.load(out)
    assert saved.metadata["env"] == "highway" and saved.metadata["env_kwargs"] == {
        "confounding_strength": 1.0,
        "preset": "confounded",  # the experiment's regime, recorded
        "horizon": 3,
        "backend": "torch",
    }
    assert saved.metadata["view"] == {"name": "causal", "window": 2}
    loaded = minari.load_dataset("cil_torchrl/cli-v0")
    assert set(loaded.observation_space.keys()) == {"observed", "view"}
    assert "W" not in loaded.observation_space["observed"]  # nothing the causal learner is denied
    back = from_minari(loaded)
    mask = saved.episodes["collector", "mask"]
    for key in [
        ("observed", "L"),
        ("next", "observed", "D"),
        "action",
        ("latent", "U"),
        ("next", "reward"),
    ]:
        assert torch.equal(back.episodes[key][mask], saved.episodes[key][mask]), key


@pytest.mark.parametrize(
    "extra, message",
    [
        ([], "nothing to write"),
        (["--out", "FILE"], "must be an empty or new folder"),
        (["--out", "DIR", "--view", "naive"], "needs --minari-id"),
        (["--minari-id", "../../../x-v0"], "is not of the form"),
        (["--minari-id", "/abs/x-v0"], "is not of the form"),
        (["--minari-id", "cil_torchrl/w-v0", "--window", "2"], "needs --view"),
        (["--out", "DIR", "--no-latent"], "needs --minari-id"),
        (["--minari-id", "cil_torchrl/w-v0", "--view", "causal", "--window", "0"], "--window is"),
        (["--out", "DIR", "--preset", "sunny"], "unknown preset 'sunny'"),
        (
            [
                "--out",
                "DIR",
                "--preset",
                "paper",
                "--minari-id",
                "cil_torchrl/p-v0",
                "--view",
                "causal",
            ],
            "no π-backdoor set with brake_light='physical'",
        ),
    ],
)
def test_collect_refuses_bad_destinations_before_collecting(tmp_path, capsys, extra, message):
    (tmp_path / "file").write_text("x")
    extra = [
        str(tmp_path / "file") if a == "FILE" else str(tmp_path / "new") if a == "DIR" else a
        for a in extra
    ]
    assert main([*ARGS, *extra]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "new").exists() and not (tmp_path / "minari").exists()


def test_collect_takes_the_experiment_env_options(tmp_path):
    out = tmp_path / "data"
    extra = ["--preset", "paper", "--brake-light", "exogenous", "--fog", "markov"]
    extra += ["--strength", "0.5", "--minari-id", "cil_torchrl/paper-v0", "--view", "naive"]
    assert main([*ARGS, *extra, "--window", "full", "--out", str(out)]) == 0
    meta = ExpertDataset.load(out).metadata
    assert meta["env_kwargs"] == {
        "confounding_strength": 0.5,
        "preset": "paper",
        "horizon": 3,
        "backend": "torch",
        "brake_light": "exogenous",
        "fog": "markov",
    }
    assert meta["view"] == {"name": "naive", "window": None}
    loaded = minari.load_dataset("cil_torchrl/paper-v0")
    assert loaded.observation_space["view"].shape == (92,)  # padded: the whole 3-step history


def test_collect_refuses_an_existing_minari_id(capsys):
    assert main([*ARGS, "--minari-id", "cil_torchrl/twice-v0"]) == 0
    assert main([*ARGS, "--minari-id", "cil_torchrl/twice-v0"]) == 2
    assert "already exists" in capsys.readouterr().err
