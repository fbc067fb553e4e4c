"""Experiment commands: the paper's mobile-mapping set-ups in simulation, our figures next to the paper's.

Each experiment loads a bundled scene (``scenes/experiments/``), scans it
along its motion in the fast geometric mode (:func:`renderer.sequence.scan_sequence`;
the same matching and triangulation as rendered frames), synthesises the
IMU / DVL / pressure streams on one clock, runs the estimators
(:mod:`recon.mapping`) and evaluates maps and trajectories against the truth:

- :func:`plane_linear` (Table V): a plane mapped in linear motion by IMU only,
  fusion with a 'physical measurement' ``T_L_D`` (truth perturbed by 1 cm /
  2 deg) and fusion with the calibrated ``T_L_D`` (:func:`dvl_calibration`);
  max / mean distance of the mapped points to the true plane, fitted-plane angle.
- :func:`curved_rotary` (Table VI): a bottle mapped while the rig turns in
  place, low-rate dead reckoning (Palomer et al.) vs fusion; the projected
  surface (along the first scan's camera z), RMSE and mean distance after
  GICP against the ideal map (scans placed by the true poses).
- :func:`free_motion` (Tables VII / VIII, Fig. 12): 120 s of free motion in the
  pool; per-axis trajectory RMSE / MAE of dead reckoning, fusion without and
  with pressure, IMU only; map density and map accuracy.
- :func:`dvl_calibration` (Fig. 8 and the issue's acceptance): camera-DVL
  calibration from GICP between local maps and DVL dead reckoning, over seeds;
  error against the true ``T_L_D`` and, on a held-out motion, the mean position
  error of the calibrated vs the 'physical' extrinsic.

Differences from the paper, by design: distances are to the true surfaces
(the paper: to a long static scan); the 'ground truth' of Table VI is the
ideal map; the physical-measurement extrinsic is a controlled perturbation.
Every run writes ``results.json``, ``table.md``, maps (PLY), trajectories
(TUM) and plots into its output folder.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bsl_base.atomic import atomic_write_bytes
from bsl_base.errors import BslError
from bsl_base.jsonio import write_json_strict
from eval.paper_results import (PAPER_FIG8_MEAN_POSITION_ERROR_M, PAPER_TABLE_V, PAPER_TABLE_VI,
                                PAPER_TABLE_VII_RMSE_M, PAPER_TABLE_VIII_MAE_M)
from eval.tables import render_table
from recon.mapping import MobileMap, map_sequence
from recon.se3 import invert_transform, transform_points
from renderer.sequence import scan_sequence
from scenes.loader import PACKAGE_DIR, load_scene

__all__ = ["EXPERIMENTS", "ExperimentError", "ExperimentResult", "curved_rotary", "dvl_calibration",
           "free_motion", "plane_linear", "run_experiment"]

SCENES_DIR = PACKAGE_DIR / "experiments"
DEFAULT_NOISE_PX = 0.05
"""Centreline noise of the fast scans, px (the measured centreline accuracy in clear water, issue 3)."""
LINE_STEP = 4
"""Every 4th scan line: about 80 points per scan at the experiments' 320 x 256 images."""


class ExperimentError(BslError):
    """An experiment asked for with impossible settings."""


@dataclass
class ExperimentResult:
    """What an experiment measured: ``table`` (markdown, ours next to the paper's), ``figures``
    (JSON-ready), ``files`` written."""

    name: str
    table: str
    figures: dict
    files: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- shared steps


def _scene(name: str, motion_seed: int | None = None):
    """A bundled experiment scene; ``motion_seed`` replaces the seed of its random or stop-and-go motion."""
    scene = load_scene(SCENES_DIR / f"{name}.yaml")
    if motion_seed is not None and scene.motion is not None and scene.motion.kind in ("random", "stop_and_go"):
        kind = scene.motion.kind
        spec = scene.motion.params.model_copy(update={"seed": int(motion_seed)})
        scene = scene.model_copy(update={"motion": scene.motion.model_copy(update={kind: spec})})
    return scene


def _trajectory(scene):
    from recon.motion import trajectory_from_spec

    return trajectory_from_spec(scene.motion, scene.rig_pose.as_matrix(), SCENES_DIR)


def _sequence(scene, trajectory, seed: int, noise_px: float, progress: bool, t_end_s=None, workers: int = 2,
              line_step: int = LINE_STEP):
    return scan_sequence(scene, SCENES_DIR, mode="fast", noise_px=noise_px, seed=seed, progress=progress,
                         line_step=line_step, workers=workers, trajectory=trajectory, t_end_s=t_end_s)


def _true_T_L_D(scene) -> np.ndarray:
    if scene.rig.T_L_D is None:
        raise ExperimentError("the rig has no DVL (rig.T_L_D)")
    return scene.rig.T_L_D.as_matrix()


def _pose_error(T_a, T_b) -> tuple[float, float]:
    """(translation m, rotation deg) between two poses."""
    from calib.stereo import rotation_angle_deg

    return float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])), rotation_angle_deg(T_a[:3, :3].T @ T_b[:3, :3])


def _out(out_dir) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _write_result(out: Path, result: ExperimentResult) -> ExperimentResult:
    write_json_strict(out / "results.json", result.figures, indent=2)
    atomic_write_bytes(out / "table.md", result.table.encode())
    result.files.update(results=out / "results.json", table=out / "table.md")
    return result


def _write_map(out: Path, m: MobileMap) -> Path:
    from recon.scan import write_ply
    from recon.tum import write_tum

    (out / "maps").mkdir(exist_ok=True)
    (out / "trajectories").mkdir(exist_ok=True)
    write_tum(out / "trajectories" / f"{m.estimator}.tum", m.times_s, m.T_W_L)
    return write_ply(out / "maps" / f"{m.estimator}.ply", m.points_W, frame="W")


def _f(x, digits=4) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


# ----------------------------------------------------------------------------- camera-DVL calibration (Fig. 8)

HOLD_MARGIN_S = 0.1
"""Scans of a hold start this long after the rig stops and end this long before it moves."""


def _hold_scans(scene, trajectory, seed: int, noise_px: float, progress: bool):
    """Fast scans during the holds of a stop-and-go motion (every scan line)."""
    windows = trajectory.hold_windows()
    times = np.concatenate([np.arange(a + HOLD_MARGIN_S, b - HOLD_MARGIN_S, 1.0 / 40.0) for a, b in windows])
    seq = scan_sequence(scene, SCENES_DIR, mode="fast", noise_px=noise_px, seed=seed, progress=progress,
                        line_step=1, workers=2, trajectory=trajectory, times_s=times)
    return seq, np.c_[windows[:, 0] + HOLD_MARGIN_S, windows[:, 1] - HOLD_MARGIN_S]


def _hold_motions(seq, windows, T_L_D_guess):
    """GICP motions between the local maps of consecutive holds (the rig is still: a map is its scans in L);
    the same step as ``bsl calibrate dvl`` (:func:`calib.dvl_dataset.hold_motions`)."""
    from calib.dvl_dataset import hold_motions

    bsl, skipped, _ = hold_motions(seq.scans, seq.nav.dvl_dr, windows, T_L_D_guess)
    return bsl, skipped


HELDOUT_MAX_ANGLE_MISMATCH_DEG = 0.5
"""Held-out pairs whose BSL and DR rotation angles differ by more than this are GICP failures
(the angle of a relative rotation does not depend on the extrinsic, so the test favours neither
candidate) and are left out of the Fig. 8 comparison."""


def _consistent(bsl, dr):
    """The pairs of ``bsl`` whose rotation angle agrees with the DR's (see HELDOUT_MAX_ANGLE_MISMATCH_DEG)."""
    from calib.dvl_dataset import consistent_pairs

    return consistent_pairs(bsl, dr, HELDOUT_MAX_ANGLE_MISMATCH_DEG)


def dvl_calibration(out_dir, seeds: int = 5, noise_px: float = DEFAULT_NOISE_PX, progress: bool = True) -> ExperimentResult:
    """Camera-DVL calibration over ``seeds`` calibration / held-out motion pairs (Fig. 8).

    The rig hovers at seeded waypoints (``scenes/experiments/dvl_calibration.yaml``,
    a stop-and-go motion); a local map is the scans of one hold; GICP between
    maps 1, 2 and 3 holds apart (initialised from the DR through the physical
    extrinsic) gives the BSL motions, the DVL dead reckoning the matched DVL
    motions; :func:`calib.dvl.calibrate_camera_dvl` estimates ``T_L_D`` and
    the DVL scale error. Seed ``s`` uses waypoint seed ``100 + s`` to
    calibrate and ``200 + s`` to evaluate. Returns the error of the calibrated ``T_L_D`` against the truth
    per seed (mean and spread), and on the held-out motion the Fig. 8 mean
    position error of DR mapped into the BSL frame with the calibrated and the
    physical-measurement extrinsic.
    """
    from calib.dvl import calibrate_camera_dvl, evaluate_extrinsic, perturbed_extrinsic

    if seeds < 1:
        raise ExperimentError(f"seeds: expected >= 1, got {seeds}")
    out = _out(out_dir)
    rows, per_seed = [], []
    for s in range(seeds):
        scene = _scene("dvl_calibration", 100 + s)
        X = _true_T_L_D(scene)
        physical = perturbed_extrinsic(X, 0.01, 2.0, seed=s)
        traj = _trajectory(scene)
        seq, windows = _hold_scans(scene, traj, s, noise_px, progress)
        bsl, skipped = _hold_motions(seq, windows, physical)
        cal = calibrate_camera_dvl(bsl, seq.nav.dvl_dr, estimate_scale=True)  # the DVL's scale error moves t_L_D otherwise
        e_t, e_r = _pose_error(cal.T_L_D, X)

        held = _scene("dvl_calibration", 200 + s)
        traj_h = _trajectory(held)
        seq_h, windows_h = _hold_scans(held, traj_h, 1000 + s, noise_px, progress)
        bsl_h, _ = _consistent(_hold_motions(seq_h, windows_h, physical)[0], seq_h.nav.dvl_dr)
        ev_cal = evaluate_extrinsic(cal.T_L_D, bsl_h, seq_h.nav.dvl_dr)
        ev_phy = evaluate_extrinsic(physical, bsl_h, seq_h.nav.dvl_dr)
        per_seed.append({"seed": s, "pairs": cal.n_pairs, "pairs_refused": len(skipped),
                         "error_translation_mm": 1e3 * e_t, "error_rotation_deg": e_r,
                         "heldout_mean_position_error_m": {"calibrated": ev_cal.mean_position_error_m,
                                                           "physical_measurement": ev_phy.mean_position_error_m},
                         "heldout_std_position_error_m": {"calibrated": ev_cal.std_position_error_m,
                                                          "physical_measurement": ev_phy.std_position_error_m},
                         "T_L_D": cal.T_L_D.tolist(), "residuals": cal.residual_stats()})
        rows.append([str(s), str(cal.n_pairs), f"{1e3 * e_t:.2f}", f"{e_r:.3f}",
                     f"{1e3 * ev_phy.mean_position_error_m:.1f} +- {1e3 * ev_phy.std_position_error_m:.1f}",
                     f"{1e3 * ev_cal.mean_position_error_m:.1f} +- {1e3 * ev_cal.std_position_error_m:.1f}"])
    et = np.array([p["error_translation_mm"] for p in per_seed])
    er = np.array([p["error_rotation_deg"] for p in per_seed])
    mc = np.array([p["heldout_mean_position_error_m"]["calibrated"] for p in per_seed])
    mp = np.array([p["heldout_mean_position_error_m"]["physical_measurement"] for p in per_seed])
    figures = {"seeds": per_seed,
               "error_translation_mm": {"mean": float(et.mean()), "std": float(et.std()), "max": float(et.max())},
               "error_rotation_deg": {"mean": float(er.mean()), "std": float(er.std()), "max": float(er.max())},
               "heldout_mean_position_error_m": {"calibrated": float(mc.mean()), "physical_measurement": float(mp.mean())},
               "paper_fig8_mean_position_error_m": PAPER_FIG8_MEAN_POSITION_ERROR_M,
               "acceptance": {"translation_mm": 5.0, "rotation_deg": 0.2}}
    table = render_table(["seed", "pairs", "T_L_D error mm", "deg", "held-out DR error, physical mm",
                          "calibrated mm"], rows, [False] + [True] * 5, markdown=True,
                         title="Camera-DVL calibration (Fig. 8): error against the true T_L_D and held-out mean position error")
    table += (f"\nmean over {seeds} seeds: {et.mean():.2f} +- {et.std():.2f} mm (max {et.max():.2f}), "
              f"{er.mean():.3f} +- {er.std():.3f} deg (max {er.max():.3f}); acceptance <= 5 mm, <= 0.2 deg\n"
              f"held-out mean position error: physical {1e3 * mp.mean():.1f} mm, calibrated {1e3 * mc.mean():.1f} mm "
              f"(paper Fig. 8: {1e3 * PAPER_FIG8_MEAN_POSITION_ERROR_M['physical_measurement']:.0f} mm and "
              f"{1e3 * PAPER_FIG8_MEAN_POSITION_ERROR_M['calibrated']:.0f} mm)\n")
    best = per_seed[0]["T_L_D"]
    write_json_strict(out / "T_L_D_calibrated.json", {"T_L_D": best}, indent=2)
    res = ExperimentResult("dvl_calibration", table, figures, {"T_L_D": out / "T_L_D_calibrated.json"})
    return _write_result(out, res)


def calibrated_T_L_D(out_dir, noise_px: float = DEFAULT_NOISE_PX, progress: bool = True) -> np.ndarray:
    """``T_L_D`` calibrated on one motion of the calibration scene (cached in ``out_dir``)."""
    path = Path(out_dir) / "T_L_D_calibrated.json"
    if not path.exists():
        dvl_calibration(out_dir, seeds=1, noise_px=noise_px, progress=progress)
    return np.array(json.loads(path.read_text())["T_L_D"], dtype=np.float64)


# ----------------------------------------------------------------------------- Table V


def plane_linear(out_dir, seed: int = 0, noise_px: float = DEFAULT_NOISE_PX, T_L_D_calibrated=None,
                 progress: bool = True) -> ExperimentResult:
    """Table V: the plane in linear motion (``scenes/experiments/plane_linear.yaml``)."""
    from calib.dvl import perturbed_extrinsic
    from eval.map_metrics import evaluate_map

    out = _out(out_dir)
    scene = _scene("plane_linear")
    X = _true_T_L_D(scene)
    physical = perturbed_extrinsic(X, 0.01, 2.0, seed=seed)
    if T_L_D_calibrated is None:
        T_L_D_calibrated = calibrated_T_L_D(out / "dvl_calibration", noise_px, progress)
    traj = _trajectory(scene)
    seq = _sequence(scene, traj, seed, noise_px, progress)
    runs = [("Only IMU", "only_imu", "imu_only", X),
            ("Fusion, physical-measurement T_L_D", "fusion_physical_extrinsics", "fusion", physical),
            ("Fusion, calibrated T_L_D", "fusion_calibrated_extrinsics", "fusion", T_L_D_calibrated),
            ("Fusion, true T_L_D", None, "fusion", X),
            ("Dead reckoning (DVL), calibrated T_L_D", None, "dead_reckoning", T_L_D_calibrated),
            ("True poses (ideal map)", None, "truth", X)]
    rows, figs = [], {}
    for label, key, est, T_L_D in runs:
        m = map_sequence(seq, scene, traj, est, T_L_D=T_L_D)
        name = key or est + ("_true_extrinsics" if est == "fusion" else "")
        m = MobileMap(name, m.times_s, m.T_W_L, m.T_W_L_true, m.points_W, m.scan_index)
        _write_map(out, m)
        ev = evaluate_map(m.points_W, scene, target="panel")
        d = ev.distances
        paper = PAPER_TABLE_V.get(key, {})
        figs[name] = {"label": label, **ev.as_dict(), "paper": paper or None}
        rows.append([label, f"{d.max_m:.4f}", _f(paper.get("max_distance_m"), 3), f"{d.mae_m:.4f}",
                     _f(paper.get("mean_distance_m"), 3), _f(ev.plane_angle_deg, 2),
                     _f(paper.get("plane_angle_deg"), 2)])
    table = render_table(["method", "max distance m", "paper", "mean distance m", "paper", "plane angle deg",
                          "paper"], rows, [False] + [True] * 6, markdown=True,
                         title="Table V: mobile mapping of a plane in linear motion (distances to the true plane)")
    return _write_result(out, ExperimentResult("plane_linear", table, figs))


# ----------------------------------------------------------------------------- Table VI


def curved_rotary(out_dir, seed: int = 0, noise_px: float = DEFAULT_NOISE_PX, progress: bool = True) -> ExperimentResult:
    """Table VI: the bottle in rotary motion (``scenes/experiments/curved_rotary.yaml``)."""
    from eval.map_metrics import icp_errors, projected_area_m2, surface_distances
    from scenes.geometry import scene_meshes

    out = _out(out_dir)
    scene = _scene("curved_rotary")
    traj = _trajectory(scene)
    seq = _sequence(scene, traj, seed, noise_px, progress)
    names = [t.name for t in scene.targets]
    meshes = scene_meshes(scene)
    bottle = names.index("bottle")
    T_L0_W = invert_transform(np.asarray(seq.T_W_L)[0])

    def on_bottle(points_W):
        _, nearest = surface_distances(points_W, meshes)
        return points_W[nearest == bottle]

    ref = on_bottle(map_sequence(seq, scene, traj, "truth").points_W)
    ref_area = projected_area_m2(transform_points(T_L0_W, ref))
    rows = [["Ground truth (ideal map)", f"{ref_area.area_m2:.4f}", _f(PAPER_TABLE_VI["ground_truth"]["surface_m2"], 3),
             "-", "-", "-", "-"]]
    figs = {"ground_truth": {"surface_m2": ref_area.area_m2, "n_points": int(len(ref)),
                             "paper": PAPER_TABLE_VI["ground_truth"]}}
    for label, key, est in (("Palomer's [18] (low-rate DR)", "palomer_low_rate_dead_reckoning", "dead_reckoning"),
                            ("Our method (multi-rate fusion)", "multi_rate_fusion", "fusion")):
        m = map_sequence(seq, scene, traj, est)
        _write_map(out, m)
        pts = on_bottle(m.points_W)
        area = projected_area_m2(transform_points(T_L0_W, pts), max_edge_m=ref_area.max_edge_m)
        icp = icp_errors(pts, ref)
        paper = PAPER_TABLE_VI[key]
        figs[key] = {"label": label, "surface_m2": area.area_m2, "rmse_cm": 100 * icp.rmse_m,
                     "mean_distance_cm": 100 * icp.mean_m, "n_points": int(len(pts)), "icp": icp.as_dict(),
                     "paper": paper}
        rows.append([label, f"{area.area_m2:.4f}", _f(paper["surface_m2"], 3), f"{100 * icp.rmse_m:.3f}",
                     _f(paper["rmse_cm"], 2), f"{100 * icp.mean_m:.3f}", _f(paper["mean_distance_cm"], 2)])
    table = render_table(["method", "surface m^2", "paper", "RMSE cm", "paper", "mean distance cm", "paper"], rows,
                         [False] + [True] * 6, markdown=True,
                         title="Table VI: mobile mapping of a curved surface in rotary motion (after GICP to the ideal map)")
    return _write_result(out, ExperimentResult("curved_rotary", table, figs))


# ----------------------------------------------------------------------------- Tables VII / VIII


def free_motion(out_dir, seed: int = 0, noise_px: float = DEFAULT_NOISE_PX, duration_s: float | None = None,
                progress: bool = True) -> ExperimentResult:
    """Tables VII / VIII (free motion row) and Fig. 12: trajectories and maps over the pool's free motion."""
    from eval.map_metrics import surface_distances
    from eval.trajectory import trajectory_errors
    from eval.trajectory_plots import write_trajectory_plots
    from scenes.geometry import scene_meshes

    out = _out(out_dir)
    scene = _scene("free_motion")
    traj = _trajectory(scene)
    t_end = None if duration_s is None else min(float(duration_s), traj.t_end_s)
    seq = _sequence(scene, traj, seed, noise_px, progress, t_end_s=t_end)
    meshes = scene_meshes(scene)
    runs = [("DR ([19], [20]; scans at DR reports)", "dr", "dead_reckoning_sparse"),
            ("Fusion without pressure", None, "fusion_no_pressure"),
            ("Fusion (ours)", "fusion", "fusion"),
            ("IMU only", None, "imu_only")]
    paper_r, paper_m = PAPER_TABLE_VII_RMSE_M["free_motion"], PAPER_TABLE_VIII_MAE_M["free_motion"]
    rows, figs, errs = [], {}, {}
    span = float(seq.times_s[-1] - seq.times_s[0])
    for label, key, est in runs:
        m = map_sequence(seq, scene, traj, est)
        _write_map(out, m)
        e = trajectory_errors(m.times_s, m.T_W_L, seq.times_s, seq.T_W_L)
        errs[label] = e
        d, _ = surface_distances(m.points_W, meshes) if len(m.points_W) else (np.zeros(0), None)
        figs[est] = {"label": label, **e.as_dict(), "n_scans": m.n_scans, "points": int(len(m.points_W)),
                     "points_per_s": len(m.points_W) / span if span > 0 else None,
                     "map_mean_distance_m": float(d.mean()) if d.size else None,
                     "paper_rmse_xyz_m": paper_r.get(key) if key else None,
                     "paper_mae_xyz_m": paper_m.get(key) if key else None}
        r, a = e.rmse_xyz_m, e.mae_xyz_m
        pr = paper_r.get(key) if key else None
        pm = paper_m.get(key) if key else None
        rows.append([label, *(f"{x:.4f}" for x in r), "-" if pr is None else " / ".join(f"{x:.3f}" for x in pr),
                     *(f"{x:.4f}" for x in a), "-" if pm is None else " / ".join(f"{x:.3f}" for x in pm),
                     str(m.n_scans), "-" if not d.size else f"{1e3 * d.mean():.1f}"])
    # IMU only drifts by tens of metres: drawn with the others it would hide them
    plots = write_trajectory_plots(out, {k: v for k, v in errs.items() if k != "IMU only"}, prefix="free_motion")
    table = render_table(["method", "RMSE X m", "Y", "Z", "paper RMSE X/Y/Z", "MAE X m", "Y", "Z", "paper MAE X/Y/Z",
                          "scans mapped", "map mean distance mm"], rows, [False] + [True] * 10, markdown=True,
                         title=f"Tables VII / VIII (free motion, {span:.0f} s): trajectory errors per axis")
    res = ExperimentResult("free_motion", table, figs, {k: v for k, v in plots.items()})
    return _write_result(out, res)


EXPERIMENTS = {"dvl-calibration": dvl_calibration, "plane-linear": plane_linear, "curved-rotary": curved_rotary,
               "free-motion": free_motion}


def run_experiment(name: str, out_dir, **kwargs) -> ExperimentResult:
    """Run one of :data:`EXPERIMENTS` into ``out_dir / name``."""
    if name not in EXPERIMENTS:
        raise ExperimentError(f"experiment {name!r}: expected one of {', '.join(EXPERIMENTS)}")
    return EXPERIMENTS[name](Path(out_dir) / name, **kwargs)


def run_experiments(name: str, out_dir, seeds: int = 5, seed: int = 0, noise_px: float = DEFAULT_NOISE_PX,
                    duration_s: float | None = None, progress: bool = True):
    """``bsl experiment NAME|all``: run one experiment or all of them in order, yielding
    ``(name, ExperimentResult)`` as each finishes. ``seeds`` goes to dvl-calibration, ``seed``
    to the others, ``duration_s`` to free-motion; plane-linear uses the ``T_L_D`` a
    dvl-calibration in ``out_dir`` wrote (this run's or an earlier one), when there is one."""
    names = list(EXPERIMENTS) if name == "all" else [name]
    for n in names:
        kw = {"progress": progress, "noise_px": noise_px}
        if n == "dvl-calibration":
            kw["seeds"] = seeds
        else:
            kw["seed"] = seed
        if n == "free-motion" and duration_s is not None:
            kw["duration_s"] = duration_s
        if n == "plane-linear":
            cal = Path(out_dir) / "dvl-calibration"
            if (cal / "T_L_D_calibrated.json").exists():  # from this run's (or an earlier) dvl-calibration
                kw["T_L_D_calibrated"] = calibrated_T_L_D(cal)
        yield n, run_experiment(n, out_dir, **kw)
