"""ExpertDataset.load on hostile or malformed folders: nothing is unpickled, every error is a
DatasetError."""

from __future__ import annotations

import hashlib
import json
import pathlib
import shutil
import warnings

import pytest
import torch
from tensordict import TensorDict

from cil_torchrl.pipeline import DatasetError, ExpertDataset


class _WritesMarker:
    """Unpickling this object writes a marker file (a stand-in for an arbitrary command)."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.write_text, (self.marker, "unpickled"))


def _episodes() -> TensorDict:
    E, T = 3, 4
    return TensorDict(
        {
            "action": torch.arange(E * T).reshape(E, T) % 2,
            ("observed", "A"): torch.ones(E, T, dtype=torch.int64),
            ("collector", "mask"): torch.ones(E, T, dtype=torch.bool),
        },
        [E, T],
    )


def _regenerate_manifest(root: pathlib.Path) -> None:
    """What an attacker does after editing a dataset: a fresh, self-consistent manifest."""
    files = sorted(p for p in root.rglob("*") if p.is_file() and p.name != "manifest.json")
    manifest = {
        p.relative_to(root).as_posix(): {
            "bytes": p.stat().st_size,
            "sha256": hashlib.sha256(p.read_bytes()).hexdigest(),
        }
        for p in files
    }
    (root / "manifest.json").write_text(json.dumps(manifest))


@pytest.fixture
def saved(tmp_path) -> pathlib.Path:
    return ExpertDataset(_episodes(), {"env": "toy"}).save(tmp_path / "ds")


def test_pickled_field_is_never_unpickled(saved, tmp_path):
    marker = tmp_path / "marker"
    episodes = TensorDict.load_memmap(saved / "episodes").clone()
    episodes.set_non_tensor("payload", _WritesMarker(marker))
    shutil.rmtree(saved / "episodes")
    episodes.memmap(saved / "episodes")  # tensordict pickles the non-tensor field
    assert (saved / "episodes" / "payload" / "other.pickle").is_file()
    _regenerate_manifest(saved)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not even tensordict's "loading a pickled field" warning
        with pytest.raises(DatasetError, match="payload.*tensors only"):
            ExpertDataset.load(saved)
    assert not marker.exists()
    # the control: tensordict itself would have run it
    with pytest.warns(FutureWarning, match="pickled"):
        TensorDict.load_memmap(saved / "episodes")
    assert marker.read_text() == "unpickled"


def test_pickle_file_dropped_into_the_episodes_is_refused(saved, tmp_path):
    import pickle

    marker = tmp_path / "marker"
    (saved / "episodes" / "other.pickle").write_bytes(pickle.dumps({"x": _WritesMarker(marker)}))
    _regenerate_manifest(saved)
    with pytest.raises(DatasetError, match="other.pickle"):
        ExpertDataset.load(saved)
    assert not marker.exists()


def test_non_tensordict_type_is_refused(saved):
    meta_file = saved / "episodes" / "observed" / "meta.json"
    meta = json.loads(meta_file.read_text())
    meta["_type"] = "<class 'tensordict.tensorclass.NonTensorData'>"
    meta_file.write_text(json.dumps(meta))
    _regenerate_manifest(saved)
    with pytest.raises(DatasetError, match="plain TensorDict"):
        ExpertDataset.load(saved)


def test_tensor_file_of_the_wrong_size_for_its_shape_is_refused(saved):
    meta_file = saved / "episodes" / "meta.json"
    meta = json.loads(meta_file.read_text())
    meta["action"]["shape"] = [30, 40]  # would read past the end of action.memmap
    meta_file.write_text(json.dumps(meta))
    _regenerate_manifest(saved)
    with pytest.raises(DatasetError, match=r"action.memmap must hold 9600 bytes"):
        ExpertDataset.load(saved)


@pytest.mark.parametrize(
    ("manifest", "match"),
    [
        ([], "got a JSON list"),
        ("episodes", "got a JSON str"),
        ({"metadata.json": {"sha256": "0" * 64}}, r"must be \{bytes, sha256\}"),
        ({"metadata.json": [1, 2]}, r"must be \{bytes, sha256\}"),
        ({"metadata.json": {"bytes": "12", "sha256": "0" * 64}}, "non-negative integer"),
        ({"metadata.json": {"bytes": True, "sha256": "0" * 64}}, "non-negative integer"),
        ({"metadata.json": {"bytes": 1, "sha256": "xyz"}}, "64 hex digits"),
        ({"../outside": {"bytes": 1, "sha256": "0" * 64}}, "not a relative path"),
        ({"/etc/passwd": {"bytes": 1, "sha256": "0" * 64}}, "not a relative path"),
    ],
)
def test_malformed_manifest_raises_dataset_error(saved, manifest, match):
    (saved / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=match):
        ExpertDataset.load(saved)


def test_unlisted_file_is_refused_and_listed_files_are_all_verified(saved):
    manifest = json.loads((saved / "manifest.json").read_text())
    (saved / "episodes" / "extra.memmap").write_bytes(b"\0" * 8)
    with pytest.raises(DatasetError, match=r"not in its manifest.*extra.memmap"):
        ExpertDataset.load(saved)
    (saved / "episodes" / "extra.memmap").unlink()
    # a file dropped from the manifest is no longer exempt from verification: it is refused
    del manifest["episodes/observed/A.memmap"]
    (saved / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"not in its manifest.*A.memmap"):
        ExpertDataset.load(saved)


def test_symlink_is_refused(saved, tmp_path):
    target = tmp_path / "elsewhere"
    target.write_bytes((saved / "episodes" / "action.memmap").read_bytes())
    (saved / "episodes" / "action.memmap").unlink()
    (saved / "episodes" / "action.memmap").symlink_to(target)
    with pytest.raises(DatasetError, match="symbolic link"):
        ExpertDataset.load(saved)


def test_clean_dataset_loads_without_warnings(saved):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = ExpertDataset.load(saved)
    assert (loaded.episodes == _episodes()).all()
    assert loaded.metadata == {"env": "toy"}
