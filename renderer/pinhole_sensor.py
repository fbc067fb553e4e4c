"""``bsl_pinhole``: a Mitsuba sensor for pinhole cameras with non-square pixels (fx != fy).

Mitsuba's ``perspective`` sensor has square pixels and refuses a scaled
``to_world`` ("Scale factors in the camera-to-world transformation are not
allowed"), but calibrated cameras always have fx != fy. This sensor shoots,
through film position ``(x, y)`` (pixels, centres at +0.5), the ray of our
pinhole model: OpenCV direction ``((u - cx) / fx, (v - cy) / fy, 1)`` with
``(u, v) = (x, y) - 0.5`` (a film crop window is honoured), in Mitsuba's camera frame (x left, y up, z forward)
and then ``to_world`` (rigid, scene units). It is traced into the same JIT
kernel as Mitsuba's own sensors (same speed on the LLVM / CUDA variants;
per-sample Python calls, much slower, on ``scalar_rgb``). Rays are checked
against :class:`recon.camera.PinholeCamera` in tests/renderer/test_mitsuba_frames.py.

Parameters (Mitsuba properties): ``fx``, ``fy``, ``cx``, ``cy`` (pixels, our
convention), ``to_world``, ``near_clip``, ``far_clip`` (scene units), and the
usual ``film`` and ``sampler``.
"""
from __future__ import annotations

import numpy as np

PLUGIN = "bsl_pinhole"
_registered: set = set()


def register(mi) -> None:
    """Register the ``bsl_pinhole`` sensor with the active Mitsuba variant (once per variant)."""
    variant = mi.variant()
    if variant in _registered:
        return
    import drjit as dr

    class BslPinhole(mi.Sensor):
        def __init__(self, props):
            mi.Sensor.__init__(self, props)
            M = np.array(props["to_world"].matrix, dtype=np.float64) if "to_world" in props else np.eye(4)
            R = M[:3, :3]
            if not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
                raise ValueError(f"{PLUGIN}: to_world must be rigid (rotation + translation)")
            self.R = mi.Matrix3f(R.astype(np.float32).tolist())
            self.o = mi.Point3f(*(float(x) for x in M[:3, 3]))
            self.fx, self.fy = float(props["fx"]), float(props["fy"])
            self.cx, self.cy = float(props["cx"]), float(props["cy"])
            self.near = float(props.get("near_clip", 1e-2))
            self.far = float(props.get("far_clip", 1e4))
            self.m_needs_sample_3 = False

        def sample_ray(self, time, wavelength_sample, position_sample, aperture_sample, active=True):
            wav, weight = self.sample_wavelengths(dr.zeros(mi.SurfaceInteraction3f), wavelength_sample, active)
            # The integrator's position sample is relative to the film's crop window. The film is
            # read here, at trace time, not in __init__: a ``batch`` sensor resizes its children's
            # films after constructing them (Mitsuba's batch.cpp: ``film()->set_size``).
            film = self.film()
            offset = [float(x) for x in film.crop_offset()]
            size = [float(x) for x in film.crop_size()]
            u = offset[0] + position_sample.x * size[0] - 0.5
            v = offset[1] + position_sample.y * size[1] - 0.5
            # OpenCV (x right, y down) -> Mitsuba's camera frame (x left, y up): negate x and y
            d = dr.normalize(mi.Vector3f(-(u - self.cx) / self.fx, -(v - self.cy) / self.fy, 1.0))
            inv_z = dr.rcp(d.z)
            d_w = self.R @ d
            ray = mi.Ray3f(self.o + d_w * (self.near * inv_z), d_w, time, wav)
            ray.maxt = (self.far - self.near) * inv_z
            return ray, weight

        def sample_ray_differential(self, time, wavelength_sample, position_sample, aperture_sample, active=True):
            ray, weight = self.sample_ray(time, wavelength_sample, position_sample, aperture_sample, active)
            return mi.RayDifferential3f(ray), weight

        def bbox(self):
            return mi.ScalarBoundingBox3f(mi.ScalarPoint3f(*(float(x) for x in np.array(self.o).ravel()[:3])))

        def to_string(self):
            return f"BslPinhole[fx={self.fx}, fy={self.fy}, cx={self.cx}, cy={self.cy}]"

    mi.register_sensor(PLUGIN, lambda props: BslPinhole(props))
    _registered.add(variant)
