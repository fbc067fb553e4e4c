"""Camera-DVL calibration of a moving-rig dataset on disk (``bsl calibrate dvl``).

The rig hovers and scans (a stop-and-go motion): each hold gives one local
map without motion distortion; GICP between the maps of consecutive holds
gives the BSL motions ``A_i``, the DVL dead reckoning the matched motions
``B_i``, and :func:`calib.dvl.calibrate_camera_dvl` estimates ``T_L_D`` (and the
DVL scale error, and on request the DVL clock offset) with its covariance
(paper Sec. III-B, Eq. 1-4).

What the folder holds (any of our layouts, or a user's own files in them; the layout is
:mod:`bsl_dataset.moving_rig`, docs/dataset.md "Moving-rig folders"):

- ``dvl_dr.tum`` (``T_D0_D``, the DVL's own dead reckoning; in the folder or
  its ``nav/``: a rendered dataset or ``bsl map`` output);
- ``dvl.csv`` (DVL velocities in D), used to find the holds: runs of valid
  reports slower than :data:`HOLD_MAX_SPEED_M_S` lasting at least
  :data:`HOLD_MIN_S`; or the holds of the scene's ``stop_and_go`` motion;
- scans: ``scans/*.ply`` (one scan per file, points in L, the capture time in
  the ``comment time_s:`` line written by :func:`recon.scan.write_ply`): what
  ``bsl map --save-scans`` and ``bsl reconstruct`` write; another folder with
  ``scans_dir``;
- ``scene.yaml`` (optional): its rig's ``T_L_D`` is the truth the errors are
  reported against (a simulated dataset) and the default initial guess.

The initial guess only seeds GICP (through ``X B_i X^-1``): a 'physical
measurement' good to a few cm / degrees is enough; the estimate itself starts
from the closed-form hand-eye solution.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bsl_base.atomic import atomic_write_bytes
from bsl_dataset.moving_rig import DVL_DR_FILE, DVL_FILE, SCANS_DIR, SCENE_FILE, find_stream
from calib.dvl import DvlCalibration, calibrate_camera_dvl
from calib.dvl_motions import RelativeMotions, bsl_motions_from_maps, dvl_relative_motions, local_maps
from calib.errors import CalibrationError
from recon.navdata import DvlDeadReckoning, DvlStream, read_dvl_csv
from recon.registration import GicpParams
from recon.scan import Scan, read_ply
from recon.se3 import check_transform, invert_transform
from recon.tum import read_tum

__all__ = ["DEFAULT_GICP", "HOLD_MARGIN_S", "HOLD_MAX_SPEED_M_S", "HOLD_MIN_S", "MAX_ANGLE_MISMATCH_DEG",
           "DvlDatasetCalibration", "consistent_pairs", "hold_motions", "hold_windows_from_dvl", "read_scan_folder",
           "run_dvl_calibration"]

HOLD_MARGIN_S = 0.1
"""Scans of a hold start this long after the rig stops and end this long before it moves, s."""
HOLD_MAX_SPEED_M_S = 0.01
"""A DVL report slower than this (norm of the velocity in D) counts as holding, m/s (the simulated
DVL's white noise is 2 mm/s per axis; the moves of the calibration scene reach ~0.2 m/s)."""
HOLD_MIN_S = 0.5
"""Shortest run of slow DVL reports taken as a hold, s."""
TIME_OFFSET_UNOBSERVABLE_S = 0.01
"""A DVL clock offset estimated with a larger 1-sigma than this (s) is reported as not observable."""
DEFAULT_GICP = dict(coarse_resolution_m=0.02, max_correspondence_distance_m=0.015, min_fitness=0.15)
"""GICP settings for the local maps (a coarse stage: the initial guess, from the DR through a
physical-measurement extrinsic, is off by up to a few cm)."""


# ----------------------------------------------------------------------------- inputs


def read_scan_folder(folder) -> list[Scan]:
    """Read ``folder/*.ply`` as scans (points in L), sorted by capture time.

    Each file needs the ``comment time_s: <s>`` line of :func:`recon.scan.write_ply`
    and, when it names one, the frame ``L``. The frame number is the file name's
    digits (else the file's rank). Raises :class:`CalibrationError` naming the file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise CalibrationError(f"{folder}: no scan folder (expected one PLY file per scan, points in L)")
    files = sorted(folder.glob("*.ply"))
    if not files:
        raise CalibrationError(f"{folder}: no *.ply scans")
    scans = []
    for k, f in enumerate(files):
        try:
            d = read_ply(f)
        except ValueError as e:
            raise CalibrationError(str(e)) from None
        if d.time_s is None:
            raise CalibrationError(f"{f}: no 'comment time_s: <seconds>' line (the scan's capture time)")
        if d.frame not in (None, "L"):
            raise CalibrationError(f"{f}: points in frame {d.frame!r}; camera-DVL calibration needs scans in L")
        P = d.points[np.isfinite(d.points).all(axis=1)]
        digits = re.sub(r"\D", "", f.stem)
        n = len(P)
        scans.append(Scan(P, d.time_s, np.full((n, 2), np.nan), np.full((n, 2), np.nan), np.full(n, np.nan),
                          int(digits) if digits else k))
    scans.sort(key=lambda s: s.timestamp_s)
    return scans


def hold_windows_from_dvl(dvl: DvlStream, max_speed_m_s: float = HOLD_MAX_SPEED_M_S, min_s: float = HOLD_MIN_S,
                          margin_s: float = HOLD_MARGIN_S) -> np.ndarray:
    """(K, 2) scan windows ``(t_start, t_end)`` of the holds the DVL sees, s.

    A hold is a run of consecutive valid reports with ``|v_D| < max_speed_m_s``
    from its first to its last report, at least ``min_s`` long; a drop-out ends
    a run. Each window is the hold shrunk by ``margin_s`` at both ends.
    """
    if not isinstance(dvl, DvlStream):
        raise CalibrationError(f"dvl: expected a DvlStream, got {type(dvl).__name__}")
    for name, v in (("max_speed_m_s", max_speed_m_s), ("min_s", min_s), ("margin_s", margin_s)):
        if not (math.isfinite(v) and v >= 0):
            raise CalibrationError(f"{name}: expected a finite value >= 0, got {v!r}")
    slow = dvl.valid.copy()
    slow[dvl.valid] = np.linalg.norm(dvl.velocity_D_m_s[dvl.valid], axis=1) < max_speed_m_s
    edges = np.flatnonzero(np.diff(np.r_[0, slow.astype(np.int8), 0]))
    out = []
    for a, b in zip(edges[::2], edges[1::2] - 1):
        t0, t1 = dvl.t_s[a], dvl.t_s[b]
        if t1 - t0 >= min_s and t1 - t0 > 2 * margin_s:
            out.append((t0 + margin_s, t1 - margin_s))
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def hold_motions(scans, dr: DvlDeadReckoning, windows, T_L_D_guess, gicp: dict | None = None):
    """GICP motions between the local maps of consecutive holds (the rig is still: a map is its scans in L).

    Only consecutive holds are paired (measured in ``bsl experiment dvl-calibration``: adding pairs
    2 and 3 holds apart made ``T_L_D`` worse, 4.3 -> 6.9 mm on one seed: their DR intervals are longer
    and share DR segments, so their errors are larger and correlated).

    Parameters
    ----------
    scans : sequence of Scan (points in L, capture times on the camera clock).
    dr : DvlDeadReckoning (``T_D0_D``).
    windows : (K, 2) hold windows, s; those without scans are dropped.
    T_L_D_guess : (4, 4) initial extrinsic: GICP starts from ``X B_i X^-1``.
    gicp : dict, optional, :class:`recon.registration.GicpParams` fields (default :data:`DEFAULT_GICP`).

    Returns
    -------
    (RelativeMotions, skipped, windows_used)
        ``skipped``: ``(pair index, reason)`` of the registrations that failed.
    """
    X = check_transform(T_L_D_guess, "T_L_D_guess")
    W = np.asarray(windows, dtype=np.float64).reshape(-1, 2)
    times = np.array([s.timestamp_s for s in scans])
    has = np.array([np.any((times >= a) & (times < b)) for a, b in W], dtype=bool)
    W = W[has]
    if len(W) < 2:
        raise CalibrationError(f"{len(W)} hold(s) with scans; camera-DVL calibration needs at least 5 "
                               f"(a stop-and-go motion: the rig hovers and scans, moves, hovers again)")

    def still(t):
        return np.tile(np.eye(4), (np.size(t), 1, 1))

    maps = local_maps(scans, still, W)
    pairs = np.c_[np.arange(len(maps) - 1), np.arange(1, len(maps))]
    t_maps = np.array([m.t_s for m in maps])
    B = dvl_relative_motions(dr, t_maps[pairs[:, 0]], t_maps[pairs[:, 1]])
    init = X[None] @ B @ invert_transform(X)[None]
    params = GicpParams(**(DEFAULT_GICP if gicp is None else gicp))
    bsl, skipped = bsl_motions_from_maps(maps, params, pairs=pairs, init_T_L0_L1=init, on_failure="skip")
    return bsl, skipped, W


# ----------------------------------------------------------------------------- result


def _pose_error(T_a, T_b) -> tuple[float, float]:
    """(translation m, rotation deg) between two poses."""
    dR = T_a[:3, :3].T @ T_b[:3, :3]
    c = np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])), math.degrees(math.acos(c))


@dataclass(frozen=True, eq=False)
class DvlDatasetCalibration:
    """What ``bsl calibrate dvl`` found.

    Attributes
    ----------
    calibration : the :class:`calib.dvl.DvlCalibration` (``T_L_D``, covariance, residuals).
    T_L_D_init : (4, 4) the initial guess GICP started from, and where it came from (``init_source``).
    windows : (K, 2) hold windows used, s; ``holds_source``: 'dvl' or 'scene'.
    n_scans : scans read; ``skipped``: failed registrations ``(pair, reason)``; ``n_inconsistent``:
        registered pairs left out because their rotation angle disagrees with the DR's
        (:func:`consistent_pairs`).
    T_L_D_true : (4, 4) or None, the dataset's truth; ``errors``: against it (or None).
    files : paths written.
    """

    calibration: DvlCalibration
    T_L_D_init: np.ndarray
    init_source: str
    windows: np.ndarray
    holds_source: str
    n_scans: int
    skipped: list
    n_inconsistent: int
    T_L_D_true: np.ndarray | None
    errors: dict | None
    files: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON/YAML-ready record (SI units unless the key says otherwise)."""
        c = self.calibration
        std = np.sqrt(np.diag(c.covariance))
        d = {"T_L_D": c.T_L_D.tolist(),
             "std_rotation_deg": c.std_rotation_deg.tolist(), "std_translation_mm": c.std_translation_mm.tolist(),
             "covariance": {"order": list(c.estimated), "note": "rotation: right perturbation of R_L_D (rad); "
                            "translation: t_L_D (m); time_offset (s); scale (1)", "matrix": c.covariance.tolist()},
             "estimated": list(c.estimated),
             "pairs": c.n_pairs, "registrations_refused": len(self.skipped),
             "pairs_inconsistent": self.n_inconsistent, "holds": int(len(self.windows)),
             "holds_from": self.holds_source, "scans": self.n_scans,
             "T_L_D_init": self.T_L_D_init.tolist(), "init_from": self.init_source,
             "residuals": c.residual_stats()}
        i = 6
        if "time_offset" in c.estimated:
            d["time_offset_s"], d["std_time_offset_s"] = c.time_offset_s, float(std[i])
            i += 1
        if "scale" in c.estimated:
            d["dvl_scale_error"], d["std_dvl_scale_error"] = c.scale_error, float(std[i])
        if self.errors is not None:
            d["errors_against_truth"] = self.errors
            d["T_L_D_true"] = self.T_L_D_true.tolist()
        return d

    def table(self) -> str:
        """Printable summary."""
        c = self.calibration
        t = c.T_L_D[:3, 3] * 1e3
        lines = [f"camera-DVL calibration: {c.n_pairs} pairs of {len(self.windows)} holds (from {self.holds_source}), "
                 f"{self.n_scans} scans, {len(self.skipped)} registrations refused, {self.n_inconsistent} pairs "
                 f"inconsistent with the DR",
                 f"t_L_D = [{t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}] mm",
                 c.summary()]
        if "time_offset" in c.estimated:
            std_td = float(np.sqrt(c.covariance[6, 6]))
            if std_td > TIME_OFFSET_UNOBSERVABLE_S:
                lines.append(f"the time offset is not observable here (1-sigma {std_td * 1e3:.0f} ms): the maps are "
                             f"scanned while the rig holds still, so the DR does not change near the map times")
        if self.errors is not None:
            e = self.errors
            lines.append(f"against the truth: translation {e['translation_mm']:.2f} mm, rotation "
                         f"{e['rotation_deg']:.3f} deg (initial guess: {e['init_translation_mm']:.2f} mm, "
                         f"{e['init_rotation_deg']:.3f} deg)")
        return "\n".join(lines)


# ----------------------------------------------------------------------------- the command


def _scene(root: Path):
    from scenes.loader import load_scene

    p = root / SCENE_FILE
    return load_scene(p) if p.is_file() else None


def _scene_holds(scene, root: Path) -> np.ndarray:
    from recon.motion import trajectory_from_spec

    if scene is None or scene.motion is None or scene.motion.kind != "stop_and_go":
        raise CalibrationError(f"{root}: holds from the scene need a scene.yaml with a 'stop_and_go' motion")
    traj = trajectory_from_spec(scene.motion, scene.rig_pose.as_matrix(), root)
    W = traj.hold_windows()
    return np.c_[W[:, 0] + HOLD_MARGIN_S, W[:, 1] - HOLD_MARGIN_S]


def _write(out: Path, result: DvlDatasetCalibration, scene) -> dict:
    import yaml

    out.mkdir(parents=True, exist_ok=True)
    files = {}
    head = ("# Camera-DVL calibration (bsl calibrate dvl). T_L_D maps DVL-frame points into the left camera\n"
            "# frame (p_L = T_L_D p_D), metres; 1-sigmas from the final weighted Gauss-Newton system.\n")
    text = head + yaml.safe_dump(result.as_dict(), sort_keys=False, default_flow_style=None, width=120)
    files["calibration"] = out / "dvl_calibration.yaml"
    atomic_write_bytes(files["calibration"], text.encode())
    if scene is not None:
        from calib.rig_files import rig_yaml_text
        from scenes.schema import RigSpec

        d = scene.rig.model_dump(mode="json", exclude_none=True)
        d["T_L_D"] = {"matrix": result.calibration.T_L_D.tolist()}
        files["rig"] = out / "rig_calibrated.yaml"
        atomic_write_bytes(files["rig"], rig_yaml_text(RigSpec.model_validate(d)).encode())
    return files


def run_dvl_calibration(dataset, out_dir, *, scans_dir=None, init_rig=None, holds: str = "auto",
                        estimate_time_offset: bool = False, max_time_offset_s: float = 0.2,
                        estimate_scale: bool = True) -> DvlDatasetCalibration:
    """``bsl calibrate dvl``: ``T_L_D`` of a moving-rig dataset; writes ``dvl_calibration.yaml``
    (and ``rig_calibrated.yaml``, the dataset's rig with the calibrated ``T_L_D``, when it has one).

    Parameters
    ----------
    dataset : folder with ``dvl_dr.tum`` (and ``dvl.csv``, ``scene.yaml``), see the module docstring.
    out_dir : output folder (created); nothing is written when the calibration fails.
    scans_dir : folder of scan PLY files (default ``dataset/scans``).
    init_rig : rig YAML whose ``T_L_D`` seeds GICP (default: the dataset's rig).
    holds : 'auto' (``dvl.csv`` when present, else the scene), 'dvl' or 'scene'.
    estimate_time_offset, max_time_offset_s : also solve the DVL clock offset within +- that span.
    estimate_scale : also solve the DVL scale error (default; it moves ``t_L_D`` otherwise).

    Raises
    ------
    CalibrationError
        Missing or malformed files (named), too few holds or pairs, degenerate motion.
    """
    from scenes.loader import load_rig

    root = Path(dataset)
    if not root.is_dir():
        raise CalibrationError(f"{root}: no such dataset folder")
    if holds not in ("auto", "dvl", "scene"):
        raise CalibrationError(f"holds: expected 'auto', 'dvl' or 'scene', got {holds!r}")
    dr_path = find_stream(root, DVL_DR_FILE)
    if dr_path is None:
        raise CalibrationError(f"{root}: no dvl_dr.tum (the DVL dead reckoning T_D0_D) in the folder or its nav/")
    t_dr, T_dr = read_tum(dr_path)
    try:
        dr = DvlDeadReckoning(t_dr, T_dr)
    except ValueError as e:
        raise CalibrationError(f"{dr_path}: {e}") from None
    scene = _scene(root)
    scans_folder = Path(scans_dir) if scans_dir is not None else root / SCANS_DIR
    if scans_dir is None and not scans_folder.is_dir():
        raise CalibrationError(f"{root}: no scans/ folder (bsl map --save-scans writes one; for a rendered dataset "
                               f"run 'bsl reconstruct' and pass --scans RECON/scans)")
    scans = read_scan_folder(scans_folder)

    dvl_path = find_stream(root, DVL_FILE)
    use = holds if holds != "auto" else ("dvl" if dvl_path is not None else "scene")
    if use == "dvl":
        if dvl_path is None:
            raise CalibrationError(f"{root}: no dvl.csv (holds from the DVL velocities)")
        windows = hold_windows_from_dvl(read_dvl_csv(dvl_path))
    else:
        windows = _scene_holds(scene, root)

    truth = scene.rig.T_L_D.as_matrix() if scene is not None and scene.rig.T_L_D is not None else None
    if init_rig is not None:
        rig = load_rig(init_rig)
        if rig.T_L_D is None:
            raise CalibrationError(f"{init_rig}: the rig has no T_L_D (the initial guess)")
        X0, source = rig.T_L_D.as_matrix(), str(init_rig)
    elif truth is not None:
        X0, source = truth, f"{root / SCENE_FILE} (the dataset's rig)"
    else:
        raise CalibrationError(f"{root}: no scene.yaml with a rig T_L_D; give an initial guess with --init RIG.yaml")

    bsl, skipped, used = hold_motions(scans, dr, windows, X0)
    bsl, n_inconsistent = consistent_pairs(bsl, dr)
    cal = calibrate_camera_dvl(bsl, dr, estimate_scale=estimate_scale, estimate_time_offset=estimate_time_offset,
                               max_time_offset_s=max_time_offset_s)
    errors = None
    if truth is not None:
        e_t, e_r = _pose_error(cal.T_L_D, truth)
        i_t, i_r = _pose_error(X0, truth)
        errors = {"translation_mm": 1e3 * e_t, "rotation_deg": e_r,
                  "translation_xyz_mm": (1e3 * (cal.T_L_D[:3, 3] - truth[:3, 3])).tolist(),
                  "init_translation_mm": 1e3 * i_t, "init_rotation_deg": i_r}
    result = DvlDatasetCalibration(cal, X0, source, used, use, len(scans), skipped, n_inconsistent, truth, errors)
    files = _write(Path(out_dir), result, scene)
    result.files.update(files)
    return result


MAX_ANGLE_MISMATCH_DEG = 0.5
"""Pairs whose BSL and DR rotation angles differ by more than this are GICP failures (the angle of a
relative rotation does not depend on the extrinsic, so the test favours no candidate) and are left out."""


def consistent_pairs(bsl: RelativeMotions, dr: DvlDeadReckoning,
                     max_mismatch_deg: float = MAX_ANGLE_MISMATCH_DEG) -> tuple[RelativeMotions, int]:
    """The pairs of ``bsl`` whose rotation angle agrees with the DR's within ``max_mismatch_deg``,
    and how many were left out."""
    from scipy.spatial.transform import Rotation

    B = dvl_relative_motions(dr, bsl.t0_s, bsl.t1_s)

    def angle(T):
        return np.degrees(np.linalg.norm(Rotation.from_matrix(T[:, :3, :3]).as_rotvec(), axis=1))

    keep = np.abs(angle(bsl.T_L0_L1) - angle(B)) <= max_mismatch_deg
    return bsl.subset(keep), int((~keep).sum())
