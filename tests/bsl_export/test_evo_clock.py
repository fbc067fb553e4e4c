"""One clock and one body across the trajectory files we write (issue 23, item 14), checked with evo's
own Python API, as ``evo_ape euroc mav0/state_groundtruth_estimate0/data.csv run.tum`` runs it: the
exported EuRoC ground truth and a TUM file of the same run (the dataset's ``poses_gt.tum``, or one
written by :func:`recon.tum.write_tum` as ``bsl map`` writes ``trajectories/<estimator>.tum``) match
at every pose with no ``--t_offset``, and with the TUM file as the truth the APE is below 1e-6 m and
1e-6 rad. Before: TUM seconds from 0 against EuRoC epoch ns (no pose matched), and the ground truth
in the IMU (a 7.9 cm lever arm from L)."""
from __future__ import annotations

import numpy as np
import pytest

from bsl_export.euroc import export_euroc
from recon.tum import read_tum, write_tum


def _evo_ape(gt_csv, tum):
    """(matched poses, TUM poses, max translation APE m, max rotation APE rad) as evo computes them."""
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_euroc_csv_trajectory(str(gt_csv))
    est = file_interface.read_tum_trajectory_file(str(tum))
    n_est = est.num_poses
    ref, est = sync.associate_trajectories(ref, est)  # evo's defaults: nearest stamp within 10 ms, no offset
    out = []
    for rel in (metrics.PoseRelation.translation_part, metrics.PoseRelation.rotation_angle_rad):
        ape = metrics.APE(rel)
        ape.process_data((ref, est))
        out.append(ape.get_statistic(metrics.StatisticsType.max))
    return est.num_poses, n_est, out[0], out[1]


def _check(ds_root, out, epoch_ns=None):
    kw = {} if epoch_ns is None else {"epoch_ns": epoch_ns}
    export_euroc(ds_root, out, progress=False, **kw)
    gt = out / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    t, T = read_tum(ds_root / "poses_gt.tum")
    written = write_tum(out / "fusion.tum", t, T, **({} if epoch_ns is None else {"epoch_ns": epoch_ns}))
    for tum in (ds_root / "poses_gt.tum", written):
        matched, n, ape_m, ape_rad = _evo_ape(gt, tum)
        assert matched == n == len(t)
        assert ape_m < 1e-6 and ape_rad < 1e-6


def test_euroc_gt_and_tum_share_clock_and_body_static(tmp_path):
    """A static rig with an IMU (the fake dataset: 3 frames, poses at the camera times)."""
    from tests.bsl_dataset.fake_dataset import write_fake_dataset

    write_fake_dataset(tmp_path / "ds", exr=False, imu=True)
    _check(tmp_path / "ds", tmp_path / "out")


@pytest.mark.render
def test_euroc_gt_and_tum_share_clock_and_body_moving(moving_dataset, tmp_path):
    """The moving rig (ground truth rebuilt from the scene's motion at the IMU and camera times)."""
    _check(moving_dataset, tmp_path / "out")


def test_mismatched_epoch_is_what_breaks_it(tmp_path):
    """The one rule a user keeps: the same --epoch-ns for the export and the TUM files (the default
    for both). With another epoch for the TUM file evo matches nothing."""
    from evo.core.sync import SyncException

    from tests.bsl_dataset.fake_dataset import write_fake_dataset

    write_fake_dataset(tmp_path / "ds", exr=False, imu=True)
    export_euroc(tmp_path / "ds", tmp_path / "out", progress=False)
    t, T = read_tum(tmp_path / "ds" / "poses_gt.tum")
    write_tum(tmp_path / "other.tum", t, T, epoch_ns=1_403_636_579_000_000_000)
    with pytest.raises(SyncException):
        _evo_ape(tmp_path / "out" / "mav0" / "state_groundtruth_estimate0" / "data.csv", tmp_path / "other.tum")
