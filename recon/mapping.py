"""Mobile mapping: place a scan sequence in W with a pose estimator (paper Sec. IV-B).

A :class:`renderer.sequence.ScanSequence` (or anything with its attributes:
scans in L plus the navigation streams) -> :func:`recon.fusion.fuse` in one
of its modes -> each scan placed by the estimate at its time -> a map in W.

Estimators (:data:`ESTIMATORS`):

- ``fusion``, ``fusion_no_pressure``, ``imu_only``: :mod:`recon.fusion` modes,
  every scan placed by the causal estimate at its time;
- ``dead_reckoning``: low-rate DVL dead reckoning, every scan placed by the
  last DR pose (Palomer et al., the paper's ref. [18]: motion distortion);
- ``dead_reckoning_sparse``: only the scan nearest each DR report is kept,
  placed by that report's pose (refs. [19], [20]: a sparse map; the scan is up
  to half a scan period from the report, so it is off by that much motion);
- ``truth``: the true poses (the ideal map, for reference).

The estimators start from the true initial pose and velocity (W is the frame
of the first scan's true pose), with zero bias estimates.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bsl_base.errors import BslError
from recon.fusion import FusionConfig, InitialState, NavExtrinsics, fuse
from recon.navdata import WATER_DENSITY_KG_M3
from recon.se3 import check_transform, transform_points
from recon.trajectory import Trajectory
from scenes.schema import SceneSpec

__all__ = ["ESTIMATORS", "MappingError", "MobileMap", "fusion_config", "map_sequence", "nav_extrinsics"]

ESTIMATORS = ("fusion", "fusion_no_pressure", "imu_only", "dead_reckoning", "dead_reckoning_sparse", "truth")


class MappingError(BslError):
    """Mapping asked for with missing data or an unknown estimator."""


@dataclass(frozen=True, eq=False)
class MobileMap:
    """A scan sequence placed in W by one estimator.

    Attributes
    ----------
    estimator : one of :data:`ESTIMATORS`.
    times_s : (K,) times of the scans used, s.
    T_W_L : (K, 4, 4) estimated pose of each scan used.
    T_W_L_true : (K, 4, 4) its true pose.
    points_W : (N, 3) all points of the scans used, placed by ``T_W_L``, m.
    scan_index : (K,) index of each used scan in the sequence.
    """

    estimator: str
    times_s: np.ndarray
    T_W_L: np.ndarray
    T_W_L_true: np.ndarray
    points_W: np.ndarray
    scan_index: np.ndarray

    @property
    def n_scans(self) -> int:
        return int(self.times_s.size)


def fusion_config(scene: SceneSpec, mode: str) -> FusionConfig:
    """The estimator settings that match the scene's water and surface (noise: the simulator's defaults)."""
    nav = scene.navigation
    return FusionConfig(mode=mode, density_kg_m3=WATER_DENSITY_KG_M3[nav.water], surface_z_m=nav.surface_z_m)


def nav_extrinsics(scene: SceneSpec, T_L_D=None, T_L_I=None) -> NavExtrinsics:
    """Extrinsics the estimator assumes: the rig's (true) ones unless given (e.g. calibrated or measured)."""
    rig = scene.rig
    if T_L_I is None:
        if rig.T_L_I is None:
            raise MappingError("the rig has no IMU (rig.T_L_I)")
        T_L_I = rig.T_L_I.as_matrix()
    if T_L_D is None and rig.T_L_D is not None:
        T_L_D = rig.T_L_D.as_matrix()
    return NavExtrinsics(T_L_I=check_transform(T_L_I, "T_L_I"),
                         T_L_D=None if T_L_D is None else check_transform(T_L_D, "T_L_D"),
                         T_L_P=rig.pressure_sensor_pose())


def _place(seq, idx: np.ndarray, T_W_L: np.ndarray) -> np.ndarray:
    parts = [transform_points(T, seq.scans[k].points_L) for k, T in zip(idx, T_W_L) if len(seq.scans[k])]
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def map_sequence(seq, scene: SceneSpec, trajectory: Trajectory, estimator: str = "fusion",
                 T_L_D=None, T_L_I=None) -> MobileMap:
    """Place the scans of ``seq`` in W with ``estimator``.

    Parameters
    ----------
    seq : renderer.sequence.ScanSequence (or an object with its attributes)
        Scans in L (``seq.scans``) at ``seq.times_s`` with their true poses
        ``seq.T_W_L`` and navigation streams (``seq.nav``).
    scene : scenes.schema.SceneSpec
        The scene the sequence comes from (rig extrinsics, water, surface).
    trajectory : recon.trajectory.Trajectory
        The true motion: only its state at the first scan (the estimators' start) is used.
    estimator : one of :data:`ESTIMATORS`.
    T_L_D, T_L_I : (4, 4), optional
        Extrinsics the estimator assumes (default: the rig's true ones).

    Returns
    -------
    MobileMap
    """
    if estimator not in ESTIMATORS:
        raise MappingError(f"estimator {estimator!r}: expected one of {', '.join(ESTIMATORS)}")
    t = np.asarray(seq.times_s, float)
    if t.size == 0:
        raise MappingError("the sequence has no scans")
    all_idx = np.arange(t.size)
    if estimator == "truth":
        T = np.asarray(seq.T_W_L)
        return MobileMap(estimator, t, T, T, _place(seq, all_idx, T), all_idx)
    if seq.nav is None:
        raise MappingError("the sequence has no navigation streams (a scene with 'motion' is needed)")
    mode = "dead_reckoning" if estimator.startswith("dead_reckoning") else estimator
    state = trajectory.state(t[0])
    initial = InitialState(t_s=float(t[0]), T_W_L=state.T_W_L[0], velocity_W_m_s=state.v_W[0])
    ext, config = nav_extrinsics(scene, T_L_D, T_L_I), fusion_config(scene, mode)
    if estimator == "dead_reckoning_sparse":
        reports = seq.nav.dvl.t_s[seq.nav.dvl.valid]
        reports = reports[(reports >= t[0]) & (reports <= t[-1])]
        j = np.clip(np.searchsorted(t, reports), 1, t.size - 1)
        near = np.where(reports - t[j - 1] < t[j] - reports, j - 1, j)  # the scan nearest each report
        idx, first = np.unique(near, return_index=True)
        T_est = np.asarray(fuse(seq.nav, ext, initial, reports[first], config).T_W_L)  # each report's own pose
        return MobileMap(estimator, t[idx], T_est, np.asarray(seq.T_W_L)[idx], _place(seq, idx, T_est), idx)
    T_est = np.asarray(fuse(seq.nav, ext, initial, t, config).T_W_L)
    return MobileMap(estimator, t, T_est, np.asarray(seq.T_W_L), _place(seq, all_idx, T_est), all_idx)
