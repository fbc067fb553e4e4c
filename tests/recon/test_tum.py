import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from recon.tum import DEFAULT_EPOCH_NS, TumError, read_tum, tum_text, write_tum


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
    """evo (an independent reader) sees the same positions and orientations, at epoch-based seconds
    (DEFAULT_EPOCH_NS + t: the exports' clock; 1.7e9 s in a float64 resolves 2.4e-7 s)."""
    file_interface = pytest.importorskip("evo.tools.file_interface")
    t, T = _poses(20, seed=3)
    write_tum(tmp_path / "a.tum", t, T)
    traj = file_interface.read_tum_trajectory_file(str(tmp_path / "a.tum"))
    np.testing.assert_allclose(traj.timestamps - DEFAULT_EPOCH_NS / 1e9, t, atol=1e-6)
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


def test_clock_line_round_trip_exact(tmp_path):
    """Epoch-based stamps are written exactly to the ns and read back on the camera clock; a file
    without the clock line (someone else's) is read as written; epoch_ns=None writes t as given."""
    t = np.array([0.0, 0.0025, 0.01, 12.345678901])
    T = np.tile(np.eye(4), (4, 1, 1))
    text = tum_text(t, T, epoch_ns=1_403_636_579_000_000_001)
    assert text.splitlines()[1].endswith("epoch_ns 1403636579000000001")
    assert text.splitlines()[2].startswith("1403636579.000000001 ")
    assert text.splitlines()[5].startswith("1403636591.345678902 ")
    (tmp_path / "a.tum").write_text(text)
    t2, _ = read_tum(tmp_path / "a.tum")
    np.testing.assert_array_equal(t2, [0.0, 0.0025, 0.01, 12.345678901])
    (tmp_path / "b.tum").write_text("\n".join(text.splitlines()[:1] + text.splitlines()[2:]) + "\n")
    t3, _ = read_tum(tmp_path / "b.tum")
    assert t3[0] == pytest.approx(1403636579.0)
    assert tum_text(t, T, epoch_ns=None).splitlines()[1].startswith("0.000000000 ")


def test_epoch_stamped_times_are_not_shifted_again(tmp_path):
    """Times read from someone else's epoch-stamped TUM file (no clock line) are written back as they
    are (bsl eval trajectory rewrites its inputs as *_aligned.tum): not 1.7e9 s later."""
    (tmp_path / "theirs.tum").write_text("1403636580.5 0 0 0 0 0 0 1\n1403636580.55 0 0 0 0 0 0 1\n")
    t, T = read_tum(tmp_path / "theirs.tum")
    write_tum(tmp_path / "ours.tum", t, T)
    t2, _ = read_tum(tmp_path / "ours.tum")
    np.testing.assert_array_equal(t2, t)
    assert "clock" not in (tmp_path / "ours.tum").read_text()
