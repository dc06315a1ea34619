"""Moved to :mod:`cil_torchrl.data.collect`; this module re-exports it for old imports."""

from cil_torchrl.data.collect import (
    collect_episodes,
    collect_expert_data,
    collect_shards,
    episode_mask,
    episode_returns,
)

__all__ = [
    "collect_episodes",
    "collect_expert_data",
    "collect_shards",
    "episode_mask",
    "episode_returns",
]
