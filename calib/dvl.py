"""Camera-DVL extrinsic calibration ``T_L_D`` from matched relative motions (paper Sec. III-B).

The motion pairs themselves (:class:`RelativeMotions`, local maps, GICP and
dead-reckoning motions) are :mod:`calib.dvl_motions`.

The BSL measures its own relative motion between two moments by registering
local scan maps (GICP, :mod:`recon.registration`): ``A_i = T_{L_{i-1}}_{L_i}``.
The DVL's dead reckoning (DR) measures the same motion in its frame:
``B_i = T_{D_{i-1}}_{D_i}``. With the extrinsic ``X = T_L_D`` (D -> L; the
paper's ``T_D^L``) the BSL motion seen from D is (paper Eq. 1)

    ``B_hat_i = X^-1 A_i X``

and the residual of pair ``i`` (Eq. 3; rotation first, then translation,
both in ``D_{i-1}``) is

    ``r_i = [log(R_B_i R_hat_i^T)^vee, p_B_i - p_hat_i]``  (rad, m).

``X`` minimises ``sum_i rho(r_i^T Omega_i r_i)`` (Eq. 4, the factor graph of
Fig. 3: one unary factor per pair on the single extrinsic node), with

- ``Omega_i = Sigma_i^-1`` the information of the residual: the BSL motion's
  covariance (GICP, ordering (omega, v), right perturbation in ``L_i``)
  carried to D with the adjoint of ``X^-1`` and rotated by ``R_hat_i``, plus
  the DR motion's covariance (a documented diagonal by default);
- ``rho`` a robust loss on the whitened squared norm (Huber or Cauchy) solved
  by iteratively re-weighted least squares (scipy ``least_squares``, LM, for
  each weighted problem; the weights and ``Omega_i`` are refreshed from the
  current ``X`` between solves).

Optional unknowns: the time offset ``t_d`` of the DVL clock,
``t_dvl = t_cam + t_d`` (the DR poses are interpolated at the shifted times:
C2 cubic spline of positions and scipy's ``RotationSpline``), and a DVL
velocity scale error ``k`` (``p_B`` measured = ``(1 + k)`` true).

Initialisation (closed form hand-eye, ``A X = X B``): the rotation by Kabsch
on the rotation vectors (``R_X beta_i = alpha_i``, Park and Martin 1994), the
translation (and the scale) by linear least squares on
``(R_A_i - I) t_X = R_X p_B_i - p_A_i``. With a time offset, that closed form
is scanned over a grid of offsets and the best is refined jointly.

Observability: rotation about at least two non-parallel axes is needed
(about a single axis ``a`` the rotation of ``X`` about ``a`` and its
translation along ``a`` are free); :func:`calibrate_camera_dvl` refuses
motions whose second singular value of the stacked BSL rotation vectors is
below :data:`MIN_SECOND_AXIS_ROTATION_RAD` (RMS per pair).

DVL scale: the renderer's DVL (:mod:`bsl_sensors.dvl`) draws a per-run scale
error (1-sigma 0.5 %); unmodelled, a 1 % error moved ``t_L_D`` by 15 mm in
the end-to-end test (tests/calib/test_dvl.py), estimated it left 1 mm. The
scale is observable only when the motion translates independently of its
rotation: an orbit about a point ``c`` ahead gives ``p_A ~ (R_A - I) c``,
which a scale change mimics with a shift of ``t_L_D`` along ``c``.

Evaluation (Fig. 8): :func:`evaluate_extrinsic` maps the DR motions into the
BSL frame with a given ``T_L_D`` (``X B_i X^-1``) and reports the position
error against the GICP motions per pair ("one-pair error") and along the
chained trajectory, mean and std.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from bsl_base.checks import require_positive_finite
from bsl_base.fmt import fmt_num
from bsl_base.rng import as_generator
from calib.dvl_motions import RelativeMotions, _DrInterpolator, _transforms, dvl_relative_motions
from calib.errors import CalibrationError
from recon.navdata import DvlDeadReckoning
from recon.se3 import check_transform, exp_so3, invert_transform, log_so3, rotation_about_axis, skew

__all__ = [
    "DEFAULT_BSL_SIGMA_ROTATION_RAD",
    "DEFAULT_BSL_SIGMA_TRANSLATION_M",
    "DEFAULT_DVL_SIGMA_ROTATION_RAD",
    "DEFAULT_DVL_SIGMA_TRANSLATION_M",
    "DvlCalibration",
    "ExtrinsicEvaluation",
    "MAX_MEDIAN_ANGLE_MISMATCH_RAD",
    "MIN_PAIRS",
    "MIN_SECOND_AXIS_ROTATION_RAD",
    "calibrate_camera_dvl",
    "evaluate_extrinsic",
    "hand_eye",
    "perturbed_extrinsic",
]

MIN_PAIRS = 3
"""Fewest matched motion pairs accepted (4 with the time offset or the scale as unknowns)."""

MIN_SECOND_AXIS_ROTATION_RAD = math.radians(1.0)
"""Smallest accepted second singular value of the stacked BSL rotation vectors, RMS per pair (rad)."""

MAX_MEDIAN_ANGLE_MISMATCH_RAD = math.radians(2.0)
"""Largest accepted median difference of the rotation angles of matched BSL and DVL motions, rad."""

DEFAULT_BSL_SIGMA_ROTATION_RAD = math.radians(0.01)
"""Default 1-sigma of a GICP relative rotation (per axis), rad, when no covariance is given."""

DEFAULT_BSL_SIGMA_TRANSLATION_M = 2e-4
"""Default 1-sigma of a GICP relative translation (per axis), m, when no covariance is given."""

DEFAULT_DVL_SIGMA_ROTATION_RAD = 1.5e-3
"""Default 1-sigma of a DR relative rotation (per axis), rad: AHRS drift over ~1 s (~0.09 deg)."""

DEFAULT_DVL_SIGMA_TRANSLATION_M = 2e-3
"""Default 1-sigma of a DR relative translation (per axis), m: 2 mm/s velocity noise and
0.5 % scale over ~1 s and ~0.1 m."""


# ----------------------------------------------------------------------------- small SO(3)/SE(3) helpers


def _adjoint(T: np.ndarray) -> np.ndarray:
    """Adjoint (6, 6) of ``T`` for twists ordered (omega, v): ``T exp(xi) T^-1 = exp(Ad_T xi)``."""
    R, t = T[:3, :3], T[:3, 3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[3:, 3:] = R
    Ad[3:, :3] = skew(t) @ R
    return Ad


def _rotation_error_rad(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(log_so3(R_a @ np.swapaxes(R_b, -1, -2)), axis=-1)


# ----------------------------------------------------------------------------- closed form


def hand_eye(T_L0_L1, T_D0_D1, weights=None, estimate_scale: bool = False) -> tuple[np.ndarray, float]:
    """Closed-form ``X = T_L_D`` from ``A_i X = X B_i`` (Park-Martin rotation, linear translation).

    Parameters
    ----------
    T_L0_L1, T_D0_D1 : (m, 4, 4) matched BSL and DVL motions.
    weights : (m,), optional, non-negative pair weights.
    estimate_scale : also solve the DVL scale error ``k`` (``p_B = (1 + k) p_B_true``).

    Returns
    -------
    (T_L_D (4, 4), k)  (``k = 0`` unless ``estimate_scale``).
    """
    A = _transforms("T_L0_L1", T_L0_L1)
    m = A.shape[0]
    B = _transforms("T_D0_D1", T_D0_D1, m)
    if m < 2:
        raise CalibrationError(f"hand_eye: {m} motion pair(s); needs at least 2 with non-parallel rotation axes")
    w = np.ones(m) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (m,) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise CalibrationError(f"weights: expected ({m},) finite values >= 0")
    return _hand_eye(A, B, w, estimate_scale)


def _hand_eye(A: np.ndarray, B: np.ndarray, w: np.ndarray, estimate_scale: bool) -> tuple[np.ndarray, float]:
    alpha = log_so3(A[:, :3, :3])
    beta = log_so3(B[:, :3, :3])
    M = (w[:, None] * beta).T @ alpha  # sum w beta alpha^T
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R_X = Vt.T @ D @ U.T
    sw = np.sqrt(w)[:, None, None]
    lhs = (A[:, :3, :3] - np.eye(3)) * sw
    RpB = np.einsum("ij,mj->mi", R_X, B[:, :3, 3])
    if estimate_scale:  # (R_A - I) t - mu R_X p_B = -p_A, mu = 1 / (1 + k)
        lhs = np.concatenate([lhs, -RpB[:, :, None] * sw], axis=2)
        rhs = -A[:, :3, 3] * sw[:, :, 0]
        sol = np.linalg.lstsq(lhs.reshape(-1, 4), rhs.ravel(), rcond=None)[0]
        t, k = sol[:3], 1.0 / sol[3] - 1.0
    else:
        rhs = (RpB - A[:, :3, 3]) * sw[:, :, 0]
        t, k = np.linalg.lstsq(lhs.reshape(-1, 3), rhs.ravel(), rcond=None)[0], 0.0
    X = np.eye(4)
    X[:3, :3] = R_X
    X[:3, 3] = t
    return X, float(k)


# ----------------------------------------------------------------------------- residuals


def _predicted(X: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``B_hat_i = X^-1 A_i X`` (m, 4, 4)."""
    return invert_transform(X)[None] @ A @ X[None]


def _residuals(X: np.ndarray, A: np.ndarray, B: np.ndarray, k: float = 0.0) -> np.ndarray:
    """Eq. 3 residuals (m, 6): rotation log (rad), translation difference (m), in D_{i-1}."""
    Bh = _predicted(X, A)
    r_rot = log_so3(B[:, :3, :3] @ np.swapaxes(Bh[:, :3, :3], -1, -2))
    r_t = B[:, :3, 3] - (1.0 + k) * Bh[:, :3, 3]
    return np.concatenate([r_rot, r_t], axis=1)


def _residual_covariance(X, A, cov_A, cov_B) -> np.ndarray:
    """Sigma_i (m, 6, 6) of the Eq. 3 residual at ``X`` (module docstring)."""
    Bh = _predicted(X, A)
    Ad = _adjoint(invert_transform(X))
    J = np.zeros((len(A), 6, 6))
    J[:, :3, :3] = Bh[:, :3, :3]
    J[:, 3:, 3:] = Bh[:, :3, :3]
    J = J @ Ad[None]
    return J @ cov_A @ np.swapaxes(J, -1, -2) + cov_B


def _sqrt_information(S: np.ndarray) -> np.ndarray:
    """Upper factors ``L^T`` (m, 6, 6) with ``L L^T = S^-1``: whitened ``e = L^T r``."""
    Linv = np.linalg.cholesky(S)            # S = Linv Linv^T
    return np.linalg.inv(Linv)              # (Linv^-1)^T (Linv^-1) = S^-1


def _robust_weights(s: np.ndarray, loss: str, c: float) -> np.ndarray:
    """IRLS weights ``rho'(s)`` of the whitened squared norms ``s`` (rho(s) ~ s near 0)."""
    if loss == "linear":
        return np.ones_like(s)
    if loss == "huber":
        return np.where(s <= c * c, 1.0, c / np.sqrt(np.maximum(s, 1e-300)))
    return 1.0 / (1.0 + s / (c * c))  # cauchy


def _robust_cost(s: np.ndarray, loss: str, c: float) -> float:
    if loss == "linear":
        return float(np.sum(s))
    if loss == "huber":
        return float(np.sum(np.where(s <= c * c, s, 2.0 * c * np.sqrt(s) - c * c)))
    return float(np.sum(c * c * np.log1p(s / (c * c))))


# ----------------------------------------------------------------------------- result


@dataclass(frozen=True, eq=False)
class DvlCalibration:
    """Result of :func:`calibrate_camera_dvl`.

    Attributes
    ----------
    T_L_D : (4, 4) DVL -> left camera.
    time_offset_s : ``t_d`` in ``t_dvl = t_cam + t_d``, s (0 unless estimated or given).
    scale_error : DVL scale error ``k`` (0 unless estimated).
    T_L_D_init, time_offset_init_s : the closed-form initial values.
    residuals : (m, 6) Eq. 3 residuals at the solution (rad, rad, rad, m, m, m) in ``D_{i-1}``.
    whitened_norm : (m,) ``sqrt(r_i^T Omega_i r_i)``.
    weights : (m,) final robust weights (1: inlier).
    covariance : (p, p) covariance of the unknowns ``(phi [rad] (right perturbation of R_L_D),
        t_L_D [m], [t_d s], [k])`` from the final weighted Gauss-Newton system.
    excitation_rad : second singular value of the stacked BSL rotation vectors, RMS per pair.
    iterations : IRLS re-weightings.
    estimated : names of the unknowns.
    """

    T_L_D: np.ndarray
    time_offset_s: float
    scale_error: float
    T_L_D_init: np.ndarray
    time_offset_init_s: float
    residuals: np.ndarray
    whitened_norm: np.ndarray
    weights: np.ndarray
    covariance: np.ndarray
    excitation_rad: float
    iterations: int
    estimated: tuple[str, ...] = field(default=("rotation", "translation"))

    @property
    def n_pairs(self) -> int:
        return int(self.residuals.shape[0])

    @property
    def n_downweighted(self) -> int:
        """Pairs the robust loss weighs below 0.5."""
        return int(np.sum(self.weights < 0.5))

    def residual_stats(self) -> dict[str, float]:
        """RMS / median / max of the rotation (deg) and translation (mm) residual norms, and the
        RMS whitened residual per degree of freedom (about 1 when the weights describe the noise)."""
        rot = np.rad2deg(np.linalg.norm(self.residuals[:, :3], axis=1))
        tr = 1e3 * np.linalg.norm(self.residuals[:, 3:], axis=1)
        return {"rms_rotation_deg": float(np.sqrt(np.mean(rot**2))), "median_rotation_deg": float(np.median(rot)),
                "max_rotation_deg": float(rot.max()), "rms_translation_mm": float(np.sqrt(np.mean(tr**2))),
                "median_translation_mm": float(np.median(tr)), "max_translation_mm": float(tr.max()),
                "rms_whitened_per_dof": float(np.sqrt(np.mean(self.whitened_norm**2) / 6.0))}

    @property
    def std_rotation_deg(self) -> np.ndarray:
        """(3,) 1-sigma of the rotation of ``T_L_D`` (right perturbation), deg."""
        return np.rad2deg(np.sqrt(np.diag(self.covariance)[:3]))

    @property
    def std_translation_mm(self) -> np.ndarray:
        """(3,) 1-sigma of ``t_L_D``, mm."""
        return 1e3 * np.sqrt(np.diag(self.covariance)[3:6])

    def summary(self) -> str:
        s = self.residual_stats()
        lines = [f"T_L_D from {self.n_pairs} motion pairs ({self.n_downweighted} down-weighted), "
                 f"excitation {np.rad2deg(self.excitation_rad):.2f} deg",
                 f"residuals: rotation RMS {fmt_num(s['rms_rotation_deg'], '.4f')} deg "
                 f"(max {fmt_num(s['max_rotation_deg'], '.4f')}), "
                 f"translation RMS {fmt_num(s['rms_translation_mm'], '.3f')} mm "
                 f"(max {fmt_num(s['max_translation_mm'], '.3f')}), "
                 f"whitened RMS per dof {s['rms_whitened_per_dof']:.2f}",
                 f"1-sigma: rotation {np.round(self.std_rotation_deg, 4).tolist()} deg, "
                 f"translation {np.round(self.std_translation_mm, 3).tolist()} mm"]
        if "time_offset" in self.estimated:
            lines.append(f"time offset {fmt_num(self.time_offset_s * 1e3, '+.3f')} ms")
        if "scale" in self.estimated:
            lines.append(f"DVL scale error {fmt_num(self.scale_error * 100, '+.3f')} %")
        return "\n".join(lines)


# ----------------------------------------------------------------------------- calibration


def _excitation(A: np.ndarray) -> float:
    alpha = log_so3(A[:, :3, :3])
    s = np.linalg.svd(alpha, compute_uv=False)
    return float(s[1] / math.sqrt(len(A))) if len(s) > 1 else 0.0


def _diag_cov(m: int, sigma_rot: float, sigma_t: float, name: str) -> np.ndarray:
    require_positive_finite(CalibrationError, ((f"{name}_sigma_rotation_rad", sigma_rot),
                                               (f"{name}_sigma_translation_m", sigma_t)))
    return np.broadcast_to(np.diag([sigma_rot**2] * 3 + [sigma_t**2] * 3), (m, 6, 6)).copy()


def calibrate_camera_dvl(
    bsl: RelativeMotions,
    dvl,
    *,
    T_L_D_init=None,
    estimate_time_offset: bool = False,
    time_offset_s: float = 0.0,
    max_time_offset_s: float = 0.2,
    estimate_scale: bool = False,
    dvl_covariance=None,
    dvl_sigma_rotation_rad: float = DEFAULT_DVL_SIGMA_ROTATION_RAD,
    dvl_sigma_translation_m: float = DEFAULT_DVL_SIGMA_TRANSLATION_M,
    bsl_sigma_rotation_rad: float = DEFAULT_BSL_SIGMA_ROTATION_RAD,
    bsl_sigma_translation_m: float = DEFAULT_BSL_SIGMA_TRANSLATION_M,
    loss: str = "huber",
    loss_scale: float = 3.5,
    max_reweightings: int = 20,
) -> DvlCalibration:
    """Estimate ``T_L_D`` from matched BSL and DVL relative motions (paper Eq. 1-4).

    Parameters
    ----------
    bsl : RelativeMotions
        GICP motions ``A_i = T_{L(t0)}_{L(t1)}``; their ``covariance`` (if set)
        weights the pairs, else the diagonal ``bsl_sigma_*``.
    dvl : DvlDeadReckoning or array (m, 4, 4)
        The DR output (poses ``T_D0_D`` on the DVL clock, interpolated at
        ``t + t_d``), or the matched motions ``B_i = T_{D(t0)}_{D(t1)}`` directly
        (then the time offset cannot be estimated).
    T_L_D_init : (4, 4), optional
        Initial guess; default: the closed-form hand-eye solution.
    estimate_time_offset : bool
        Solve ``t_d`` (needs a DvlDeadReckoning); the closed form is scanned over
        ``[-max_time_offset_s, max_time_offset_s]`` first.
    time_offset_s : float
        ``t_d`` used when not estimated (and the scan's centre when estimated).
    estimate_scale : bool
        Solve a DVL scale error ``k``.
    dvl_covariance : (m, 6, 6) or (6, 6), optional
        Covariance of each DR motion in the residual's coordinates (rotation
        as a left perturbation in ``D_{i-1}``, then translation); default: the
        diagonal of ``dvl_sigma_rotation_rad`` and ``dvl_sigma_translation_m``.
    loss : {'huber', 'cauchy', 'linear'}
        Robust loss on the whitened squared residual norm; ``loss_scale`` is
        its scale in sigmas (3.5: the 95 % point of chi-square with 6 dof).
    max_reweightings : int
        IRLS iterations.

    Returns
    -------
    DvlCalibration

    Raises
    ------
    CalibrationError
        Too few pairs, motions without rotation about two non-parallel axes,
        mismatched inputs, a DR span that does not cover the pairs.
    """
    if not isinstance(bsl, RelativeMotions):
        raise CalibrationError(f"bsl: expected RelativeMotions, got {type(bsl).__name__}")
    if loss not in ("huber", "cauchy", "linear"):
        raise CalibrationError(f"loss: expected 'huber', 'cauchy' or 'linear', got {loss!r}")
    if not (math.isfinite(loss_scale) and loss_scale > 0):
        raise CalibrationError(f"loss_scale: expected a finite value > 0, got {loss_scale!r}")
    m = len(bsl)
    n_extra = int(estimate_time_offset) + int(estimate_scale)
    need = MIN_PAIRS + (1 if n_extra else 0)
    if isinstance(max_reweightings, bool) or not isinstance(max_reweightings, (int, np.integer)) \
            or max_reweightings < 1:
        raise CalibrationError(f"max_reweightings: expected an integer >= 1, got {max_reweightings!r}")
    if m < need:
        raise CalibrationError(f"{m} motion pairs; calibration needs at least {need} (more pairs, rotating about "
                               f"different axes, give a better estimate)")
    A = bsl.T_L0_L1
    exc = _excitation(A)
    if exc < MIN_SECOND_AXIS_ROTATION_RAD:
        raise CalibrationError(
            f"the motions rotate about one axis only (second singular value of the rotation vectors "
            f"{math.degrees(exc):.3f} deg RMS < {math.degrees(MIN_SECOND_AXIS_ROTATION_RAD):g} deg): the extrinsic's "
            f"translation along that axis is unobservable; rotate about at least two non-parallel axes")

    if isinstance(dvl, DvlDeadReckoning):
        interp = _DrInterpolator(dvl)
        span = max_time_offset_s if estimate_time_offset else 0.0
        if not (math.isfinite(max_time_offset_s) and max_time_offset_s >= 0):
            raise CalibrationError(f"max_time_offset_s: expected a finite value >= 0, got {max_time_offset_s!r}")
        times = np.r_[bsl.t0_s, bsl.t1_s] + time_offset_s
        if not (interp.covers(times - span) and interp.covers(times + span)):
            raise CalibrationError(
                f"dvl: dead reckoning [{interp.t_s[0]:.3f}, {interp.t_s[-1]:.3f}] s does not cover the pairs "
                f"[{bsl.t0_s.min():.3f}, {bsl.t1_s.max():.3f}] s shifted by {time_offset_s:+.3f} "
                f"+- {span:.3f} s (drop the pairs at the ends or lower max_time_offset_s)")

        def motions_B(td):
            return interp.relative(bsl.t0_s, bsl.t1_s, td)
    else:
        if estimate_time_offset:
            raise CalibrationError("estimate_time_offset needs the DVL dead reckoning (DvlDeadReckoning), "
                                   "not pre-matched motions")
        B_fixed = _transforms("dvl", dvl, m)

        def motions_B(td):
            return B_fixed

    cov_A = (bsl.covariance if bsl.covariance is not None
             else _diag_cov(m, bsl_sigma_rotation_rad, bsl_sigma_translation_m, "bsl"))
    if dvl_covariance is None:
        cov_B = _diag_cov(m, dvl_sigma_rotation_rad, dvl_sigma_translation_m, "dvl")
    else:
        cov_B = np.array(dvl_covariance, dtype=np.float64)
        if cov_B.shape == (6, 6):
            cov_B = np.broadcast_to(cov_B, (m, 6, 6)).copy()
        if cov_B.shape != (m, 6, 6) or not np.all(np.isfinite(cov_B)):
            raise CalibrationError(f"dvl_covariance: expected finite (6, 6) or ({m}, 6, 6), got {cov_B.shape}")

    # --- initial values: closed form (scanned over the time offset)
    def closed_form(td):
        B = motions_B(td)
        X, k = _hand_eye(A, B, np.ones(len(A)), estimate_scale)
        S = _residual_covariance(X, A, cov_A, cov_B)
        e = np.einsum("mij,mj->mi", _sqrt_information(S), _residuals(X, A, B, k))
        return _robust_cost(np.sum(e**2, axis=1), loss, loss_scale), X, k

    if estimate_time_offset:
        dt_dr = float(np.median(np.diff(interp.t_s)))
        n_grid = int(min(401, max(21, 2 * math.ceil(max_time_offset_s / (0.25 * dt_dr)) + 1)))
        grid = time_offset_s + np.linspace(-max_time_offset_s, max_time_offset_s, n_grid)
        costs = [closed_form(td)[0] for td in grid]
        td0 = float(grid[int(np.argmin(costs))])
    else:
        td0 = float(time_offset_s)
    angle_gap = np.abs(np.linalg.norm(log_so3(A[:, :3, :3]), axis=1)
                       - np.linalg.norm(log_so3(motions_B(td0)[:, :3, :3]), axis=1))
    if np.median(angle_gap) > MAX_MEDIAN_ANGLE_MISMATCH_RAD:
        raise CalibrationError(
            f"BSL and DVL motions disagree: their rotation angles (equal for matched motions, Eq. 1) differ by "
            f"{math.degrees(float(np.median(angle_gap))):.2f} deg in the median pair (> "
            f"{math.degrees(MAX_MEDIAN_ANGLE_MISMATCH_RAD):g} deg): check the pairing, the clocks "
            f"(time offset) and DVL drop-outs")
    _, X_cf, k0 = closed_form(td0)
    if T_L_D_init is not None:
        try:
            X0 = check_transform(T_L_D_init, "T_L_D_init")
        except ValueError as e:
            raise CalibrationError(str(e)) from None
    else:
        X0 = X_cf

    # --- joint refinement: x = (phi (3), t (3), [t_d], [k]); R = R0 Exp(phi)
    R0 = X0[:3, :3].copy()
    names = ["rotation", "translation"] + (["time_offset"] if estimate_time_offset else []) + \
        (["scale"] if estimate_scale else [])

    def unpack(x):
        X = np.eye(4)
        X[:3, :3] = R0 @ exp_so3(x[:3])
        X[:3, 3] = x[3:6]
        i = 6
        td = td0
        if estimate_time_offset:
            td = td0 + x[i]
            i += 1
        k = x[i] if estimate_scale else 0.0
        return X, td, k

    x = np.r_[np.zeros(3), X0[:3, 3], np.zeros(n_extra)]
    if estimate_scale:
        x[-1] = k0
    lo = np.full(x.size, -np.inf)
    hi = np.full(x.size, np.inf)
    if estimate_time_offset:
        lo[6] = -max_time_offset_s - (td0 - time_offset_s)
        hi[6] = max_time_offset_s - (td0 - time_offset_s)
    weights = np.ones(m)
    it = 0
    for it in range(1, max_reweightings + 1):
        X, td, k = unpack(x)
        B = motions_B(td)
        Lt = _sqrt_information(_residual_covariance(X, A, cov_A, cov_B))
        e = np.einsum("mij,mj->mi", Lt, _residuals(X, A, B, k))
        weights = _robust_weights(np.sum(e**2, axis=1), loss, loss_scale)
        sw = np.sqrt(weights)[:, None]

        def fun(xx):
            XX, tdd, kk = unpack(xx)
            return (sw * np.einsum("mij,mj->mi", Lt, _residuals(XX, A, motions_B(tdd), kk))).ravel()

        bounded = estimate_time_offset
        sol = least_squares(fun, x, method="trf" if bounded else "lm", jac="3-point" if bounded else "2-point",
                            bounds=(lo, hi) if bounded else (-np.inf, np.inf), x_scale="jac",
                            xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=200 * x.size)
        step = np.abs(sol.x - x)
        x = sol.x
        if np.all(step[:6] < 1e-12) and (x.size == 6 or np.all(step[6:] < 1e-12)):
            break
        if loss == "linear" and it >= 2:
            break
    X, td, k = unpack(x)
    B = motions_B(td)
    r = _residuals(X, A, B, k)
    Lt = _sqrt_information(_residual_covariance(X, A, cov_A, cov_B))
    e = np.einsum("mij,mj->mi", Lt, r)
    s = np.sum(e**2, axis=1)
    weights = _robust_weights(s, loss, loss_scale)
    J = sol.jac  # of the weighted whitened residuals at the solution
    try:
        cov = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((x.size, x.size), np.inf)
    X[3] = [0.0, 0.0, 0.0, 1.0]
    return DvlCalibration(T_L_D=check_transform(X, "T_L_D"), time_offset_s=float(td), scale_error=float(k),
                          T_L_D_init=X0, time_offset_init_s=td0, residuals=r, whitened_norm=np.sqrt(s),
                          weights=weights, covariance=cov, excitation_rad=exc, iterations=it,
                          estimated=tuple(names))


# ----------------------------------------------------------------------------- evaluation (Fig. 8)


@dataclass(frozen=True, eq=False)
class ExtrinsicEvaluation:
    """DR motions mapped into the BSL frame with one ``T_L_D``, against the GICP motions.

    Attributes
    ----------
    pair_position_error_m : (m,) ``|p(A_i) - p(X B_i X^-1)|`` per pair (Fig. 8a), m.
    pair_rotation_error_rad : (m,) rotation angle of ``R(A_i)^T R(X B_i X^-1)``, rad.
    mean_position_error_m, std_position_error_m : over the pairs (Fig. 8b), m.
    trajectory_position_error_m : (m + 1,) position error of the chained motions
        ``T_L0_Lk`` (BSL chain vs ``X T_D0_Dk X^-1``) when the pairs form one
        chain (``t0[i] == t1[i-1]``), else None; starts at 0.
    """

    pair_position_error_m: np.ndarray
    pair_rotation_error_rad: np.ndarray
    mean_position_error_m: float
    std_position_error_m: float
    trajectory_position_error_m: np.ndarray | None

    @property
    def mean_trajectory_error_m(self) -> float | None:
        t = self.trajectory_position_error_m
        return None if t is None else float(np.mean(t[1:]))


def evaluate_extrinsic(T_L_D, bsl: RelativeMotions, dvl, time_offset_s: float = 0.0,
                       scale_error: float = 0.0) -> ExtrinsicEvaluation:
    """Fig. 8: position errors between the GICP motions and the DR motions transformed by ``T_L_D``.

    Parameters
    ----------
    T_L_D : (4, 4) the extrinsic under test (calibrated, or a physical measurement).
    bsl : RelativeMotions (held-out data: not the pairs it was calibrated on).
    dvl : DvlDeadReckoning (interpolated at ``t + time_offset_s``) or matched motions (m, 4, 4).
    scale_error : DVL scale error ``k`` to undo (``p_B / (1 + k)``).
    """
    try:
        X = check_transform(T_L_D, "T_L_D")
    except ValueError as e:
        raise CalibrationError(str(e)) from None
    if isinstance(dvl, DvlDeadReckoning):
        B = dvl_relative_motions(dvl, bsl.t0_s, bsl.t1_s, time_offset_s)
    else:
        B = _transforms("dvl", dvl, len(bsl))
    B = B.copy()
    B[:, :3, 3] /= 1.0 + scale_error
    A = bsl.T_L0_L1
    A_hat = X[None] @ B @ invert_transform(X)[None]
    pos = np.linalg.norm(A[:, :3, 3] - A_hat[:, :3, 3], axis=1)
    rot = _rotation_error_rad(A[:, :3, :3], A_hat[:, :3, :3])
    traj = None
    if len(bsl) > 1 and np.allclose(bsl.t0_s[1:], bsl.t1_s[:-1], rtol=0, atol=1e-9):
        Ta, Tb = np.eye(4), np.eye(4)
        traj = [0.0]
        for Ai, Bi in zip(A, A_hat):
            Ta, Tb = Ta @ Ai, Tb @ Bi
            traj.append(float(np.linalg.norm(Ta[:3, 3] - Tb[:3, 3])))
        traj = np.array(traj)
    return ExtrinsicEvaluation(pair_position_error_m=pos, pair_rotation_error_rad=rot,
                               mean_position_error_m=float(pos.mean()), std_position_error_m=float(pos.std()),
                               trajectory_position_error_m=traj)


def perturbed_extrinsic(T_L_D, translation_m: float = 0.01, rotation_deg: float = 2.0, seed=0) -> np.ndarray:
    """A 'physical measurement' of ``T_L_D``: the truth moved by exactly ``translation_m``
    and turned by exactly ``rotation_deg`` (about a random axis; random direction), (4, 4)."""
    rng = as_generator(seed)
    X = check_transform(T_L_D, "T_L_D")
    axis = rng.normal(size=3)
    d = rng.normal(size=3)
    out = X.copy()
    out[:3, :3] = X[:3, :3] @ rotation_about_axis(axis, math.radians(rotation_deg))
    out[:3, 3] = X[:3, 3] + translation_m * d / np.linalg.norm(d)
    return out
