"""Speckle on a rendered camera image: the laser light the surface reflects, made coherent.

The renderer's radiance image is incoherent. Only the light the laser sheet throws on a surface
and the surface reflects straight to the camera forms speckle; light scattered by the water's
moving particles averages out within the exposure (``../shared/notes/speckle.md``). Per camera
and frame, in a band of columns around the true stripe (row blocks, each with a margin of a few
grains so that the fields join):

1. **Fine geometry.** Each pixel of the band is split into ``k x k`` samples
   (:attr:`renderer.speckle.SpeckleOptics.k`); each sample's ray is traced through the flat port
   (:meth:`recon.refraction.RefractiveCamera.backproject`) to the first surface
   (:class:`renderer.groundtruth.SceneRaycaster`).
2. **Incoherent irradiance of the sheet** at each sample's surface point: the Gaussian profile
   ``exp(-a^2 / 2 sigma^2)`` of the angle ``a`` of the point from the sheet plane seen from the
   mirror, inside the fan. Slow factors (cosines, range, albedo, attenuation) are left out: they
   cancel in the ratio of step 4.
3. **Speckle.** :func:`renderer.speckle.coherent_intensity` with keys of the surface cells
   (:func:`renderer.speckle.surface_keys`, a cell half a sample's footprint, in the frame
   ``local_of`` gives: the target's own) and the optical path mirror -> point -> port (times the
   water's index) for the line spectrum.
4. **Modulation.** ``m = bin(coherent) / bin(incoherent)`` per pixel (the incoherent image is the
   same irradiance through the same pupil's intensity PSF, :func:`renderer.speckle.incoherent_intensity`):
   the speckle with mean 1 where the stripe is.
5. **The rendered image.** The stripe part ``D`` of each band row is the radiance above the
   line through the medians of the band's two flanks (the water's glow and ambient light are
   smooth across the stripe); the row becomes ``T + D (m - 1)``.

Pixel coordinates ``(u, v)``, centre of the top-left pixel (0, 0); frames ``T_A_B`` (DESIGN.md).
"""
from __future__ import annotations

import math

import numpy as np

from recon.se3 import invert_transform, transform_directions, transform_points
from renderer.speckle import SpeckleOptics, bin_pixels, coherent_intensity, incoherent_intensity, surface_keys

__all__ = ["speckle_stripe", "stripe_band_rows"]


def stripe_band_rows(uv_true: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, u) of the true stripe at every whole image row its finite points span."""
    uv = np.asarray(uv_true, np.float64).reshape(-1, 2)
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    if len(uv) < 2:
        return np.zeros(0, int), np.zeros(0)
    uv = uv[np.argsort(uv[:, 1])]
    rows = np.arange(max(0, int(np.ceil(uv[0, 1]))), min(height - 1, int(np.floor(uv[-1, 1]))) + 1)
    return rows, np.interp(rows, uv[:, 1], uv[:, 0])


def _fine_irradiance(P_W: np.ndarray, T_sheet_W: np.ndarray, sheet_sigma_rad: float, fan_angle_rad: float):
    P_s = transform_points(T_sheet_W, P_W)
    across = np.arctan2(P_s[:, 0], np.hypot(P_s[:, 1], P_s[:, 2]))
    along = np.arctan2(P_s[:, 1], P_s[:, 2])
    irr = np.exp(-0.5 * (across / sheet_sigma_rad) ** 2) * (np.abs(along) <= 0.5 * fan_angle_rad) * (P_s[:, 2] > 0)
    return np.where(np.isfinite(irr), irr, 0.0)


def speckle_stripe(radiance: np.ndarray, cam, T_W_C: np.ndarray, caster, T_W_sheet: np.ndarray,
                   sheet_sigma_rad: float, fan_angle_rad: float, uv_true: np.ndarray, optics: SpeckleOptics,
                   camera: int, roughness_m: float = 0.0, local_of=None, n_water: float = 1.337,
                   block_rows: int = 32) -> np.ndarray:
    """The radiance image with the surface-reflected laser light speckled.

    Parameters
    ----------
    radiance : (H, W) float, the rendered (incoherent) radiance of camera ``cam``.
    cam : :class:`recon.refraction.RefractiveCamera` at the rendered resolution.
    T_W_C : (4, 4) the camera in the world, m.
    caster : :class:`renderer.groundtruth.SceneRaycaster` of the frame's targets (world frame).
    T_W_sheet : (4, 4) the laser sheet's frame in the world (x: sheet normal, y: along the fan,
        z: the fan's centre direction; origin at the mirror).
    sheet_sigma_rad, fan_angle_rad : the sheet's 1-sigma thickness and full fan angle, rad.
    uv_true : (N, 2) the true stripe pixels of this camera (NaN: hidden): where the band goes.
    optics : :class:`renderer.speckle.SpeckleOptics` of this camera (pixel pitch at the rendered
        resolution).
    camera : 0 left, 1 right (each its own speckle).
    roughness_m : rms surface height, m.
    local_of : ``f(P_W (N, 3), target (N,)) -> (N, 3)`` the points in their target's own frame
        (a moving target keeps its speckle); None: world coordinates (static targets).
    n_water : the water's index (optical path of the line spectrum's phases).
    block_rows : rows per block.

    Returns
    -------
    (H, W) float32.
    """
    T = np.asarray(radiance, np.float64)
    H, W = T.shape
    rows, u_true = stripe_band_rows(uv_true, H)
    out = T.copy()
    if len(rows) == 0:
        return out.astype(np.float32)
    k = optics.k
    grain_px = optics.grain_m / optics.pixel_pitch_m
    half = int(math.ceil(max(6.0, 3.0 * grain_px + 4.0)))
    margin = int(math.ceil(2.0 * grain_px)) + 2
    focal_m = float(cam.K[0, 0]) * optics.pixel_pitch_m
    T_sheet_W = invert_transform(T_W_sheet)
    mirror_W = T_W_sheet[:3, 3]
    for r0 in range(int(rows[0]), int(rows[-1]) + 1, block_rows):
        r1 = min(r0 + block_rows, int(rows[-1]) + 1)
        e0, e1 = max(0, r0 - margin), min(H, r1 + margin)
        sel = (rows >= e0) & (rows < e1)
        c0 = max(0, int(np.floor(u_true[sel].min())) - half)
        c1 = min(W, int(np.ceil(u_true[sel].max())) + half + 1)
        if c1 - c0 < 4:
            continue
        vs = e0 + (np.arange((e1 - e0) * k) + 0.5) / k - 0.5
        us = c0 + (np.arange((c1 - c0) * k) + 0.5) / k - 0.5
        UU, VV = np.meshgrid(us, vs)
        o_C, d_C = cam.backproject(np.stack([UU.ravel(), VV.ravel()], axis=1))
        t, P_W, tgt = caster.cast(transform_points(T_W_C, o_C), transform_directions(T_W_C, d_C))
        irr = _fine_irradiance(P_W, T_sheet_W, sheet_sigma_rad, fan_angle_rad)
        hit = np.isfinite(t)
        if not np.any(irr > 0):
            continue
        rng_m = np.linalg.norm(P_W[hit] - T_W_C[:3, 3], axis=1)
        cell = 0.5 * optics.dx_m * float(np.median(rng_m)) / focal_m
        P_key = P_W if local_of is None else local_of(P_W, tgt)
        keys = surface_keys(np.where(hit[:, None], P_key, np.nan), cell, np.where(hit, tgt, 0))
        path = n_water * (np.linalg.norm(P_W - mirror_W, axis=1) + t)
        shape = UU.shape
        irr, keys, path = irr.reshape(shape), keys.reshape(shape), np.where(hit, path, 0.0).reshape(shape)
        coh = bin_pixels(coherent_intensity(irr, keys, optics, camera, path, roughness_m), k)
        inc = bin_pixels(incoherent_intensity(irr, optics), k)
        lit = inc > 1e-3 * inc.max()
        m = np.where(lit, coh / np.where(lit, inc, 1.0), 1.0)
        block = T[e0:e1, c0:c1]
        fl = max(1, min(3, (c1 - c0) // 4))
        bl, br = np.median(block[:, :fl], axis=1), np.median(block[:, -fl:], axis=1)
        x = np.arange(c1 - c0, dtype=np.float64)
        bg = bl[:, None] + (br - bl)[:, None] * (x[None, :] - 0.5 * (fl - 1)) / max(1.0, (c1 - c0) - fl)
        D = np.clip(block - bg, 0.0, None)
        new = block + D * (m - 1.0)
        out[r0:r1, c0:c1] = new[r0 - e0:r1 - e0]
    return out.astype(np.float32)
