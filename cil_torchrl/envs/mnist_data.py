"""A strict reader for the MNIST IDX files (gzip-compressed or not).

MNIST ships as four IDX files per split, ``{split}-images-idx3-ubyte`` and
``{split}-labels-idx1-ubyte`` for ``split`` in ``{"train", "t10k"}``, usually gzip-compressed
(``.gz``). An IDX file is a big-endian header — a magic number ``0x0000 <dtype> <ndim>`` followed
by ``ndim`` int32 dimension sizes — and the raw array. :func:`load_mnist` checks every part of
that header against what MNIST must be (unsigned bytes, ``28 x 28`` images, as many labels as
images, labels in ``0..9``, no missing or trailing bytes) and names the offending file in the
error, so a truncated download never turns into silently wrong data.

No network access: the files must already be on disk (the repository's ``tests/data/mnist``
holds the t10k split).
"""

from __future__ import annotations

import gzip
import hashlib
import os
import struct
import zlib
from pathlib import Path

import torch

__all__ = ["MNIST_SPLITS", "load_mnist", "mnist_files", "mnist_digest"]

#: split name -> number of examples in the official release
MNIST_SPLITS = {"train": 60_000, "t10k": 10_000}

_IMAGE_MAGIC = 0x00000803  # unsigned byte, 3 dimensions
_LABEL_MAGIC = 0x00000801  # unsigned byte, 1 dimension
_ROWS = _COLS = 28


def mnist_files(root: str | os.PathLike, split: str) -> tuple[Path, Path]:
    """The image and label files of ``split`` under ``root`` (gzip preferred).

    Args:
        root: folder holding the IDX files.
        split: ``"train"`` or ``"t10k"``.

    Returns:
        ``(images_path, labels_path)``.

    Raises:
        ValueError: if ``split`` is unknown.
        FileNotFoundError: if a file exists neither compressed nor uncompressed; the message
            names both candidates.

    Examples:
        >>> import tempfile
        >>> try:
        ...     mnist_files(tempfile.mkdtemp(), "t10k")
        ... except FileNotFoundError as err:
        ...     print("t10k-images-idx3-ubyte.gz" in str(err))
        True
    """
    if split not in MNIST_SPLITS:
        raise ValueError(f"unknown MNIST split {split!r}; choose one of {sorted(MNIST_SPLITS)}")
    root = Path(root).expanduser()
    paths = []
    for kind in ("images-idx3", "labels-idx1"):
        name = f"{split}-{kind}-ubyte"
        for candidate in (root / f"{name}.gz", root / name):
            if candidate.is_file():
                paths.append(candidate)
                break
        else:
            raise FileNotFoundError(
                f"MNIST {split} file not found: expected {root / (name + '.gz')} or {root / name} "
                f"(the IDX files of the official MNIST release)"
            )
    return paths[0], paths[1]


def mnist_digest(root: str | os.PathLike, split: str = "t10k") -> str:
    """SHA-256 of ``split``'s image and label data (decompressed): what a run read, whatever
    folder it lies in or whether it is gzip-compressed, so results are keyed by the data, not by
    its path.

    Raises:
        ValueError, FileNotFoundError: as :func:`mnist_files`, or a corrupt gzip stream.

    Examples:
        >>> import gzip, shutil, tempfile
        >>> from pathlib import Path
        >>> src = Path(os.environ.get("CIL_MNIST_ROOT", "tests/data/mnist"))
        >>> raw = Path(tempfile.mkdtemp())
        >>> for gz in src.glob("t10k-*.gz"):
        ...     _ = (raw / gz.stem).write_bytes(gzip.decompress(gz.read_bytes()))
        >>> mnist_digest(src) == mnist_digest(raw)  # moved and decompressed: the same data
        True
    """
    digest = hashlib.sha256()
    for path in mnist_files(root, split):
        digest.update(_read_bytes(path))
    return digest.hexdigest()


def _read_bytes(path: Path) -> bytes:
    if path.suffix != ".gz":
        return path.read_bytes()
    try:
        with gzip.open(path, "rb") as f:
            return f.read()
    except (OSError, EOFError, zlib.error) as err:  # BadGzipFile is an OSError
        raise ValueError(f"{path}: corrupt gzip stream ({err})") from err


def _read_idx(path: Path, magic: int, ndim: int) -> tuple[tuple[int, ...], bytes]:
    data = _read_bytes(path)
    header = 4 + 4 * ndim
    if len(data) < header:
        raise ValueError(f"{path}: {len(data)} bytes is shorter than the {header}-byte IDX header")
    (found,) = struct.unpack(">i", data[:4])
    if found != magic:
        raise ValueError(f"{path}: IDX magic number is {found:#010x}, expected {magic:#010x}")
    dims = struct.unpack(f">{ndim}i", data[4:header])
    expected = header + (dims[0] * _ROWS * _COLS if ndim == 3 else dims[0])
    if ndim == 3 and dims[1:] != (_ROWS, _COLS):
        raise ValueError(f"{path}: images are {dims[1]}x{dims[2]}, expected {_ROWS}x{_COLS}")
    if len(data) != expected:
        raise ValueError(f"{path}: {len(data)} bytes, expected {expected} for {dims[0]} items")
    return dims, data[header:]


def load_mnist(root: str | os.PathLike, split: str = "t10k") -> tuple[torch.Tensor, torch.Tensor]:
    """Reads one MNIST split from its IDX files.

    Args:
        root: folder holding ``{split}-images-idx3-ubyte[.gz]`` and
            ``{split}-labels-idx1-ubyte[.gz]``.
        split: ``"train"`` (60,000 examples) or ``"t10k"`` (10,000 examples).

    Returns:
        ``(images, labels)``: ``uint8`` images of shape ``(N, 28, 28)`` (0 = background) and
        ``int64`` labels of shape ``(N,)`` in ``0..9``.

    Raises:
        FileNotFoundError: a file of the split is missing.
        ValueError: a file is corrupt: bad gzip stream, wrong magic number or image size,
            truncated or oversized payload, mismatched counts, or labels outside ``0..9``.

    Examples:
        >>> import os
        >>> root = os.environ.get("CIL_MNIST_ROOT", "tests/data/mnist")
        >>> images, labels = load_mnist(root, "t10k")  # doctest: +SKIP
        >>> images.shape, labels.shape  # doctest: +SKIP
        (torch.Size([10000, 28, 28]), torch.Size([10000]))
    """
    image_path, label_path = mnist_files(root, split)
    (n_images, _, _), pixels = _read_idx(image_path, _IMAGE_MAGIC, 3)
    (n_labels,), label_bytes = _read_idx(label_path, _LABEL_MAGIC, 1)
    if n_images != n_labels:
        raise ValueError(
            f"{image_path} holds {n_images} images but {label_path} holds {n_labels} labels"
        )
    images = torch.frombuffer(bytearray(pixels), dtype=torch.uint8).reshape(n_images, _ROWS, _COLS)
    labels = torch.frombuffer(bytearray(label_bytes), dtype=torch.uint8).to(torch.int64)
    if labels.numel() and int(labels.max()) > 9:
        raise ValueError(f"{label_path}: label {int(labels.max())} outside 0..9")
    return images, labels
