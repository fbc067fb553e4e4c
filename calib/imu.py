"""Camera-IMU calibration (the Kalibr step of the paper): ``T_L_I`` and the time offset.

Inputs: camera poses ``T_W_L`` at camera times (board PnP in the real
pipeline; W is the board/world frame) and an IMU stream (gyro rad/s, specific
force m/s^2, in the IMU clock ``t_imu = t_cam + t_d``).

Method
------
1. Initialisation (closed form):
   - camera body rates from consecutive poses, ``omega_L = log(R_k^T R_k+1) / dt``;
     gyro rates averaged over the same intervals;
   - time offset ``t_d`` from the cross-correlation of the rate magnitudes
     ``|omega|`` (rotation-invariant), on a grid within ``+-max_time_offset_s``
     refined by a parabola;
   - ``R_L_I`` by Kabsch / SVD on the paired rate vectors; gyro bias as the mean
     residual; gravity direction from the mean specific force rotated into W.
2. Joint batch non-linear least squares over
   - a continuous-time trajectory in the IMU clock: clamped B-splines (default
     degree 5, as Kalibr's order-6 pose splines) of the position ``p_W(L)(s)`` and of
     the Cayley vector ``g(s)`` with ``R_W_L = R_W_ref cay(g)`` (same rotation
     scheme as :mod:`recon.trajectory`), knot spacing ``knot_spacing_s``;
   - ``R_L_I`` (a Cayley correction of the initial one), the lever arm ``t_L_I``,
     the time offset ``t_d``, constant gyro and accelerometer biases and the
     gravity direction in W (its magnitude is fixed).
   Residuals: each camera pose against the spline at ``s = t_cam + t_d``
   (position / ``sigma_position_m``, the skew part of ``R_meas^T R_spline`` /
   ``sigma_rotation_rad``) and every IMU sample predicted from the spline
   through ``T_L_I`` (with the lever-arm terms ``alpha x r + omega x (omega x r)``),
   weighted by the discrete noise ``sigma_c sqrt(rate)``.

   Solver: the per-sample measurement models and their exact Jacobians are
   CasADi (SX) functions, mapped over the samples; the sparse problem Jacobian
   is assembled through the spline basis and solved by Levenberg-Marquardt
   (sparse normal equations). CasADi's ``nlpsol("ipopt")`` on the same
   objective was tried and is far slower here: with an exact or Gauss-Newton
   Hessian built by CasADi's MX AD, 5 s of 400 Hz data took 30-60 s, and
   expanding to SX took minutes to build; the LM solve takes about a second.

Not modelled: bias random walk (biases are constant over the sequence), IMU
intrinsics (scale, misalignment, g-sensitivity), rolling shutter.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.interpolate import BSpline
from scipy.sparse import coo_matrix, diags
from scipy.sparse.linalg import spsolve
from scipy.spatial.transform import Rotation

from bsl_base.checks import is_positive_finite, strictly_increasing
from calib.errors import CalibrationError
from recon.se3 import check_transform, orthonormalize_rotation, transform_from
from recon.trajectory import cayley_to_rotation, rotation_to_cayley

__all__ = ["ImuCalibration", "calibrate_camera_imu", "MIN_CAMERA_POSES", "MIN_DURATION_S", "MIN_ROTATION_RATE_RAD_S"]

MIN_DURATION_S = 3.0
"""Shortest overlap of camera and IMU data accepted, s."""

MIN_CAMERA_POSES = 20
"""Fewest camera poses accepted."""

MIN_ROTATION_RATE_RAD_S = 0.05
"""Excitation threshold: RMS rotation rate, and the RMS rate about the second principal axis, rad/s."""


@dataclass(frozen=True, eq=False)
class ImuCalibration:
    """Result of :func:`calibrate_camera_imu`.

    Attributes
    ----------
    T_L_I : (4, 4) IMU -> left camera.
    time_offset_s : ``t_d`` in ``t_imu = t_cam + t_d``, s.
    gyro_bias : (3,) rad/s, in I.
    accel_bias : (3,) m/s^2, in I.
    gravity_W : (3,) gravity in W, m/s^2 (magnitude fixed to ``gravity_m_s2``).
    rms_gyro_rad_s, rms_accel_m_s2 : RMS IMU residuals per component.
    rms_position_m, rms_rotation_rad : RMS camera-pose residuals (per component / angle).
    iterations : Levenberg-Marquardt iterations.
    converged : the cost stopped decreasing (relative 1e-12) or the parameter step vanished.
    initial_T_L_I, initial_time_offset_s : the closed-form initialisation.
    excitation_rad_s : (3,) RMS camera rotation rate about the principal axes (descending).
    n_knots, knot_spacing_s, spline_degree : the trajectory spline.
    n_imu, n_camera : samples used.
    solver_status : why the solver stopped;
    solve_time_s : wall time of the whole calibration.
    """

    T_L_I: np.ndarray
    time_offset_s: float
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    gravity_W: np.ndarray
    rms_gyro_rad_s: float
    rms_accel_m_s2: float
    rms_position_m: float
    rms_rotation_rad: float
    iterations: int
    converged: bool
    initial_T_L_I: np.ndarray
    initial_time_offset_s: float
    excitation_rad_s: np.ndarray
    n_knots: int
    knot_spacing_s: float
    spline_degree: int
    n_imu: int
    n_camera: int
    solver_status: str
    solve_time_s: float

    def __post_init__(self):
        for name in ("T_L_I", "gyro_bias", "accel_bias", "gravity_W", "initial_T_L_I", "excitation_rad_s"):
            getattr(self, name).setflags(write=False)


# ----------------------------------------------------------------------------- input checks


def _positive(name: str, v) -> float:
    if not is_positive_finite(v):
        raise CalibrationError(f"{name}={v!r}: expected a finite number > 0")
    return float(v)


def _times(name: str, t) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1:
        raise CalibrationError(f"{name}: expected shape (N,), got {t.shape}")
    if not strictly_increasing(t):
        raise CalibrationError(f"{name}: timestamps must be finite and strictly increasing")
    return t


def _samples(name: str, x, n: int) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (n, 3):
        raise CalibrationError(f"{name}: expected shape ({n}, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise CalibrationError(f"{name}: contains non-finite values")
    return x


# ----------------------------------------------------------------------------- initialisation


def _camera_rates(t_cam: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Body rates over each camera interval, (M-1, 3): log(R_k^T R_k+1) / dt."""
    rel = np.swapaxes(R[:-1], 1, 2) @ R[1:]
    return Rotation.from_matrix(rel).as_rotvec() / np.diff(t_cam)[:, None]


def _cumulative(t_imu: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Trapezoidal running integral (N, 3) of the (N, 3) signal x."""
    return np.vstack([np.zeros(3), np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t_imu)[:, None], axis=0)])


def _interval_means(t_imu: np.ndarray, cum: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean over [a_k, b_k] of the signal whose running integral is ``cum`` (linear interpolation)."""
    Ia = np.stack([np.interp(a, t_imu, cum[:, j]) for j in range(3)], axis=1)
    Ib = np.stack([np.interp(b, t_imu, cum[:, j]) for j in range(3)], axis=1)
    return (Ib - Ia) / (b - a)[:, None]


def _initial_time_offset(t_cam, w_cam, t_imu, cum_gyro, max_td):
    """Offset maximising the correlation of |omega_cam| with the interval-averaged |gyro|."""
    a, b = t_cam[:-1], t_cam[1:]
    ok = (a - max_td >= t_imu[0]) & (b + max_td <= t_imu[-1])
    if ok.sum() < 10:
        raise CalibrationError(
            "camera and IMU timestamps barely overlap: check that both are in seconds on comparable clocks "
            f"(camera [{t_cam[0]:.3f}, {t_cam[-1]:.3f}] s, IMU [{t_imu[0]:.3f}, {t_imu[-1]:.3f}] s)"
        )
    a, b, wc = a[ok], b[ok], np.linalg.norm(w_cam[ok], axis=1)
    wc = (wc - wc.mean()) / (wc.std() + 1e-300)
    step = min(5e-4, max_td / 10)
    grid = np.arange(-max_td, max_td + 0.5 * step, step)
    corr = np.empty(grid.size)
    for i, td in enumerate(grid):
        wi = np.linalg.norm(_interval_means(t_imu, cum_gyro, a + td, b + td), axis=1)
        corr[i] = np.mean(wc * (wi - wi.mean()) / (wi.std() + 1e-300))
    i = int(np.argmax(corr))
    td = grid[i]
    if 0 < i < grid.size - 1:
        c0, c1, c2 = corr[i - 1:i + 2]
        den = c0 - 2 * c1 + c2
        if den < 0:
            td += 0.5 * step * (c0 - c2) / den
    return float(td)


def _kabsch(w_L: np.ndarray, w_I: np.ndarray) -> np.ndarray:
    """R_L_I minimising sum |w_L - R w_I|^2."""
    U, _, Vt = np.linalg.svd(w_L.T @ w_I)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


# ----------------------------------------------------------------------------- spline and models


def _banded_basis(knots: np.ndarray, k: int, x: np.ndarray, n_deriv: int) -> tuple[np.ndarray, np.ndarray]:
    """Non-zero B-spline basis values at each x.

    Returns
    -------
    first : (len(x),) int
        Index of the first of the k + 1 basis functions that can be non-zero at x.
    values : (n_deriv + 1, len(x), k + 1)
        ``values[nu, i, m]`` = nu-th derivative of basis function ``first[i] + m`` at ``x[i]``.
    """
    n_basis = knots.size - k - 1
    seg = np.clip(np.searchsorted(knots, x, side="right") - 1, k, n_basis - 1)
    first = seg - k
    idx = first[:, None] + np.arange(k + 1)
    spl = BSpline(knots, np.eye(n_basis), k)
    fns = [spl] + [spl.derivative(nu) for nu in range(1, n_deriv + 1)]
    values = np.empty((n_deriv + 1, x.size, k + 1))
    for lo in range(0, x.size, 2048):
        sl = slice(lo, lo + 2048)
        for nu, fn in enumerate(fns):
            values[nu, sl] = np.take_along_axis(fn(x[sl]), idx[sl], axis=1)
    return first, values


def _eval_spline(C: np.ndarray, first: np.ndarray, values_nu: np.ndarray) -> np.ndarray:
    """(N, 3) spline values from control points C (K, 3) and one derivative's banded basis (N, k + 1)."""
    idx = first[:, None] + np.arange(values_nu.shape[1])
    return np.einsum("nm,nmc->nc", values_nu, C[idx])


def _cay_sx(g):
    K = ca.skew(g)
    return ca.SX.eye(3) + 2.0 / (1.0 + ca.dot(g, g)) * (K + K @ K)


def _imu_model(R_L_I0, R_W_ref, d0, E, g_mag, sigma_g, sigma_a) -> tuple[ca.Function, ca.Function]:
    """Per-sample weighted IMU residual (6,), and (residual, Jacobians w.r.t. the spline state z (12) and theta (14)).

    z = (g, g', g'', a_W(L)); theta = (dR, r, b_g, b_a, u): R_L_I = R_L_I0 cay(dR), lever arm r = t_L_I,
    biases, gravity g_W = g_mag (d0 + E u) / |d0 + E u|.
    """
    z, th, meas = ca.SX.sym("z", 12), ca.SX.sym("theta", 14), ca.SX.sym("meas", 6)
    g, gd, gdd, a_W = z[0:3], z[3:6], z[6:9], z[9:12]
    dR, r, bg, ba, u = th[0:3], th[3:6], th[6:9], th[9:12], th[12:14]
    gdir = ca.DM(d0) + ca.DM(E) @ u
    g_W = g_mag * gdir / ca.norm_2(gdir)
    s = 1.0 + ca.dot(g, g)
    v = gd - ca.cross(g, gd)
    w = 2.0 / s * v
    alpha = -4.0 * ca.dot(g, gd) / s**2 * v + 2.0 / s * (gdd - ca.cross(g, gdd))
    f_L = _cay_sx(g).T @ (ca.DM(R_W_ref.T) @ (a_W - g_W)) + ca.cross(alpha, r) + ca.cross(w, ca.cross(w, r))
    R_I_L = (ca.DM(R_L_I0) @ _cay_sx(dR)).T
    res = ca.vertcat((R_I_L @ w + bg - meas[:3]) / sigma_g, (R_I_L @ f_L + ba - meas[3:]) / sigma_a)
    return (ca.Function("imu_res", [z, th, meas], [res]),
            ca.Function("imu_jac", [z, th, meas], [res, ca.densify(ca.jacobian(res, z)),
                                                    ca.densify(ca.jacobian(res, th))]))


def _camera_model(sigma_p: float, sigma_r: float) -> tuple[ca.Function, ca.Function]:
    """Per-pose weighted residual (6,), and (residual, Jacobian w.r.t. y = (p, g) (6)).

    Position error / sigma_p and the skew part of ``R_meas^T R_W_ref cay(g)`` / sigma_r.
    """
    y, A, p_meas = ca.SX.sym("y", 6), ca.SX.sym("A", 3, 3), ca.SX.sym("p_meas", 3)  # A = R_meas^T R_W_ref
    M = A @ _cay_sx(y[3:6])
    rot = 0.5 * ca.vertcat(M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1])
    res = ca.vertcat((y[0:3] - p_meas) / sigma_p, rot / sigma_r)
    return (ca.Function("cam_res", [y, A, p_meas], [res]),
            ca.Function("cam_jac", [y, A, p_meas], [res, ca.densify(ca.jacobian(res, y))]))


class _Mapped:
    """A CasADi function mapped over n samples, evaluated into numpy buffers (no DM conversions).

    Per-sample inputs are passed as C-contiguous (n, size) arrays (CasADi is column-major, so a
    (size, n) CasADi matrix is an (n, size) numpy array); shared inputs once. Output j comes back as
    an (n, ncol, nrow) array (each sample's matrix transposed).
    """

    def __init__(self, f: ca.Function, n: int, shared: list[bool]):
        self.f = f.map(n, shared, [False] * f.n_out())
        self.n = n
        self.out = [np.zeros((n, f.size2_out(j), f.size1_out(j))) for j in range(f.n_out())]
        self.buf, self.trigger = self.f.buffer()
        for j, o in enumerate(self.out):
            self.buf.set_res(j, memoryview(o))

    def __call__(self, *args):
        keep = [np.ascontiguousarray(a, dtype=np.float64) for a in args]
        for i, a in enumerate(keep):
            self.buf.set_arg(i, memoryview(a))
        self.trigger()
        return self.out


class _Problem:
    """Weighted residuals and Gauss-Newton normal equations for x = (Cp, Cg, theta (14), t_d).

    ``Cp``, ``Cg`` are the (K, 3) position and Cayley-vector control points, stored axis-major in x
    (``x[c * K + j] = C[j, c]``).
    """

    def __init__(self, knots, k, t_imu, meas_imu, t_cam, A_cam, p_cam, imu_f, imu_jac_f, cam_f, cam_jac_f):
        self.knots, self.k = knots, k
        self.n_basis = K = knots.size - k - 1
        self.n_x = 6 * K + 15
        self.t_cam, self.n_imu, self.n_cam = t_cam, t_imu.size, t_cam.size
        self.first_i, self.B_i = _banded_basis(knots, k, t_imu, 2)
        N, M = self.n_imu, self.n_cam
        self.imu_res = _Mapped(imu_f, N, [False, True, False])  # theta is shared by all samples
        self.imu_jac = _Mapped(imu_jac_f, N, [False, True, False])
        self.cam_res, self.cam_jac = _Mapped(cam_f, M, [False, False, False]), _Mapped(cam_jac_f, M, [False] * 3)
        self.meas_imu = np.ascontiguousarray(meas_imu)
        self.A_cam = np.ascontiguousarray(np.swapaxes(A_cam, 1, 2))  # column-major 3x3 per pose
        self.p_cam = np.ascontiguousarray(p_cam)
        k1 = k + 1
        self.n_local = 6 * k1 + 15
        self._offsets = np.r_[(np.arange(3)[:, None] * K + np.arange(k1)).ravel(),
                              (3 * K + np.arange(3)[:, None] * K + np.arange(k1)).ravel()]

    def split(self, x):
        K3 = 3 * self.n_basis
        return x[:K3].reshape(3, -1).T, x[K3:2 * K3].reshape(3, -1).T, x[2 * K3:2 * K3 + 14], x[-1]

    def _imu_state(self, Cp, Cg):
        f, B = self.first_i, self.B_i
        return np.hstack([_eval_spline(Cg, f, B[0]), _eval_spline(Cg, f, B[1]), _eval_spline(Cg, f, B[2]),
                          _eval_spline(Cp, f, B[2])])

    def _camera(self, x, n_deriv):
        Cp, Cg, _, td = self.split(x)
        # a pose pushed past an end of the spline by a change of t_d uses the end segment's polynomial
        first_c, Bc = _banded_basis(self.knots, self.k, self.t_cam + td, n_deriv)
        y = np.hstack([_eval_spline(Cp, first_c, Bc[0]), _eval_spline(Cg, first_c, Bc[0])])
        return first_c, Bc, y

    def residuals(self, x) -> np.ndarray:
        """Weighted residuals: 6 per IMU sample (gyro, accel), then 6 per camera pose (position, rotation)."""
        Cp, Cg, th, _ = self.split(x)
        r_i = self.imu_res(self._imu_state(Cp, Cg), th, self.meas_imu)[0]
        _, _, y = self._camera(x, 0)
        r_c = self.cam_res(y, self.A_cam, self.p_cam)[0]
        return np.r_[r_i.ravel(), r_c.ravel()]

    def normal_equations(self, x):
        """Residuals r, the Gauss-Newton matrix J^T J (sparse CSC) and the gradient J^T r."""
        Cp, Cg, th, _ = self.split(x)
        k1, N, M, L = self.k + 1, self.n_imu, self.n_cam, self.n_local
        r_i, Jz, Jth = self.imu_jac(self._imu_state(Cp, Cg), th, self.meas_imu)
        r_i = r_i[:, 0, :]  # (N, 6)
        Jz, Jth = Jz.transpose(0, 2, 1), Jth.transpose(0, 2, 1)  # (N, 6, 12), (N, 6, 14)
        B = self.B_i
        V_i = np.zeros((N, 6, L))
        V_i[:, :, :3 * k1] = np.einsum("nrc,nm->nrcm", Jz[:, :, 9:12], B[2]).reshape(N, 6, -1)
        V_i[:, :, 3 * k1:6 * k1] = np.einsum("nrdc,dnm->nrcm", Jz[:, :, :9].reshape(N, 6, 3, 3), B).reshape(N, 6, -1)
        V_i[:, :, 6 * k1:6 * k1 + 14] = Jth

        first_c, Bc, y = self._camera(x, 1)
        r_c, Jy = self.cam_jac(y, self.A_cam, self.p_cam)
        r_c, Jy = r_c[:, 0, :], Jy.transpose(0, 2, 1)  # (M, 6), (M, 6, 6)
        V_c = np.zeros((M, 6, L))
        V_c[:, :, :3 * k1] = np.einsum("mrc,mj->mrcj", Jy[:, :, 0:3], Bc[0]).reshape(M, 6, -1)
        V_c[:, :, 3 * k1:6 * k1] = np.einsum("mrc,mj->mrcj", Jy[:, :, 3:6], Bc[0]).reshape(M, 6, -1)
        V_c[:, :, -1] = (np.einsum("mrc,mc->mr", Jy[:, :, 0:3], _eval_spline(Cp, first_c, Bc[1]))
                         + np.einsum("mrc,mc->mr", Jy[:, :, 3:6], _eval_spline(Cg, first_c, Bc[1])))

        blocks, cols, grads = [], [], []
        shared = 6 * self.n_basis + np.arange(15)
        for first, V, r in ((self.first_i, V_i, r_i), (first_c, V_c, r_c)):
            # rows with the same first basis function touch the same columns: sum their Gram matrices
            starts = np.r_[0, np.flatnonzero(np.diff(first)) + 1]
            ends = np.r_[starts[1:], first.size]
            for s0, s1 in zip(starts, ends):
                Vg = V[s0:s1].reshape(-1, L)
                blocks.append(Vg.T @ Vg)
                grads.append(Vg.T @ r[s0:s1].ravel())
            cols.append(np.hstack([first[starts, None] + self._offsets, np.broadcast_to(shared, (starts.size, 15))]))
        cols = np.vstack(cols)
        H = coo_matrix((np.stack(blocks).ravel(), (np.repeat(cols, L, axis=1).ravel(), np.tile(cols, (1, L)).ravel())),
                       shape=(self.n_x, self.n_x)).tocsc()
        grad = np.bincount(cols.ravel(), weights=np.stack(grads).ravel(), minlength=self.n_x)
        return np.r_[r_i.ravel(), r_c.ravel()], H, grad


def _levenberg_marquardt(problem: _Problem, x0: np.ndarray, max_iterations: int):
    """Minimise 0.5 |r(x)|^2 by Levenberg-Marquardt (Marquardt's diagonal scaling).

    Returns (x, iterations, converged, reason).
    """
    x = x0.copy()
    r, H, grad = problem.normal_equations(x)
    cost = 0.5 * r @ r
    lam = 1e-6
    for it in range(1, max_iterations + 1):
        d = H.diagonal()
        while True:
            dx = -spsolve((H + diags(lam * d + 1e-12 * d.max())).tocsc(), grad)
            x_new = x + dx
            r_new = problem.residuals(x_new)
            cost_new = 0.5 * r_new @ r_new
            if np.isfinite(cost_new) and cost_new <= cost:
                break
            lam *= 10.0
            if lam > 1e10:
                return x, it, False, "no descent step found"
        decrease = cost - cost_new
        x, cost = x_new, cost_new
        lam = max(lam / 10.0, 1e-12)
        if decrease <= 1e-12 * cost + 1e-20:
            return x, it, True, "converged: cost stopped decreasing"
        r, H, grad = problem.normal_equations(x)
    return x, max_iterations, False, "iteration limit reached"


# ----------------------------------------------------------------------------- main entry


def calibrate_camera_imu(
    t_cam_s,
    T_W_L,
    t_imu_s,
    gyro_rad_s,
    accel_m_s2,
    *,
    gyro_noise_density: float,
    accel_noise_density: float,
    sigma_position_m: float = 1e-4,
    sigma_rotation_rad: float = math.radians(0.01),
    gravity_m_s2: float = 9.81,
    knot_spacing_s: float = 0.1,
    spline_degree: int = 5,
    max_time_offset_s: float = 0.1,
    max_iterations: int = 100,
) -> ImuCalibration:
    """Estimate ``T_L_I``, the time offset, IMU biases and gravity (see the module docstring).

    Parameters
    ----------
    t_cam_s : array_like (M,)
        Camera timestamps (camera clock), s, strictly increasing.
    T_W_L : array_like (M, 4, 4)
        Camera poses (L -> W), e.g. from board PnP.
    t_imu_s : array_like (N,)
        IMU timestamps (IMU clock ``t_imu = t_cam + t_d``), s.
    gyro_rad_s, accel_m_s2 : array_like (N, 3)
        Angular rate (rad/s) and specific force (m/s^2) in I.
    gyro_noise_density, accel_noise_density : float
        Continuous-time white-noise densities (rad/s/sqrt(Hz), m/s^2/sqrt(Hz)), used as weights.
    sigma_position_m, sigma_rotation_rad : float
        Camera pose noise (per axis), used as weights.
    gravity_m_s2 : float
        Gravity magnitude (fixed); its direction in W is estimated.
    knot_spacing_s : float
        Spline knot spacing, s (shorter follows faster motion; more unknowns).
    spline_degree : int
        3..7; 5 by default.
    max_time_offset_s : float
        Search range of the time-offset initialisation, +-s.
    max_iterations : int
        Levenberg-Marquardt iteration limit.

    Returns
    -------
    ImuCalibration

    Raises
    ------
    calib.errors.CalibrationError
        Bad shapes or timestamps, too short a sequence, too little rotation
        ("no motion excitation"), or accelerations far from gravity (units).
    """
    t0_wall = time.perf_counter()
    t_cam = _times("t_cam_s", t_cam_s)
    t_imu = _times("t_imu_s", t_imu_s)
    T_W_L = np.asarray(T_W_L, dtype=np.float64)
    if T_W_L.shape != (t_cam.size, 4, 4):
        raise CalibrationError(f"T_W_L: expected shape ({t_cam.size}, 4, 4), got {T_W_L.shape}")
    for i in range(t_cam.size):
        try:
            check_transform(T_W_L[i], f"T_W_L[{i}]")
        except ValueError as e:
            raise CalibrationError(str(e)) from None
    gyro = _samples("gyro_rad_s", gyro_rad_s, t_imu.size)
    accel = _samples("accel_m_s2", accel_m_s2, t_imu.size)
    sigma_cg = _positive("gyro_noise_density", gyro_noise_density)
    sigma_ca = _positive("accel_noise_density", accel_noise_density)
    sigma_p = _positive("sigma_position_m", sigma_position_m)
    sigma_r = _positive("sigma_rotation_rad", sigma_rotation_rad)
    g_mag = _positive("gravity_m_s2", gravity_m_s2)
    h = _positive("knot_spacing_s", knot_spacing_s)
    max_td = _positive("max_time_offset_s", max_time_offset_s)
    if spline_degree not in range(3, 8):
        raise CalibrationError(f"spline_degree={spline_degree!r}: expected an integer in 3..7")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
        raise CalibrationError(f"max_iterations={max_iterations!r}: expected an integer >= 1")
    k = int(spline_degree)

    if t_cam.size < MIN_CAMERA_POSES:
        raise CalibrationError(f"sequence too short: {t_cam.size} camera poses, need >= {MIN_CAMERA_POSES}")
    overlap = min(t_cam[-1], t_imu[-1]) - max(t_cam[0], t_imu[0])
    if overlap < MIN_DURATION_S:
        raise CalibrationError(
            f"sequence too short: {max(overlap, 0.0):.2f} s of overlapping camera and IMU data, "
            f"need >= {MIN_DURATION_S:g} s"
        )

    # ---- excitation and closed-form initialisation
    R_cam = T_W_L[:, :3, :3]
    w_cam = _camera_rates(t_cam, R_cam)
    excitation = np.linalg.svd(w_cam, compute_uv=False) / math.sqrt(len(w_cam))
    rms_rate = float(np.sqrt(np.mean(np.sum(w_cam**2, axis=1))))
    if rms_rate < MIN_ROTATION_RATE_RAD_S:
        raise CalibrationError(
            f"no motion excitation: camera rotation rate RMS {rms_rate:.3g} rad/s < {MIN_ROTATION_RATE_RAD_S:g} rad/s; "
            "rotate the rig about at least two axes"
        )
    if excitation[1] < MIN_ROTATION_RATE_RAD_S:
        raise CalibrationError(
            f"no motion excitation: rotation about fewer than 2 axes (rate about the second axis "
            f"{excitation[1]:.3g} rad/s < {MIN_ROTATION_RATE_RAD_S:g} rad/s), R_L_I is not observable"
        )
    cum_gyro = _cumulative(t_imu, gyro)
    td0 = _initial_time_offset(t_cam, w_cam, t_imu, cum_gyro, max_td)
    w_imu = _interval_means(t_imu, cum_gyro, t_cam[:-1] + td0, t_cam[1:] + td0)
    inside = (t_cam[:-1] + td0 >= t_imu[0]) & (t_cam[1:] + td0 <= t_imu[-1])
    R_L_I0 = _kabsch(w_cam[inside], w_imu[inside])
    bg0 = np.mean(w_imu[inside] - w_cam[inside] @ R_L_I0, axis=0)  # w_I - R_I_L w_L

    # ---- spline in the IMU clock over the overlap
    a, b = max(t_imu[0], t_cam[0] + td0), min(t_imu[-1], t_cam[-1] + td0)
    if b - a < MIN_DURATION_S:
        raise CalibrationError(
            f"sequence too short: {b - a:.2f} s of overlapping camera and IMU data after the time offset "
            f"{td0 * 1e3:.1f} ms, need >= {MIN_DURATION_S:g} s"
        )
    n_int = max(1, int(round((b - a) / h)))
    knots = np.r_[[a] * k, np.linspace(a, b, n_int + 1), [b] * k]
    n_knots = knots.size - k - 1
    margin = min(0.5 * h, 0.01)
    cam_sel = (t_cam + td0 >= a + margin) & (t_cam + td0 <= b - margin)
    imu_sel = (t_imu >= a) & (t_imu <= b)
    tc, Tc = t_cam[cam_sel], T_W_L[cam_sel]
    ti, gyro_i, accel_i = t_imu[imu_sel], gyro[imu_sel], accel[imu_sel]
    n_cam, n_imu = tc.size, ti.size
    R_W_ref = orthonormalize_rotation(Tc[:, :3, :3].mean(axis=0))
    try:
        g_meas = rotation_to_cayley(R_W_ref.T @ Tc[:, :3, :3])
    except ValueError:
        raise CalibrationError(
            "camera rotation spans more than 150 deg: use a calibration sequence that keeps the board in view"
        ) from None

    first_c, Bc = _banded_basis(knots, k, tc + td0, 0)
    D0 = np.zeros((n_cam, n_knots))
    np.put_along_axis(D0, first_c[:, None] + np.arange(k + 1), Bc[0], axis=1)
    Cp0 = np.linalg.lstsq(D0, Tc[:, :3, 3], rcond=None)[0]
    Cg0 = np.linalg.lstsq(D0, g_meas, rcond=None)[0]

    # gravity direction: mean over IMU samples of a_W(L) - R_W_I f (lever arm ignored)
    first_i, Bi = _banded_basis(knots, k, ti, 2)
    R_W_L_i = R_W_ref @ cayley_to_rotation(_eval_spline(Cg0, first_i, Bi[0]))
    g_est = np.mean(_eval_spline(Cp0, first_i, Bi[2]) - np.einsum("nij,nj->ni", R_W_L_i @ R_L_I0, accel_i), axis=0)
    if not 0.5 * g_mag < np.linalg.norm(g_est) < 2.0 * g_mag:
        raise CalibrationError(
            f"mean specific force {np.linalg.norm(g_est):.3g} m/s^2 is far from gravity {g_mag:g} m/s^2: "
            "accel_m_s2 must be in m/s^2 (not g)"
        )
    d0 = g_est / np.linalg.norm(g_est)
    E = np.linalg.svd(d0[None])[2][1:].T  # (3, 2) orthonormal basis of the plane normal to d0

    # ---- joint non-linear least squares
    rate = 1.0 / float(np.median(np.diff(ti)))
    sigma_g, sigma_a = sigma_cg * math.sqrt(rate), sigma_ca * math.sqrt(rate)
    problem = _Problem(
        knots, k, ti, np.c_[gyro_i, accel_i], tc, np.swapaxes(Tc[:, :3, :3], 1, 2) @ R_W_ref, Tc[:, :3, 3],
        *_imu_model(R_L_I0, R_W_ref, d0, E, g_mag, sigma_g, sigma_a), *_camera_model(sigma_p, sigma_r),
    )
    x0 = np.r_[Cp0.T.ravel(), Cg0.T.ravel(), np.zeros(6), bg0, np.zeros(3), np.zeros(2), td0]
    xs, iterations, converged, reason = _levenberg_marquardt(problem, x0, int(max_iterations))

    # ---- unpack
    _, _, th, td = problem.split(xs)
    R_L_I = orthonormalize_rotation(R_L_I0 @ cayley_to_rotation(th[0:3]))
    gdir = d0 + E @ th[12:14]
    r_all = problem.residuals(xs)
    r_imu, r_cam = r_all[:6 * n_imu].reshape(n_imu, 6), r_all[6 * n_imu:].reshape(n_cam, 6)
    return ImuCalibration(
        T_L_I=transform_from(R_L_I, th[3:6]),
        time_offset_s=float(td),
        gyro_bias=th[6:9].copy(),
        accel_bias=th[9:12].copy(),
        gravity_W=g_mag * gdir / np.linalg.norm(gdir),
        rms_gyro_rad_s=float(np.sqrt(np.mean(r_imu[:, :3] ** 2)) * sigma_g),
        rms_accel_m_s2=float(np.sqrt(np.mean(r_imu[:, 3:] ** 2)) * sigma_a),
        rms_position_m=float(np.sqrt(np.mean(r_cam[:, :3] ** 2)) * sigma_p),
        rms_rotation_rad=float(np.sqrt(np.mean(np.sum(r_cam[:, 3:] ** 2, axis=1))) * sigma_r),
        iterations=int(iterations),
        converged=bool(converged),
        initial_T_L_I=transform_from(R_L_I0, np.zeros(3)),
        initial_time_offset_s=float(td0),
        excitation_rad_s=excitation,
        n_knots=int(n_knots),
        knot_spacing_s=float((b - a) / n_int),
        spline_degree=k,
        n_imu=int(n_imu),
        n_camera=int(n_cam),
        solver_status=reason,
        solve_time_s=time.perf_counter() - t0_wall,
    )
