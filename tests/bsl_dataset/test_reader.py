"""The dataset reader (bsl_dataset.reader): frames, radiance, streams, and
every file checked against the manifest (cameras.json included).

The datasets here are written with the dataset writer from known arrays (no
rendering), so every value read back has a known truth."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bsl_dataset.errors import DatasetError
from bsl_dataset.reader import open_dataset
from tests.bsl_dataset.fake_dataset import N, write_fake_dataset as _write


def test_frames_images_radiance_truth(tmp_path):
    truth = _write(tmp_path / "ds")
    ds = open_dataset(tmp_path / "ds")
    assert len(ds) == N and [f.index for f in ds] == [0, 1, 2]
    assert ds[-1].index == 2 and ds[1].index == 1
    with pytest.raises(IndexError, match="out of range"):
        ds[N]
    for f in ds:
        for cam in ("left", "right"):
            np.testing.assert_array_equal(getattr(f, cam), truth["dn"][cam, f.index])
            rad = getattr(f, f"{cam}_radiance")
            assert rad.dtype == np.float32
            np.testing.assert_array_equal(rad, truth["rad"][cam, f.index])
        np.testing.assert_array_equal(f.T_W_L, truth["T"][f.index])
        assert f.time_s == pytest.approx(truth["t"][f.index], abs=1e-12)
        assert f.truth["time_s"] == pytest.approx(truth["t"][f.index], abs=1e-12)
    t, T = ds.poses_gt()
    np.testing.assert_allclose(T, truth["T"], atol=1e-9)
    imu = ds.imu()
    np.testing.assert_allclose(imu.t_s, truth["imu"].t_s, atol=1e-9)
    np.testing.assert_allclose(imu.gyro_rad_s, truth["imu"].gyro_rad_s, rtol=1e-15)
    assert ds.dvl() is None and ds.pressure() is None  # not in this dataset
    np.testing.assert_allclose(ds.T_L_I, ds.scene.rig.T_L_I.as_matrix())
    assert ds.rig.left.width == 160 and ds.bit_depth("left") == 12


def test_dvl_and_pressure_streams(tmp_path):
    truth = _write(tmp_path / "ds", dvl=True)
    ds = open_dataset(tmp_path / "ds")
    dvl, pr = ds.dvl(), ds.pressure()
    np.testing.assert_array_equal(dvl.valid, truth["dvl"].valid)
    ok = truth["dvl"].valid
    np.testing.assert_allclose(dvl.velocity_D_m_s[ok], truth["dvl"].velocity_D_m_s[ok], rtol=1e-15)
    assert np.isnan(dvl.velocity_D_m_s[~ok]).all()
    np.testing.assert_allclose(pr.pressure_pa, truth["pressure"].pressure_pa, rtol=1e-15)


def test_no_exr_is_a_clear_error(tmp_path):
    _write(tmp_path / "ds", exr=False, imu=False)
    ds = open_dataset(tmp_path / "ds")
    assert ds.imu() is None
    with pytest.raises(DatasetError, match=r"000001\.exr.*render\.exr"):
        ds[1].left_radiance


def test_cameras_json_is_checked(tmp_path):
    """Issue 10 point 9: an edited fx used to be read silently, a truncated file gave a JSONDecodeError."""
    _write(tmp_path / "ds", imu=False)
    path = tmp_path / "ds" / "cameras.json"
    good = path.read_text()
    d = json.loads(good)
    d["left"]["K"][0][0] *= 1.01
    path.write_text(json.dumps(d, indent=1))
    with pytest.raises(DatasetError, match=r"cameras\.json: corrupt or edited"):
        open_dataset(tmp_path / "ds")
    path.write_text(good[: len(good) // 2])
    with pytest.raises(DatasetError, match=r"cameras\.json: corrupt or edited"):
        open_dataset(tmp_path / "ds")
    # even with the manifest's sha256 made to match, a truncated file is one clear error, not a traceback
    m = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    import hashlib

    m["files"]["cameras.json"] = hashlib.sha256(path.read_bytes()).hexdigest()
    (tmp_path / "ds" / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match=r"cameras\.json: not a valid cameras file"):
        open_dataset(tmp_path / "ds")


def test_edited_stream_and_image_are_errors(tmp_path):
    _write(tmp_path / "ds")
    ds = open_dataset(tmp_path / "ds")
    imu = tmp_path / "ds" / "imu.csv"
    imu.write_text(imu.read_text().replace("0.002500000", "0.002600000", 1))
    with pytest.raises(DatasetError, match=r"imu\.csv: corrupt or edited"):
        ds.imu()
    (tmp_path / "ds" / "right" / "000002.png").write_bytes(b"\x89PNG")
    with pytest.raises(DatasetError, match=r"right/000002\.png: corrupt"):
        ds[2].right
