"""The causal imitation pipeline: identify -> collect -> train -> evaluate -> report."""
from cil_torchrl.pipeline.collect import collect_episodes, episode_mask, episode_returns
from cil_torchrl.pipeline.dataset import DatasetError, ExpertDataset

__all__ = ["collect_episodes", "episode_mask", "episode_returns", "DatasetError", "ExpertDataset"]
