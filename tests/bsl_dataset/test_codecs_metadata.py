"""Metadata that travels with the image files: PNG sBIT (the sensor's bit depth), EXR header
attributes (units, frame, exposure), read back with independent readers (a chunk parser written
here, Pillow, OpenEXR)."""
from __future__ import annotations

import io
import struct
import zlib

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from bsl_dataset.codecs import (EXR_RADIANCE_UNITS, decode_png16, encode_exr, encode_png16, exr_attributes, read_exr,
                                read_exr_attributes)


def png_chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    """(type, payload) of every chunk, CRCs checked (PNG spec 5.3): independent of the encoder."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    out, i = [], 8
    while i < len(data):
        (n,) = struct.unpack(">I", data[i:i + 4])
        kind, payload = data[i + 4:i + 8], data[i + 8:i + 8 + n]
        (crc,) = struct.unpack(">I", data[i + 8 + n:i + 12 + n])
        assert crc == zlib.crc32(kind + payload) & 0xFFFFFFFF, kind
        out.append((kind, payload))
        i += 12 + n
    return out


def test_png_sbit_is_the_bit_depth_and_samples_are_msb_aligned(tmp_path):
    rng = np.random.default_rng(0)
    dn = rng.integers(0, 4096, size=(37, 53)).astype(np.uint16)
    data = encode_png16(dn, bit_depth=12)
    chunks = png_chunks(data)
    kinds = [k for k, _ in chunks]
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND"
    assert kinds.index(b"sBIT") < kinds.index(b"IDAT")  # the spec: before the image data
    assert dict(chunks)[b"sBIT"] == bytes([12])  # greyscale: one byte of significant bits
    ihdr = dict(chunks)[b"IHDR"]
    assert ihdr[8] == 16 and ihdr[9] == 0  # 16-bit greyscale
    with Image.open(io.BytesIO(data)) as im:  # Pillow decodes it (and checks the CRCs it reads), raw samples:
        np.testing.assert_array_equal(np.asarray(im).astype(np.uint16), dn << 4)  # MSB-aligned (PNG spec 12.5)
    (tmp_path / "a.png").write_bytes(data)
    np.testing.assert_array_equal(decode_png16(tmp_path / "a.png"), dn)
    assert b"sBIT" not in [k for k, _ in png_chunks(encode_png16(dn))]  # no bit depth given: no chunk


def test_png_bit_depth_checked():
    with pytest.raises(ValueError, match="does not fit"):
        encode_png16(np.full((2, 2), 4096, np.uint16), bit_depth=12)
    for bad in (0, 17, 12.0, True):
        with pytest.raises(ValueError, match="bit_depth"):
            encode_png16(np.zeros((2, 2), np.uint16), bit_depth=bad)


def test_exr_attributes_read_back_with_openexr(tmp_path):
    a = np.linspace(0, 1, 12, dtype=np.float32).reshape(3, 4)
    p = tmp_path / "r.exr"
    p.write_bytes(encode_exr(a, exr_attributes("R", 0.008, 2.8, 450.0)))
    with OpenEXR.File(str(p)) as f:
        h = f.header()
        assert h["units"] == EXR_RADIANCE_UNITS == "W m^-2 sr^-1"
        assert h["frame"].startswith("R (camera frame")
        assert h["expTime"] == pytest.approx(0.008, rel=1e-6)  # standard EXR attribute, float32
        assert h["aperture"] == pytest.approx(2.8, rel=1e-6)
        assert h["wavelength_nm"] == pytest.approx(450.0, rel=1e-6)
    np.testing.assert_array_equal(read_exr(p), a)
    attrs = read_exr_attributes(p)
    assert attrs["units"] == EXR_RADIANCE_UNITS and "channels" not in attrs
    for bad in ({"dataWindow": "x"}, {"bad key": 1.0}, {"u": float("nan")}, {"u": [1, 2]}):
        with pytest.raises(ValueError, match="attribute"):
            encode_exr(a, bad)


@pytest.mark.render
def test_rendered_dataset_carries_the_metadata(tmp_path):
    from renderer.render_dataset import render_dataset
    from tests.renderer.scenes_for_tests import plane_scene

    scene = plane_scene(1.0, water="clear", scale=0.125, spp=1, angles=(0.0,))
    scene = scene.model_copy(update={"render": scene.render.model_copy(update={"exr": True})})
    render_dataset(scene, tmp_path / "ds", progress=False)
    sensor = scene.rig.left.sensor
    for cam, frame in (("left", "L"), ("right", "R")):
        data = (tmp_path / "ds" / cam / "000000.png").read_bytes()
        assert dict(png_chunks(data))[b"sBIT"] == bytes([sensor.bit_depth])
        h = read_exr_attributes(tmp_path / "ds" / cam / "000000.exr")
        assert h["units"] == EXR_RADIANCE_UNITS and h["frame"].startswith(frame + " ")
        assert h["expTime"] == pytest.approx(getattr(scene.rig, cam).sensor.exposure_s, rel=1e-6)
        assert h["wavelength_nm"] == pytest.approx(scene.rig.laser.wavelength_nm, rel=1e-6)
