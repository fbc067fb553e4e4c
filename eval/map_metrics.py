"""Mapped point clouds against the true scene (the paper's Tables V and VI).

All points are (N, 3) in the world frame W (z up), metres.

* Table V: :func:`surface_distances` (unsigned distance of each mapped point to
  the true target surfaces, via :func:`eval.surface.distance_to_mesh`; its
  max and mean) and :func:`fitted_plane_angle_deg` (the angle between the
  total-least-squares plane of the mapped points, :func:`eval.planes.fit_plane`,
  and the true plane of a planar target).
* Table VI: :func:`projected_area_m2` (area of the cloud's projection along z)
  and :func:`icp_errors` (RMSE and mean nearest-neighbour distance to a
  reference cloud after ICP / GICP alignment with ``small_gicp``).
* :func:`evaluate_map` runs all of them for a scene (:func:`scenes.loader.load_scene`).

Bad input raises :class:`MapEvalError`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bsl_base.errors import BslError
from eval.planes import Plane, check_points, fit_plane, plane_angle_deg
from eval.surface import ErrorStats, distance_to_mesh

__all__ = [
    "MapEvalError",
    "read_map_cloud",
    "read_map_points",
    "target_names",
    "surface_distances",
    "true_plane_of_mesh",
    "fitted_plane_angle_deg",
    "ProjectedArea",
    "projected_area_m2",
    "IcpResult",
    "icp_errors",
    "MapEvaluation",
    "evaluate_map",
]

PLANAR_RMS_REL = 1e-9
"""A mesh counts as planar when its vertices' plane-fit RMS is below this fraction of its size."""


class MapEvalError(BslError):
    """A map that cannot be evaluated (unreadable file, empty cloud, unknown target, degenerate geometry)."""


def _points(points, name: str = "points") -> np.ndarray:
    try:
        return check_points(points, name)
    except ValueError as e:
        raise MapEvalError(str(e)) from None


def read_map_points(path) -> np.ndarray:
    """(N, 3) points of a PLY file (``recon.scan.read_ply``); non-finite rows are dropped
    (:func:`read_map_cloud` also says how many).

    Raises MapEvalError (naming the file) for a missing or malformed file or one without finite points.
    """
    return read_map_cloud(path)[0]


def read_map_cloud(path) -> tuple[np.ndarray, int]:
    """``(points (N, 3), n_dropped)``: the finite vertices of a PLY file and how many
    vertices with a NaN or infinite coordinate were dropped.

    Raises MapEvalError (naming the file) for a missing or malformed file or one without finite points.
    """
    from pathlib import Path

    from recon.scan import read_ply

    path = Path(path)
    try:
        p = read_ply(path).points
    except FileNotFoundError:
        raise MapEvalError(f"{path}: no such file") from None
    except OSError as e:
        raise MapEvalError(f"{path}: cannot read ({e.strerror})") from None
    except (ValueError, IndexError) as e:
        msg = str(e) if str(path) in str(e) else f"{path}: {e}"
        raise MapEvalError(msg) from None
    keep = np.isfinite(p).all(axis=1)
    if not keep.any():
        raise MapEvalError(f"{path}: no finite points ({len(p)} vertices, all with NaN/inf coordinates)")
    return p[keep], int(len(p) - keep.sum())


def target_names(scene) -> list[str]:
    """The name of each target of a scene, in scene order (``target<i>`` for an unnamed one)."""
    return [t.name if t.name else f"target{i}" for i, t in enumerate(scene.targets)]


# --------------------------------------------------------------------------- Table V


def surface_distances(points_W, meshes) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point to the nearest of the true surfaces.

    points_W : (N, 3) in W (m). meshes : sequence of ``trimesh.Trimesh`` in W.
    Returns ``(distance_m (N,), nearest (N,) int)``: the unsigned distance (m)
    to the closest triangle of any mesh and the index of that mesh (ties go to
    the first).
    """
    p = _points(points_W)
    meshes = list(meshes)
    if not meshes:
        raise MapEvalError("meshes: the scene has no target surfaces")
    d = np.stack([distance_to_mesh(p, m) for m in meshes])  # (K, N)
    k = np.argmin(d, axis=0)
    return d[k, np.arange(len(p))], k


def true_plane_of_mesh(mesh, name: str = "target") -> Plane:
    """The plane of a planar mesh (a plane or board target): :func:`fit_plane` of its vertices.

    Raises MapEvalError when the vertices are not coplanar (RMS above
    :data:`PLANAR_RMS_REL` of the mesh's size): such a target has no "true plane".
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    size = float(np.linalg.norm(np.ptp(v, axis=0)))
    try:
        pl = fit_plane(v)
    except ValueError as e:
        raise MapEvalError(f"{name}: {e}") from None
    if pl.rms_m > PLANAR_RMS_REL * size:
        raise MapEvalError(f"{name}: not a planar target (its vertices are {pl.rms_m * 1e3:.3g} mm RMS off a plane); "
                           f"the fitted-plane angle needs a plane or board target")
    return pl


def fitted_plane_angle_deg(points_W, true_plane: Plane) -> tuple[float, Plane]:
    """Angle (deg, in [0, 90]) between the plane fitted to the points and ``true_plane``; and the fitted plane."""
    p = _points(points_W)
    try:
        fitted = fit_plane(p)
    except ValueError as e:
        raise MapEvalError(str(e)) from None
    return plane_angle_deg(fitted.normal, true_plane.normal), fitted


# --------------------------------------------------------------------------- Table VI: area


@dataclass(frozen=True)
class ProjectedArea:
    """Result of :func:`projected_area_m2`.

    area_m2 : area of the kept triangles; max_edge_m : the edge-length limit used;
    n_triangles : kept of n_triangles_all Delaunay triangles; n_points : distinct projected points.
    """

    area_m2: float
    max_edge_m: float
    n_triangles: int
    n_triangles_all: int
    n_points: int


def projected_area_m2(points, max_edge_m: float | None = None, axis: int = 2,
                      edge_factor: float = 3.0) -> ProjectedArea:
    """Area (m^2) covered by the projection of a cloud along ``axis`` (2: the z direction, Table VI).

    Method (an edge-length-limited Delaunay triangulation, a relative of the
    alpha shape): drop the ``axis`` coordinate, triangulate the projected
    points (2-D Delaunay, scipy/Qhull), keep the triangles whose longest
    edge is at most ``max_edge_m``, and sum their areas. Overlapping layers
    (a surface that folds over itself in the projection) count once. Gaps
    and holes wider than ``max_edge_m`` stay uncovered; concave outlines are
    followed to that scale.

    ``max_edge_m=None``: ``edge_factor`` x the median edge length of the
    triangulation. For scan lines (dense along a stripe, spaced between
    stripes) most Delaunay edges join neighbouring stripes, so the median is
    about the stripe spacing and the default bridges the stripes but not
    larger gaps.

    Bias: the region is the union of triangles between sampled points, so
    the area falls short of the sampled surface's by up to about the mean
    point spacing times its perimeter (2 % for 20 000 uniform random points
    on a 0.1 m disc, spacing 1.25 mm; 0 for a regular grid that samples the
    outline itself). Concave corners sharper than ``max_edge_m`` are bridged
    (at most about ``max_edge_m**2 / 2`` each). Compare clouds of similar
    sampling, as Table VI does (mobile vs static map).

    Raises MapEvalError for fewer than 3 distinct projected points or all
    of them on one line.
    """
    from scipy.spatial import Delaunay, QhullError

    p = _points(points)
    if axis not in (0, 1, 2):
        raise MapEvalError(f"axis: expected 0, 1 or 2, got {axis}")
    q = np.unique(np.delete(p, axis, axis=1), axis=0)
    if len(q) < 3:
        raise MapEvalError(f"projected area: need at least 3 distinct projected points, got {len(q)}")
    try:
        tri = Delaunay(q)
    except QhullError:
        raise MapEvalError("projected area: the projected points are collinear (zero area)") from None
    v = q[tri.simplices]  # (T, 3, 2)
    e = np.linalg.norm(v[:, [1, 2, 0]] - v, axis=2)  # (T, 3) edge lengths
    if max_edge_m is None:
        if not (edge_factor > 0 and math.isfinite(edge_factor)):
            raise MapEvalError(f"edge_factor: must be > 0, got {edge_factor}")
        max_edge_m = edge_factor * float(np.median(e))
    elif not (max_edge_m > 0 and math.isfinite(max_edge_m)):
        raise MapEvalError(f"max_edge_m: must be a length > 0 m, got {max_edge_m}")
    keep = e.max(axis=1) <= max_edge_m
    a, b, c = v[keep, 0], v[keep, 1], v[keep, 2]
    areas = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    return ProjectedArea(float(areas.sum()), float(max_edge_m), int(keep.sum()), int(len(keep)), int(len(q)))


# --------------------------------------------------------------------------- Table VI: ICP


@dataclass(frozen=True, eq=False)
class IcpResult:
    """Result of :func:`icp_errors`.

    T_ref_map : (4, 4) transform that aligns the map onto the reference (``p_ref = T_ref_map @ p_map``).
    rmse_m, mean_m, max_m : of the nearest-neighbour distance of every aligned map point to the
        reference cloud (all points, no cut-off).
    inlier_fraction : share of map points within ``max_correspondence_m`` after alignment.
    method, converged, iterations, downsample_m, max_correspondence_m, n_map, n_reference : what ran.
    """

    T_ref_map: np.ndarray
    rmse_m: float
    mean_m: float
    max_m: float
    inlier_fraction: float
    method: str
    converged: bool
    iterations: int
    downsample_m: float
    max_correspondence_m: float
    n_map: int
    n_reference: int

    @property
    def translation_m(self) -> float:
        return float(np.linalg.norm(self.T_ref_map[:3, 3]))

    @property
    def rotation_deg(self) -> float:
        c = (np.trace(self.T_ref_map[:3, :3]) - 1.0) / 2.0
        return math.degrees(math.acos(min(1.0, max(-1.0, c))))

    def as_dict(self) -> dict:
        return {"method": self.method, "rmse_m": self.rmse_m, "mean_m": self.mean_m, "max_m": self.max_m,
                "inlier_fraction": self.inlier_fraction, "converged": self.converged,
                "iterations": self.iterations, "downsample_m": self.downsample_m,
                "max_correspondence_m": self.max_correspondence_m, "n_map": self.n_map,
                "n_reference": self.n_reference, "T_ref_map": self.T_ref_map.tolist(),
                "alignment_translation_m": self.translation_m, "alignment_rotation_deg": self.rotation_deg}


def _register(ref, src, init, method: str, ds: float, mc: float, max_iterations: int) -> tuple[np.ndarray, bool, int]:
    """``T_ref_src`` by ``small_gicp.align`` on clouds prepared by :func:`recon.registration.prepare_cloud`,
    restarted from its own result until one call moves it by less than 1e-6 rad and 1e-9 m. (small_gicp
    ends each call once a step is below 0.1 deg and 1 mm, too coarse for millimetre-sized errors and for the
    slow final steps of point-to-point ICP.) Returns (T (4, 4), converged, total iterations)."""
    import small_gicp
    from scipy.spatial.transform import Rotation

    from recon.registration import RegistrationError, prepare_cloud

    try:
        target = prepare_cloud(ref, ds, name="reference points")
        source = prepare_cloud(src, ds, name="map points")
    except RegistrationError as e:
        raise MapEvalError(str(e)) from None
    T = np.array(init, dtype=np.float64)
    total, converged = 0, False
    while total < max_iterations:
        res = small_gicp.align(target.cloud, source.cloud, target.tree, init_T_target_source=T,
                               registration_type=method, max_correspondence_distance=mc, num_threads=1,
                               max_iterations=max_iterations - total)
        T_new = np.asarray(res.T_target_source, dtype=np.float64)
        total += max(int(res.iterations), 1)
        step = np.linalg.inv(T) @ T_new
        T = T_new
        if np.linalg.norm(Rotation.from_matrix(step[:3, :3]).as_rotvec()) < 1e-6 and np.linalg.norm(step[:3, 3]) < 1e-9:
            converged = True
            break
    T[3] = [0.0, 0.0, 0.0, 1.0]
    return T, converged, total


def icp_errors(map_points, reference_points, method: str = "GICP", downsample_m: float | None = None,
               max_correspondence_m: float | None = None, max_iterations: int = 500,
               init_T_ref_map=None) -> IcpResult:
    """Align a mapped cloud onto a reference cloud, then measure their distance (Table VI).

    Registration: ``small_gicp.align`` (target = reference, source = map),
    ``method`` ``"GICP"`` (default), ``"PLANE_ICP"`` or ``"ICP"`` (point to
    point, the paper's word; on a wavy 0.1 m patch moved by 2.3 deg / 7 mm it
    stalled 0.4-0.5 deg / 0.9-1.2 mm from the truth where GICP got within
    0.002 deg / 5 um, so it is not the default), on voxel-downsampled copies
    with 20-neighbour covariances (:func:`recon.registration.prepare_cloud`;
    ``downsample_m``, default 1 % of the reference's bounding-box diagonal),
    iterated to convergence (1e-6 rad, 1e-9 m), with correspondences up to
    ``max_correspondence_m`` (default 10 x ``downsample_m``), from
    ``init_T_ref_map`` (default identity: both clouds are in W).

    Errors: every *full-resolution* map point is moved by the result and its
    distance to the nearest reference point (scipy cKDTree) is taken; RMSE,
    mean and max are over all map points. That is a point-to-point distance:
    a reference sampled on a grid of spacing h adds about ``h / sqrt(6)``
    (h / 2.4) RMS in quadrature (the lateral offset to the nearest sample;
    see the tests), so the reference should be denser than the errors of
    interest.
    """
    from scipy.spatial import cKDTree

    src = _points(map_points, "map points")
    ref = _points(reference_points, "reference points")
    if method not in ("ICP", "PLANE_ICP", "GICP"):
        raise MapEvalError(f"ICP method: expected ICP, PLANE_ICP or GICP, got {method!r}")
    if len(src) < 10 or len(ref) < 10:
        raise MapEvalError(f"ICP needs at least 10 points in each cloud (map {len(src)}, reference {len(ref)})")
    diag = float(np.linalg.norm(np.ptp(ref, axis=0)))
    if diag == 0.0:
        raise MapEvalError("reference points: all at one place")
    ds = 0.01 * diag if downsample_m is None else float(downsample_m)
    mc = 10.0 * ds if max_correspondence_m is None else float(max_correspondence_m)
    if not (ds > 0 and math.isfinite(ds) and mc > 0 and math.isfinite(mc)):
        raise MapEvalError(f"downsample_m / max_correspondence_m: must be > 0, got {ds}, {mc}")
    init = np.eye(4) if init_T_ref_map is None else np.asarray(init_T_ref_map, dtype=np.float64)
    if init.shape != (4, 4):
        raise MapEvalError(f"init_T_ref_map: expected (4, 4), got {init.shape}")
    T, converged, iterations = _register(ref, src, init, method, ds, mc, int(max_iterations))
    moved = src @ T[:3, :3].T + T[:3, 3]
    d, _ = cKDTree(ref).query(moved)
    return IcpResult(T, float(np.sqrt(np.mean(d * d))), float(d.mean()), float(d.max()),
                     float(np.mean(d <= mc)), method, converged, iterations, ds, mc,
                     len(src), len(ref))


# --------------------------------------------------------------------------- everything for a scene


@dataclass(frozen=True, eq=False)
class MapEvaluation:
    """What :func:`evaluate_map` measured.

    targets : names of the surfaces the points were measured against.
    n_points, n_total : points evaluated (attributed to ``targets``) of all mapped points.
    distances : :class:`ErrorStats` of the point-to-surface distances (m; mae = mean, bias = mean too).
    plane_angle_deg, fitted_plane : Table V's fitted-plane angle (None without a planar target).
    area : :class:`ProjectedArea` of the evaluated points; reference_area : of the reference cloud.
    icp : :class:`IcpResult` against the reference cloud (None without one).
    note : why a figure is missing.
    """

    targets: tuple[str, ...]
    n_points: int
    n_total: int
    distances: ErrorStats
    plane_angle_deg: float | None
    fitted_plane: Plane | None
    area: ProjectedArea | None
    reference_area: ProjectedArea | None
    icp: IcpResult | None
    note: str = ""

    def table(self) -> str:
        d = self.distances
        who = ", ".join(self.targets)
        lines = [f"{self.n_points} of {self.n_total} mapped points against {who}",
                 "Table V:  max distance {:.4f} m, average distance {:.4f} m, RMS {:.4f} m, fitted plane angle {}".format(
                     d.max_m, d.mae_m, d.rms_m,
                     "-" if self.plane_angle_deg is None else f"{self.plane_angle_deg:.2f} deg")]
        t6 = []
        if self.area is not None:
            t6.append(f"surface (z projection) {self.area.area_m2:.4f} m^2")
        if self.reference_area is not None:
            t6.append(f"reference {self.reference_area.area_m2:.4f} m^2")
        if self.icp is not None:
            t6.append(f"after {self.icp.method}: RMSE {self.icp.rmse_m * 100:.3f} cm, average distance "
                      f"{self.icp.mean_m * 100:.3f} cm (alignment {self.icp.translation_m * 100:.2f} cm, "
                      f"{self.icp.rotation_deg:.2f} deg)")
        if t6:
            lines.append("Table VI: " + "; ".join(t6))
        if self.note:
            lines.append(f"note: {self.note}")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        d = self.distances
        return {"targets": list(self.targets), "n_points": self.n_points, "n_total": self.n_total,
                "max_distance_m": d.max_m, "mean_distance_m": d.mae_m, "rms_distance_m": d.rms_m,
                "p95_distance_m": d.p95_m, "plane_angle_deg": self.plane_angle_deg,
                "surface_area_m2": None if self.area is None else self.area.area_m2,
                "area_max_edge_m": None if self.area is None else self.area.max_edge_m,
                "reference_area_m2": None if self.reference_area is None else self.reference_area.area_m2,
                "icp": None if self.icp is None else self.icp.as_dict(), "note": self.note}


def evaluate_map(points_W, scene, target: str | None = None, reference_points=None, icp_method: str = "GICP",
                 max_edge_m: float | None = None) -> MapEvaluation:
    """Tables V and VI for a mapped cloud in a scene (a ``SceneSpec``; its targets at frame 0).

    Which points: with one target (or ``target=None``) all points, measured
    against the nearest surface of all targets. With ``target`` named in a
    scene of several targets, the points whose nearest true surface is that
    target (nearest-surface attribution; a map so distorted that its points
    come nearer another target loses them, reported as ``n_points`` <
    ``n_total``). The fitted-plane angle needs a planar target: the named
    one, or the only target of the scene. The area and the ICP use the same
    points; the reference cloud is taken whole.
    """
    from scenes.geometry import scene_meshes

    p = _points(points_W)
    names = target_names(scene)
    meshes = scene_meshes(scene)
    if not meshes:
        raise MapEvalError("scene: has no targets")
    dist, nearest = surface_distances(p, meshes)
    note = []
    if target is None:
        sel = np.ones(len(p), dtype=bool)
        used = tuple(names)
        plane_index = 0 if len(meshes) == 1 else None
        if plane_index is None:
            note.append("several targets: name one (--target) for the fitted-plane angle")
    else:
        if target not in names:
            raise MapEvalError(f"target {target!r} is not in the scene (targets: {', '.join(names)})")
        k = names.index(target)
        sel = nearest == k
        if not sel.any():
            raise MapEvalError(f"target {target!r}: no mapped point is nearer to it than to another target")
        used = (target,)
        plane_index = k
    q = p[sel]
    stats = ErrorStats.from_errors(dist[sel])
    angle = fitted = None
    if plane_index is not None:
        try:
            angle, fitted = fitted_plane_angle_deg(q, true_plane_of_mesh(meshes[plane_index], names[plane_index]))
        except MapEvalError as e:
            note.append(f"no fitted-plane angle ({e})")
    try:
        area = projected_area_m2(q, max_edge_m=max_edge_m)
    except MapEvalError as e:
        area = None
        note.append(f"no area ({e})")
    ref_area = icp = None
    if reference_points is not None:
        ref = _points(reference_points, "reference points")
        ref_area = projected_area_m2(ref, max_edge_m=max_edge_m)
        icp = icp_errors(q, ref, method=icp_method)
    return MapEvaluation(used, int(sel.sum()), len(p), stats, angle, fitted, area, ref_area, icp, "; ".join(note))
