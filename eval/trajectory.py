"""Trajectory errors of an estimate against the truth (the paper's Tables VII / VIII).

Both trajectories are poses ``T_W_B`` (N, 4, 4) of one body frame B in the
world W (z up), at times ``t_s`` (N,) on one clock, as :mod:`recon.tum` reads
them from TUM files.

Pipeline
--------
1. Matching (:func:`match_trajectories`): each estimated pose is paired with
   the truth at its time, either by interpolating the truth (default: position
   linear, rotation slerp, i.e. the constant-velocity SE(3) interpolation that
   ``evo``'s ``SyncMethod.interpolation`` also uses) or by the nearest truth
   time within ``max_dt_s`` (``evo``'s ``associate_trajectories`` default).
   Estimated poses outside the truth's time span are dropped (never
   extrapolated).
2. Alignment (:func:`align_trajectory`): ``"none"`` (default: both are in W and
   the estimator started from the true initial pose, the paper's set-up), or a
   least-squares Umeyama fit of the estimated positions onto the true ones,
   ``"se3"`` (rotation + translation) or ``"sim3"`` (plus one scale).
3. Errors (:func:`trajectory_errors`): per-axis position error ``e = p_est -
   p_true`` in W; per-axis RMSE ``sqrt(mean(e_k**2))`` and MAE
   ``mean(|e_k|)`` for k = X, Y, Z (metres, Tables VII / VIII); 3-D position
   RMSE ``sqrt(mean(|e|**2))`` (= ``evo`` APE translation RMSE); rotation error
   = angle of ``R_true^T R_est`` (deg, = ``evo`` APE ``rotation_angle_deg``).
4. Relative pose error (:func:`relative_pose_error`): for pose pairs (i, j) a
   distance, time or index delta apart, ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``
   (Q truth, P estimate; the TUM RGB-D definition, as ``evo``'s RPE).

Bad input (a malformed pose array, no time overlap, too few poses for an
alignment) raises :class:`TrajectoryEvalError`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from bsl_base.errors import BslError
from recon.se3 import ORTHONORMAL_TOL

__all__ = [
    "TrajectoryEvalError",
    "ALIGNMENTS",
    "MatchedTrajectories",
    "Alignment",
    "TrajectoryErrors",
    "RelativePoseErrors",
    "interpolate_poses",
    "match_trajectories",
    "umeyama_alignment",
    "align_trajectory",
    "trajectory_errors",
    "relative_pose_error",
    "comparison_table",
    "evaluate_tum_files",
    "check_time_bases",
    "MIN_MATCHED_POSES",
]

ALIGNMENTS = ("none", "se3", "sim3")
MIN_MATCHED_POSES = 10
"""The fewest matched poses ``bsl eval trajectory`` (:func:`evaluate_tum_files`) scores: an RMSE of
one or two poses says nothing (and is what a units mix-up that leaves one pose in the overlap gives)."""
TIME_BASE_ORDERS = 3
"""Estimate and truth timestamps whose magnitudes differ by this many orders of magnitude or more
(and whose spans do not nest) are refused as different time bases (ns vs s, ...)."""
_TIME_TOL_S = 1e-9
"""Two times closer than this count as equal (TUM files store 9 decimals)."""


class TrajectoryEvalError(BslError):
    """Trajectories that cannot be compared (bad poses, no time overlap, degenerate alignment)."""


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _check_trajectory(t_s, T_W_B, name: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    T = np.asarray(T_W_B, dtype=np.float64)
    if T.shape != (t.size, 4, 4):
        raise TrajectoryEvalError(f"{name}: expected poses of shape ({t.size}, 4, 4) for {t.size} times, "
                                  f"got {T.shape}")
    if t.size == 0:
        raise TrajectoryEvalError(f"{name}: empty trajectory (0 poses)")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(T))):
        raise TrajectoryEvalError(f"{name}: non-finite times or poses")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise TrajectoryEvalError(f"{name}: times must increase strictly")
    R = T[:, :3, :3]
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max()
    if err > ORTHONORMAL_TOL or np.any(np.linalg.det(R) < 0):
        raise TrajectoryEvalError(f"{name}: rotation parts are not rotations (max |R^T R - I| = {err:.3g})")
    if np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-12:
        raise TrajectoryEvalError(f"{name}: the last row of each pose must be [0, 0, 0, 1]")
    return t, T


def _rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """(N,) rotation angles (deg) of (N, 3, 3) rotations, accurate near 0 (via the rotation vector)."""
    return np.degrees(np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=1))


# --------------------------------------------------------------------------- matching


def interpolate_poses(t_s, T_W_B, t_query) -> np.ndarray:
    """(M, 4, 4) poses at ``t_query`` (M,): position linear, rotation slerp between neighbours.

    ``t_s`` (N,) strictly increasing times (s), ``T_W_B`` (N, 4, 4) poses.
    A query equal to a knot time (within 1e-9 s) returns that knot's pose
    exactly. Raises TrajectoryEvalError for a query outside ``[t_s[0],
    t_s[-1]]`` (no extrapolation).
    """
    t, T = _check_trajectory(t_s, T_W_B, "trajectory")
    q = np.asarray(t_query, dtype=np.float64).reshape(-1)
    if q.size == 0:
        return np.zeros((0, 4, 4))
    if not np.all(np.isfinite(q)):
        raise TrajectoryEvalError("t_query: non-finite times")
    if q.min() < t[0] - _TIME_TOL_S or q.max() > t[-1] + _TIME_TOL_S:
        raise TrajectoryEvalError(f"t_query: times [{q.min():.6f}, {q.max():.6f}] s leave the trajectory's span "
                                  f"[{t[0]:.6f}, {t[-1]:.6f}] s; no extrapolation")
    out = np.tile(np.eye(4), (q.size, 1, 1))
    if t.size == 1:
        out[:] = T[0]
        return out
    k = np.clip(np.searchsorted(t, q + _TIME_TOL_S, side="right") - 1, 0, t.size - 2)  # t[k] <= q (within tol)
    a = np.clip((q - t[k]) / (t[k + 1] - t[k]), 0.0, 1.0)
    a[np.abs(q - t[k]) <= _TIME_TOL_S] = 0.0
    out[:, :3, 3] = (1.0 - a)[:, None] * T[k, :3, 3] + a[:, None] * T[k + 1, :3, 3]
    R0 = Rotation.from_matrix(T[k, :3, :3])
    rel = (R0.inv() * Rotation.from_matrix(T[k + 1, :3, :3])).as_rotvec()
    R = (R0 * Rotation.from_rotvec(a[:, None] * rel)).as_matrix()
    at_k, at_k1 = a == 0.0, a == 1.0
    R[at_k] = T[k[at_k], :3, :3]
    R[at_k1] = T[k[at_k1] + 1, :3, :3]
    out[:, :3, :3] = R
    return out


@dataclass(frozen=True, eq=False)
class MatchedTrajectories:
    """Estimated and true poses paired at common times.

    t_s : (N,) times (s), the estimate's times that have a truth.
    T_W_est, T_W_true : (N, 4, 4) poses at ``t_s``.
    method : ``"interpolate"`` or ``"nearest"``.
    n_dropped : estimated poses without a truth (outside its span, or no
        truth time within ``max_dt_s``).
    """

    t_s: np.ndarray
    T_W_est: np.ndarray
    T_W_true: np.ndarray
    method: str
    n_dropped: int

    def __post_init__(self):
        for k in ("t_s", "T_W_est", "T_W_true"):
            object.__setattr__(self, k, _readonly(getattr(self, k)))


def match_trajectories(t_est, T_W_est, t_true, T_W_true, method: str = "interpolate",
                       max_dt_s: float = 0.01) -> MatchedTrajectories:
    """Pair each estimated pose with the truth at its time.

    method ``"interpolate"``: the truth interpolated (:func:`interpolate_poses`)
    at every estimated time inside the truth's span. ``"nearest"``: the truth
    pose nearest in time, if within ``max_dt_s`` (s); every estimated pose
    keeps its own time and several may share one truth pose (``evo`` instead
    thins the longer of the two trajectories; the same pairs when the
    estimate is the sparser one, the usual case). Raises
    TrajectoryEvalError when no pose pairs up (no time overlap).
    """
    te, Te = _check_trajectory(t_est, T_W_est, "estimate")
    tg, Tg = _check_trajectory(t_true, T_W_true, "truth")
    if method == "interpolate":
        keep = (te >= tg[0] - _TIME_TOL_S) & (te <= tg[-1] + _TIME_TOL_S)
        if not keep.any():
            raise TrajectoryEvalError(f"no time overlap: estimate spans [{te[0]:.6f}, {te[-1]:.6f}] s, "
                                      f"truth [{tg[0]:.6f}, {tg[-1]:.6f}] s")
        T_true = interpolate_poses(tg, Tg, te[keep])
    elif method == "nearest":
        if not (max_dt_s >= 0 and math.isfinite(max_dt_s)):
            raise TrajectoryEvalError(f"max_dt_s: must be a finite time >= 0 s, got {max_dt_s}")
        hi = np.clip(np.searchsorted(tg, te), 0, tg.size - 1)  # first truth time >= te (clipped)
        lo = np.clip(hi - 1, 0, tg.size - 1)
        j = np.where(np.abs(tg[lo] - te) <= np.abs(tg[hi] - te), lo, hi)
        keep = np.abs(tg[j] - te) <= max_dt_s + _TIME_TOL_S
        if not keep.any():
            raise TrajectoryEvalError(f"no time overlap: no truth time within {max_dt_s} s of any estimated time "
                                      f"(estimate [{te[0]:.6f}, {te[-1]:.6f}] s, truth [{tg[0]:.6f}, {tg[-1]:.6f}] s)")
        T_true = Tg[j[keep]]
    else:
        raise TrajectoryEvalError(f"method: expected 'interpolate' or 'nearest', got {method!r}")
    return MatchedTrajectories(te[keep], Te[keep], T_true, method, int(np.sum(~keep)))


# --------------------------------------------------------------------------- alignment


def umeyama_alignment(x, y, with_scale: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``(R, t, s)`` minimising ``sum |y_i - (s R x_i + t)|**2`` (Umeyama 1991).

    x, y : (N, 3) corresponding points. Returns R (3, 3) rotation, t (3,) (m),
    s (1.0 unless ``with_scale``). Raises TrajectoryEvalError for fewer than
    3 points or points that are collinear (a rotation about their line is
    undetermined).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise TrajectoryEvalError(f"umeyama: expected two (N, 3) arrays of one shape, got {x.shape}, {y.shape}")
    if len(x) < 3:
        raise TrajectoryEvalError(f"alignment needs at least 3 matched poses, got {len(x)}")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    sv = np.linalg.svd(xc, compute_uv=False)
    if sv[0] == 0.0 or sv[1] <= 1e-9 * sv[0]:
        raise TrajectoryEvalError("alignment: the estimated positions are collinear (a straight run); a rotation "
                                  "about that line is undetermined, use alignment 'none'")
    sigma = yc.T @ xc / len(x)  # cov(y, x)
    U, d, Vt = np.linalg.svd(sigma)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(d) @ S) / (np.sum(xc * xc) / len(x))) if with_scale else 1.0
    t = my - s * R @ mx
    return R, t, s


@dataclass(frozen=True, eq=False)
class Alignment:
    """The alignment applied to the estimate: ``p' = scale * R_W_est @ p + t_W_est``, ``R' = R_W_est @ R``.

    method : ``"none"``, ``"se3"`` or ``"sim3"``; R_W_est (3, 3), t_W_est_m (3,), scale.
    """

    method: str
    R_W_est: np.ndarray
    t_W_est_m: np.ndarray
    scale: float

    def __post_init__(self):
        object.__setattr__(self, "R_W_est", _readonly(self.R_W_est))
        object.__setattr__(self, "t_W_est_m", _readonly(self.t_W_est_m))
        object.__setattr__(self, "scale", float(self.scale))

    @property
    def angle_deg(self) -> float:
        return float(_rotation_angle_deg(self.R_W_est[None])[0])

    def apply(self, T_W_B) -> np.ndarray:
        """(N, 4, 4) poses moved by this alignment."""
        T = np.array(T_W_B, dtype=np.float64)
        T[:, :3, 3] = self.scale * T[:, :3, 3] @ self.R_W_est.T + self.t_W_est_m
        T[:, :3, :3] = self.R_W_est @ T[:, :3, :3]
        return T

    def as_dict(self) -> dict:
        return {"method": self.method, "R_W_est": self.R_W_est.tolist(), "t_W_est_m": self.t_W_est_m.tolist(),
                "scale": self.scale, "angle_deg": self.angle_deg}


def align_trajectory(matched: MatchedTrajectories, method: str = "none") -> Alignment:
    """The :class:`Alignment` of the estimated positions onto the true ones (:func:`umeyama_alignment`)."""
    if method not in ALIGNMENTS:
        raise TrajectoryEvalError(f"alignment: expected one of {', '.join(ALIGNMENTS)}, got {method!r}")
    if method == "none":
        return Alignment("none", np.eye(3), np.zeros(3), 1.0)
    R, t, s = umeyama_alignment(matched.T_W_est[:, :3, 3], matched.T_W_true[:, :3, 3], with_scale=method == "sim3")
    return Alignment(method, R, t, s)


# --------------------------------------------------------------------------- absolute errors


@dataclass(frozen=True, eq=False)
class TrajectoryErrors:
    """Absolute errors of an estimate against the truth (all positions in W, metres).

    t_s : (N,) matched times (s).
    T_W_est : (N, 4, 4) estimate after the alignment; T_W_true (N, 4, 4) truth at ``t_s``.
    error_W_m : (N, 3) position error ``p_est - p_true`` (X, Y, Z).
    rotation_error_deg : (N,) angle of ``R_true^T R_est``.
    rmse_xyz_m, mae_xyz_m : (3,) per-axis RMSE and MAE (Tables VII / VIII).
    rmse_m, mean_m, max_m : of the 3-D position error norm.
    rotation_rmse_deg, rotation_mean_deg, rotation_max_deg : of ``rotation_error_deg``.
    alignment : the :class:`Alignment` applied; match_method, n_dropped: from matching.
    """

    t_s: np.ndarray
    T_W_est: np.ndarray
    T_W_true: np.ndarray
    alignment: Alignment
    match_method: str = "interpolate"
    n_dropped: int = 0
    error_W_m: np.ndarray = field(init=False)
    rotation_error_deg: np.ndarray = field(init=False)

    def __post_init__(self):
        for k in ("t_s", "T_W_est", "T_W_true"):
            object.__setattr__(self, k, _readonly(getattr(self, k)))
        object.__setattr__(self, "error_W_m", _readonly(self.T_W_est[:, :3, 3] - self.T_W_true[:, :3, 3]))
        R = np.einsum("nji,njk->nik", self.T_W_true[:, :3, :3], self.T_W_est[:, :3, :3])
        object.__setattr__(self, "rotation_error_deg", _readonly(_rotation_angle_deg(R)))

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    @property
    def rmse_xyz_m(self) -> np.ndarray:
        return np.sqrt(np.mean(self.error_W_m ** 2, axis=0))

    @property
    def mae_xyz_m(self) -> np.ndarray:
        return np.mean(np.abs(self.error_W_m), axis=0)

    @property
    def position_error_m(self) -> np.ndarray:
        """(N,) norm of the 3-D position error (m)."""
        return np.linalg.norm(self.error_W_m, axis=1)

    @property
    def rmse_m(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.error_W_m ** 2, axis=1))))

    @property
    def mean_m(self) -> float:
        return float(np.mean(self.position_error_m))

    @property
    def max_m(self) -> float:
        return float(np.max(self.position_error_m))

    @property
    def rotation_rmse_deg(self) -> float:
        return float(np.sqrt(np.mean(self.rotation_error_deg ** 2)))

    @property
    def rotation_mean_deg(self) -> float:
        return float(np.mean(self.rotation_error_deg))

    @property
    def rotation_max_deg(self) -> float:
        return float(np.max(self.rotation_error_deg))

    def table(self) -> str:
        """Per-axis RMSE / MAE table (m), the 3-D figures and the rotation error."""
        r, m = self.rmse_xyz_m, self.mae_xyz_m
        a = self.alignment
        how = {"none": "none (both in W)", "se3": "SE(3) Umeyama", "sim3": f"Sim(3) Umeyama, scale {a.scale:.6f}"}
        lines = [f"{self.n} poses matched ({'truth interpolated' if self.match_method == 'interpolate' else 'nearest truth time'}"
                 f"{f', {self.n_dropped} estimated poses without truth dropped' if self.n_dropped else ''}); "
                 f"alignment: {how[a.method]}"
                 + (f" ({a.angle_deg:.3f} deg, {np.linalg.norm(a.t_W_est_m):.4f} m)" if a.method != "none" else ""),
                 f"{'':>10} {'X':>9} {'Y':>9} {'Z':>9} {'3-D':>9}",
                 f"{'RMSE [m]':>10} {r[0]:9.4f} {r[1]:9.4f} {r[2]:9.4f} {self.rmse_m:9.4f}",
                 f"{'MAE [m]':>10} {m[0]:9.4f} {m[1]:9.4f} {m[2]:9.4f} {self.mean_m:9.4f}",
                 f"max position error {self.max_m:.4f} m; rotation error RMSE {self.rotation_rmse_deg:.3f} deg, "
                 f"mean {self.rotation_mean_deg:.3f} deg, max {self.rotation_max_deg:.3f} deg"]
        return "\n".join(lines)

    def as_dict(self) -> dict:
        return {"n_poses": self.n, "n_dropped": self.n_dropped, "match_method": self.match_method,
                "t_start_s": float(self.t_s[0]), "t_end_s": float(self.t_s[-1]),
                "alignment": self.alignment.as_dict(),
                "rmse_xyz_m": self.rmse_xyz_m.tolist(), "mae_xyz_m": self.mae_xyz_m.tolist(),
                "rmse_m": self.rmse_m, "mean_m": self.mean_m, "max_m": self.max_m,
                "rotation_rmse_deg": self.rotation_rmse_deg, "rotation_mean_deg": self.rotation_mean_deg,
                "rotation_max_deg": self.rotation_max_deg}


def trajectory_errors(t_est, T_W_est, t_true, T_W_true, align: str = "none", match: str = "interpolate",
                      max_dt_s: float = 0.01, min_poses: int = 1) -> TrajectoryErrors:
    """Match (:func:`match_trajectories`), align (:func:`align_trajectory`) and compare.

    t_est (N,), T_W_est (N, 4, 4): the estimate; t_true (M,), T_W_true (M, 4, 4): the truth.
    Fewer than ``min_poses`` matched poses is a TrajectoryEvalError (``bsl eval trajectory``
    asks for :data:`MIN_MATCHED_POSES`).
    """
    if align not in ALIGNMENTS:
        raise TrajectoryEvalError(f"alignment: expected one of {', '.join(ALIGNMENTS)}, got {align!r}")
    m = match_trajectories(t_est, T_W_est, t_true, T_W_true, method=match, max_dt_s=max_dt_s)
    if len(m.t_s) < min_poses:
        n_est = len(m.t_s) + m.n_dropped
        how = ("inside the truth's span" if match == "interpolate" else f"within {max_dt_s} s of a truth time")
        raise TrajectoryEvalError(f"only {len(m.t_s)} of {n_est} estimated poses match the truth ({how}); "
                                  f"at least {min_poses} matched poses are needed for an error figure "
                                  f"(--min-poses)")
    a = align_trajectory(m, align)
    return TrajectoryErrors(m.t_s, a.apply(m.T_W_est), m.T_W_true, a, m.method, m.n_dropped)



def comparison_table(errors: dict) -> str:
    """Tables VII and VIII side by side: one row per estimate (name -> :class:`TrajectoryErrors`),
    per-axis RMSE and MAE in metres."""
    if not errors:
        raise TrajectoryEvalError("comparison_table: no trajectories")
    w = max(8, *(len(n) for n in errors))
    lines = [f"{'':<{w}}  {'RMSE (m)':^26}  {'MAE (m)':^26}",
             f"{'':<{w}}  {'X':>8} {'Y':>8} {'Z':>8}  {'X':>8} {'Y':>8} {'Z':>8}"]
    for name, e in errors.items():
        r, m = e.rmse_xyz_m, e.mae_xyz_m
        lines.append(f"{name:<{w}}  {r[0]:8.4f} {r[1]:8.4f} {r[2]:8.4f}  {m[0]:8.4f} {m[1]:8.4f} {m[2]:8.4f}")
    return "\n".join(lines)

# --------------------------------------------------------------------------- relative errors


@dataclass(frozen=True, eq=False)
class RelativePoseErrors:
    """Relative pose errors over pose pairs (i, j) ``delta`` apart (in ``unit``).

    pairs : (K, 2) indices into the matched poses.
    translation_m : (K,) ``|t(E)|``; rotation_deg : (K,) angle of ``E``,
    ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``.
    """

    delta: float
    unit: str
    pairs: np.ndarray
    translation_m: np.ndarray
    rotation_deg: np.ndarray

    def __post_init__(self):
        p = np.array(self.pairs, dtype=np.int64).reshape(-1, 2)
        p.setflags(write=False)
        object.__setattr__(self, "pairs", p)
        object.__setattr__(self, "translation_m", _readonly(self.translation_m))
        object.__setattr__(self, "rotation_deg", _readonly(self.rotation_deg))

    @property
    def n(self) -> int:
        return int(len(self.pairs))

    @property
    def translation_rmse_m(self) -> float:
        return float(np.sqrt(np.mean(self.translation_m ** 2)))

    @property
    def translation_mean_m(self) -> float:
        return float(np.mean(self.translation_m))

    @property
    def rotation_rmse_deg(self) -> float:
        return float(np.sqrt(np.mean(self.rotation_deg ** 2)))

    @property
    def rotation_mean_deg(self) -> float:
        return float(np.mean(self.rotation_deg))

    def summary(self) -> str:
        return (f"RPE over {self.delta:g} {self.unit} ({self.n} pairs): translation RMSE "
                f"{self.translation_rmse_m:.4f} m, mean {self.translation_mean_m:.4f} m; rotation RMSE "
                f"{self.rotation_rmse_deg:.3f} deg, mean {self.rotation_mean_deg:.3f} deg")

    def as_dict(self) -> dict:
        return {"delta": self.delta, "unit": self.unit, "n_pairs": self.n,
                "translation_rmse_m": self.translation_rmse_m, "translation_mean_m": self.translation_mean_m,
                "rotation_rmse_deg": self.rotation_rmse_deg, "rotation_mean_deg": self.rotation_mean_deg}


def _pairs_consecutive(d: np.ndarray, delta: float) -> list[tuple[int, int]]:
    """Consecutive pairs along a non-decreasing measure ``d`` (accumulated path or time): a new pair
    ends at the first index where the measure since the pair's start reaches ``delta``."""
    pairs, i = [], 0
    for j in range(1, len(d)):
        if d[j] - d[i] >= delta - (_TIME_TOL_S if delta > 0 else 0.0):
            pairs.append((i, j))
            i = j
    return pairs


def _pairs_all(d: np.ndarray, delta: float, tol: float) -> list[tuple[int, int]]:
    """For every start i, the j > i whose measure ``d[j] - d[i]`` is closest to ``delta``, within ``tol``."""
    pairs = []
    for i in range(len(d) - 1):
        rest = d[i + 1:] - d[i]
        k = int(np.argmin(np.abs(rest - delta)))
        if abs(rest[k] - delta) <= tol:
            pairs.append((i, i + 1 + k))
    return pairs


def relative_pose_error(errors: TrajectoryErrors | MatchedTrajectories, delta: float = 1.0, unit: str = "m",
                        all_pairs: bool = False, rel_tol: float = 0.1) -> RelativePoseErrors:
    """Relative pose error over a path distance (``unit="m"``), time (``"s"``) or pose count (``"frames"``).

    Pairs are chosen on the *truth* (so every estimate is judged on the same
    pairs): consecutive, non-overlapping pairs by default: a pair ends where the
    travelled true path (or the time) since its start first reaches ``delta``;
    with ``all_pairs`` every pose starts a pair, ending at the pose whose
    distance (time) is nearest ``delta`` and within ``rel_tol * delta``.
    Index deltas: pairs (i, i + delta). The same pairs as ``evo``'s RPE with
    ``pairs_from_reference=True``. Raises TrajectoryEvalError when no pair fits.
    """
    if not (delta > 0 and math.isfinite(delta)):
        raise TrajectoryEvalError(f"RPE delta: must be > 0, got {delta}")
    P = np.asarray(errors.T_W_est)
    Q = np.asarray(errors.T_W_true)
    t = np.asarray(errors.t_s)
    if unit == "m":
        d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Q[:, :3, 3], axis=0), axis=1))])
        pairs = _pairs_all(d, delta, delta * rel_tol) if all_pairs else _pairs_consecutive(d, delta)
    elif unit == "s":
        pairs = _pairs_all(t, delta, delta * rel_tol) if all_pairs else _pairs_consecutive(t, delta)
    elif unit == "frames":
        k = int(delta)
        if k != delta:
            raise TrajectoryEvalError(f"RPE delta: a frame count must be an integer, got {delta}")
        starts = range(len(t) - k) if all_pairs else range(0, len(t) - k, k)
        pairs = [(i, i + k) for i in starts]
    else:
        raise TrajectoryEvalError(f"RPE unit: expected 'm', 's' or 'frames', got {unit!r}")
    if not pairs:
        raise TrajectoryEvalError(f"RPE: no pose pair {delta:g} {unit} apart among {len(t)} poses "
                                  f"(true path {_path_length(Q):.3f} m, {t[-1] - t[0]:.3f} s)")
    ij = np.array(pairs, dtype=np.int64)
    i, j = ij[:, 0], ij[:, 1]
    Q_rel = np.linalg.inv(Q[i]) @ Q[j]
    P_rel = np.linalg.inv(P[i]) @ P[j]
    E = np.linalg.inv(Q_rel) @ P_rel
    return RelativePoseErrors(float(delta), unit, ij, np.linalg.norm(E[:, :3, 3], axis=1),
                              _rotation_angle_deg(E[:, :3, :3]))


def _path_length(T: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)))


# --------------------------------------------------------------------------- files


def _order(x: float) -> int:
    return int(math.floor(math.log10(x)))


def check_time_bases(t_est, t_true) -> None:
    """Refuse an estimate and a truth on different time bases: their largest timestamps differ by
    :data:`TIME_BASE_ORDERS` or more orders of magnitude and the estimate's span is not inside the
    truth's (a short estimate inside a long truth is fine). The message names both magnitudes and
    guesses the units (e.g. ``estimate timestamps are ~1e18, truth ~1e2: the time bases differ by
    16 orders of magnitude (ns vs s?)``)."""
    te, tg = np.asarray(t_est, float), np.asarray(t_true, float)
    a, b = float(np.max(np.abs(te))), float(np.max(np.abs(tg)))
    if a == 0.0 or b == 0.0 or not (math.isfinite(a) and math.isfinite(b)):
        return
    if te.min() >= tg.min() - _TIME_TOL_S and te.max() <= tg.max() + _TIME_TOL_S:
        return
    oa, ob = _order(a), _order(b)
    d = abs(oa - ob)
    if abs(math.log10(a / b)) < TIME_BASE_ORDERS or d < TIME_BASE_ORDERS:
        return
    big = max(a, b)
    if big >= 1e15 or d in (8, 9, 10):
        hint = "ns vs s?"
    elif d in (5, 6, 7):
        hint = "us vs s?" if big < 1e8 else "seconds since the Unix epoch vs from the start?"
    elif d in (2, 3, 4):
        hint = "ms vs s?"
    else:
        hint = "another unit or clock origin?"
    raise TrajectoryEvalError(f"estimate timestamps are ~1e{oa}, truth ~1e{ob}: the time bases differ by {d} "
                              f"orders of magnitude ({hint}); write both in seconds on one clock")


def evaluate_tum_files(est_path, true_path, align: str = "none", match: str = "interpolate",
                       max_dt_s: float = 0.01, min_poses: int = MIN_MATCHED_POSES) -> TrajectoryErrors:
    """:func:`trajectory_errors` of two TUM files (``recon.tum.read_tum``); errors name the files.

    Refuses two different time bases (:func:`check_time_bases`) and fewer than ``min_poses``
    matched poses (default :data:`MIN_MATCHED_POSES`)."""
    from recon.tum import read_tum

    t_est, T_est = read_tum(est_path)
    t_true, T_true = read_tum(true_path)
    if t_est.size == 0:
        raise TrajectoryEvalError(f"{est_path}: no poses")
    if t_true.size == 0:
        raise TrajectoryEvalError(f"{true_path}: no poses")
    try:
        check_time_bases(t_est, t_true)
        return trajectory_errors(t_est, T_est, t_true, T_true, align=align, match=match, max_dt_s=max_dt_s,
                                 min_poses=min_poses)
    except TrajectoryEvalError as e:
        raise TrajectoryEvalError(f"{est_path} vs {true_path}: {e}") from None
