"""Issue 23 item 13 in the exports: the ROS bag's mono16 images are MSB-aligned like the
dataset's PNGs (``DN << (16 - bit_depth)``), the EuRoC images 8-bit full range (the top 8
bits); read back with independent readers (rosbags, pypng). A fake dataset of known 12-bit
DN (no rendering)."""
from __future__ import annotations

import functools

import numpy as np
import png  # pypng
import yaml

from bsl_dataset.codecs import encode_png16
from bsl_export.euroc import export_euroc
from bsl_export.rosbag import export_rosbag
from tests.bsl_dataset import fake_dataset
from tests.bsl_dataset.fake_dataset import N, write_fake_dataset
from tests.bsl_export.bag_reading import read_rosbags


def _dataset(tmp_path, monkeypatch):
    monkeypatch.setattr(fake_dataset, "encode_png16", functools.partial(encode_png16, bit_depth=12))
    root = tmp_path / "ds"
    truth = write_fake_dataset(root, exr=False, imu=False)
    return root, truth


def test_rosbag_mono16_is_msb_aligned(tmp_path, monkeypatch):
    root, truth = _dataset(tmp_path, monkeypatch)
    out = tmp_path / "bag"
    export_rosbag(root, out, progress=False)
    msgs = read_rosbags(out)
    for cam in ("left", "right"):
        assert len(msgs[f"/{cam}/image_raw"]) == N
        for k, (_, m) in enumerate(msgs[f"/{cam}/image_raw"]):
            assert m.encoding == "mono16" and not m.is_bigendian and m.step == 2 * m.width
            img = np.frombuffer(m.data.tobytes(), "<u2").reshape(m.height, m.width)
            dn = truth["dn"][cam, k]
            np.testing.assert_array_equal(img, dn << 4)  # 12-bit DN in the top 12 bits
            np.testing.assert_array_equal(img >> 4, dn)
            assert int(img.max()) > 4095  # full range, not the bottom 1/16
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["bsl.bit_depth_left"] == meta["custom_data"]["bsl.bit_depth_right"] == "12"


def test_euroc_images_are_the_top_8_bits(tmp_path, monkeypatch):
    root, truth = _dataset(tmp_path, monkeypatch)
    mav = export_euroc(root, tmp_path / "euroc", progress=False).path
    for k, cam in enumerate(("left", "right")):
        files = sorted((mav / f"cam{k}" / "data").glob("*.png"))
        assert len(files) == N
        for i, f in enumerate(files):
            w, h, rows, info = png.Reader(bytes=f.read_bytes()).asDirect()
            img = np.array([list(r) for r in rows], np.int64).reshape(h, w)
            assert info["bitdepth"] == 8
            np.testing.assert_array_equal(img, truth["dn"][cam, i] >> 4)  # 8-bit, full 0..255 range
            assert img.max() == 255
