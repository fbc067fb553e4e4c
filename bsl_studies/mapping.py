"""``bsl map``: scan a scene along its motion and map it with each estimator.

The estimators and the map placement are :mod:`recon.mapping`; the scans
:func:`renderer.sequence.scan_sequence`; the folder's layout :mod:`bsl_dataset.moving_rig`.
"""
from __future__ import annotations

import numpy as np

from bsl_base.jsonio import write_json_strict
from recon.mapping import ESTIMATORS, MappingError, map_sequence

__all__ = ["run_mobile_mapping"]


def run_mobile_mapping(scene_path, out_dir, mode: str = "fast", estimators=("fusion", "dead_reckoning", "imu_only"),
                       t_end_s: float | None = None, noise_px: float = 0.05, seed: int = 0, line_step: int = 2,
                       workers: int = 2, progress: bool = True, save_scans: bool = False) -> dict:
    """`bsl map`: scan a scene along its motion, synthesise the navigation streams, map with each estimator.

    Writes into ``out_dir``: ``nav/`` (``imu.csv``, ``dvl.csv``, ``dvl_dr.tum``,
    ``pressure.csv``, ``poses_gt.tum`` at the scan times), ``maps/<estimator>.ply``
    (points in W), ``trajectories/<estimator>.tum`` (``T_W_L`` of the scans used)
    and ``summary.json`` (per estimator: trajectory RMSE / MAE per axis and the
    mapped points' distance to the true surfaces); with ``save_scans`` also
    ``scans/<k>.ply`` (scan ``k``'s points in L, its time in the header) and the
    resolved ``scene.yaml`` (what ``bsl calibrate dvl`` reads). Returns the summary.
    """
    from pathlib import Path

    from bsl_base.atomic import atomic_write_bytes
    from bsl_dataset.moving_rig import (MAPS_DIR, NAV_DIR, SCENE_FILE, SUMMARY_FILE, TRAJECTORIES_DIR, map_path,
                                        trajectory_path, write_nav_streams, write_scans)
    from renderer.sequence import scan_sequence
    from eval.map_metrics import surface_distances
    from eval.trajectory import trajectory_errors
    from recon.motion import trajectory_from_spec
    from recon.scan import write_ply
    from recon.tum import write_tum
    from scenes.geometry import scene_meshes
    from scenes.loader import load_scene

    bad = [e for e in estimators if e not in ESTIMATORS]
    if bad:
        raise MappingError(f"estimator {bad[0]!r}: expected one of {', '.join(ESTIMATORS)}")
    scene_path = Path(scene_path)
    scene = load_scene(scene_path)
    if scene.motion is None:
        raise MappingError(f"{scene_path}: the scene has no 'motion' (mobile mapping needs a moving rig)")
    traj = trajectory_from_spec(scene.motion, scene.rig_pose.as_matrix(), scene_path.parent)
    seq = scan_sequence(scene, scene_path.parent, mode=mode, t_end_s=t_end_s, noise_px=noise_px if mode == "fast" else 0.0,
                        seed=seed, progress=progress, line_step=line_step, workers=workers, trajectory=traj)
    out = Path(out_dir)
    for sub in (NAV_DIR, MAPS_DIR, TRAJECTORIES_DIR):
        (out / sub).mkdir(parents=True, exist_ok=True)
    write_nav_streams(out / NAV_DIR, seq.nav, seq.times_s, seq.T_W_L)
    if save_scans:
        from scenes.loader import dump_scene

        write_scans(out, seq.scans)
        atomic_write_bytes(out / SCENE_FILE, dump_scene(scene).encode())
    meshes = scene_meshes(scene)
    summary = {"scene": str(scene_path), "mode": mode, "scans": len(seq), "seed": seed,
               "span_s": [float(seq.times_s[0]), float(seq.times_s[-1])], "estimators": {}}
    for est in ("truth",) + tuple(e for e in estimators if e != "truth"):
        m = map_sequence(seq, scene, traj, est)
        write_ply(map_path(out, est), m.points_W, frame="W")
        write_tum(trajectory_path(out, est), m.times_s, m.T_W_L)
        e = trajectory_errors(m.times_s, m.T_W_L, seq.times_s, seq.T_W_L)
        d = surface_distances(m.points_W, meshes)[0] if len(m.points_W) else np.zeros(0)
        summary["estimators"][est] = {"scans": m.n_scans, "points": int(len(m.points_W)),
                                      "rmse_xyz_m": e.rmse_xyz_m.tolist(), "mae_xyz_m": e.mae_xyz_m.tolist(),
                                      "rotation_rmse_deg": e.rotation_rmse_deg,
                                      "map_mean_distance_m": float(d.mean()) if d.size else None,
                                      "map_max_distance_m": float(d.max()) if d.size else None}
    write_json_strict(out / SUMMARY_FILE, summary, indent=2)
    return summary
