"""Smooth rigid-body trajectories ``T_W_L(t)`` with exact velocity and acceleration.

Two kinds share one rotation scheme and one interface (:class:`Trajectory`):

- :class:`SplineTrajectory` interpolates timed poses (e.g. a TUM file, board
  PnP poses): positions with an interpolating B-spline of degree 3 (C2, the
  scipy ``make_interp_spline`` "not-a-knot" cubic) or 5 (C4).
- :class:`SinusoidTrajectory` is analytic (sums of sines); its derivatives are
  exact. :func:`exciting_trajectory` draws one for camera-IMU calibration.

Rotation scheme
---------------
``R_W_L(t) = R_W_ref @ cay(g(t))`` where ``R_W_ref`` is a fixed reference
rotation (for a spline: the chordal mean of the given rotations) and ``g(t)``
is the Cayley / Gibbs vector (``g = tan(angle / 2) * axis``, so
``cay(g) = I + 2 / (1 + g.g) ([g]x + [g]x^2)``) of the rotation relative to
the reference. ``g(t)`` is splined (or a sum of sines) component-wise, so the
rotation is as smooth as ``g``: C2 for the cubic spline. The map is rational
(no trigonometric 0/0 at the identity) and its rates are closed-form:

- body angular velocity ``omega_L = 2 / (1 + g.g) (g' - g x g')``,
- body angular acceleration ``alpha_L = d omega_L / dt
  = -2 s' / s^2 (g' - g x g') + 2 / s (g'' - g x g'')`` with ``s = 1 + g.g``.

Limitation: the Cayley vector is singular at 180 deg from the reference, so a
trajectory may turn at most :data:`MAX_ROTATION_FROM_REFERENCE_DEG` away from
``R_W_ref`` (split longer, e.g. full-yaw, trajectories into pieces). The
splined ``g`` does not give the geodesic (constant-rate) interpolation between
two poses; it is a smooth interpolant that passes through every pose exactly.

Conventions: ``T_W_L`` maps points in the body/left-camera frame L to the
world W (``docs/conventions.md``); times in seconds, SI units throughout.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline

from bsl_base.checks import strictly_increasing
from recon.se3 import check_transform, orthonormalize_rotation, rotation_angle, skew  # skew: public here too

__all__ = [
    "MAX_ROTATION_FROM_REFERENCE_DEG",
    "SinusoidTrajectory",
    "SplineTrajectory",
    "Trajectory",
    "TrajectoryState",
    "cayley_rates",
    "cayley_to_rotation",
    "exciting_trajectory",
    "rotation_to_cayley",
    "skew",
]

MAX_ROTATION_FROM_REFERENCE_DEG = 150.0
"""Largest rotation away from the reference rotation a trajectory may reach."""


# ----------------------------------------------------------------------------- Cayley helpers


def cayley_to_rotation(g) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of Cayley vectors ``g = tan(angle/2) axis`` (..., 3)."""
    g = np.asarray(g, dtype=np.float64)
    K = skew(g)
    s = 1.0 + np.einsum("...i,...i->...", g, g)
    return np.eye(3) + (2.0 / s)[..., None, None] * (K + K @ K)


def rotation_to_cayley(R) -> np.ndarray:
    """Cayley vectors (..., 3) of rotations (..., 3, 3): ``g = 2 vee(skew(R)) / (1 + trace R)``.

    Raises
    ------
    ValueError
        If a rotation is more than :data:`MAX_ROTATION_FROM_REFERENCE_DEG` from the identity.
    """
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R, axis1=-2, axis2=-1)
    limit = 1.0 + 2.0 * math.cos(math.radians(MAX_ROTATION_FROM_REFERENCE_DEG))
    if np.any(tr < limit):
        worst = math.degrees(float(np.max(rotation_angle(R))))
        raise ValueError(
            f"rotation of {worst:.1f} deg from the reference exceeds {MAX_ROTATION_FROM_REFERENCE_DEG:g} deg "
            "(Cayley parameterisation): split the trajectory into shorter pieces"
        )
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return vee / (1.0 + tr)[..., None]


def cayley_rates(g, g_dot, g_ddot) -> tuple[np.ndarray, np.ndarray]:
    """Body angular velocity and acceleration of ``R(t) = R0 cay(g(t))``.

    Parameters
    ----------
    g, g_dot, g_ddot : array_like, shape (..., 3)
        Cayley vector and its first and second time derivatives.

    Returns
    -------
    omega_body : numpy.ndarray, shape (..., 3)
        ``vee(R^T dR/dt)`` in rad/s (independent of the constant ``R0``).
    alpha_body : numpy.ndarray, shape (..., 3)
        Its time derivative in rad/s^2.
    """
    g, gd, gdd = (np.asarray(x, dtype=np.float64) for x in (g, g_dot, g_ddot))
    s = 1.0 + np.einsum("...i,...i->...", g, g)[..., None]
    s_dot = 2.0 * np.einsum("...i,...i->...", g, gd)[..., None]
    u = gd - np.cross(g, gd)
    omega = 2.0 / s * u
    alpha = -2.0 * s_dot / s**2 * u + 2.0 / s * (gdd - np.cross(g, gdd))
    return omega, alpha


# ----------------------------------------------------------------------------- interface


@dataclass(frozen=True, eq=False)
class TrajectoryState:
    """Pose and its derivatives at N times (all arrays have the batch axis first).

    Attributes
    ----------
    t_s : (N,) times, s.
    T_W_L : (N, 4, 4) poses (L -> W).
    v_W : (N, 3) velocity of the origin of L in W, m/s.
    a_W : (N, 3) acceleration of the origin of L in W, m/s^2.
    omega_L : (N, 3) angular velocity of L relative to W, in L, rad/s.
    alpha_L : (N, 3) its time derivative (in L), rad/s^2.

    The names before the frame convention (``velocity_world``,
    ``acceleration_world``, ``angular_velocity_body``,
    ``angular_acceleration_body``) are deprecated read-only aliases.
    """

    t_s: np.ndarray
    T_W_L: np.ndarray
    v_W: np.ndarray
    a_W: np.ndarray
    omega_L: np.ndarray
    alpha_L: np.ndarray

    @property
    def velocity_world(self) -> np.ndarray:
        """Deprecated alias of :attr:`v_W`."""
        return self.v_W

    @property
    def acceleration_world(self) -> np.ndarray:
        """Deprecated alias of :attr:`a_W`."""
        return self.a_W

    @property
    def angular_velocity_body(self) -> np.ndarray:
        """Deprecated alias of :attr:`omega_L`."""
        return self.omega_L

    @property
    def angular_acceleration_body(self) -> np.ndarray:
        """Deprecated alias of :attr:`alpha_L`."""
        return self.alpha_L


class Trajectory(ABC):
    """A C2 trajectory ``T_W_L(t) = [R_W_ref cay(g(t)), p_W(t)]``.

    Subclasses provide ``g, g', g''`` and ``p, p', p''`` at given times
    (:meth:`_evaluate`). Scalar ``t`` gives unbatched results ((4, 4), (3,));
    an array ``t`` of shape (N,) gives batched ones ((N, 4, 4), (N, 3)).
    """

    def __init__(self, R_W_ref, t_start_s: float, t_end_s: float):
        self.R_W_ref = np.array(R_W_ref, dtype=np.float64)
        self.t_start_s = float(t_start_s)
        self.t_end_s = float(t_end_s)

    @abstractmethod
    def _evaluate(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """Return ``(g, g', g'', p, p', p'')``, each (N, 3), at times ``t`` (N,)."""

    def _times(self, t) -> tuple[np.ndarray, bool]:
        t_arr = np.asarray(t, dtype=np.float64)
        scalar = t_arr.ndim == 0
        t_arr = np.atleast_1d(t_arr)
        if t_arr.ndim != 1:
            raise ValueError(f"t: expected a scalar or shape (N,), got {t_arr.shape}")
        if not np.all(np.isfinite(t_arr)):
            raise ValueError("t: contains non-finite values")
        tol = 1e-9 * max(1.0, abs(self.t_start_s), abs(self.t_end_s))
        if t_arr.size and (t_arr.min() < self.t_start_s - tol or t_arr.max() > self.t_end_s + tol):
            raise ValueError(
                f"t: [{t_arr.min():.6g}, {t_arr.max():.6g}] s is outside the trajectory's "
                f"[{self.t_start_s:.6g}, {self.t_end_s:.6g}] s"
            )
        return t_arr, scalar

    def state(self, t) -> TrajectoryState:
        """All quantities at times ``t`` (scalar or (N,)); arrays are always batched."""
        t_arr, _ = self._times(t)
        g, gd, gdd, p, v, a = self._evaluate(t_arr)
        omega, alpha = cayley_rates(g, gd, gdd)
        T = np.zeros((t_arr.size, 4, 4))
        T[:, :3, :3] = self.R_W_ref @ cayley_to_rotation(g)
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        return TrajectoryState(t_arr, T, v, a, omega, alpha)

    def _pick(self, t, index: int):
        t_arr, scalar = self._times(t)
        out = self._evaluate(t_arr)
        if index < 6:
            x = out[index]
        else:
            x = cayley_rates(*out[:3])[index - 6]
        return x[0] if scalar else x

    def pose(self, t) -> np.ndarray:
        """``T_W_L`` at ``t``: (4, 4) for a scalar, (N, 4, 4) for (N,) times."""
        t_arr, scalar = self._times(t)
        T = self.state(t_arr).T_W_L
        return T[0] if scalar else T

    def position_world(self, t) -> np.ndarray:
        """Origin of L in W, m: (3,) or (N, 3)."""
        return self._pick(t, 3)

    def velocity_world(self, t) -> np.ndarray:
        """Velocity of the origin of L in W, m/s: (3,) or (N, 3)."""
        return self._pick(t, 4)

    def linear_acceleration_world(self, t) -> np.ndarray:
        """Acceleration of the origin of L in W (no gravity), m/s^2: (3,) or (N, 3)."""
        return self._pick(t, 5)

    def angular_velocity_body(self, t) -> np.ndarray:
        """Angular velocity of L w.r.t. W expressed in L, rad/s: (3,) or (N, 3)."""
        return self._pick(t, 6)

    def angular_acceleration_body(self, t) -> np.ndarray:
        """Time derivative of :meth:`angular_velocity_body`, rad/s^2: (3,) or (N, 3)."""
        return self._pick(t, 7)


# ----------------------------------------------------------------------------- spline through poses


def _chordal_mean(R: np.ndarray) -> np.ndarray:
    return orthonormalize_rotation(R.mean(axis=0))


class SplineTrajectory(Trajectory):
    """Interpolating spline through timed poses ``T_W_L[i]`` at ``t_s[i]``.

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Strictly increasing times, s; N >= degree + 1.
    T_W_L : array_like, shape (N, 4, 4)
        Poses (L -> W).
    degree : {3, 5}
        Spline degree for both position and Cayley vector: 3 gives a C2
        trajectory (continuous acceleration and angular acceleration), 5 a C4 one.
    R_W_ref : array_like, shape (3, 3), optional
        Reference rotation; default: the chordal mean of the pose rotations.

    Raises
    ------
    ValueError
        On bad shapes, non-increasing times, too few poses, invalid transforms,
        or a rotation more than :data:`MAX_ROTATION_FROM_REFERENCE_DEG` from the reference.
    """

    def __init__(self, t_s, T_W_L, degree: int = 3, R_W_ref=None):
        t_s = np.asarray(t_s, dtype=np.float64)
        T_W_L = np.asarray(T_W_L, dtype=np.float64)
        if degree not in (3, 5):
            raise ValueError(f"degree: expected 3 or 5, got {degree!r}")
        if t_s.ndim != 1 or T_W_L.shape != (t_s.size, 4, 4):
            raise ValueError(f"t_s (N,) and T_W_L (N, 4, 4) expected, got {t_s.shape} and {T_W_L.shape}")
        if t_s.size < degree + 1:
            raise ValueError(f"need at least {degree + 1} poses for a degree-{degree} spline, got {t_s.size}")
        if not strictly_increasing(t_s):
            raise ValueError("t_s: must be finite and strictly increasing")
        for i, T in enumerate(T_W_L):
            check_transform(T, f"T_W_L[{i}]")
        R = T_W_L[:, :3, :3]
        R_ref = _chordal_mean(R) if R_W_ref is None else np.asarray(R_W_ref, dtype=np.float64)
        super().__init__(R_ref, t_s[0], t_s[-1])
        g = rotation_to_cayley(np.swapaxes(R_ref, -1, -2) @ R)
        self.degree = degree
        self._g = make_interp_spline(t_s, g, k=degree)
        self._p = make_interp_spline(t_s, T_W_L[:, :3, 3], k=degree)

    def _evaluate(self, t):
        return (self._g(t), self._g(t, 1), self._g(t, 2), self._p(t), self._p(t, 1), self._p(t, 2))


# ----------------------------------------------------------------------------- analytic sums of sines


class SinusoidTrajectory(Trajectory):
    """Analytic trajectory: ``g(t)`` and ``p(t)`` are sums of sines around a base pose.

    ``g_j(t) = sum_h A[j, h] sin(2 pi f[j, h] t + phi[j, h])`` (Cayley vector of
    ``R_W_base^T R_W_L``, component j = rotation about L's axis j near the
    base pose) and ``p_j(t) = p_base_j + sum_h B[j, h] sin(2 pi F[j, h] t + psi[j, h])``.
    Derivatives are exact. It can be evaluated at any time; ``t_start_s`` and
    ``t_end_s`` only record the intended span.

    Parameters
    ----------
    T_W_base : array_like, shape (4, 4)
        Pose at which all sines are zero.
    rot_amplitude, rot_freq_hz, rot_phase_rad : array_like, shape (3, H)
        Cayley-vector sine amplitudes (dimensionless), frequencies (Hz) and phases (rad).
    pos_amplitude_m, pos_freq_hz, pos_phase_rad : array_like, shape (3, H')
        Position sine amplitudes (m), frequencies (Hz) and phases (rad), in W.
    t_start_s, t_end_s : float
        Intended span (informational).
    """

    def __init__(self, T_W_base, rot_amplitude, rot_freq_hz, rot_phase_rad,
                 pos_amplitude_m, pos_freq_hz, pos_phase_rad, t_start_s: float = 0.0, t_end_s: float = 1.0):
        T_W_base = check_transform(T_W_base, "T_W_base")
        arrays = [np.asarray(x, dtype=np.float64) for x in
                  (rot_amplitude, rot_freq_hz, rot_phase_rad, pos_amplitude_m, pos_freq_hz, pos_phase_rad)]
        for name, x, ref in zip(("rot_freq_hz", "rot_phase_rad"), arrays[1:3], (arrays[0],) * 2):
            if x.shape != ref.shape:
                raise ValueError(f"{name}: shape {x.shape} differs from rot_amplitude's {ref.shape}")
        for name, x, ref in zip(("pos_freq_hz", "pos_phase_rad"), arrays[4:6], (arrays[3],) * 2):
            if x.shape != ref.shape:
                raise ValueError(f"{name}: shape {x.shape} differs from pos_amplitude_m's {ref.shape}")
        if arrays[0].ndim != 2 or arrays[0].shape[0] != 3 or arrays[3].ndim != 2 or arrays[3].shape[0] != 3:
            raise ValueError("sine parameters: expected shape (3, H)")
        if not all(np.all(np.isfinite(x)) for x in arrays):
            raise ValueError("sine parameters: must be finite")
        super().__init__(T_W_base[:3, :3], t_start_s, t_end_s)
        self.T_W_base = T_W_base
        self._rot = (arrays[0], 2.0 * np.pi * arrays[1], arrays[2])
        self._pos = (arrays[3], 2.0 * np.pi * arrays[4], arrays[5])

    def _times(self, t):
        t_arr = np.asarray(t, dtype=np.float64)
        scalar = t_arr.ndim == 0
        t_arr = np.atleast_1d(t_arr)
        if t_arr.ndim != 1 or not np.all(np.isfinite(t_arr)):
            raise ValueError(f"t: expected a finite scalar or shape (N,), got shape {t_arr.shape}")
        return t_arr, scalar

    @staticmethod
    def _sines(params, t):
        A, w, phi = params
        arg = w[None] * t[:, None, None] + phi[None]  # (N, 3, H)
        s, c = np.sin(arg), np.cos(arg)
        return ((A * s).sum(-1), (A * w * c).sum(-1), (-A * w**2 * s).sum(-1))

    def _evaluate(self, t):
        g, gd, gdd = self._sines(self._rot, t)
        p, v, a = self._sines(self._pos, t)
        return g, gd, gdd, p + self.T_W_base[:3, 3], v, a


def exciting_trajectory(
    duration_s: float,
    seed,
    *,
    rotation_amplitude_deg: float = 30.0,
    rotation_freq_hz: tuple[float, float] = (0.3, 1.0),
    translation_amplitude_m: float = 0.2,
    translation_freq_hz: tuple[float, float] = (0.2, 0.6),
    n_sines: int = 3,
    standoff_m: float = 0.6,
    T_W_base=None,
) -> SinusoidTrajectory:
    """Random smooth motion in front of a calibration board, exciting all six axes.

    Default scene: the board lies in W's z = 0 plane (W is z-up, so gravity is
    ``(0, 0, -g)``) with its centre at the W origin; the base camera pose is
    ``standoff_m`` above it looking straight down (L: x = W x, y = -W y,
    z = -W z). About each camera axis the rotation is a sum of ``n_sines`` sines
    with random frequencies in ``rotation_freq_hz``, phases and weights, whose
    peak is at most ``rotation_amplitude_deg`` (exactly that for a rotation about
    a single axis; the Cayley component is bounded by ``tan(amplitude / 2)``).
    Each W-axis of the position moves likewise within ``+-translation_amplitude_m``
    at frequencies in ``translation_freq_hz``.

    Parameters
    ----------
    duration_s : float
        Span, > 0 (the trajectory is analytic and can be evaluated anywhere).
    seed : int or numpy.random.Generator
        Same seed, same trajectory.
    T_W_base : array_like (4, 4), optional
        Override the base pose.

    Returns
    -------
    SinusoidTrajectory
    """
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s: expected a finite value > 0, got {duration_s!r}")
    for name, (lo, hi) in (("rotation_freq_hz", rotation_freq_hz), ("translation_freq_hz", translation_freq_hz)):
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ValueError(f"{name}: expected 0 < low <= high, got {(lo, hi)!r}")
    if not 0 <= rotation_amplitude_deg < 180:
        raise ValueError(f"rotation_amplitude_deg: expected [0, 180), got {rotation_amplitude_deg!r}")
    if not (math.isfinite(translation_amplitude_m) and translation_amplitude_m >= 0):
        raise ValueError(f"translation_amplitude_m: expected >= 0, got {translation_amplitude_m!r}")
    if int(n_sines) != n_sines or n_sines < 1:
        raise ValueError(f"n_sines: expected an integer >= 1, got {n_sines!r}")
    if isinstance(seed, np.random.Generator):
        rng = seed
    elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        rng = np.random.default_rng(int(seed))
    else:
        raise TypeError(f"seed: expected an int or a numpy Generator, got {type(seed).__name__}")
    n = int(n_sines)

    def draw(peak, band):
        w = rng.uniform(0.5, 1.0, (3, n))
        A = peak * w / w.sum(axis=1, keepdims=True)
        return A, rng.uniform(band[0], band[1], (3, n)), rng.uniform(0.0, 2.0 * np.pi, (3, n))

    rot = draw(math.tan(math.radians(rotation_amplitude_deg) / 2.0), rotation_freq_hz)
    pos = draw(translation_amplitude_m, translation_freq_hz)
    if T_W_base is None:
        T_W_base = np.diag([1.0, -1.0, -1.0, 1.0])
        T_W_base[2, 3] = standoff_m
    return SinusoidTrajectory(T_W_base, *rot, *pos, t_start_s=0.0, t_end_s=float(duration_s))
