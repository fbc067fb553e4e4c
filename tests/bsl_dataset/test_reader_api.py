"""Issue 23 item 17: the Dataset API as docs/dataset.md describes it: ``bit_depth`` /
``black_level`` attributes (the older call form still works), a clear error for point maps a
dataset does not have, the target's name beside its index in the truth, and the docs naming
every file and field the reader gives."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from bsl_dataset.codecs import encode_npz, encode_png16
from bsl_dataset.errors import DatasetError
from bsl_dataset.manifest import read_manifest
from bsl_dataset.reader import CameraValues, SameForBothCameras, cameras_json, open_dataset
from bsl_dataset.writer import DatasetWriter
from recon.rig import rig_from_spec
from recon.tum import tum_text
from scenes.loader import scene_from_dict
from tests.bsl_dataset.fake_dataset import write_fake_dataset
from tests.renderer.scenes_for_tests import plane_scene

DOCS = Path(__file__).resolve().parents[2] / "docs" / "dataset.md"


def _with_scene(ds, change):
    """``ds`` read with its scene changed by ``change(raw scene dict)`` (what the reader consults)."""
    raw = ds.scene.model_dump(mode="json")
    change(raw)
    return dataclasses.replace(ds, scene=scene_from_dict(raw))


def _one_frame(root: Path, change=None, truth: dict | None = None) -> Path:
    """A one-frame 160x128 dataset of the plane scene changed by ``change(raw)``, frame 0's truth ``truth``."""
    raw = plane_scene(scale=0.125, angles=(0.0,)).model_dump(mode="json")
    if change:
        change(raw)
    s = scene_from_dict(raw)
    rig = rig_from_spec(s.rig, 0.125)
    with DatasetWriter(root, {"scene": s.model_dump(mode="json"), "seed": 0}) as w:
        w.write_static({"cameras.json": json.dumps(cameras_json(rig)).encode(),
                        "poses_gt.tum": tum_text(s.sequence.times_s(), np.eye(4)[None]).encode()})
        dn = np.full((rig.left.height, rig.left.width), 100, np.uint16)
        w.write_frame(0, {"left/000000.png": encode_png16(dn, 12), "right/000000.png": encode_png16(dn, 12),
                          "gt/000000.npz": encode_npz(**(truth or {}), time_s=np.array(0.0))})
        w.finish()
    return root


def test_bit_depth_and_black_level_are_attributes(tmp_path):
    write_fake_dataset(tmp_path / "ds", exr=False, imu=False)
    ds = open_dataset(tmp_path / "ds")
    sensor = ds.scene.rig.left.sensor
    assert isinstance(ds.bit_depth, SameForBothCameras)
    assert ds.bit_depth == 12 and int(ds.bit_depth) == 12 and ds.bit_depth + 0 == 12 and repr(ds.bit_depth) == "12"
    assert ds.bit_depth["left"] == ds.bit_depth["right"] == 12
    assert ds.black_level == sensor.black_level_dn and ds.black_level["right"] == sensor.black_level_dn
    assert ds.bit_depth("left") == 12 and ds.black_level("right") == sensor.black_level_dn  # the older form
    with pytest.raises(DatasetError, match="no camera 'middle' in a dataset; the cameras are left, right"):
        ds.bit_depth["middle"]
    with pytest.raises(DatasetError, match="no camera 'middle'"):
        ds.image("middle", 0)
    # cameras that differ: a dict per camera, callable as before
    mixed = _with_scene(ds, lambda r: r["rig"]["right"]["sensor"].update(bit_depth=10, black_level_dn=16))
    assert isinstance(mixed.bit_depth, CameraValues)
    assert mixed.bit_depth == {"left": 12, "right": 10} and mixed.bit_depth("right") == 10
    assert mixed.black_level == {"left": sensor.black_level_dn, "right": 16}
    with pytest.raises(DatasetError, match=r"the cameras differ \(left 12, right 10\)"):
        int(mixed.bit_depth)
    with pytest.raises(DatasetError, match="no camera 'x'"):
        mixed.bit_depth("x")


def test_pointmap_of_a_dataset_without_one_says_why(tmp_path):
    root = _one_frame(tmp_path / "static")
    ds = open_dataset(root)
    with pytest.raises(DatasetError, match=r"pointmap_left\.npy: this dataset has no point maps \(they are written "
                                           r"only when the rig and every target are static\): use each frame's truth"):
        ds.pointmap("left")
    moving = _with_scene(ds, lambda r: r.update(
        motion={"straight": {"displacement_m": [0.02, 0.0, 0.0], "duration_s": 0.04}}))
    with pytest.raises(DatasetError, match=r"no point maps \(its rig moves; .*points_L"):
        moving.pointmap("right")
    with pytest.raises(DatasetError, match="no camera 'centre'"):
        ds.pointmap("centre")
    # a static board-less dataset that has them: the array as written
    pm = np.arange(128 * 160 * 3, dtype=np.float32).reshape(128, 160, 3)
    header = {k: v for k, v in read_manifest(root).items() if k not in ("format", "files", "frames", "complete")}
    import io

    buf = io.BytesIO()
    np.save(buf, pm)
    with DatasetWriter(root, header) as w:
        w.write_static({"gt/pointmap_left.npy": buf.getvalue()})
        w.finish()
    np.testing.assert_array_equal(open_dataset(root).pointmap("left"), pm)


def test_truth_names_the_target_beside_its_index(tmp_path):
    def two_targets(raw):
        second = json.loads(json.dumps(raw["targets"][0]))
        second["name"] = None
        second["pose"]["position_m"][2] = 2.0
        raw["targets"].append(second)

    target = np.array([0, 1, 1, 0, 0], np.int64)
    root = _one_frame(tmp_path / "ds", two_targets, {"points_L": np.zeros((5, 3)), "target": target})
    ds = open_dataset(root)
    assert ds.target_names == ("wall", "targets.1")
    gt = ds[0].truth
    np.testing.assert_array_equal(gt["target"], target)  # the index, as before
    assert gt["target_name"].tolist() == ["wall", "targets.1", "targets.1", "wall", "wall"]
    assert "target_name" not in open_dataset(_one_frame(tmp_path / "nolaser")).truth(0)  # laser off: no stripe


def test_docs_describe_every_file_and_field(tmp_path):
    text = DOCS.read_text()
    for name in ("manifest.json", ".manifest.journal", "scene.yaml", "cameras.json", "poses_gt.tum", "imu.csv",
                 "dvl.csv", "dvl_dr.tum", "pressure.csv", "gt/pointmap_left.npy", "gt/NNNNNN.npz", "log/NNNNNN.json",
                 "left/NNNNNN.png", "left/NNNNNN.exr", "sBIT", "DN << (16 - bit_depth)", "bsl-dataset/1",
                 "bsl-dataset/2"):
        assert name in text, name
    from recon.navdata import DVL_COLUMNS, IMU_COLUMNS, PRESSURE_COLUMNS

    for col in IMU_COLUMNS + DVL_COLUMNS + PRESSURE_COLUMNS:  # every stream column
        assert f"`{col}`" in text, col
    for field in ("gyro_rad_s", "accel_m_s2", "velocity_D_m_s", "valid", "pressure_pa", "T_D0_D"):
        assert f"`{field}`" in text, field
    for key in ("points_L", "uv_left", "uv_right", "fan_angle", "target", "target_name", "T_L_sheet", "sheet_plane",
                "T_L_B", "corner_ids", "corners_L", "corners_uv_left", "corners_uv_right", "T_W_L",
                "mirror_angle_rad", "time_s"):  # every truth key (renderer.render_dataset.frame_truth)
        assert f"`{key}`" in text, key
    for attr in ("ds.bit_depth", "ds.black_level", "ds.pointmap", "ds.target_names", "ds.png_msb_aligned"):
        assert attr in text, attr
