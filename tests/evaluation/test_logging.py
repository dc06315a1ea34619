"""Loggers: CSV files, an offline wandb run read back from disk, and the error paths."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest
import torch

from cil_torchrl.evaluation import logging as ev_logging
from cil_torchrl.evaluation import plots
from cil_torchrl.evaluation.logging import Dashboard, make_logger

RESULTS = {
    "expert": {"mean_return": 10.0, "ci95": [9.0, 11.0], "n_seeds": 1, "n_episodes": 50},
    "causal": {"mean_return": 8.5, "ci95": [8.0, 9.0], "n_seeds": 3, "n_episodes": 150, "tv": 0.05},
    "naive": {"mean_return": 6.0, "ci95": [float("nan"), float("nan")], "n_seeds": 1, "tv": 0.2},
}
CONFIG = {
    "env": "highway",
    "z_sets": {"X0": frozenset({"D0", "L0"})},
    "train": {"lr": 1e-3, "epochs": 3},
}
LOSSES = {"causal/train_loss": [0.9, 0.5, 0.25], "naive/train_loss": [1.0, 0.6, 0.4]}


@pytest.fixture(scope="module")
def png(tmp_path_factory) -> Path:
    stats = {
        "expert": {"mean_return": 1.0, "ci95": [0.9, 1.1]},
        "causal": {"mean_return": 0.8, "ci95": [0.7, 0.9]},
    }
    return plots.plot_returns(stats, tmp_path_factory.mktemp("png") / "returns.png")


def _log_everything(dash: Dashboard, png: Path) -> None:
    for step in range(3):
        dash.log_scalars({name: values[step] for name, values in LOSSES.items()}, step=step)
    dash.log_results(RESULTS)
    dash.log_histogram("eval/steering", torch.tensor([-0.5, -0.1, 0.0, 0.2, 0.9]), step=0, bins=4)
    dash.log_image("plots/returns", png)


# ---------------------------------------------------------------------------- CSV
class TestCSV:
    def test_files(self, tmp_path, png):
        dash = Dashboard.create("csv", "exp", tmp_path, config=CONFIG)
        assert dash.kind == "csv" and dash.run_dir == tmp_path / "exp"
        _log_everything(dash, png)
        dash.finish()
        run = tmp_path / "exp"
        for name, values in LOSSES.items():
            rows = (run / "scalars" / f"{name}.csv").read_text().splitlines()
            assert rows == [f"{step},{value}" for step, value in enumerate(values)]
        hparams = (run / "texts" / "hparams0.txt").read_text()
        assert "train/lr: 0.001" in hparams and "z_sets/X0: ['D0', 'L0']" in hparams
        with (run / "tables" / "comparison.csv").open() as handle:
            table = list(csv.DictReader(handle))
        assert [row["method"] for row in table] == ["expert", "causal", "naive"]
        assert (
            table[1]["mean_return"] == "8.5"
            and table[1]["ci95_lo"] == "8.0"
            and table[1]["tv"] == "0.05"
        )
        assert table[2]["ci95_lo"] == "" and table[0]["l1"] == ""  # NaN / missing -> empty cell
        with (run / "histograms" / "eval" / "steering_0.csv").open() as handle:
            hist = list(csv.DictReader(handle))
        assert [int(r["count"]) for r in hist] == [1, 2, 1, 1]
        assert float(hist[0]["bin_low"]) == -0.5
        assert float(hist[-1]["bin_high"]) == pytest.approx(0.9)  # a float32 input
        assert (run / "images" / "plots" / "returns_0.png").read_bytes() == png.read_bytes()

    def test_finish_is_idempotent_and_final(self, tmp_path):
        with Dashboard.create("csv", "exp", tmp_path) as dash:
            dash.log_scalars({"a": 1.0}, step=0)
        dash.finish()
        with pytest.raises(RuntimeError, match="finished"):
            dash.log_scalars({"a": 2.0}, step=1)

    def test_tensordict_of_losses(self, tmp_path):
        from tensordict import TensorDict

        dash = Dashboard.create("csv", "exp", tmp_path)
        losses = TensorDict(
            {"causal": {"loss_bc": torch.tensor(0.75)}, "loss_total": torch.tensor(1.5)}
        )
        dash.log_scalars(losses, step=4)
        dash.finish()
        assert (tmp_path / "exp" / "scalars" / "causal" / "loss_bc.csv").read_text() == "4,0.75\n"
        assert (tmp_path / "exp" / "scalars" / "loss_total.csv").read_text() == "4,1.5\n"

    def test_config_after_creation(self, tmp_path):
        dash = Dashboard.create("csv", "exp", tmp_path)
        dash.log_config({"seed": 3})
        assert (tmp_path / "exp" / "texts" / "hparams0.txt").read_text() == "seed: 3"

    def test_bad_input(self, tmp_path):
        dash = Dashboard.create("csv", "exp", tmp_path)
        with pytest.raises(ValueError, match="scalar"):
            dash.log_scalars({"loss": torch.ones(3)})
        with pytest.raises(ValueError, match="row dicts"):
            dash.log_table("t", [])
        with pytest.raises(ValueError, match="finite"):
            dash.log_histogram("h", [1.0, float("nan")])
        with pytest.raises(ValueError, match="does not exist"):
            dash.log_image("i", tmp_path / "missing.png")
        with pytest.raises(ValueError, match=r"'\.\.'"):
            dash.log_table("../escape", [{"a": 1}])


# ---------------------------------------------------------------------------- none / errors
def test_none_logs_nothing(tmp_path, png):
    assert make_logger("none", "exp", tmp_path) is None
    dash = Dashboard.create("none", "exp", tmp_path / "logs")
    assert dash.kind == "none" and dash.run_dir is None
    _log_everything(dash, png)
    assert dash.log_table("t", [{"a": 1}]) is None
    dash.finish()
    assert not (tmp_path / "logs").exists()


def test_unknown_kind_and_misplaced_wandb_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown logger kind 'mlflow'"):
        make_logger("mlflow", "exp", tmp_path)
    with pytest.raises(ValueError, match="wandb.init"):
        make_logger("csv", "exp", tmp_path, tags=["a"])
    with pytest.raises(ValueError, match="torchrl Logger"):
        Dashboard(object())


def test_tensorboard_missing_names_the_extra(tmp_path, monkeypatch):
    real_find_spec = importlib.util.find_spec

    def find_spec(name, *args):
        return None if name == "tensorboard" else real_find_spec(name, *args)

    monkeypatch.setattr(ev_logging.importlib.util, "find_spec", find_spec)
    with pytest.raises(ImportError, match=r"pip install 'cil-torchrl\[tensorboard\]'"):
        make_logger("tensorboard", "exp", tmp_path)


# ---------------------------------------------------------------------------- wandb (offline)
def _read_wandb_records(path: Path) -> list:
    """Records of a ``.wandb`` file (wandb >= 0.18 has no Python reader; the format is a
    7-byte ``:W&B`` header and LevelDB-log framed protobuf ``Record``\\ s in 32 KiB blocks)."""
    from wandb.proto import wandb_internal_pb2

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    block, pos, pending, records = 32768, 7, b"", []
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:  # block trailer padding
            pos += left
            continue
        _crc, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        if kind == 0:  # zero padding up to the block end
            pos += left
            continue
        pending += data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):  # FULL or LAST chunk
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            records.append(record)
            pending = b""
    return records


@pytest.fixture(scope="module")
def wandb_run(tmp_path_factory, png):
    """One offline wandb run for the whole module (wandb.init takes ~1-2 s)."""
    log_dir = tmp_path_factory.mktemp("wandb_logs")
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("WANDB_MODE", raising=False)
        mp.setenv("WANDB_SILENT", "true")
        dash = Dashboard.create("wandb", "exp", log_dir, config=CONFIG, settings={"console": "off"})
        run_dir = dash.run_dir
        _log_everything(dash, png)
        dash.finish()
        environ_after = dict(os.environ)
    return {"log_dir": log_dir, "run_dir": run_dir, "environ": environ_after, "dash": dash}


class TestWandbOffline:
    def test_offline_without_touching_the_environment(self, wandb_run):
        assert "WANDB_MODE" not in wandb_run["environ"]  # TorchRL's offline=True would set "dryrun"
        assert wandb_run["run_dir"].parent == wandb_run["log_dir"] / "wandb"
        assert wandb_run["run_dir"].name.startswith("offline-run-")
        assert wandb_run["dash"].kind == "wandb"

    def test_run_file_holds_the_logged_metrics(self, wandb_run):
        (run_file,) = wandb_run["run_dir"].glob("run-*.wandb")
        records = _read_wandb_records(run_file)
        history = []
        for record in records:
            if record.WhichOneof("record_type") == "history":
                items = record.history.item
                history.append(
                    {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in items}
                )
        for name, values in LOSSES.items():
            logged = [
                (row[name.rsplit("/", 1)[0] + "/step"], row[name]) for row in history if name in row
            ]
            assert logged == list(enumerate(values))
        summary = {}
        for record in records:
            if record.WhichOneof("record_type") == "summary":
                items = [item for item in record.summary.update if item.key]
                summary.update({item.key: json.loads(item.value_json) for item in items})
        assert summary["causal/mean_return"] == 8.5 and summary["expert/mean_return"] == 10.0
        config = {}
        for record in records:
            if record.WhichOneof("record_type") in ("config", "run"):
                items = (
                    record.config.update if record.HasField("config") else record.run.config.update
                )
                config.update({item.key: json.loads(item.value_json) for item in items})
        # TorchRL's log_env_packages=True would overwrite config["env"] with the package list
        assert config["env"] == "highway"
        assert config["z_sets"] == {"X0": ["D0", "L0"]}
        assert config["train"] == {"lr": 1e-3, "epochs": 3}
        (histogram,) = [row for row in history if "eval/steering/values" in row]
        assert histogram["eval/steering/values"] == [1, 2, 1, 1] and histogram["eval/step"] == 0
        assert (
            histogram["eval/steering/bins"][0] == -0.5 and len(histogram["eval/steering/bins"]) == 5
        )
        (image,) = [row for row in history if "plots/returns/path" in row]
        assert image["plots/returns/_type"] == "image-file"

    def test_media_files(self, wandb_run):
        files = wandb_run["run_dir"] / "files" / "media"
        (table_file,) = (files / "table").glob("comparison_*.table.json")
        table = json.loads(table_file.read_text())
        assert table["columns"][:4] == ["method", "mean_return", "ci95_lo", "ci95_hi"]
        assert [row[0] for row in table["data"]] == ["expert", "causal", "naive"]
        assert table["data"][1][1] == 8.5 and table["data"][2][2] is None
        (image,) = (files / "images" / "plots").glob("returns_*.png")
        assert image.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert image.stat().st_size > 10_000


def test_finished_wandb_dashboard_refuses_more(wandb_run):
    with pytest.raises(RuntimeError, match="finished"):
        wandb_run["dash"].log_table("late", [{"a": np.float32(1.0)}])
