"""Expert datasets: whole episodes in a TorchRL replay buffer, saved without loss.

An :class:`ExpertDataset` holds ``E`` padded episodes ``[E, T]`` (TorchRL layout plus
``("collector", "mask")``) in a :class:`~torchrl.data.TensorDictReplayBuffer`. Storage grows
linearly with episode length: only per-step SCM values are kept, and each learner's view of
the history is computed on demand by its :class:`~cil_torchrl.transforms.AdjustmentSetTransform`
(one buffer serves every learner).

On disk a dataset is a folder: the episodes as a memory-mapped TensorDict, ``metadata.json``,
and ``manifest.json`` with the size and SHA-256 of every file, checked on load so a truncated
or corrupted file is reported by name instead of silently yielding wrong data.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer

__all__ = ["ExpertDataset", "DatasetError"]

_FORMAT = "cil_torchrl.expert_dataset/1"


class DatasetError(ValueError):
    """A dataset folder is missing, truncated, corrupted or of an unknown format."""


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
            :func:`~cil_torchrl.pipeline.collect.collect_episodes`.
        metadata: JSON-serialisable facts about the data (env name, horizon, seeds, ...).
        scratch_dir: if given, episodes live in a :class:`~torchrl.data.LazyMemmapStorage`
            there (for datasets larger than memory) instead of a
            :class:`~torchrl.data.LazyTensorStorage`.

    Examples:
        >>> import tempfile
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.pipeline import ExpertDataset, collect_episodes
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
            raise ValueError(f"episodes must have batch dims [E, T], got {tuple(episodes.batch_size)}")
        if ("collector", "mask") not in episodes.keys(True):
            raise ValueError("episodes lack the ('collector', 'mask') key marking each episode's steps")
        self.metadata = dict(metadata or {})
        json.dumps(self.metadata)  # fail early on non-serialisable metadata
        n = episodes.batch_size[0]
        storage = LazyTensorStorage(n) if scratch_dir is None else LazyMemmapStorage(n, scratch_dir=scratch_dir)
        self.buffer = TensorDictReplayBuffer(storage=storage, sampler=SamplerWithoutReplacement(), batch_size=n)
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
        return int(self.episodes.get(("collector", "mask")).sum())

    def save(self, path: str | Path) -> Path:
        """Writes the dataset folder ``path`` (created; must be empty or absent)."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        if any(path.iterdir()):
            raise ValueError(f"refusing to overwrite non-empty folder {path}")
        self.episodes.clone().memmap(path / "episodes")
        (path / "metadata.json").write_text(json.dumps({"format": _FORMAT, **self.metadata}, indent=2))
        files = sorted(p for p in path.rglob("*") if p.is_file())
        manifest = {str(p.relative_to(path)): {"bytes": p.stat().st_size, "sha256": _sha256(p)} for p in files}
        (path / "manifest.json").write_text(json.dumps(manifest, indent=2))
        return path

    @classmethod
    def load(cls, path: str | Path, *, scratch_dir: str | Path | None = None) -> ExpertDataset:
        """Reads a dataset folder written by :meth:`save`, verifying every file first.

        Raises:
            DatasetError: the folder or a file is missing, truncated or corrupted.
        """
        path = Path(path)
        manifest_path = path / "manifest.json"
        if not manifest_path.is_file():
            raise DatasetError(f"{path} is not an expert dataset: {manifest_path.name} is missing")
        try:
            manifest = json.loads(manifest_path.read_text())
        except json.JSONDecodeError as err:
            raise DatasetError(f"{manifest_path} is corrupted: {err}") from err
        for name, entry in manifest.items():
            file = path / name
            if not file.is_file():
                raise DatasetError(f"dataset file {file} is missing")
            size = file.stat().st_size
            if size != entry["bytes"]:
                raise DatasetError(f"dataset file {file} is truncated or padded: {size} bytes, expected {entry['bytes']}")
            if _sha256(file) != entry["sha256"]:
                raise DatasetError(f"dataset file {file} is corrupted (SHA-256 mismatch)")
        metadata = json.loads((path / "metadata.json").read_text())
        if metadata.pop("format", None) != _FORMAT:
            raise DatasetError(f"{path} has an unknown dataset format; expected {_FORMAT}")
        episodes = TensorDict.load_memmap(path / "episodes").clone()
        return cls(episodes, metadata, scratch_dir=scratch_dir)
