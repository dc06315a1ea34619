"""Expert datasets: whole episodes in a TorchRL replay buffer, saved without loss.

An :class:`ExpertDataset` holds ``E`` padded episodes ``[E, T]`` (TorchRL layout plus
``("collector", "mask")``) in a :class:`~torchrl.data.TensorDictReplayBuffer`. Storage grows
linearly with episode length: only per-step SCM values are kept, and each learner's view of
the history is computed on demand by its :class:`~cil_torchrl.transforms.AdjustmentSetTransform`
(one buffer serves every learner).

On disk a dataset is a folder: the episodes as a memory-mapped TensorDict, ``metadata.json``,
and ``manifest.json`` with the size and SHA-256 of every file, checked on load so a truncated
or corrupted file is reported by name instead of silently yielding wrong data. A dataset holds
tensors only: :meth:`ExpertDataset.load` refuses pickled fields and checks the folder's layout
(JSON only) before any tensor is read.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import (
    LazyMemmapStorage,
    LazyTensorStorage,
    SamplerWithoutReplacement,
    TensorDictReplayBuffer,
)

from cil_torchrl.transforms import VIEW_KEYS

__all__ = ["ExpertDataset", "DatasetError"]

_FORMAT = "cil_torchrl.expert_dataset/1"
_MANIFEST = "manifest.json"
_TENSORDICT_TYPE = str(TensorDict)
#: keys a saved episode TensorDict may use (file names need no encoding)
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_HEX64 = re.compile(r"[0-9a-f]{64}")
_DTYPES = {
    str(d): d
    for d in (
        torch.bool,
        torch.uint8,
        torch.int8,
        torch.int16,
        torch.int32,
        torch.int64,
        torch.float16,
        torch.bfloat16,
        torch.float32,
        torch.float64,
    )
}


class DatasetError(ValueError):
    """A dataset folder is missing, truncated, corrupted or of an unknown format.

    Examples:
        >>> import tempfile
        >>> try:
        ...     ExpertDataset.load(tempfile.mkdtemp())
        ... except DatasetError as err:
        ...     print(isinstance(err, ValueError))
        True
    """


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


class ExpertDataset:
    """Padded expert episodes ``[E, T]`` behind a TorchRL replay buffer.

    Args:
        episodes: TensorDict ``[E, T]`` as returned by
            :func:`~cil_torchrl.data.collect_episodes`.
        metadata: JSON-serialisable facts about the data (env name, horizon, seeds, ...).
        scratch_dir: if given, episodes live in a :class:`~torchrl.data.LazyMemmapStorage`
            there (for datasets larger than memory) instead of a
            :class:`~torchrl.data.LazyTensorStorage`.

    Examples:
        >>> import tempfile
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.data import ExpertDataset, collect_episodes
        >>> env = HighwayEnv(horizon=4, batch_size=[4], backend="torch", seed=0)
        >>> data = ExpertDataset(collect_episodes(env, env.expert_policy(), 4, progress=False))
        >>> path = data.save(tempfile.mkdtemp())
        >>> ExpertDataset.load(path).num_episodes
        4
    """

    def __init__(
        self,
        episodes: TensorDictBase,
        metadata: Mapping[str, Any] | None = None,
        *,
        scratch_dir: str | Path | None = None,
    ) -> None:
        if episodes.batch_dims != 2:
            raise ValueError(
                f"episodes must have batch dims [E, T], got {tuple(episodes.batch_size)}"
            )
        VIEW_KEYS.check_episodes(episodes)
        self.metadata = dict(metadata or {})
        json.dumps(self.metadata)  # fail early on non-serialisable metadata
        n = episodes.batch_size[0]
        storage = (
            LazyTensorStorage(n)
            if scratch_dir is None
            else LazyMemmapStorage(n, scratch_dir=scratch_dir)
        )
        self.buffer = TensorDictReplayBuffer(
            storage=storage, sampler=SamplerWithoutReplacement(), batch_size=n
        )
        self.buffer.extend(episodes)

    @property
    def num_episodes(self) -> int:
        """Number of stored episodes."""
        return len(self.buffer)

    @property
    def episodes(self) -> TensorDictBase:
        """All episodes ``[E, T]`` in insertion order."""
        return self.buffer[: len(self.buffer)].exclude("index")

    @property
    def num_steps(self) -> int:
        """Number of real (unpadded) steps."""
        return int(self.episodes.get(VIEW_KEYS.episode_mask).sum())

    def save(self, path: str | Path) -> Path:
        """Writes the dataset folder ``path`` (created; must be empty or absent)."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        if any(path.iterdir()):
            raise ValueError(f"refusing to overwrite non-empty folder {path}")
        self.episodes.clone().memmap(path / "episodes")
        _check_tensor_layout(path / "episodes", path)  # what load accepts: plain tensors only
        (path / "metadata.json").write_text(
            json.dumps({"format": _FORMAT, **self.metadata}, indent=2)
        )
        files = sorted(p for p in path.rglob("*") if p.is_file())
        manifest = {
            str(p.relative_to(path)): {"bytes": p.stat().st_size, "sha256": _sha256(p)}
            for p in files
        }
        (path / _MANIFEST).write_text(json.dumps(manifest, indent=2))
        return path

    @classmethod
    def load(cls, path: str | Path, *, scratch_dir: str | Path | None = None) -> ExpertDataset:
        """Reads a dataset folder written by :meth:`save`, verifying every file first.

        Nothing in the folder is deserialised before it has been checked: the manifest must
        list exactly the files present (none missing, none extra, no links), each with its
        size and SHA-256; the episodes must be plain tensors in the layout :meth:`save`
        writes (nested TensorDicts of ``*.memmap`` leaves of known dtypes, each file the size
        its shape says). A dataset holds tensors only, so pickled fields are refused outright
        (a manifest proves integrity, not origin: unpickling can run arbitrary code).

        Raises:
            DatasetError: the folder or a file is missing, truncated, corrupted, unlisted, or
                not plain tensors in the expected layout.
        """
        path = Path(path)
        manifest = _read_manifest(path)
        _check_files(path, manifest)
        metadata = _read_json(path / "metadata.json")
        if not isinstance(metadata, dict) or metadata.pop("format", None) != _FORMAT:
            raise DatasetError(f"{path} has an unknown dataset format; expected {_FORMAT}")
        _check_tensor_layout(path / "episodes", path)
        episodes = TensorDict.load_memmap(path / "episodes", allow_pickle=False).clone()
        return cls(episodes, metadata, scratch_dir=scratch_dir)


# ---------------------------------------------------------------------------- validation on load
def _read_json(file: Path) -> Any:
    try:
        return json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"{file} is corrupted: {err}") from err


def _read_manifest(path: Path) -> dict[str, dict[str, Any]]:
    """The manifest ``{relative file name: {"bytes": int, "sha256": hex}}``, checked for shape."""
    manifest_path = path / _MANIFEST
    if not manifest_path.is_file():
        raise DatasetError(f"{path} is not an expert dataset: {manifest_path.name} is missing")
    manifest = _read_json(manifest_path)
    if not isinstance(manifest, dict):
        raise DatasetError(
            f"{manifest_path} is malformed: expected an object mapping file names to "
            f"{{bytes, sha256}}, got a JSON {type(manifest).__name__}"
        )
    for name, entry in manifest.items():
        parts = PurePosixPath(name).parts
        if (
            not name
            or name.startswith("/")
            or "\\" in name
            or any(p in ("", ".", "..") for p in parts)
        ):
            raise DatasetError(
                f"{manifest_path} is malformed: {name!r} is not a relative path inside the dataset"
            )
        if not isinstance(entry, dict) or set(entry) != {"bytes", "sha256"}:
            raise DatasetError(
                f"{manifest_path} is malformed: the entry of {name!r} must be {{bytes, sha256}}, "
                f"got {entry!r}"
            )
        size, digest = entry["bytes"], entry["sha256"]
        if isinstance(size, bool) or not isinstance(size, int) or size < 0:
            raise DatasetError(
                f"{manifest_path} is malformed: 'bytes' of {name!r} must be a non-negative integer"
            )
        if not isinstance(digest, str) or not _HEX64.fullmatch(digest):
            raise DatasetError(
                f"{manifest_path} is malformed: 'sha256' of {name!r} must be 64 hex digits"
            )
    return manifest


def _check_files(path: Path, manifest: Mapping[str, Mapping[str, Any]]) -> None:
    """The folder holds exactly the manifest's files (regular files, no links), each intact."""
    present = set()
    for root, dirs, files in os.walk(path):
        for name in (*dirs, *files):
            entry = Path(root) / name
            if entry.is_symlink():
                raise DatasetError(
                    f"dataset entry {entry} is a symbolic link; datasets hold regular files only"
                )
        for name in files:
            entry = Path(root) / name
            if not entry.is_file():
                raise DatasetError(f"dataset entry {entry} is not a regular file")
            present.add((entry.relative_to(path)).as_posix())
    present.discard(_MANIFEST)
    missing = sorted(set(manifest) - present)
    if missing:
        raise DatasetError(
            f"dataset file {path / missing[0]} is missing ({len(missing)} listed file(s) absent)"
        )
    extra = sorted(present - set(manifest))
    if extra:
        raise DatasetError(f"{path} holds file(s) not in its manifest, refused: {extra[:5]}")
    for required in ("metadata.json", "episodes/meta.json"):
        if required not in manifest:
            raise DatasetError(f"{path} is not an expert dataset: {required} is missing")
    for name, entry in manifest.items():
        file = path / name
        size = file.stat().st_size
        if size != entry["bytes"]:
            raise DatasetError(
                f"dataset file {file} is truncated or padded: {size} bytes, expected "
                f"{entry['bytes']}"
            )
        if _sha256(file) != entry["sha256"]:
            raise DatasetError(f"dataset file {file} is corrupted (SHA-256 mismatch)")


def _check_tensor_layout(folder: Path, root: Path) -> None:
    """``folder`` is a memory-mapped TensorDict of plain tensors, as :meth:`ExpertDataset.save`
    writes.

    Reads JSON only. Every ``meta.json`` must describe a ``TensorDict`` whose entries are
    nested TensorDicts (sub-folders, checked recursively) or dense tensors of a known dtype
    whose ``*.memmap`` file has exactly the size of the shape; the folder holds nothing else
    (in particular no pickled non-tensor field, which ``load_memmap`` would unpickle).
    """
    where = folder.relative_to(root).as_posix()
    meta_file = folder / "meta.json"
    if not meta_file.is_file():
        raise DatasetError(f"{where} is not a TensorDict folder: meta.json is missing")
    meta = _read_json(meta_file)
    if not isinstance(meta, dict) or meta.get("_type") != _TENSORDICT_TYPE:
        found = meta.get("_type") if isinstance(meta, dict) else type(meta).__name__
        raise DatasetError(
            f"{where}/meta.json must describe a plain TensorDict of tensors, found {found!r}"
        )
    expected = {"meta.json"}
    for key, entry in meta.items():
        if key in ("_type", "device"):
            continue
        if key == "shape":
            if not _is_shape(entry):
                raise DatasetError(f"{where}/meta.json: malformed batch shape {entry!r}")
            continue
        if not _KEY.fullmatch(key) or not isinstance(entry, dict):
            raise DatasetError(
                f"{where}/meta.json: unexpected entry {key!r}; a dataset holds tensors only"
            )
        if entry == {"type": "TensorDict"}:
            expected.add(key)
            if not (folder / key).is_dir():
                raise DatasetError(f"{where}/{key} is missing (a nested TensorDict)")
            _check_tensor_layout(folder / key, root)
            continue
        dtype = _DTYPES.get(entry.get("dtype"))
        if (
            set(entry) != {"device", "shape", "dtype", "is_nested"}
            or entry["is_nested"] is not False
            or dtype is None
            or not _is_shape(entry["shape"])
        ):
            raise DatasetError(
                f"{where}/{key}: not a dense tensor of a known dtype ({entry!r}); a dataset "
                "holds tensors only"
            )
        numel = math.prod(entry["shape"])
        if numel:
            expected.add(f"{key}.memmap")
            file = folder / f"{key}.memmap"
            nbytes = numel * dtype.itemsize
            if not file.is_file() or file.stat().st_size != nbytes:
                raise DatasetError(
                    f"{where}/{key}.memmap must hold {nbytes} bytes for shape {entry['shape']}"
                )
    extra = sorted(p.name for p in folder.iterdir() if p.name not in expected)
    if extra:
        raise DatasetError(
            f"{where} holds entries its meta.json does not describe, refused: {extra[:5]}"
        )


def _is_shape(value: Any) -> bool:
    return isinstance(value, list) and all(
        isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in value
    )
