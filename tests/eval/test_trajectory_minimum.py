"""``bsl eval trajectory`` scores only what can be scored: at least MIN_MATCHED_POSES (10) matched
poses, and an estimate and a truth on one time base (an estimate in ns against a truth in s is
refused, naming both magnitudes), never an RMSE of 0.0000 from one pose."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bsl.cli import main
from eval.trajectory import TrajectoryEvalError, evaluate_tum_files
from tests.cli_lines import one_error_line as _one_line


def write_tum(path, t, T):
    """A plain TUM file (``t tx ty tz qx qy qz qw``, the times as given, no clock line)."""
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    rows = [f"{float(ti)!r} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {a:.12f} {b:.12f} {c:.12f} {d:.12f}"
            for ti, p, (a, b, c, d) in zip(np.asarray(t, float), T[:, :3, 3], q)]
    path.write_text("\n".join(rows) + "\n")
    return path


def _poses(t):
    t = np.asarray(t, float)
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, 3] = np.column_stack([0.1 * t, 0.3 * np.sin(0.3 * t), 0.02 * t])
    T[:, :3, :3] = Rotation.from_rotvec(np.column_stack([0.05 * np.sin(t), 0 * t, 0.1 * t])).as_matrix()
    return T


def _off(T, dx=0.01):
    T = T.copy()
    T[:, 0, 3] += dx
    return T


def test_minimum_is_ten():
    from eval.trajectory import MIN_MATCHED_POSES

    assert MIN_MATCHED_POSES == 10


def test_one_line_files_are_refused(tmp_path, capsys):
    """One pose each at the same time: the old code printed RMSE 0.0000 from that one pose, exit 0."""
    est = write_tum(tmp_path / "est.tum", [0.0], _poses([0.0]))
    gt = write_tum(tmp_path / "gt.tum", [0.0], _poses([0.0]))
    assert main(["eval", "trajectory", str(est), str(gt), "--out", str(tmp_path / "out")]) == 1
    line = _one_line(capsys)
    assert "only 1 of 1 estimated poses match the truth" in line and "at least 10" in line, line
    assert not (tmp_path / "out").exists()


def test_estimate_in_ns_against_truth_in_s(tmp_path, capsys):
    """Estimate stamped in ns from the start (0, 1e8, ...), truth in s (0, 0.1, ...): only the t = 0
    pose overlapped, and the old code scored it (RMSE 0 from 1 pose). Now: 9 orders of magnitude."""
    t = np.arange(50) * 0.1
    est = write_tum(tmp_path / "est.tum", t * 1e9, _poses(t))
    gt = write_tum(tmp_path / "gt.tum", t, _poses(t))
    assert main(["eval", "trajectory", str(est), str(gt)]) == 1
    line = _one_line(capsys)
    assert "estimate timestamps are ~1e9, truth ~1e0" in line and "differ by 9 orders of magnitude (ns vs s?)" in line


def test_epoch_ns_against_seconds_from_the_start(tmp_path, capsys):
    t = np.arange(0.0, 200.0, 1.0)
    est = write_tum(tmp_path / "est.tum", 1.7e18 + t * 1e9, _poses(t))
    gt = write_tum(tmp_path / "gt.tum", t, _poses(t))
    assert main(["eval", "trajectory", str(est), str(gt)]) == 1
    line = _one_line(capsys)
    assert "estimate timestamps are ~1e18, truth ~1e2: the time bases differ by 16 orders of magnitude (ns vs s?)" \
        in line, line


def test_nine_matched_poses_refused_ten_scored(tmp_path, capsys):
    tg = np.arange(0.0, 10.0, 0.01)
    gt = write_tum(tmp_path / "gt.tum", tg, _poses(tg))
    for n, rc in ((9, 1), (10, 0)):
        te = np.arange(n) * 0.5
        est = write_tum(tmp_path / f"est{n}.tum", te, _off(_poses(te)))
        assert main(["eval", "trajectory", str(est), str(gt)]) == rc
        if rc:
            line = _one_line(capsys)
            assert "only 9 of 9 estimated poses match" in line and "(--min-poses)" in line
        else:
            out = capsys.readouterr().out
            assert "0.0100" in out  # the 10 mm X offset, scored from 10 poses
    # and fewer only when asked for
    te = np.arange(5) * 0.5
    est = write_tum(tmp_path / "est5.tum", te, _off(_poses(te)))
    assert main(["eval", "trajectory", str(est), str(gt), "--min-poses", "5"]) == 0
    e = evaluate_tum_files(est, gt, min_poses=5)
    assert e.n == 5 and abs(e.rmse_xyz_m[0] - 0.01) < 1e-8


def test_poses_outside_the_truth_do_not_count(tmp_path):
    """20 estimated poses of which 8 are inside the truth's span: 8 matched, refused."""
    tg = np.arange(0.0, 0.75, 0.01)
    gt = write_tum(tmp_path / "gt.tum", tg, _poses(tg))
    te = np.arange(20) * 0.1
    est = write_tum(tmp_path / "est.tum", te, _poses(te))
    with pytest.raises(TrajectoryEvalError, match="only 8 of 20 estimated poses match"):
        evaluate_tum_files(est, gt)


def test_a_short_estimate_inside_a_long_truth_is_one_time_base():
    """0-0.1 s inside 0-200 s: magnitudes 3 orders apart, but nested: not a units problem."""
    from eval.trajectory import check_time_bases

    check_time_bases(np.linspace(0.0, 0.1, 11), np.linspace(0.0, 200.0, 2001))
    check_time_bases(1.7e9 + np.arange(20.0), 1.7e9 + np.arange(-5.0, 30.0))  # both since the epoch
    with pytest.raises(TrajectoryEvalError, match=r"~1e5, truth ~1e2: the time bases differ by 3 orders .*ms vs s"):
        check_time_bases(np.arange(0.0, 2e5, 100.0), np.arange(0.0, 200.0, 0.1))
