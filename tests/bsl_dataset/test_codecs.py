"""The dataset codecs: 16-bit PNG, float EXR and npz round trips, their errors."""

import io

import numpy as np
import pytest

from bsl_dataset.codecs import decode_png16, encode_exr, encode_npz, encode_png16, read_exr
from bsl_dataset.errors import DatasetError


def test_png16_round_trip(tmp_path):
    dn = np.random.default_rng(0).integers(0, 65536, size=(31, 47), dtype=np.uint16)
    data = encode_png16(dn)
    assert data == encode_png16(dn)
    (tmp_path / "x.png").write_bytes(data)
    out = decode_png16(tmp_path / "x.png")
    assert out.dtype == np.uint16 and out.shape == (31, 47)
    np.testing.assert_array_equal(out, dn)


def test_png16_errors(tmp_path):
    with pytest.raises(DatasetError, match="missing.png"):
        decode_png16(tmp_path / "missing.png")
    (tmp_path / "bad.png").write_bytes(b"not a png at all")
    with pytest.raises(DatasetError, match="bad.png"):
        decode_png16(tmp_path / "bad.png")
    import cv2
    ok, buf = cv2.imencode(".png", np.zeros((3, 3), np.uint8))
    (tmp_path / "eight.png").write_bytes(buf.tobytes())
    with pytest.raises(DatasetError, match="eight.png.*16-bit"):
        decode_png16(tmp_path / "eight.png")
    with pytest.raises(ValueError):
        encode_png16(np.zeros((3, 3), np.float32))


def test_exr_round_trip_exact(tmp_path):
    rng = np.random.default_rng(1)
    a = (rng.standard_normal((23, 17)) * 10.0 ** rng.uniform(-30, 30, (23, 17))).astype(np.float32)
    a[0, 0], a[0, 1] = np.float32(1e-45), np.float32(3.4e38)  # denormal, near max
    data = encode_exr(a)
    (tmp_path / "r.exr").write_bytes(data)
    out = read_exr(tmp_path / "r.exr")
    assert out.dtype == np.float32 and out.shape == (23, 17)
    assert out.tobytes() == a.tobytes()
    assert encode_exr(a) == data  # deterministic bytes
    with pytest.raises(DatasetError, match="nope.exr"):
        read_exr(tmp_path / "nope.exr")
    (tmp_path / "bad.exr").write_bytes(b"garbage")
    with pytest.raises(DatasetError, match="bad.exr"):
        read_exr(tmp_path / "bad.exr")


def test_npz_round_trip_and_deterministic():
    a, b = np.arange(12.0).reshape(3, 4), np.array([1, 2, 3], np.int32)
    data = encode_npz(points=a, ids=b)
    assert data == encode_npz(points=a, ids=b)
    with np.load(io.BytesIO(data)) as z:
        np.testing.assert_array_equal(z["points"], a)
        np.testing.assert_array_equal(z["ids"], b)
