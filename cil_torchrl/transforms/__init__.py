"""Learners' views of confounded envs: TorchRL transforms masking the history to Z sets.

The keys a view is written under are owned by :class:`ViewKeys` (``transform.keys``); every
method built on a view reads them from there.
"""

from cil_torchrl.transforms._layout import Slot
from cil_torchrl.transforms.adjustment import AdjustmentSetTransform, history_length, learner_steps
from cil_torchrl.transforms.keys import VIEW_KEYS, ViewKeys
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
    "ViewKeys",
    "VIEW_KEYS",
]
