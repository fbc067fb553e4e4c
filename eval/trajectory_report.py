"""``bsl eval trajectory`` and ``bsl eval map`` as library calls: evaluate files,
optionally write the report folder (JSON, plots, aligned TUM files).

Trajectories are ``T_W_B`` in TUM files (times s, positions m); the truth is
the last file. See :mod:`eval.trajectory` and :mod:`eval.map_metrics` for the
figures themselves.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from bsl_base.jsonio import write_json_strict
from eval.trajectory import MIN_MATCHED_POSES, TrajectoryEvalError, evaluate_tum_files, relative_pose_error

__all__ = ["MapFileEvaluation", "TrajectoryFilesEvaluation", "evaluate_map_file", "evaluate_trajectory_files"]


@dataclass(eq=False)
class TrajectoryFilesEvaluation:
    """What :func:`evaluate_trajectory_files` found.

    names : display name of each estimate (file stem, or path when stems repeat).
    paths : name -> estimate path; truth : the truth file.
    results : name -> eval.trajectory.TrajectoryErrors; rpes : name -> RelativePoseErrors (with ``rpe_delta``).
    written : the files written into ``out_dir`` (key -> path; empty without ``out_dir``).
    """

    names: list
    paths: dict
    truth: Path
    results: dict
    rpes: dict = field(default_factory=dict)
    written: dict = field(default_factory=dict)


def evaluate_trajectory_files(files, align: str = "none", match: str = "interpolate", max_dt_s=None,
                              rpe_delta=None, rpe_unit: str = "m", out_dir=None,
                              min_poses: int = MIN_MATCHED_POSES) -> TrajectoryFilesEvaluation:
    """Per-axis errors (Tables VII / VIII) of ``EST.tum [EST.tum ...] GT.tum`` (the truth last).

    Each estimate needs ``min_poses`` poses matched to the truth (default
    :data:`eval.trajectory.MIN_MATCHED_POSES`) on the truth's time base
    (:func:`eval.trajectory.check_time_bases`); otherwise one TrajectoryEvalError line.

    With ``out_dir``: ``trajectory_errors.json``, ``<tag>_aligned.tum`` /
    ``<tag>_truth.tum`` per estimate (``evo_ape tum <truth> <aligned>`` gives
    the same APE) and the trajectory plots.
    """
    if len(files) < 2:
        raise TrajectoryEvalError("bsl eval trajectory needs EST.tum [EST.tum ...] GT.tum (the truth last)")
    *estimates, truth = [Path(f) for f in files]
    stems = [p.stem for p in estimates]
    unique = len(set(stems)) == len(stems)
    names = stems if unique else [str(p) for p in estimates]
    if len(stems) == 1:
        prefixes = ["est"]
    else:  # file-name prefixes of the written TUM files
        prefixes = stems if unique else [f"est{i + 1}" for i in range(len(stems))]
    tags = dict(zip(names, prefixes))
    results, rpes = {}, {}
    for name, path in zip(names, estimates):
        results[name] = e = evaluate_tum_files(path, truth, align=align, match=match, max_dt_s=max_dt_s,
                                               min_poses=min_poses)
        if rpe_delta is not None:
            try:
                rpes[name] = relative_pose_error(e, rpe_delta, rpe_unit)
            except TrajectoryEvalError as err:
                raise TrajectoryEvalError(f"{path}: {err}") from None
    ev = TrajectoryFilesEvaluation(names, dict(zip(names, estimates)), truth, results, rpes)
    if out_dir:
        from eval.trajectory_plots import write_trajectory_plots
        from recon.tum import write_tum

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        report = {"truth": str(truth), "estimates": {}}
        for name, path in zip(names, estimates):
            e = results[name]
            tag = tags[name]
            write_tum(out / f"{tag}_aligned.tum", e.t_s, e.T_W_est, frames=f"T_W_B, {path.name}, alignment {align}")
            write_tum(out / f"{tag}_truth.tum", e.t_s, e.T_W_true, frames=f"T_W_B, {truth.name} at {path.name}'s times")
            report["estimates"][name] = {"file": str(path), "tum_prefix": tag, **e.as_dict(),
                                         **({"rpe": rpes[name].as_dict()} if name in rpes else {})}
        ev.written["json"] = write_json_strict(out / "trajectory_errors.json", report, indent=2)
        ev.written.update(write_trajectory_plots(out, results))
    return ev


@dataclass(eq=False)
class MapFileEvaluation:
    """What :func:`evaluate_map_file` found: the map's finite points used and the NaN/inf vertices
    dropped (also of the reference), the :class:`eval.map_metrics.MapEvaluation`, the JSON written."""

    n_points: int
    dropped: int
    n_reference: int | None
    reference_dropped: int
    evaluation: object
    json_path: Path | None = None


def evaluate_map_file(map_path, scene_path, target=None, reference=None, icp_method: str = "GICP",
                      max_edge_m=None, out_dir=None) -> MapFileEvaluation:
    """Tables V / VI of a map PLY (points in W) against a scene's true surfaces (and a reference PLY);
    with ``out_dir`` also ``map_metrics.json``."""
    from eval.map_metrics import evaluate_map, read_map_cloud
    from scenes.loader import load_scene

    points, dropped = read_map_cloud(map_path)
    ref_points, ref_dropped = read_map_cloud(reference) if reference else (None, 0)
    scene = load_scene(scene_path)
    ev = evaluate_map(points, scene, target=target, reference_points=ref_points, icp_method=icp_method,
                      max_edge_m=max_edge_m)
    res = MapFileEvaluation(len(points), dropped, None if ref_points is None else len(ref_points), ref_dropped, ev)
    if out_dir:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        res.json_path = write_json_strict(out / "map_metrics.json", {"map": str(map_path),
                                                                    "scene": str(scene_path), "reference": reference,
                                                                    "map_vertices_dropped_nonfinite": dropped,
                                                                    **ev.as_dict()}, indent=2)
    return res
