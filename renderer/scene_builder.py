"""Build the Mitsuba scene description from a scene spec (pure, no mitsuba import).

The result is a plain nested dict in Mitsuba's ``load_dict`` layout, in
millimetres (see :mod:`renderer.mitsuba_frames`), except for two kinds of
placeholder that :func:`renderer.mitsuba_scene.materialise` turns into Mitsuba
objects: ``{'type': 'mesh_arrays', 'vertices': (N,3) mm, 'faces': (M,3)}`` and
bitmap textures whose ``'data'`` is a float32 (H, W) array. ``to_world`` values
are (4,4) numpy arrays.

What is in the scene
--------------------
* two ``perspective`` sensors ``left`` and ``right`` in air (no medium), box
  pixel filter, so a pixel is the mean radiance over its area;
* per camera a flat port: two ``rectangle`` shapes with ``dielectric`` BSDFs
  (air|glass, glass|water, normals along the port normal, i.e. into the
  water); the outer face carries the water medium as its exterior;
* the water: a ``homogeneous`` medium with an HG phase function
  (absent when ``water`` is null: the port still refracts with its indices);
* the targets as triangle meshes with two-sided diffuse BSDFs;
* the laser: a ``projector`` with a tall, narrow texture (rows along the
  fan, a Gaussian across), placed at the galvo mirror in the water.
"""
from __future__ import annotations

import numpy as np

from recon.rig import StereoRig, rig_from_spec
from renderer.mitsuba_frames import MM_PER_M, T_C_M, mitsuba_to_world, perspective_params, to_scene_units
from scenes.geometry import scene_meshes
from scenes.schema import SceneSpec

LASER_ROWS = 4096
"""Texture rows along the fan (pitch 0.15 mrad at 35 deg)."""


def laser_texture(fan_angle_rad: float, sigma_rad: float, rows: int = LASER_ROWS) -> tuple[np.ndarray, float]:
    """Projector texture of a Gaussian laser sheet.

    Texels are square on the projector's z = 1 plane with pitch
    ``p = 2 tan(fan/2) / rows``. Across the sheet the profile is Gaussian in
    the angle from the sheet plane (``x cos(phi) / sigma``); along it the rows
    are weighted by ``cos^3(phi)`` so the power per unit fan angle is uniform.

    Returns
    -------
    tex : float32 (rows, cols), peak 1.
    pitch : float, texel pitch on the z = 1 plane (rad at the centre).
    """
    p = 2.0 * np.tan(fan_angle_rad / 2.0) / rows
    if p > sigma_rad / 3.0:
        raise ValueError(f"laser texture pitch {p * 1e3:.3f} mrad is coarser than sigma/3; use more rows")
    half = int(np.ceil(4.0 * sigma_rad / p))
    cols = 2 * half
    y = (np.arange(rows) + 0.5 - rows / 2) * p
    x = (np.arange(cols) + 0.5 - cols / 2) * p
    cphi = 1.0 / np.sqrt(1.0 + y ** 2)
    tex = cphi[:, None] ** 3 * np.exp(-0.5 * (x[None, :] * cphi[:, None] / sigma_rad) ** 2)
    return tex.astype(np.float32), p


def laser_scale(power_w: float, tex: np.ndarray, pitch: float) -> float:
    """Projector ``scale`` that makes it emit ``power_w`` and the rendered
    values SI radiance (W m^-2 sr^-1) in a millimetre scene.

    Mitsuba's projector has intensity ``pi * scale * tex`` per unit area of the
    z = 1 plane, so its power is ``pi * scale * sum(tex) * pitch^2``; lengths in
    mm make irradiance come out per mm^2, hence the factor 1e6.
    """
    return float(power_w / (np.pi * float(np.sum(tex, dtype=np.float64)) * pitch ** 2) * MM_PER_M ** 2)


def _frame_with_z(n: np.ndarray) -> np.ndarray:
    n = n / np.linalg.norm(n)
    x = np.cross((0.0, 1.0, 0.0), n)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(n, x), n], axis=1)


def port_half_size_m(cam) -> float:
    """Half side of the square port faces: 1.3x the footprint of the image
    corners on the outer face, plus 2 mm."""
    w, h = cam.width, cam.height
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    o, _ = cam.backproject(corners)
    n = cam.port.normal_vector
    lateral = o - (o @ n)[:, None] * n
    return float(1.3 * np.linalg.norm(lateral, axis=1).max() + 2e-3)


def _interface(T_W_C, n, dist_m, half_m, int_ior, ext_ior, exterior_water: bool) -> dict:
    T = np.eye(4)
    T[:3, :3] = _frame_with_z(n) * half_m
    T[:3, 3] = n * dist_m
    shape = {"type": "rectangle", "to_world": to_scene_units(T_W_C @ T)}
    # the scale lives in T[:3,:3]; to_scene_units only scales translation: scale the frame as well
    shape["to_world"][:3, :3] *= MM_PER_M
    if abs(int_ior - ext_ior) < 1e-12:
        shape["bsdf"] = {"type": "null"}
    else:
        shape["bsdf"] = {"type": "dielectric", "int_ior": float(int_ior), "ext_ior": float(ext_ior)}
    if exterior_water:
        shape["exterior"] = {"type": "ref", "id": "water"}
    return shape


def build_scene_dict(scene: SceneSpec, mirror_angle_rad: float = 0.0, rig: StereoRig | None = None,
                     meshes=None, spp: int | None = None) -> dict:
    """Mitsuba scene description of ``scene`` with the mirror at ``mirror_angle_rad``.

    ``rig`` (at the scene's resolution scale) and ``meshes`` (world frame,
    metres) may be passed to avoid rebuilding them.
    """
    rs = scene.render
    rig = rig if rig is not None else rig_from_spec(scene.rig, rs.resolution_scale)
    meshes = meshes if meshes is not None else scene_meshes(scene)
    water = scene.water
    has_water = water is not None
    T_W_L = scene.rig_pose.as_matrix()
    d: dict = {"type": "scene"}
    d["integrator"] = {"type": "volpath" if has_water else "path", "max_depth": int(rs.max_depth)}
    if has_water:
        sigma_t = water.extinction_per_m / MM_PER_M
        albedo = water.scattering_per_m / water.extinction_per_m if water.extinction_per_m > 0 else 0.0
        d["water"] = {"type": "homogeneous", "sigma_t": float(sigma_t), "albedo": float(albedo),
                      "phase": {"type": "hg", "g": float(water.hg_g)}}
    for name in ("left", "right"):
        cam = rig.camera(name)
        T_W_C = T_W_L @ rig.T_L_C(name)
        d[name] = {
            "type": "perspective", **perspective_params(cam.K, cam.width, cam.height),
            "near_clip": 1.0, "far_clip": 1e6,
            "to_world": mitsuba_to_world(T_W_C),
            "sampler": {"type": "independent", "sample_count": int(spp or rs.spp)},
            "film": {"type": "hdrfilm", "width": cam.width, "height": cam.height,
                     "rfilter": {"type": "box"}, "component_format": "float32", "sample_border": False},
        }
        port = cam.port
        n = port.normal_vector
        half = port_half_size_m(cam)
        d[f"port_{name}_inner"] = _interface(T_W_C, n, port.distance_m, half, port.n_air, port.n_glass, False)
        d[f"port_{name}_outer"] = _interface(T_W_C, n, port.outer_distance_m, half, port.n_glass, port.n_water, has_water)
    for i, (t, m) in enumerate(zip(scene.targets, meshes)):
        d[f"target_{i:02d}"] = {
            "type": "mesh_arrays",
            "vertices": np.asarray(m.vertices, float) * MM_PER_M,
            "faces": np.asarray(m.faces, np.uint32),
            "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {"type": "uniform", "value": float(t.albedo)}}},
        }
    laser = rig.laser
    tex, pitch = laser_texture(laser.fan_angle_rad, laser.sheet_sigma_rad)
    d["laser"] = {
        "type": "projector",
        "irradiance": {"type": "bitmap", "data": tex, "raw": True, "filter_type": "bilinear", "wrap_mode": "clamp"},
        "fov": float(np.rad2deg(laser.fan_angle_rad)), "fov_axis": "y",
        "scale": laser_scale(laser.power_w, tex, pitch),
        "to_world": laser_to_world(T_W_L, rig, mirror_angle_rad),
    }
    if rs.ambient_radiance > 0:
        d["ambient"] = {"type": "constant", "radiance": {"type": "uniform", "value": float(rs.ambient_radiance)}}
    return d


def laser_to_world(T_W_L: np.ndarray, rig: StereoRig, mirror_angle_rad: float) -> np.ndarray:
    """Projector ``to_world`` (mm) for a mirror angle: the sheet frame in W, Mitsuba axes."""
    return to_scene_units(T_W_L @ rig.laser.T_L_sheet(mirror_angle_rad) @ T_C_M)
