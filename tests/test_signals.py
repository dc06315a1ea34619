"""cil_torchrl._signals: an interrupt stays an interrupt, even where tensordict's context exit
replaces it (the pinned shortcoming below)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from cil_torchrl._signals import TERMINATED, Terminated, interrupts_kept


def _interrupted_inside_to_module(interrupt: KeyboardInterrupt) -> None:
    module = torch.nn.Linear(2, 2)
    with TensorDict.from_module(module).to_module(module):  # what every TorchRL loss enters
        raise interrupt


def test_tensordict_to_module_replaces_an_interrupt_with_a_runtime_error():
    # tensordict 0.14: the context's exit returns a TensorDict for a non-Exception unwinding, and
    # Python's truth test of it raises. When this fails, tensordict is fixed: drop the workaround
    # (interrupts_kept in the command line and the run folder's dashboard).
    with pytest.raises(RuntimeError, match="Converting a tensordict to boolean") as info:
        _interrupted_inside_to_module(KeyboardInterrupt())
    assert isinstance(info.value.__context__, KeyboardInterrupt)
    module = torch.nn.Linear(2, 2)
    swapped = TensorDict.from_module(module).to_module(module)
    with pytest.raises(ValueError, match="ordinary"), swapped:  # an Exception passes unchanged
        raise ValueError("ordinary")


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt(), Terminated(TERMINATED)])
def test_interrupts_kept_reraises_the_very_interrupt(interrupt):
    with pytest.raises(KeyboardInterrupt) as info, interrupts_kept():
        _interrupted_inside_to_module(interrupt)
    assert info.value is interrupt  # the same object: a SIGTERM stays Terminated


def test_interrupts_kept_leaves_other_errors_alone():
    with pytest.raises(RuntimeError, match="plain"), interrupts_kept():
        raise RuntimeError("plain")
    # an error raised while another error (not an interrupt) unwinds
    with pytest.raises(ValueError, match="after"), interrupts_kept():
        try:
            raise KeyError("first")
        except KeyError:
            raise ValueError("after") from None
