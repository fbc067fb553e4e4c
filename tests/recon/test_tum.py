import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from recon.tum import TumError, read_tum, write_tum


def _poses(n, seed=0):
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return np.arange(n) * 0.025, T


def test_round_trip(tmp_path):
    t, T = _poses(50)
    write_tum(tmp_path / "a.tum", t, T)
    t2, T2 = read_tum(tmp_path / "a.tum")
    np.testing.assert_allclose(t2, t, atol=1e-9)
    np.testing.assert_allclose(T2, T, atol=5e-9)


def test_evo_reads_our_files(tmp_path):
    """evo (an independent reader) sees the same positions and orientations."""
    file_interface = pytest.importorskip("evo.tools.file_interface")
    t, T = _poses(20, seed=3)
    write_tum(tmp_path / "a.tum", t, T)
    traj = file_interface.read_tum_trajectory_file(str(tmp_path / "a.tum"))
    np.testing.assert_allclose(traj.timestamps, t, atol=1e-9)
    np.testing.assert_allclose(np.array(traj.poses_se3), T, atol=5e-9)


def test_bad_files(tmp_path):
    p = tmp_path / "bad.tum"
    p.write_text("0 1 2 3 0 0 0\n")
    with pytest.raises(TumError, match=r"bad.tum:1: expected 8 values"):
        read_tum(p)
    p.write_text("0 1 2 3 0 0 0 1\n0 1 2 3 0 0 0 1\n")
    with pytest.raises(TumError, match="increase"):
        read_tum(p)
    p.write_text("0 1 2 3 0 0 0 0\n")
    with pytest.raises(TumError, match="zero quaternion"):
        read_tum(p)
    with pytest.raises(TumError, match="cannot read"):
        read_tum(tmp_path / "missing.tum")
