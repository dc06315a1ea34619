"""The MNIST IDX reader: the real t10k files, and every way a file can be missing or corrupt."""

from __future__ import annotations

import gzip
import hashlib
import shutil
import struct

import pytest
import torch

from cil_torchrl.envs.mnist_data import load_mnist, mnist_files


def _write_idx(path, magic: int, dims: tuple[int, ...], payload: bytes, compress: bool) -> None:
    data = struct.pack(f">i{len(dims)}i", magic, *dims) + payload
    if compress:
        with gzip.open(path, "wb") as f:
            f.write(data)
    else:
        path.write_bytes(data)


def _write_split(
    root, images: torch.Tensor, labels: torch.Tensor, compress: bool = True, split: str = "t10k"
):
    suffix = ".gz" if compress else ""
    _write_idx(
        root / f"{split}-images-idx3-ubyte{suffix}",
        0x803,
        tuple(images.shape),
        images.to(torch.uint8).numpy().tobytes(),
        compress,
    )
    _write_idx(
        root / f"{split}-labels-idx1-ubyte{suffix}",
        0x801,
        (labels.numel(),),
        labels.to(torch.uint8).numpy().tobytes(),
        compress,
    )


@pytest.fixture
def small_split(tmp_path):
    images = torch.arange(3 * 28 * 28, dtype=torch.int64).remainder(256).reshape(3, 28, 28)
    labels = torch.tensor([0, 1, 7])
    _write_split(tmp_path, images, labels)
    return tmp_path, images.to(torch.uint8), labels


#: the official release's MD5s (torchvision's ``MNIST.resources``) and sizes
OFFICIAL = {
    "t10k-images-idx3-ubyte.gz": ("9fb629c4189551a2d022fa330f9573f3", 1_648_877),
    "t10k-labels-idx1-ubyte.gz": ("ec29112dd5afa0611ce80d1b7f02629c", 4_542),
}


@pytest.mark.parametrize("name", sorted(OFFICIAL))
def test_shipped_files_match_the_official_checksums(mnist_root, name):
    data = (mnist_root / name).read_bytes()
    assert (hashlib.md5(data).hexdigest(), len(data)) == OFFICIAL[name]


def test_real_t10k(mnist_root):
    images, labels = load_mnist(mnist_root, "t10k")
    assert images.shape == (10_000, 28, 28) and images.dtype == torch.uint8
    assert labels.shape == (10_000,) and labels.dtype == torch.int64
    assert torch.bincount(labels).tolist() == [
        980,
        1135,
        1032,
        1010,
        982,
        892,
        958,
        1028,
        974,
        1009,
    ]
    assert labels[:5].tolist() == [7, 2, 1, 0, 4]
    assert int(images.max()) == 255 and int(images.min()) == 0


def test_uncompressed_equals_gzip(mnist_root, tmp_path):
    for name in ("t10k-images-idx3-ubyte", "t10k-labels-idx1-ubyte"):
        with gzip.open(mnist_root / f"{name}.gz", "rb") as src, open(tmp_path / name, "wb") as dst:
            shutil.copyfileobj(src, dst)
    images, labels = load_mnist(tmp_path, "t10k")
    ref_images, ref_labels = load_mnist(mnist_root, "t10k")
    assert torch.equal(images, ref_images) and torch.equal(labels, ref_labels)


def test_small_roundtrip(small_split):
    root, images, labels = small_split
    got_images, got_labels = load_mnist(root, "t10k")
    assert torch.equal(got_images, images) and got_labels.tolist() == labels.tolist()


def test_missing_file_is_named(small_split):
    root, _, _ = small_split
    (root / "t10k-labels-idx1-ubyte.gz").unlink()
    with pytest.raises(FileNotFoundError, match="t10k-labels-idx1-ubyte"):
        load_mnist(root, "t10k")
    with pytest.raises(FileNotFoundError, match="train-images-idx3-ubyte.gz"):
        mnist_files(root, "train")


def test_unknown_split(small_split):
    with pytest.raises(ValueError, match="unknown MNIST split 'test'"):
        load_mnist(small_split[0], "test")


def test_corrupt_gzip_stream(small_split):
    root, _, _ = small_split
    path = root / "t10k-images-idx3-ubyte.gz"
    path.write_bytes(path.read_bytes()[:40])  # truncated gzip member
    with pytest.raises(ValueError, match="t10k-images-idx3-ubyte.gz: corrupt gzip"):
        load_mnist(root, "t10k")
    path.write_bytes(b"not a gzip file at all")
    with pytest.raises(ValueError, match="corrupt gzip"):
        load_mnist(root, "t10k")


def test_wrong_magic(tmp_path):
    _write_split(tmp_path, torch.zeros(2, 28, 28), torch.tensor([0, 1]))
    _write_idx(tmp_path / "t10k-labels-idx1-ubyte.gz", 0x803, (2,), bytes(2), True)
    with pytest.raises(ValueError, match="magic number is 0x00000803, expected 0x00000801"):
        load_mnist(tmp_path, "t10k")


def test_wrong_image_size(tmp_path):
    _write_split(tmp_path, torch.zeros(2, 28, 28), torch.tensor([0, 1]))
    _write_idx(tmp_path / "t10k-images-idx3-ubyte.gz", 0x803, (2, 32, 32), bytes(2 * 32 * 32), True)
    with pytest.raises(ValueError, match="images are 32x32, expected 28x28"):
        load_mnist(tmp_path, "t10k")


@pytest.mark.parametrize("extra", [-5, 3])
def test_truncated_or_oversized_payload(tmp_path, extra):
    _write_split(tmp_path, torch.zeros(2, 28, 28), torch.tensor([0, 1]))
    payload = bytes(2 * 28 * 28 + extra)
    _write_idx(tmp_path / "t10k-images-idx3-ubyte.gz", 0x803, (2, 28, 28), payload, True)
    with pytest.raises(
        ValueError, match=f"{16 + len(payload)} bytes, expected {16 + 2 * 28 * 28} for 2 items"
    ):
        load_mnist(tmp_path, "t10k")


def test_header_too_short(tmp_path):
    _write_split(tmp_path, torch.zeros(2, 28, 28), torch.tensor([0, 1]), compress=False)
    (tmp_path / "t10k-labels-idx1-ubyte").write_bytes(b"\x00\x00")
    with pytest.raises(ValueError, match="shorter than the 8-byte IDX header"):
        load_mnist(tmp_path, "t10k")


def test_count_mismatch(tmp_path):
    _write_split(tmp_path, torch.zeros(2, 28, 28), torch.tensor([0, 1, 1]))
    with pytest.raises(ValueError, match="holds 2 images but .* holds 3 labels"):
        load_mnist(tmp_path, "t10k")


def test_label_out_of_range(tmp_path):
    _write_split(tmp_path, torch.zeros(2, 28, 28), torch.tensor([0, 12]))
    with pytest.raises(ValueError, match="label 12 outside 0..9"):
        load_mnist(tmp_path, "t10k")
