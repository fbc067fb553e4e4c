"""Issue 23 item 13: the PNG layout of a dataset's images, read with independent readers.

The PNG specification (section 12.5) means ``sBIT`` = b as "the top b bits of each 16-bit
sample are significant": a 12-bit DN is stored as ``DN << 4`` (as a camera's Mono12-in-16
does), a reader that honours sBIT (pypng ``asDirect()``) shifts it back, a raw read (OpenCV
``IMREAD_UNCHANGED``) gets ``DN << 4``. The dataset reader returns the DN exactly, also for
datasets written before (format bsl-dataset/1: DN stored unshifted under the same sBIT)."""
from __future__ import annotations

import functools
import json
import struct
import zlib

import cv2
import numpy as np
import png  # pypng: an independent PNG decoder that honours sBIT
import pytest

from bsl_dataset.codecs import decode_png16, encode_png16, png_significant_bits
from bsl_dataset.errors import DatasetError
from bsl_dataset.manifest import FORMAT, read_manifest, sha256_file
from bsl_dataset.reader import open_dataset
from bsl_dataset.writer import DatasetWriter
from tests.bsl_dataset import fake_dataset
from tests.bsl_dataset.fake_dataset import N, write_fake_dataset

# DN that the old layout gave back wrong through pypng (503 -> 31, 4095 -> 255)
KNOWN = np.array([[0, 1, 15, 16], [503, 2048, 4094, 4095]], np.uint16)


def _pypng(data: bytes) -> tuple[np.ndarray, dict]:
    w, h, rows, info = png.Reader(bytes=data).asDirect()
    return np.array([list(r) for r in rows], np.int64).reshape(h, w), info


def _legacy_png(dn: np.ndarray, bits: int = 12) -> bytes:
    """The bsl-dataset/1 layout (before issue 23): DN unshifted, with sBIT = bits."""
    data = encode_png16(dn)
    end = 8 + 8 + struct.unpack(">I", data[8:12])[0] + 4
    chunk = struct.pack(">I", 1) + b"sBIT" + bytes([bits]) + struct.pack(">I", zlib.crc32(b"sBIT" + bytes([bits])))
    return data[:end] + chunk + data[end:]


def _write_12bit(root, monkeypatch, encoder=None) -> dict:
    """The fake dataset (random 12-bit DN) with its PNGs written by ``encoder``
    (default: the writer's codec with the sensor's 12 bits)."""
    monkeypatch.setattr(fake_dataset, "encode_png16", encoder or functools.partial(encode_png16, bit_depth=12))
    return write_fake_dataset(root, exr=False, imu=False)


def _make_legacy(root) -> None:
    """Turn a fake dataset written with :func:`_legacy_png` into a bsl-dataset/1 one (its manifest's format)."""
    m = json.loads((root / "manifest.json").read_text())
    m["format"] = "bsl-dataset/1"
    (root / "manifest.json").write_text(json.dumps(m, indent=1, sort_keys=True) + "\n")


def test_png_samples_are_msb_aligned_with_sbit(tmp_path):
    data = encode_png16(KNOWN, bit_depth=12)
    assert png_significant_bits(data) == 12
    got, info = _pypng(data)  # honours sBIT: the DN (the old layout gave a maximum of 255 here, 503 -> 31)
    np.testing.assert_array_equal(got, KNOWN)
    assert info["bitdepth"] == 12 and got.max() == 4095 and got[1, 0] == 503
    raw = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)  # raw samples: DN << 4
    np.testing.assert_array_equal(raw, KNOWN.astype(np.uint32) << 4)
    assert raw[1, 0] == 8048 and raw.max() == 65520  # full range: viewers no longer show it near black
    (tmp_path / "a.png").write_bytes(data)
    np.testing.assert_array_equal(decode_png16(tmp_path / "a.png"), KNOWN)
    np.testing.assert_array_equal(decode_png16(tmp_path / "a.png", msb_aligned=False), KNOWN << 4)
    for bits in (8, 10, 14, 16):  # every bit depth: DN << (16 - bits), pypng gives DN back
        dn = (KNOWN.astype(np.int64) % (1 << bits)).astype(np.uint16)
        data = encode_png16(dn, bit_depth=bits)
        np.testing.assert_array_equal(_pypng(data)[0], dn)
        np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED),
                                      dn << (16 - bits))


def test_dataset_reader_returns_dn_of_msb_aligned_pngs(tmp_path, monkeypatch):
    root = tmp_path / "ds"
    truth = _write_12bit(root, monkeypatch)
    m = read_manifest(root)
    assert m["format"] == FORMAT == "bsl-dataset/2"
    ds = open_dataset(root)
    assert ds.png_msb_aligned
    for i in range(N):
        for cam in ("left", "right"):
            dn = truth["dn"][cam, i]
            data = (root / cam / f"{i:06d}.png").read_bytes()
            np.testing.assert_array_equal(_pypng(data)[0], dn)  # an independent reader: DN
            np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED),
                                          dn << 4)
            img = ds.image(cam, i)
            assert img.dtype == np.uint16
            np.testing.assert_array_equal(img, dn)  # exactly the DN


def test_old_layout_dataset_still_reads_dn(tmp_path, monkeypatch):
    root = tmp_path / "old"
    truth = _write_12bit(root, monkeypatch, encoder=_legacy_png)
    _make_legacy(root)
    ds = open_dataset(root)
    assert not ds.png_msb_aligned
    for i in range(N):
        for cam in ("left", "right"):
            np.testing.assert_array_equal(ds.image(cam, i), truth["dn"][cam, i])
    # read alone, an old file's sBIT does not match its samples: one clear line, not DN / 16
    with pytest.raises(DatasetError, match=r"000000\.png.*unshifted.*bsl-dataset/1.*open_dataset"):
        decode_png16(root / "left" / "000000.png")
    np.testing.assert_array_equal(decode_png16(root / "left" / "000000.png", msb_aligned=False),
                                  truth["dn"]["left", 0])


def test_old_layout_dataset_is_not_resumed_in_the_new_layout(tmp_path, monkeypatch):
    root = tmp_path / "old"
    _write_12bit(root, monkeypatch, encoder=_legacy_png)
    _make_legacy(root)
    header = {k: v for k, v in read_manifest(root).items() if k not in ("format", "files", "frames", "complete")}
    before = {p.name: sha256_file(p) for p in sorted(root.rglob("*")) if p.is_file()}
    with pytest.raises(DatasetError, match=r"bsl-dataset/1 dataset.*unshifted.*cannot be resumed.*another --out"):
        DatasetWriter(root, header)
    assert {p.name: sha256_file(p) for p in sorted(root.rglob("*")) if p.is_file()} == before  # untouched


def test_unknown_format_is_refused(tmp_path, monkeypatch):
    root = tmp_path / "ds"
    _write_12bit(root, monkeypatch)
    m = json.loads((root / "manifest.json").read_text())
    m["format"] = "bsl-dataset/9"
    (root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match=r"format 'bsl-dataset/9'; expected 'bsl-dataset/2'"):
        open_dataset(root)
