"""Controllers of the vehicle (paper Sec. V-C: classical PID) and their measured inputs.

:class:`VelocityController`: PI loops on the body velocity the DVL measures
and the yaw rate the IMU's gyroscope measures (:func:`body_velocity_from_dvl`,
:func:`yaw_rate_from_gyro`); :class:`PositionController`: proportional loops
on a pose *estimate* (the fused state), so the loop suffers the estimator's
errors. Frames: W z-up world, V vehicle body (x forward, y left, z up); the
dynamics they drive are :mod:`nav.vehicle`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bsl_base.checks import require_positive_finite
from nav.vehicle import VehicleError, VehicleParams, _vec, axis_force_range, wrap_angle
from recon.se3 import check_transform

__all__ = ["PID", "PositionController", "VelocityController", "body_velocity_from_dvl", "yaw_rate_from_gyro"]


# ----------------------------------------------------------------------------- measurements -> controller inputs


def body_velocity_from_dvl(velocity_D, yaw_rate: float, T_V_D) -> np.ndarray:
    """Velocity of V's origin in V (3,) from a DVL velocity (3,) of D's origin
    in D, m/s: ``R_V_D v_D - omega x t_V_D`` with ``omega = (0, 0, yaw_rate)``
    (level vehicle; rad/s, from the gyroscope). ``T_V_D = T_V_L T_L_D``."""
    T = check_transform(T_V_D, "T_V_D")
    v = T[:3, :3] @ _vec(velocity_D, 3, "velocity_D")
    return v - np.cross([0.0, 0.0, float(yaw_rate)], T[:3, 3])


def yaw_rate_from_gyro(omega_I, T_V_I) -> float:
    """Yaw rate (rad/s) from a gyroscope reading (3,) in the IMU frame I:
    the z component of ``R_V_I omega_I``. ``T_V_I = T_V_L T_L_I``."""
    T = check_transform(T_V_I, "T_V_I")
    return float((T[:3, :3] @ _vec(omega_I, 3, "omega_I"))[2])


# ----------------------------------------------------------------------------- controllers


@dataclass
class PID:
    """One PID loop with output limits and conditional integration (anti-windup).

    ``out = kp e + ki integral(e) + kd de/dt`` (``de/dt`` from consecutive
    errors, or given), clipped to ``[out_min, out_max]``; the integral
    stops growing while the output saturates in the direction of the error.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    out_min: float = -math.inf
    out_max: float = math.inf
    integral: float = 0.0
    _last_error: float | None = field(default=None, repr=False)

    def reset(self) -> None:
        self.integral, self._last_error = 0.0, None

    def update(self, error: float, dt_s: float, derivative: float | None = None) -> float:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise VehicleError(f"dt_s: expected a finite value > 0, got {dt_s!r}")
        if derivative is None:
            derivative = 0.0 if self._last_error is None else (error - self._last_error) / dt_s
        self._last_error = error
        trial = self.integral + error * dt_s
        raw = self.kp * error + self.ki * trial + self.kd * derivative
        out = min(max(raw, self.out_min), self.out_max)
        if out == raw or (raw > out) != (error > 0):  # not saturated, or the error unwinds it
            self.integral = trial
        return out


def _velocity_gains(params: VehicleParams, bandwidth_rad_s: float) -> list[tuple[float, float]]:
    """PI gains per axis placing both closed-loop poles at -bandwidth for the
    low-speed linearised plant ``m dnu/dt = tau - d nu``: ``kp = 2 w m - d``, ``ki = w^2 m``."""
    m = params.inertia
    d = np.asarray(params.linear_damping, dtype=np.float64)
    w = bandwidth_rad_s
    return [(max(2 * w * mi - di, 0.0), w * w * mi) for mi, di in zip(m, d)]


class VelocityController:
    """Inner loops: PI on surge, sway, heave velocity (measured, e.g. by the
    DVL, in V) and on yaw rate (the gyroscope), plus feed-forward of the
    net buoyancy. Output: the desired (X, Y, Z, N).

    Parameters
    ----------
    params : VehicleParams, the model the gains are designed for.
    bandwidth_rad_s : float, closed-loop bandwidth of each loop (default 2 rad/s).
    """

    def __init__(self, params: VehicleParams | None = None, bandwidth_rad_s: float = 2.0):
        self.params = VehicleParams() if params is None else params
        if not (math.isfinite(bandwidth_rad_s) and bandwidth_rad_s > 0):
            raise VehicleError(f"bandwidth_rad_s: expected > 0, got {bandwidth_rad_s!r}")
        # anti-windup at what the thrusters can give on each axis (heave: less the buoyancy feed-forward)
        rng = [axis_force_range(self.params, k) for k in range(4)]
        nb = self.params.net_buoyancy_n
        rng[2] = (rng[2][0] + nb, rng[2][1] + nb)
        self.loops = [PID(kp, ki, out_min=lo, out_max=hi)
                      for (kp, ki), (lo, hi) in zip(_velocity_gains(self.params, bandwidth_rad_s), rng)]

    def reset(self) -> None:
        for p in self.loops:
            p.reset()

    def update(self, dt_s: float, nu_desired, velocity_V, yaw_rate: float) -> np.ndarray:
        """Desired (X, Y, Z, N) from the desired (u, v, w, r) and the measured
        body velocity (3,) m/s and yaw rate rad/s."""
        nd = _vec(nu_desired, 4, "nu_desired")
        meas = np.r_[_vec(velocity_V, 3, "velocity_V"), float(yaw_rate)]
        tau = np.array([loop.update(float(e), dt_s) for loop, e in zip(self.loops, nd - meas)])
        tau[2] -= self.params.net_buoyancy_n
        return tau


class PositionController:
    """Outer loops on a pose estimate: proportional position and heading
    control giving the desired body velocity for :class:`VelocityController`.

    ``v_W = k_pos (p_set - p_est)``, its horizontal part limited to
    ``max_speed_m_s`` and its vertical part to ``max_heave_m_s``, turned into
    the body frame by the *estimated* heading; ``r = k_yaw wrap(psi_set - psi_est)``
    limited to ``max_yaw_rate``.
    """

    def __init__(self, k_pos: float = 0.5, k_yaw: float = 0.8, max_speed_m_s: float = 0.1,
                 max_heave_m_s: float = 0.1, max_yaw_rate: float = 0.3):
        require_positive_finite(VehicleError, (("k_pos", k_pos), ("k_yaw", k_yaw), ("max_speed_m_s", max_speed_m_s),
                                               ("max_heave_m_s", max_heave_m_s), ("max_yaw_rate", max_yaw_rate)))
        self.k_pos, self.k_yaw = k_pos, k_yaw
        self.max_speed_m_s, self.max_heave_m_s, self.max_yaw_rate = max_speed_m_s, max_heave_m_s, max_yaw_rate

    def update(self, position_est_W, yaw_est_rad: float, position_set_W, yaw_set_rad: float | None) -> np.ndarray:
        """Desired (u, v, w, r) in V. ``yaw_set_rad`` None: keep the heading (r = 0)."""
        e = _vec(position_set_W, 3, "position_set_W") - _vec(position_est_W, 3, "position_est_W")
        v = self.k_pos * e
        sp = float(np.hypot(v[0], v[1]))
        if sp > self.max_speed_m_s:
            v[:2] *= self.max_speed_m_s / sp
        v[2] = min(max(v[2], -self.max_heave_m_s), self.max_heave_m_s)
        c, s = math.cos(yaw_est_rad), math.sin(yaw_est_rad)
        u, w_ = c * v[0] + s * v[1], -s * v[0] + c * v[1]
        r = 0.0 if yaw_set_rad is None else float(np.clip(self.k_yaw * wrap_angle(yaw_set_rad - yaw_est_rad),
                                                          -self.max_yaw_rate, self.max_yaw_rate))
        return np.array([u, w_, v[2], r])
