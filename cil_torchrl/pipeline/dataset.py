"""Moved to :mod:`cil_torchrl.data.dataset`; this module re-exports it for old imports."""

from cil_torchrl.data.dataset import DatasetError, ExpertDataset

__all__ = ["DatasetError", "ExpertDataset"]
