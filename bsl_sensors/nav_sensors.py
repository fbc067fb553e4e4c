"""All navigation sensors along one trajectory, on one clock, from a scene's ``navigation`` section.

- :func:`sensor_times`: camera, scan, IMU, DVL and pressure timestamps
  ``t_start + k / rate`` (the paper's 100 / 40 / 400 / 12 / 60 Hz by default),
  all on the camera clock and all starting at ``t_start``.
- :func:`synthesize_nav`: IMU (:func:`bsl_sensors.imu.synthesize_imu`), DVL
  velocity and dead reckoning (:mod:`bsl_sensors.dvl`) and pressure
  (:mod:`bsl_sensors.pressure`) as :class:`recon.navdata.NavStreams`. A sensor
  the rig does not have (no ``T_L_I`` / ``T_L_D``) gives None; the pressure
  sensor is always there (at ``rig.pressure_sensor_pose()``).

The stream files (``imu.csv``, ``dvl.csv``, ``dvl_dr.tum``, ``pressure.csv``, ``poses_gt.tum``) are
written by :mod:`bsl_dataset.moving_rig`.

Seeds: each sensor draws from its own generator,
``SeedSequence(seed, spawn_key=(k,))`` with a fixed ``k`` per sensor
(:data:`SENSOR_STREAM_KEYS`), so changing one sensor's settings never
changes another sensor's noise; same scene, trajectory and seed, same bytes.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from bsl_sensors.dvl import DvlBeams, DvlNoise, synthesize_dvl, synthesize_dvl_dead_reckoning
from bsl_sensors.imu import ImuNoise, imu_timestamps, synthesize_imu
from bsl_sensors.pressure import PressureNoise, synthesize_pressure
from recon.navdata import WATER_DENSITY_KG_M3, NavStreams
from recon.trajectory import Trajectory

__all__ = [
    "SENSORS",
    "SENSOR_STREAM_KEYS",
    "dvl_beams_from_spec",
    "dvl_noise_from_spec",
    "imu_noise_from_spec",
    "pressure_noise_from_spec",
    "sensor_generators",
    "sensor_times",
    "synthesize_nav",
]

SENSORS = ("camera", "scan", "imu", "dvl", "pressure")
"""The clocked streams :func:`sensor_times` stamps."""

SENSOR_STREAM_KEYS = {"imu": 0, "dvl": 1, "dvl_dr": 2, "pressure": 3}
"""Spawn key of each sensor's random sub-stream (fixed: never renumber)."""


def sensor_times(t_start_s: float, t_end_s: float, rates) -> dict[str, np.ndarray]:
    """Timestamps of every sensor on one clock, s.

    Parameters
    ----------
    t_start_s, t_end_s : float
        Span; every stream starts at ``t_start_s`` and ends at or before ``t_end_s``
        (inclusive within 1e-9 s).
    rates : scenes.schema.NavRates or mapping
        Rates in Hz for the names in :data:`SENSORS` (a mapping may hold a subset).

    Returns
    -------
    dict
        name -> (N,) times ``t_start_s + k / rate``.
    """
    if isinstance(rates, Mapping):
        items = dict(rates)
    else:
        items = {name: getattr(rates, name) for name in SENSORS}
    unknown = set(items) - set(SENSORS)
    if unknown:
        raise ValueError(f"rates: unknown sensor(s) {', '.join(sorted(unknown))}; expected {', '.join(SENSORS)}")
    return {name: imu_timestamps(float(t_start_s), float(t_end_s), float(rate)) for name, rate in items.items()}


def imu_noise_from_spec(nav) -> ImuNoise | None:
    """The :class:`bsl_sensors.imu.ImuNoise` of a ``NavigationSpec`` (None when noise is off)."""
    return ImuNoise(**nav.imu.model_dump()) if nav.noise else None


def dvl_noise_from_spec(nav) -> DvlNoise | None:
    """The :class:`bsl_sensors.dvl.DvlNoise` of a ``NavigationSpec`` (None when noise is off)."""
    if not nav.noise:
        return None
    d = nav.dvl
    return DvlNoise(d.velocity_sigma_m_s, d.scale_factor_sigma, d.heading_random_walk_rad_per_sqrt_s)


def dvl_beams_from_spec(nav) -> DvlBeams:
    """The :class:`bsl_sensors.dvl.DvlBeams` of a ``NavigationSpec`` (geometry: independent of the noise switch)."""
    d = nav.dvl
    return DvlBeams(d.beam_angle_deg, d.beam_azimuth_deg, d.min_range_m, d.max_range_m)


def pressure_noise_from_spec(nav) -> PressureNoise | None:
    """The :class:`bsl_sensors.pressure.PressureNoise` of a ``NavigationSpec`` (mbar -> Pa; None when noise is off)."""
    if not nav.noise:
        return None
    return PressureNoise(sigma_pa=100.0 * nav.pressure.sigma_mbar, resolution_pa=100.0 * nav.pressure.resolution_mbar)


def sensor_generators(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per sensor (:data:`SENSOR_STREAM_KEYS`) from an int seed."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise TypeError(f"seed: expected an int >= 0, got {seed!r}")
    return {name: np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(k,)))
            for name, k in SENSOR_STREAM_KEYS.items()}


def synthesize_nav(scene_spec, trajectory: Trajectory, caster=None, seed: int | None = None,
                   times: dict | None = None) -> NavStreams:
    """IMU, DVL (velocity and dead reckoning) and pressure along ``trajectory``.

    Parameters
    ----------
    scene_spec : scenes.schema.SceneSpec
        Its ``rig`` (``T_L_I``, ``T_L_D``, ``pressure_sensor_pose()``) and
        ``navigation`` (rates, noise, water, surface) are used.
    trajectory : recon.trajectory.Trajectory
        ``T_W_L(t)``, W z-up, camera clock (e.g. :func:`recon.motion.trajectory_from_spec`).
    caster : object with ``cast(origins, dirs)``, needed when the rig has a DVL
        The surfaces the DVL beams hit (first hits of world-frame rays: ``(t, points, target)``), e.g.
        ``renderer.groundtruth.SceneRaycaster(scenes.geometry.scene_meshes(scene_spec))``, which the
        renderer's callers pass (this package does not ray-cast itself).
    seed : int, optional
        Default: ``scene_spec.seed``.
    times : dict, optional
        Stream times (as :func:`sensor_times` returns); default: the
        navigation rates over ``[trajectory.t_start_s, trajectory.t_end_s]``.

    Returns
    -------
    recon.navdata.NavStreams
        ``imu`` (None without ``T_L_I``), ``dvl`` and ``dvl_dr`` (None without
        ``T_L_D``), ``pressure``.
    """
    nav = scene_spec.navigation
    rig = scene_spec.rig
    seed = scene_spec.seed if seed is None else seed
    rngs = sensor_generators(seed)
    if times is None:
        times = sensor_times(trajectory.t_start_s, trajectory.t_end_s, nav.rates_hz)
    need = ["pressure"] + (["imu"] if rig.T_L_I is not None else []) + (["dvl"] if rig.T_L_D is not None else [])
    missing = [k for k in need if k not in times]
    if missing:
        raise ValueError(f"times: missing {', '.join(missing)} (give every stream of this rig, see sensor_times)")
    if rig.T_L_D is not None and caster is None:
        raise ValueError("caster: the rig has a DVL; pass the surfaces its beams hit (e.g. "
                         "renderer.groundtruth.SceneRaycaster(scenes.geometry.scene_meshes(scene)))")

    imu = None
    if rig.T_L_I is not None:
        imu = synthesize_imu(trajectory, rig.T_L_I.as_matrix(), times["imu"], noise=imu_noise_from_spec(nav),
                             seed=rngs["imu"]).as_stream()
    dvl = dvl_dr = None
    if rig.T_L_D is not None:
        T_L_D = rig.T_L_D.as_matrix()
        noise = dvl_noise_from_spec(nav)
        beams = dvl_beams_from_spec(nav)
        dvl = synthesize_dvl(trajectory, T_L_D, times["dvl"], caster, noise, rngs["dvl"], beams=beams)
        dvl_dr = synthesize_dvl_dead_reckoning(trajectory, T_L_D, caster=caster, noise=noise, rng=rngs["dvl_dr"],
                                               beams=beams, dvl=dvl)
    pressure = synthesize_pressure(trajectory, times["pressure"], rig.pressure_sensor_pose(), nav.surface_z_m,
                                   WATER_DENSITY_KG_M3[nav.water], pressure_noise_from_spec(nav), rngs["pressure"])
    return NavStreams(imu=imu, dvl=dvl, pressure=pressure, dvl_dr=dvl_dr)

