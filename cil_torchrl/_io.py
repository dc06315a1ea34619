"""Atomic file primitives: the ground floor every writer of the package stands on.

A file the library writes is never seen half-written: it is written under a hidden temporary
name next to its destination (:func:`temporary_sibling`) and renamed onto it, and the rename is
made durable by syncing the folder. Nothing here knows what the files hold (results, run
records, datasets, plots); the modules that do call down into these.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

__all__ = ["temporary_sibling", "fsync_dir", "atomic_write_text"]


def temporary_sibling(path: str | os.PathLike) -> Path:
    """A fresh hidden name next to ``path`` for a file or folder to be renamed onto it.

    Created with plain :func:`open` (``"x"`` mode) or :func:`os.mkdir`, it gets the ordinary
    ``0o666`` / ``0o777`` minus umask, unlike :func:`tempfile.mkstemp`'s ``0600``.

    Examples:
        >>> name = temporary_sibling("out/results.json")
        >>> name.parent.as_posix(), name.name.startswith(".results.json."), name.suffix
        ('out', True, '.tmp')
    """
    path = Path(path)
    return path.parent / f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp"


def fsync_dir(path: str | os.PathLike) -> None:
    """Makes the renames inside folder ``path`` survive a crash (POSIX ``fsync`` of the folder).

    Examples:
        >>> import tempfile
        >>> fsync_dir(tempfile.mkdtemp())
    """
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Writes ``text`` to ``path`` through a temporary file renamed into place (never half a file).

    Examples:
        >>> import tempfile, pathlib
        >>> path = atomic_write_text(pathlib.Path(tempfile.mkdtemp()) / "a.txt", "hello")
        >>> path.read_text()
        'hello'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    try:
        with tmp.open("x", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)  # the rename itself survives a crash (and every rename before it)
    return path
