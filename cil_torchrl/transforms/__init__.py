"""Learners' views of confounded envs: TorchRL transforms masking the history to Z sets."""

from cil_torchrl.transforms._layout import Slot
from cil_torchrl.transforms.adjustment import AdjustmentSetTransform, history_length, learner_steps
from cil_torchrl.transforms.observed import ObservedTensor
from cil_torchrl.transforms.step_view import StepSlotTransform, learner_episodes

__all__ = [
    "AdjustmentSetTransform",
    "ObservedTensor",
    "Slot",
    "history_length",
    "learner_steps",
    "StepSlotTransform",
    "learner_episodes",
]
