"""Pressure (depth) sensor synthesis: Pascal's law, white noise and the sensor's resolution.

Model, for a sensor whose origin sits at ``t_L_P`` in the left camera frame
(``T_L_P``: pressure sensor -> camera):

- depth ``h = max(surface_z_m - z_W(P), 0)`` (W is z-up; above the surface
  the sensor reads the air pressure);
- ``p = p_surface + rho g h`` (:func:`recon.navdata.pressure_from_depth`);
- noise: ``p + N(0, sigma_pa^2)``, then quantisation to multiples of
  ``resolution_pa`` (round to nearest).

Defaults (:class:`PressureNoise`): the paper's resolving power of 0.2 mbar
(Table I), 20 Pa, which is also the RMS noise of the Blue Robotics Bar30
(TE MS5837-30BA) at its finest oversampling (OSR 8192); 20 Pa is about 2 mm
of fresh water. Quantisation counts as noise: ``noise=None`` gives exact
pressures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bsl_base.checks import strictly_increasing
from bsl_base.rng import as_generator
from bsl_sensors.imu import GRAVITY_M_S2
from recon.navdata import STANDARD_ATMOSPHERE_PA, PressureStream, pressure_from_depth
from recon.se3 import check_transform
from recon.trajectory import Trajectory
from scenes.schema import PressureNoiseSpec

__all__ = ["PressureNoise", "sensor_depth", "synthesize_pressure"]

@dataclass(frozen=True)
class PressureNoise:
    """Pressure sensor noise: white ``sigma_pa`` (Pa) and resolution ``resolution_pa`` (Pa, 0: none)."""

    sigma_pa: float = 100.0 * PressureNoiseSpec().sigma_mbar  # defaults: the scene schema's (mbar there)
    resolution_pa: float = 100.0 * PressureNoiseSpec().resolution_mbar

    def __post_init__(self):
        for name in ("sigma_pa", "resolution_pa"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"PressureNoise.{name}={v!r}: expected a finite number >= 0")


def sensor_depth(trajectory: Trajectory, t_s, T_L_P, surface_z_m: float) -> np.ndarray:
    """(N,) depth of the sensor's origin below ``surface_z_m``, m (0 above the surface)."""
    T_L_P = check_transform(T_L_P, "T_L_P")
    if not math.isfinite(surface_z_m):
        raise ValueError(f"surface_z_m: must be finite, got {surface_z_m!r}")
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"t_s: expected shape (N,) with N >= 1, got {t.shape}")
    if not strictly_increasing(t):
        raise ValueError("t_s: must be finite and strictly increasing")
    T_W_L = trajectory.pose(t)
    z = T_W_L[:, 2, :3] @ T_L_P[:3, 3] + T_W_L[:, 2, 3]
    return np.maximum(surface_z_m - z, 0.0)


def synthesize_pressure(trajectory: Trajectory, t_s, T_L_P, surface_z_m: float, density_kg_m3: float,
                        noise: PressureNoise | None = None, rng=None, *,
                        surface_pa: float = STANDARD_ATMOSPHERE_PA,
                        gravity_m_s2: float = GRAVITY_M_S2) -> PressureStream:
    """Absolute pressure at the sensor along ``trajectory`` (model: module docstring).

    Parameters
    ----------
    trajectory : recon.trajectory.Trajectory
        ``T_W_L(t)`` (W z-up), camera clock.
    t_s : array_like (N,)
        Strictly increasing sample times, s.
    T_L_P : array_like (4, 4)
        Pressure sensor -> left camera (only its translation matters).
    surface_z_m : float
        Height of the water surface in W, m.
    density_kg_m3 : float
        Water density (:data:`recon.navdata.WATER_DENSITY_KG_M3`), > 0.
    noise : PressureNoise, optional
        None: exact pressures.
    rng : int or numpy.random.Generator
        Required with ``noise``.
    surface_pa, gravity_m_s2 : float
        Air pressure at the surface (Pa) and gravity (m/s^2).

    Returns
    -------
    recon.navdata.PressureStream
    """
    if not (math.isfinite(density_kg_m3) and density_kg_m3 > 0):
        raise ValueError(f"density_kg_m3: expected a finite value > 0, got {density_kg_m3!r}")
    t = np.asarray(t_s, dtype=np.float64)
    p = pressure_from_depth(sensor_depth(trajectory, t, T_L_P, surface_z_m), density_kg_m3, surface_pa, gravity_m_s2)
    if noise is not None:
        if rng is None:
            raise ValueError("rng: a seed or numpy Generator is required when noise is given")
        p = p + noise.sigma_pa * as_generator(rng).standard_normal(p.shape)
        if noise.resolution_pa > 0:
            p = noise.resolution_pa * np.round(p / noise.resolution_pa)
    return PressureStream(t, p)
