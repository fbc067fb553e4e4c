"""Point-cloud registration (GICP) of BSL local maps with small_gicp.

A thin, documented wrapper over `small_gicp <https://github.com/koide3/small_gicp>`_
1.0.0 (``import small_gicp``): voxel downsampling and covariance estimation
(``preprocess_points``), a KD-tree of the target, and Gauss-Newton GICP
(``align(..., registration_type="GICP")``). What it adds: parameters scaled for
tank-sized scenes, the project's frame convention, a stated meaning of the
Hessian, and clear errors (too few points, too little overlap, no
convergence, degenerate geometry).

Result convention
-----------------
``T_target_source`` (4, 4) maps source points into the target frame,
``p_target = T_target_source @ p_source`` (project convention ``T_A_B``). For
two local maps expressed in L at times ``t0`` (target) and ``t1`` (source) it
is ``T_L0_L1``.

Hessian (information) ordering
------------------------------
small_gicp updates the pose by a right perturbation
``T <- T @ exp([delta])`` with ``delta = (omega, v)``: ``omega`` (rad, rotation
vector) first, ``v`` (m) second, both in the *source* frame (``se3_exp`` of
small_gicp's ``lie.hpp``: ``R = Exp(omega)``, ``t = V(omega) v``). The 6x6
``hessian`` is the Gauss-Newton ``J^T M J`` of the GICP cost
``sum_i 0.5 r_i^T (C_t,i + R C_s,i R^T)^-1 r_i`` in that ordering, taken at the
last linearisation point. small_gicp builds each point covariance ``C`` from
its neighbours with eigenvalues fixed to ``(1e-3, 1, 1)`` (plane model, in m^2
as far as the cost is concerned), so ``hessian`` is an information matrix only
up to scale: for independent point noise of standard deviation ``sigma`` along
the surface normal in both clouds, the Fisher information is approximately
``hessian * 1e-3 / sigma**2`` (the in-plane terms, 1e-3 of the normal ones,
are neglected). :meth:`GicpResult.information` and :meth:`GicpResult.covariance`
apply that scaling; it ignores correlations between neighbouring points and
the voxel averaging, so treat it as a weighting, not a calibrated covariance.

Default parameters (tank scale)
-------------------------------
small_gicp's own defaults (0.25 m voxels, 1 m correspondence distance) are for
outdoor LiDAR. A BSL local map of a tank covers about 0.3-1.5 m at 0.4-1.5 m
range with sub-millimetre point spacing along each stripe and a few
millimetres between stripes, so:

- ``downsampling_resolution_m = 0.005``: 5 mm voxels keep ~10^4 points per
  local map (registration in ~10 ms) while each voxel still averages several
  stripe points; on exact scans of planar scenes the pose error is
  ~0.03-0.1 mm at 5 mm and ~0.6 mm at 10 mm (voxel centroids at creases and
  the different samplings of the two maps), see ``tests/recon/test_registration.py``.
  The voxels must be larger than the stripe spacing, or the neighbourhoods
  become collinear and the plane covariances ill-defined.
- ``num_neighbors = 20``: neighbourhood of the covariance estimate, about
  a 2-3 voxel radius (small_gicp's default 10 is noisier on 5 mm voxels).
- ``max_correspondence_distance_m = 0.03``: pairs farther apart than 3 cm are
  rejected; larger than the residual misalignment after the coarse stage
  (below) and smaller than typical object sizes in a tank.
- ``coarse_resolution_m = 0.02``, ``coarse_correspondence_distance_m = 0.15``:
  an optional first stage on 2 cm voxels widens the basin of convergence
  (relative motions of ~10 cm / ~10 deg from an identity guess); set
  ``coarse_resolution_m=None`` to skip it when a good initial guess is given.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import small_gicp

from bsl_base.checks import require_positive_finite
from bsl_base.errors import BslError
from recon.se3 import check_transform

__all__ = [
    "GicpParams",
    "GicpResult",
    "PreparedCloud",
    "RegistrationError",
    "SMALL_GICP_COVARIANCE_NORMAL_EIGENVALUE",
    "observability",
    "prepare_cloud",
    "register",
    "register_prepared",
]

SMALL_GICP_COVARIANCE_NORMAL_EIGENVALUE = 1e-3
"""The eigenvalue small_gicp gives each point covariance along the surface normal (in-plane ones are 1)."""


class RegistrationError(BslError):
    """Registration input is unusable or GICP failed (too few points, no overlap, no convergence, degenerate)."""


@dataclass(frozen=True)
class GicpParams:
    """GICP settings; lengths in metres (defaults and their reasons: module docstring).

    Attributes
    ----------
    downsampling_resolution_m : voxel size of the fine stage, m.
    num_neighbors : neighbours for each point's covariance.
    max_correspondence_distance_m : pairs farther apart are rejected (fine stage), m.
    max_iterations : Gauss-Newton iterations per stage.
    coarse_resolution_m : voxel size of the optional coarse stage, m (None: no coarse stage).
    coarse_correspondence_distance_m : correspondence distance of the coarse stage, m.
    min_points : fewest downsampled points accepted in either cloud.
    min_fitness : smallest accepted fraction of source points with a correspondence.
    min_observability : smallest accepted :func:`observability` of the final Hessian.
        Measured: exact wide laser sweeps (sheet +-30 deg) of one plane 1.0e-3
        (small_gicp's in-plane covariance ratio), two planes 1.4e-3, a tank with
        boxes 0.1-0.2; narrow local maps of a box field (sheet +-14 deg, 24 stripes)
        1e-3 to 1e-2.
    num_threads : threads small_gicp may use.
    """

    downsampling_resolution_m: float = 0.005
    num_neighbors: int = 20
    max_correspondence_distance_m: float = 0.03
    max_iterations: int = 30
    coarse_resolution_m: float | None = 0.02
    coarse_correspondence_distance_m: float = 0.15
    min_points: int = 200
    min_fitness: float = 0.3
    min_observability: float = 2e-3
    num_threads: int = 1

    def __post_init__(self):
        require_positive_finite(RegistrationError, ((f"GicpParams.{name}", getattr(self, name)) for name in (
            "downsampling_resolution_m", "max_correspondence_distance_m", "coarse_correspondence_distance_m")),
            "a finite value > 0 m")
        if self.coarse_resolution_m is not None and not (math.isfinite(self.coarse_resolution_m)
                                                         and self.coarse_resolution_m > 0):
            raise RegistrationError(f"GicpParams.coarse_resolution_m: expected > 0 m or None, "
                                    f"got {self.coarse_resolution_m!r}")
        for name, lo in (("num_neighbors", 5), ("max_iterations", 1), ("min_points", 10), ("num_threads", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise RegistrationError(f"GicpParams.{name}: expected an integer >= {lo}, got {v!r}")
        if not 0.0 <= self.min_fitness <= 1.0:
            raise RegistrationError(f"GicpParams.min_fitness: expected a value in [0, 1], got {self.min_fitness!r}")
        if not 0.0 <= self.min_observability < 1.0:
            raise RegistrationError(f"GicpParams.min_observability: expected [0, 1), got {self.min_observability!r}")


@dataclass(frozen=True, eq=False)
class PreparedCloud:
    """A cloud downsampled, with covariances and a KD-tree, at one resolution.

    Attributes
    ----------
    cloud : small_gicp.PointCloud
    tree : small_gicp.KdTree
    resolution_m : voxel size used, m.
    n_input : number of finite input points.
    """

    cloud: object
    tree: object
    resolution_m: float
    n_input: int

    @property
    def n_points(self) -> int:
        """Number of downsampled points."""
        return int(self.cloud.size())

    @property
    def points(self) -> np.ndarray:
        """Downsampled points, (N, 3), m (a copy)."""
        return np.array(self.cloud.points()[:, :3], dtype=np.float64)


def _as_points(points, name: str) -> np.ndarray:
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise RegistrationError(f"{name}: expected points of shape (N, 3), got {P.shape}")
    return np.ascontiguousarray(P[np.isfinite(P).all(axis=1)])


def prepare_cloud(points, resolution_m: float, num_neighbors: int = 20, num_threads: int = 1,
                  name: str = "points") -> PreparedCloud:
    """Downsample ``points`` (N, 3) m on a ``resolution_m`` voxel grid and estimate covariances.

    Rows with NaN are dropped. Raises :class:`RegistrationError` for a wrong shape
    or when fewer than 5 points remain (covariances need neighbours).
    """
    P = _as_points(points, name)
    if len(P) < 5:
        raise RegistrationError(f"{name}: {len(P)} finite points; registration needs a local map of hundreds")
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise RegistrationError(f"resolution_m: expected a finite value > 0, got {resolution_m!r}")
    extent = float(np.abs(P).max())
    if extent / resolution_m >= 2**20:
        raise RegistrationError(f"{name}: coordinates up to {extent:.3g} m exceed small_gicp's voxel index range "
                                f"(2^20 voxels of {resolution_m} m); express the cloud near its origin")
    cloud, tree = small_gicp.preprocess_points(P, downsampling_resolution=float(resolution_m),
                                               num_neighbors=int(num_neighbors), num_threads=int(num_threads))
    return PreparedCloud(cloud=cloud, tree=tree, resolution_m=float(resolution_m), n_input=len(P))


def observability(hessian, points_source) -> float:
    """How well a GICP Hessian constrains all six degrees of freedom, in [0, 1].

    The Hessian is moved to a frame at the centroid ``c`` of the source points
    (``H_c = Ad^T H Ad`` with ``Ad`` the adjoint of the translation by ``c``)
    and its rotation rows/columns are scaled by the RMS distance ``L`` of the
    points from ``c`` (a rotation ``theta`` about ``c`` moves them by about
    ``L theta``), so both blocks are in the same units and the value does not
    depend on how far the cloud is from the sensor. The value is the ratio of
    the smallest to the largest eigenvalue of that matrix; see
    :class:`GicpParams` for measured values.

    Parameters
    ----------
    hessian : (6, 6) array, ordering (omega, v) as in the module docstring.
    points_source : (N, 3) source points, m.
    """
    H = np.asarray(hessian, dtype=np.float64)
    P = np.asarray(points_source, dtype=np.float64)
    if H.shape != (6, 6) or not np.all(np.isfinite(H)) or len(P) < 2:
        return 0.0
    c = P.mean(axis=0)
    L = float(np.sqrt(np.mean(np.sum((P - c) ** 2, axis=1))))
    if L <= 0:
        return 0.0
    Ad = np.eye(6)
    Ad[3:, :3] = np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])
    Hc = Ad.T @ (0.5 * (H + H.T)) @ Ad
    s = np.array([1 / L] * 3 + [1.0] * 3)
    w = np.linalg.eigvalsh(Hc * s[:, None] * s[None, :])
    return float(max(w[0], 0.0) / w[-1]) if w[-1] > 0 else 0.0


@dataclass(frozen=True, eq=False)
class GicpResult:
    """Result of :func:`register`.

    Attributes
    ----------
    T_target_source : (4, 4) source -> target (e.g. ``T_L0_L1``).
    hessian : (6, 6) GICP Gauss-Newton Hessian, ordering (omega [rad], v [m]),
        right perturbation in the source frame (module docstring).
    error : final GICP cost (0.5 sum of squared Mahalanobis residuals).
    num_inliers : source points with a correspondence within the distance limit.
    n_source, n_target : downsampled point counts.
    fitness : ``num_inliers / n_source``.
    converged : small_gicp's convergence flag of the final stage (always True
        for a returned result; a failure raises).
    iterations : Gauss-Newton iterations of the final stage.
    observability : :func:`observability` of ``hessian``.
    stages : per stage ``(name, converged, iterations, num_inliers)``, coarse first.
    """

    T_target_source: np.ndarray
    hessian: np.ndarray
    error: float
    num_inliers: int
    n_source: int
    n_target: int
    fitness: float
    converged: bool
    iterations: int
    observability: float
    stages: tuple = field(default=())

    def information(self, point_sigma_m: float) -> np.ndarray:
        """Approximate Fisher information (6, 6) of the pose for point noise ``point_sigma_m`` (m)
        along the surface normals: ``hessian * 1e-3 / sigma^2`` (see module docstring)."""
        if not (math.isfinite(point_sigma_m) and point_sigma_m > 0):
            raise RegistrationError(f"point_sigma_m: expected a finite value > 0, got {point_sigma_m!r}")
        return self.hessian * (SMALL_GICP_COVARIANCE_NORMAL_EIGENVALUE / point_sigma_m**2)

    def covariance(self, point_sigma_m: float) -> np.ndarray:
        """Inverse of :meth:`information`, (6, 6), ordering (omega [rad], v [m])."""
        return np.linalg.inv(self.information(point_sigma_m))


def _align(target: PreparedCloud, source: PreparedCloud, T_init: np.ndarray, corr_m: float, params: GicpParams):
    return small_gicp.align(target.cloud, source.cloud, target.tree, init_T_target_source=T_init,
                            registration_type="GICP", max_correspondence_distance=float(corr_m),
                            num_threads=params.num_threads, max_iterations=params.max_iterations)


def register_prepared(target: PreparedCloud, source: PreparedCloud, init_T_target_source=None,
                      params: GicpParams = GicpParams(), *, coarse: tuple[PreparedCloud, PreparedCloud] | None = None,
                      name: str = "GICP") -> GicpResult:
    """GICP on already prepared clouds (see :func:`register`); ``coarse`` is the
    optional (target, source) pair of the coarse stage."""
    try:
        T = np.eye(4) if init_T_target_source is None else check_transform(init_T_target_source,
                                                                            "init_T_target_source")
    except ValueError as e:
        raise RegistrationError(str(e)) from None
    stages = []
    for pc in (target, source):
        if pc.n_points < params.min_points:
            raise RegistrationError(f"{name}: a cloud has {pc.n_points} points after {pc.resolution_m * 1e3:g} mm "
                                    f"downsampling (< min_points {params.min_points}); accumulate a larger local map "
                                    f"or lower downsampling_resolution_m")
    for pc in coarse or ():
        if pc.n_points < 20:
            raise RegistrationError(f"{name}: a cloud has {pc.n_points} points after the coarse stage's "
                                    f"{pc.resolution_m * 1e3:g} mm downsampling (< 20); lower coarse_resolution_m "
                                    f"or set it to None")
    plan = []
    if coarse is not None:
        plan.append(("coarse", coarse[0], coarse[1], params.coarse_correspondence_distance_m))
    plan.append(("fine", target, source, params.max_correspondence_distance_m))
    r = None
    for label, tgt, src, corr in plan:
        r = _align(tgt, src, T, corr, params)
        stages.append((label, bool(r.converged), int(r.iterations), int(r.num_inliers)))
        if not r.converged:
            raise RegistrationError(f"{name}: {label} stage did not converge in {params.max_iterations} iterations "
                                    f"(give a better initial guess or raise max_iterations)")
        T = np.array(r.T_target_source, dtype=np.float64)
    fitness = r.num_inliers / source.n_points
    if fitness < params.min_fitness:
        raise RegistrationError(f"{name}: only {fitness:.0%} of source points found a correspondence within "
                                f"{params.max_correspondence_distance_m * 1e3:g} mm (< min_fitness "
                                f"{params.min_fitness:.0%}): the maps overlap too little or the guess is off")
    H = np.array(r.H, dtype=np.float64)
    obs = observability(H, source.points)
    if obs < params.min_observability:
        raise RegistrationError(f"{name}: geometry is degenerate (observability {obs:.2g} < "
                                f"{params.min_observability:g}): the scene needs several non-parallel surfaces "
                                f"(one plane or a corridor lets the maps slide)")
    T[3] = [0.0, 0.0, 0.0, 1.0]
    return GicpResult(T_target_source=check_transform(T, "T_target_source"), hessian=H, error=float(r.error),
                      num_inliers=int(r.num_inliers), n_source=source.n_points, n_target=target.n_points,
                      fitness=float(fitness), converged=bool(r.converged), iterations=int(r.iterations),
                      observability=obs, stages=tuple(stages))


def register(target_points, source_points, init_T_target_source=None,
             params: GicpParams = GicpParams()) -> GicpResult:
    """GICP of ``source_points`` onto ``target_points``.

    Parameters
    ----------
    target_points, source_points : (N, 3), (M, 3) arrays, m, each in its own
        frame (e.g. two local maps in L at two times); NaN rows are dropped.
    init_T_target_source : (4, 4), optional
        Initial guess (identity by default).
    params : GicpParams

    Returns
    -------
    GicpResult
        ``T_target_source`` maps source points into the target frame.

    Raises
    ------
    RegistrationError
        Too few points, no convergence, too little overlap (fitness), or
        degenerate geometry (observability below ``params.min_observability``).
    """
    fine_t = prepare_cloud(target_points, params.downsampling_resolution_m, params.num_neighbors,
                           params.num_threads, "target_points")
    fine_s = prepare_cloud(source_points, params.downsampling_resolution_m, params.num_neighbors,
                           params.num_threads, "source_points")
    coarse = None
    if params.coarse_resolution_m is not None:
        coarse = (prepare_cloud(target_points, params.coarse_resolution_m, params.num_neighbors,
                                params.num_threads, "target_points"),
                  prepare_cloud(source_points, params.coarse_resolution_m, params.num_neighbors,
                                params.num_threads, "source_points"))
    return register_prepared(fine_t, fine_s, init_T_target_source, params, coarse=coarse)
