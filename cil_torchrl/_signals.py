"""SIGTERM handled like SIGINT: raised as an exception where it arrives, so cleanup runs.

A ``kill`` (SIGTERM, what schedulers and ``timeout`` send) would otherwise end the process
with no ``finally`` block run: staging folders left behind, dashboards not closed, a sweep's
cells left "running". :func:`sigterm_as_interrupt` turns it into :class:`Terminated`, a
``KeyboardInterrupt``, so every path that handles Ctrl-C handles it too. This module imports
nothing heavy, for the command line's entry point.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

__all__ = [
    "TERMINATED",
    "Terminated",
    "interrupts_kept",
    "sigterm_as_interrupt",
    "sigterm_received",
]

#: the message of a bare :class:`Terminated`
TERMINATED = "terminated (SIGTERM)"


class Terminated(KeyboardInterrupt):
    """SIGTERM raised where it arrives, to unwind like Ctrl-C (:func:`sigterm_as_interrupt`).

    Every ``except KeyboardInterrupt`` / ``finally`` cleanup (staging folders, the dashboard's
    failed status, a sweep's interrupted cells) then runs for a ``kill`` as for a Ctrl-C.
    """


#: whether SIGTERM arrived inside the latest :func:`sigterm_as_interrupt` block: a library that
#: catches ``KeyboardInterrupt`` and raises its own (Ray's ``ray.wait`` does) loses the subclass
_received = False


def _raise_terminated(signum: int, frame: Any) -> None:
    global _received
    _received = True
    raise Terminated(TERMINATED)


def sigterm_received() -> bool:
    """Whether SIGTERM arrived inside the latest :func:`sigterm_as_interrupt` block."""
    return _received


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Inside the block, SIGTERM raises :class:`Terminated` (a ``KeyboardInterrupt``).

    The previous handler is restored on exit. Outside the main thread (where Python cannot set
    handlers) the block runs unchanged. Blocks nest: a library that installs its own handler
    (``ray.init`` does) can be overridden by an inner block.

    Examples:
        >>> import os, signal
        >>> try:
        ...     with sigterm_as_interrupt():
        ...         os.kill(os.getpid(), signal.SIGTERM)
        ... except KeyboardInterrupt as err:
        ...     print(type(err).__name__)
        Terminated
    """
    global _received
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received = False
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupt_behind(err: BaseException) -> KeyboardInterrupt | None:
    """The interrupt that ``err`` was raised while unwinding, if any (its ``__context__`` chain)."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return err
        seen.add(id(err))
        err = err.__context__
    return None


@contextlib.contextmanager
def interrupts_kept() -> Iterator[None]:
    """Inside the block, an error raised while an interrupt unwinds is re-raised as the interrupt.

    tensordict 0.14's ``to_module`` context, which TorchRL's losses and ours enter on every
    forward, exits a ``BaseException`` that is not an ``Exception`` (Ctrl-C, :class:`Terminated`)
    by returning a TensorDict, whose truth value Python then takes and tensordict refuses with a
    ``RuntimeError``. That error would replace the interrupt, so a Ctrl-C during fitting would end
    in a traceback instead of an interrupted run (``tests/test_signals.py`` pins the shortcoming).

    Examples:
        >>> try:
        ...     with interrupts_kept():
        ...         try:
        ...             raise KeyboardInterrupt
        ...         finally:
        ...             raise RuntimeError("raised while unwinding")
        ... except KeyboardInterrupt as err:
        ...     print(type(err).__name__)
        KeyboardInterrupt
    """
    try:
        yield
    except Exception as err:
        interrupt = _interrupt_behind(err)
        if interrupt is None:
            raise
        raise interrupt from None
