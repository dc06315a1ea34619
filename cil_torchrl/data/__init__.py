"""The data floor: expert and imitator episodes, collected and stored.

Collection and storage use only TorchRL and the view keys, so they sit just above the
transforms, below everything that trains, evaluates or orchestrates:

* :func:`collect_episodes` — whole episodes through a TorchRL collector;
* :func:`collect_shards` / :func:`collect_expert_data` — one env per seed, optionally over
  forked worker processes (the same episodes bit for bit);
* :func:`episode_mask` / :func:`episode_returns` — each episode's own steps and its return;
* :class:`ExpertDataset` — episodes in a replay buffer, saved and verified on load
  (:class:`DatasetError` when a folder is missing, truncated or corrupted).

Minari conversion is an interface, not data: :mod:`cil_torchrl.interop.minari`.
"""

from cil_torchrl.data.collect import (
    collect_episodes,
    collect_expert_data,
    collect_shards,
    episode_mask,
    episode_returns,
)
from cil_torchrl.data.dataset import DatasetError, ExpertDataset

__all__ = [
    "collect_episodes",
    "collect_expert_data",
    "collect_shards",
    "episode_mask",
    "episode_returns",
    "DatasetError",
    "ExpertDataset",
]
