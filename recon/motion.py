"""Rig motions for moving-rig sequences: straight runs, rotations in place,
smooth random free motion and timed poses from a TUM file.

Every kind implements :class:`recon.trajectory.Trajectory` (``state(t)``,
``pose(t)``, ``velocity_world``, ``linear_acceleration_world``,
``angular_velocity_body``, ``angular_acceleration_body``) with continuous
velocity and acceleration (C2), so IMU and DVL data synthesised along it are
consistent with its poses. All start at the start pose ``T_W_L0`` at
``t = 0`` (the scene's ``rig_pose``).

- :class:`StraightTrajectory`: translation by a fixed vector (given in W; the
  scene's ``frame: body`` is turned into W with ``R_W_L0``), no rotation.
- :class:`RotationInPlaceTrajectory`: ``R_W_L(t) = Exp(a_W theta(t)) R_W_L0``
  about an axis ``a_W`` through a point ``c_W``; exact for any total angle
  (no Cayley vector, so no 150 deg limit).
- Both use the quintic smootherstep profile
  ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` on ``tau = (t - hold) / duration``
  in [0, 1]: ``s' = s'' = 0`` at both ends, so velocity and acceleration are
  continuous across the rests of ``hold_s`` before and after the motion.
- :class:`RandomMotionTrajectory`: seeded sums of sines (Cayley vector about
  L0's axes, position along W's or L0's axes), faded in and out by a
  smootherstep envelope so it starts and ends at rest at the start pose.
- :func:`poses_trajectory`: a :class:`recon.trajectory.SplineTrajectory`
  through timed poses (e.g. :func:`recon.tum.read_tum`).

:func:`trajectory_from_spec` builds one from a scene's ``motion`` section.
Units: m, rad, s; ``T_W_L`` maps L to W (docs/conventions.md).
"""

from __future__ import annotations

import math
from abc import abstractmethod
from pathlib import Path

import numpy as np

from bsl_base.checks import is_positive_finite
from bsl_base.errors import BslError
from bsl_base.rng import as_generator
from recon.se3 import check_transform, log_so3, skew
from recon.trajectory import SplineTrajectory, Trajectory, TrajectoryState, cayley_rates, cayley_to_rotation
from recon.tum import read_tum
from scenes.schema import MotionSpec, PosesFileMotion, RandomMotion, RotationMotion, StopAndGoMotion, StraightMotion

__all__ = [
    "StopAndGoTrajectory",
    "stop_and_go_waypoints",
    "ExactTrajectory",
    "MotionError",
    "RandomMotionTrajectory",
    "RotationInPlaceTrajectory",
    "StraightTrajectory",
    "poses_trajectory",
    "smootherstep",
    "trajectory_from_spec",
]


class MotionError(BslError):
    """A motion specification or pose file that cannot give a trajectory."""


def smootherstep(tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smootherstep ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` and its first two
    derivatives with respect to ``tau``; ``tau`` is clipped to [0, 1] (constant outside).

    Returns
    -------
    s, ds_dtau, d2s_dtau2 : numpy.ndarray, the shape of ``tau``
    """
    tau = np.asarray(tau, dtype=np.float64)
    inside = (tau > 0.0) & (tau < 1.0)
    x = np.clip(tau, 0.0, 1.0)
    s = x**3 * (10.0 + x * (-15.0 + 6.0 * x))
    ds = np.where(inside, 30.0 * x**2 * (1.0 - x) ** 2, 0.0)
    dds = np.where(inside, 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x), 0.0)
    return s, ds, dds


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected a finite (3,) vector, got {v!r}")
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise ValueError(f"{name}: must be non-zero")
    return v / n


def _vec3(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected a finite (3,) vector, got {v!r}")
    return v


def _positive(x, name: str, allow_zero: bool = False) -> float:
    x = float(x)
    if not (is_positive_finite(x) or (allow_zero and x == 0)):
        raise ValueError(f"{name}: expected a finite value {'>=' if allow_zero else '>'} 0, got {x!r}")
    return x


# ----------------------------------------------------------------------------- exact base


class ExactTrajectory(Trajectory):
    """A trajectory whose subclass gives rotations and body rates directly.

    Subclasses implement :meth:`_full`; :meth:`state` and the single-quantity
    accessors of :class:`recon.trajectory.Trajectory` use it instead of the
    Cayley scheme, so rotations of any size are exact.
    """

    def __init__(self, T_W_L0, t_start_s: float, t_end_s: float):
        T_W_L0 = check_transform(T_W_L0, "T_W_L0")
        super().__init__(T_W_L0[:3, :3], t_start_s, t_end_s)
        self.T_W_L0 = T_W_L0

    @abstractmethod
    def _full(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(R_W_L (N,3,3), p_W (N,3), v_W, a_W, omega_L, alpha_L)`` at times ``t`` (N,)."""

    def _evaluate(self, t):  # the Cayley path of the base class is not used
        raise NotImplementedError("ExactTrajectory evaluates through _full")

    def state(self, t) -> TrajectoryState:
        t_arr, _ = self._times(t)
        R, p, v, a, w, al = self._full(t_arr)
        T = np.zeros((t_arr.size, 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        return TrajectoryState(t_arr, T, v, a, w, al)

    def _pick(self, t, index: int):
        t_arr, scalar = self._times(t)
        x = self._full(t_arr)[index - 2]  # Trajectory's indices: 3 p, 4 v, 5 a, 6 omega, 7 alpha
        return x[0] if scalar else x


class _Profiled(ExactTrajectory):
    """Rest for ``hold_s``, move over ``duration_s`` with smootherstep, rest for ``hold_s``."""

    def __init__(self, T_W_L0, duration_s: float, hold_s: float):
        self.duration_s = _positive(duration_s, "duration_s")
        self.hold_s = _positive(hold_s, "hold_s", allow_zero=True)
        super().__init__(T_W_L0, 0.0, self.duration_s + 2.0 * self.hold_s)

    def _profile(self, t):
        s, ds, dds = smootherstep((t - self.hold_s) / self.duration_s)
        return s, ds / self.duration_s, dds / self.duration_s**2


class StraightTrajectory(_Profiled):
    """A straight run from ``T_W_L0`` by ``displacement_W_m`` without turning.

    ``p_W(t) = p_W(L0) + d_W s(t)``, ``R_W_L = R_W_L0``; ``s`` is the
    smootherstep profile over ``duration_s`` after a rest of ``hold_s`` (and a
    rest of ``hold_s`` at the end). Peak speed ``1.875 |d| / duration_s``.

    Parameters
    ----------
    T_W_L0 : array_like (4, 4)
        Start pose.
    displacement_W_m : array_like (3,)
        Translation in W, m (for a body-frame vector ``d_L`` pass ``R_W_L0 @ d_L``).
    duration_s : float
        Time of the motion, > 0.
    hold_s : float
        Rest before and after, >= 0.
    """

    def __init__(self, T_W_L0, displacement_W_m, duration_s: float, hold_s: float = 0.0):
        super().__init__(T_W_L0, duration_s, hold_s)
        self.displacement_W_m = _vec3(displacement_W_m, "displacement_W_m")

    def _full(self, t):
        s, ds, dds = self._profile(t)
        d = self.displacement_W_m
        n = t.size
        R = np.broadcast_to(self.T_W_L0[:3, :3], (n, 3, 3)).copy()
        zero = np.zeros((n, 3))
        return (R, self.T_W_L0[:3, 3] + s[:, None] * d, ds[:, None] * d, dds[:, None] * d, zero, zero.copy())


class RotationInPlaceTrajectory(_Profiled):
    """A rotation by ``angle_rad`` (any size) about the axis ``axis_W`` through ``center_W_m``.

    With ``Q(t) = Exp(a_W theta(t))`` and ``theta = angle_rad * s(t)``
    (smootherstep): ``R_W_L = Q R_W_L0 = R_W_L0 Exp(a_L theta)`` with
    ``a_L = R_W_L0^T a_W``, ``p_W = c + Q (p_W(L0) - c)``; so
    ``omega_L = a_L theta'``, ``alpha_L = a_L theta''``,
    ``v_W = theta' a_W x (p - c)``,
    ``a_W = theta'' a_W x (p - c) + theta'^2 a_W x (a_W x (p - c))``.

    Parameters
    ----------
    T_W_L0 : array_like (4, 4)
        Start pose.
    axis_W : array_like (3,)
        Rotation axis in W (normalised here); positive angles turn counter-clockwise
        looking down the axis.
    angle_rad : float
        Total angle, rad (e.g. ``2 pi`` for a full turn).
    duration_s, hold_s : float
        As for :class:`StraightTrajectory`.
    center_W_m : array_like (3,), optional
        A point on the axis, in W; default: the origin of L0.
    """

    def __init__(self, T_W_L0, axis_W, angle_rad: float, duration_s: float, hold_s: float = 0.0,
                 center_W_m=None):
        super().__init__(T_W_L0, duration_s, hold_s)
        self.axis_W = _unit(axis_W, "axis_W")
        if not math.isfinite(angle_rad):
            raise ValueError(f"angle_rad: must be finite, got {angle_rad!r}")
        self.angle_rad = float(angle_rad)
        self.center_W_m = self.T_W_L0[:3, 3].copy() if center_W_m is None else _vec3(center_W_m, "center_W_m")

    def _full(self, t):
        s, ds, dds = self._profile(t)
        th, thd, thdd = self.angle_rad * s, self.angle_rad * ds, self.angle_rad * dds
        a = self.axis_W
        K = skew(a)
        # Rodrigues for a fixed axis, batched over theta
        Q = np.eye(3) + np.sin(th)[:, None, None] * K + (1.0 - np.cos(th))[:, None, None] * (K @ K)
        R = Q @ self.T_W_L0[:3, :3]
        r = np.einsum("nij,j->ni", Q, self.T_W_L0[:3, 3] - self.center_W_m)  # p - c
        ar = np.cross(a, r)
        v = thd[:, None] * ar
        acc = thdd[:, None] * ar + (thd**2)[:, None] * np.cross(a, ar)
        a_L = self.T_W_L0[:3, :3].T @ a
        return R, self.center_W_m + r, v, acc, thd[:, None] * a_L, thdd[:, None] * a_L


# ----------------------------------------------------------------------------- random free motion


class RandomMotionTrajectory(ExactTrajectory):
    """Smooth seeded free motion around ``T_W_L0``, starting and ending at rest there.

    ``R_W_L = R_W_L0 cay(w(t) G(t))`` and ``p_W = p_W(L0) + M w(t) P(t)``:
    ``G_j``, ``P_j`` are sums of ``n_sines`` sines with frequencies drawn
    uniformly in ``frequency_hz``, random phases and random positive weights
    summing to ``tan(rotation_amplitude_rad[j] / 2)`` and
    ``translation_amplitude_m[j]``; so the rotation about L0's axis j alone
    stays within ``rotation_amplitude_rad[j]`` and the displacement along axis
    j within ``translation_amplitude_m[j]``. ``M`` is the identity
    (``frame='world'``: W's axes) or ``R_W_L0`` (``'body'``: L0's axes).
    The envelope ``w`` is a smootherstep from 0 to 1 over the first
    ``ramp_s``, 1, and back to 0 over the last ``ramp_s`` (``ramp_s = 0``: no
    fade; the motion then starts and ends moving). Derivatives are exact
    (product rule and :func:`recon.trajectory.cayley_rates`).

    Parameters
    ----------
    T_W_L0 : array_like (4, 4)
    duration_s : float
        Span [0, duration_s], > 0.
    seed : int or numpy.random.Generator
        Same seed, same trajectory.
    translation_amplitude_m : array_like (3,)
        Per-axis bounds, m, >= 0.
    rotation_amplitude_rad : array_like (3,)
        Per-axis (L0's x, y, z) bounds, rad, in [0, pi/2].
    frequency_hz : (float, float)
        Band of the sine frequencies, 0 < low <= high.
    n_sines : int
        Sines per axis, >= 1.
    ramp_s : float
        Fade-in / fade-out time, 0 <= 2 ramp_s <= duration_s.
    frame : {'world', 'body'}
        Axes of the translation amplitudes.
    pivot_L0_m : array_like (3,), optional
        The point (in L0, m) the rotation turns about, e.g. a point on the scene
        the camera keeps looking at (an orbit); default: L0's origin. Then
        ``p_W = p_W(L0) + R_W_L0 (c - cay(w G) c) + M w P``.
    """

    def __init__(self, T_W_L0, duration_s: float, seed, *, translation_amplitude_m=(0.2, 0.2, 0.05),
                 rotation_amplitude_rad=(math.radians(5), math.radians(5), math.radians(15)),
                 frequency_hz=(0.05, 0.3), n_sines: int = 3, ramp_s: float = 1.0, frame: str = "world",
                 pivot_L0_m=None):
        duration_s = _positive(duration_s, "duration_s")
        super().__init__(T_W_L0, 0.0, duration_s)
        A_t = _vec3(translation_amplitude_m, "translation_amplitude_m")
        A_r = _vec3(rotation_amplitude_rad, "rotation_amplitude_rad")
        if np.any(A_t < 0):
            raise ValueError(f"translation_amplitude_m: expected values >= 0, got {A_t}")
        if np.any(A_r < 0) or np.any(A_r > math.pi / 2 + 1e-12):
            raise ValueError(f"rotation_amplitude_rad: expected values in [0, pi/2], got {A_r}")
        lo, hi = (float(x) for x in frequency_hz)
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ValueError(f"frequency_hz: expected 0 < low <= high, got {(lo, hi)!r}")
        if int(n_sines) != n_sines or n_sines < 1:
            raise ValueError(f"n_sines: expected an integer >= 1, got {n_sines!r}")
        self.ramp_s = _positive(ramp_s, "ramp_s", allow_zero=True)
        if 2.0 * self.ramp_s > duration_s:
            raise ValueError(f"ramp_s ({ramp_s}) must be at most half of duration_s ({duration_s})")
        if frame not in ("world", "body"):
            raise ValueError(f"frame: expected 'world' or 'body', got {frame!r}")
        self.frame = frame
        self.pivot_L0_m = None if pivot_L0_m is None else _vec3(pivot_L0_m, "pivot_L0_m")
        rng = as_generator(seed)
        n = int(n_sines)

        def draw(peak):
            w = rng.uniform(0.5, 1.0, (3, n))
            return (peak[:, None] * w / w.sum(axis=1, keepdims=True),
                    2.0 * np.pi * rng.uniform(lo, hi, (3, n)), rng.uniform(0.0, 2.0 * np.pi, (3, n)))

        self._rot = draw(np.tan(A_r / 2.0))
        self._pos = draw(A_t)
        self._M = np.eye(3) if frame == "world" else self.T_W_L0[:3, :3].copy()

    @staticmethod
    def _sines(params, t):
        A, w, phi = params
        arg = w[None] * t[:, None, None] + phi[None]  # (N, 3, H)
        s, c = np.sin(arg), np.cos(arg)
        return (A * s).sum(-1), (A * w * c).sum(-1), (-A * w**2 * s).sum(-1)

    def _envelope(self, t):
        if self.ramp_s == 0.0:
            one = np.ones_like(t)
            return one, 0.0 * one, 0.0 * one
        s1, d1, dd1 = smootherstep(t / self.ramp_s)
        s2, d2, dd2 = smootherstep((self.t_end_s - t) / self.ramp_s)
        r = self.ramp_s
        # product of the rising and falling ramps (each 1 where the other varies)
        return s1 * s2, (d1 * s2 - s1 * d2) / r, (dd1 * s2 - 2.0 * d1 * d2 + s1 * dd2) / r**2

    def _full(self, t):
        e, ed, edd = (x[:, None] for x in self._envelope(t))
        G, Gd, Gdd = self._sines(self._rot, t)
        P, Pd, Pdd = self._sines(self._pos, t)
        g, gd, gdd = e * G, ed * G + e * Gd, edd * G + 2.0 * ed * Gd + e * Gdd
        q, qd, qdd = e * P, ed * P + e * Pd, edd * P + 2.0 * ed * Pd + e * Pdd
        w, al = cayley_rates(g, gd, gdd)
        R_rel = cayley_to_rotation(g)
        R0 = self.T_W_L0[:3, :3]
        M = self._M
        p, v, a = self.T_W_L0[:3, 3] + q @ M.T, qd @ M.T, qdd @ M.T
        c = self.pivot_L0_m
        if c is not None:  # turn about c: p += R0 (c - R_rel c); R_rel' = R_rel [w]x, R_rel'' = R_rel ([w]x^2 + [al]x)
            wc = np.cross(w, c)
            p = p + (c - R_rel @ c) @ R0.T
            v = v - np.einsum("nij,nj->ni", R_rel, wc) @ R0.T
            a = a - np.einsum("nij,nj->ni", R_rel, np.cross(w, wc) + np.cross(al, c)) @ R0.T
        return R0 @ R_rel, p, v, a, w, al


# ----------------------------------------------------------------------------- stop and go


class StopAndGoTrajectory(ExactTrajectory):
    """Hold at each waypoint for ``hold_s``, move to the next over ``move_s``.

    Waypoints are poses ``T_L0_Lk`` relative to ``T_W_L0`` (the first must be
    the identity). Between waypoints ``k`` and ``k + 1``, with the smootherstep
    ``s(t)`` over the move: ``R = R_k Exp(a theta_k s)`` (``a theta_k`` =
    ``log(R_k^T R_k+1)``, a constant axis in the body frame, so ``omega_L = a
    theta_k s'`` and ``alpha_L = a theta_k s''``) and ``p = p_k + (p_k+1 -
    p_k) s``. Velocity and acceleration are zero at every waypoint, so the
    trajectory is C2. Timeline: hold 0, move, hold 1, ..., hold K-1.
    """

    def __init__(self, T_W_L0, T_L0_waypoints, move_s: float, hold_s: float):
        T_W_L0 = check_transform(T_W_L0, "T_W_L0")
        W = np.asarray(T_L0_waypoints, dtype=np.float64)
        if W.ndim != 3 or W.shape[1:] != (4, 4) or W.shape[0] < 2:
            raise ValueError(f"T_L0_waypoints: expected (K >= 2, 4, 4), got {W.shape}")
        for k in range(W.shape[0]):
            check_transform(W[k], f"T_L0_waypoints[{k}]")
        if not np.allclose(W[0], np.eye(4), atol=1e-12):
            raise ValueError("T_L0_waypoints[0] must be the identity (the start pose)")
        self.move_s = _positive(move_s, "move_s")
        self.hold_s = _positive(hold_s, "hold_s")
        K = W.shape[0]
        super().__init__(T_W_L0, 0.0, K * self.hold_s + (K - 1) * self.move_s)
        T = T_W_L0[None] @ W
        self._R = T[:, :3, :3]
        self._p = T[:, :3, 3]
        self._axis_angle = np.array([log_so3(self._R[k].T @ self._R[k + 1]) for k in range(K - 1)])

    def hold_windows(self) -> np.ndarray:
        """(K, 2) start and end of each hold, s."""
        k = np.arange(self._R.shape[0])
        start = k * (self.hold_s + self.move_s)
        return np.c_[start, start + self.hold_s]

    def _full(self, t):
        period = self.hold_s + self.move_s
        K = self._R.shape[0]
        k = np.clip(np.floor(t / period).astype(int), 0, K - 1)
        tau = t - k * period - self.hold_s  # time into the move after hold k (< 0: holding)
        moving = (tau > 0) & (k < K - 1)
        kk = np.minimum(k, K - 2)
        s, ds, dds = smootherstep(np.where(moving, tau / self.move_s, 0.0))
        ds, dds = ds / self.move_s, dds / self.move_s**2
        s, ds, dds = (np.where(moving, x, 0.0) for x in (s, ds, dds))
        phi = np.where(moving[:, None], self._axis_angle[kk], 0.0)
        Rk = self._R[k]
        pk = self._p[k]
        dp = np.where(moving[:, None], self._p[np.minimum(k + 1, K - 1)] - pk, 0.0)
        from scipy.spatial.transform import Rotation

        R = Rk @ Rotation.from_rotvec(phi * s[:, None]).as_matrix()
        return (R, pk + dp * s[:, None], dp * ds[:, None], dp * dds[:, None], phi * ds[:, None],
                phi * dds[:, None])


def stop_and_go_waypoints(count: int, seed, rotation_amplitude_rad=(0.26, 0.26, 0.26),
                          translation_amplitude_m=(0.1, 0.1, 0.1), pivot_L0_m=None) -> np.ndarray:
    """(count, 4, 4) seeded waypoints ``T_L0_Lk`` (the first the identity): a rotation about
    ``pivot_L0_m`` (rotation vector uniform within the per-axis amplitudes, rad) then a
    translation uniform within ``translation_amplitude_m`` (L0's axes, m)."""
    from scipy.spatial.transform import Rotation

    rng = as_generator(seed)
    A_r = _vec3(rotation_amplitude_rad, "rotation_amplitude_rad")
    A_t = _vec3(translation_amplitude_m, "translation_amplitude_m")
    c = np.zeros(3) if pivot_L0_m is None else _vec3(pivot_L0_m, "pivot_L0_m")
    W = np.tile(np.eye(4), (int(count), 1, 1))
    for k in range(1, int(count)):
        R = Rotation.from_rotvec(rng.uniform(-1.0, 1.0, 3) * A_r).as_matrix()
        W[k, :3, :3] = R
        W[k, :3, 3] = c - R @ c + rng.uniform(-1.0, 1.0, 3) * A_t
    return W


# ----------------------------------------------------------------------------- timed poses


def poses_trajectory(t_s, T_W_L, degree: int = 3, name: str = "poses") -> SplineTrajectory:
    """A C2 (degree 3) or C4 (degree 5) spline through timed poses, shifted to start at t = 0.

    Parameters
    ----------
    t_s : array_like (N,)
        Strictly increasing times, s.
    T_W_L : array_like (N, 4, 4)
        Poses L -> W.
    degree : {3, 5}
    name : str
        Named in errors (e.g. the file).

    Raises
    ------
    MotionError
        Too few poses, times not increasing, bad transforms, or rotations more
        than :data:`recon.trajectory.MAX_ROTATION_FROM_REFERENCE_DEG` from their mean.
    """
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise MotionError(f"{name}: expected at least one timed pose")
    try:
        return SplineTrajectory(t - t[0], T_W_L, degree=degree)
    except ValueError as e:
        raise MotionError(f"{name}: {e}") from None


# ----------------------------------------------------------------------------- from a scene


def trajectory_from_spec(motion_spec, T_W_L0, base_dir=None) -> Trajectory:
    """The trajectory of a scene's ``motion`` section, starting from ``T_W_L0`` (the scene's ``rig_pose``).

    Parameters
    ----------
    motion_spec : scenes.schema.MotionSpec or one of its kinds
        (``StraightMotion``, ``RotationMotion``, ``RandomMotion``, ``PosesFileMotion``).
    T_W_L0 : array_like (4, 4)
        Start pose (``scene.rig_pose.as_matrix()``).
    base_dir : path, optional
        Folder against which a relative ``poses_file.file`` is resolved (the
        loader already makes it absolute); default: the working directory.

    Returns
    -------
    Trajectory
        Defined on [0, t_end_s].

    Raises
    ------
    MotionError
        No motion given, or a pose file that cannot be read or splined.
    """
    if motion_spec is None:
        raise MotionError("the scene has no 'motion' section (the rig does not move)")
    spec = motion_spec.params if isinstance(motion_spec, MotionSpec) else motion_spec
    T_W_L0 = check_transform(T_W_L0, "T_W_L0")
    R0 = T_W_L0[:3, :3]
    if isinstance(spec, StraightMotion):
        d = np.asarray(spec.displacement_m, float)
        d_W = R0 @ d if spec.frame == "body" else d
        return StraightTrajectory(T_W_L0, d_W, spec.duration_s, spec.hold_s)
    if isinstance(spec, RotationMotion):
        axis = np.asarray(spec.axis, float)
        if spec.frame == "body":
            axis_W = R0 @ axis
            c_W = None if spec.center_m is None else T_W_L0[:3, :3] @ np.asarray(spec.center_m, float) + T_W_L0[:3, 3]
        else:
            axis_W = axis
            c_W = None if spec.center_m is None else np.asarray(spec.center_m, float)
        return RotationInPlaceTrajectory(T_W_L0, axis_W, math.radians(spec.angle_deg), spec.duration_s,
                                         spec.hold_s, center_W_m=c_W)
    if isinstance(spec, RandomMotion):
        return RandomMotionTrajectory(
            T_W_L0, spec.duration_s, spec.seed, translation_amplitude_m=spec.translation_amplitude_m,
            rotation_amplitude_rad=np.radians(spec.rotation_amplitude_deg), frequency_hz=spec.frequency_hz,
            n_sines=spec.n_sines, ramp_s=spec.ramp_s, frame=spec.frame, pivot_L0_m=spec.pivot_m)
    if isinstance(spec, StopAndGoMotion):
        W = stop_and_go_waypoints(spec.waypoints, spec.seed, np.radians(spec.rotation_amplitude_deg),
                                  spec.translation_amplitude_m, spec.pivot_m)
        return StopAndGoTrajectory(T_W_L0, W, spec.move_s, spec.hold_s)
    if isinstance(spec, PosesFileMotion):
        path = Path(spec.file)
        if not path.is_absolute():
            path = Path(base_dir if base_dir is not None else ".") / path
        t, T = read_tum(path)
        if spec.frame == "rig":
            T = T_W_L0 @ T
        return poses_trajectory(t, T, degree=spec.degree, name=str(path))
    raise TypeError(f"motion_spec: expected a MotionSpec or one of its kinds, got {type(motion_spec).__name__}")
