"""Rendering with lens distortion: an ideal pinhole film, resampled into the distorted image.

Mitsuba's ``perspective`` sensor is an ideal pinhole with square pixels. A
camera with Brown-Conrady distortion (``dist``, OpenCV's coefficients on
normalized coordinates, :mod:`recon.distortion`) is rendered in two steps:

1. :func:`ideal_film` chooses an undistorted ("ideal") pinhole film
   ``(K_ideal, w_ideal, h_ideal)``: square pixels (``fx = fy``, no skew) that
   cover the rays of every distorted pixel, pixel corners included, with a
   margin, at ``supersample`` times the output pixel density everywhere (the
   focal length is ``supersample`` times the largest local magnification
   ``|K[:2, :2] J_dist|`` over the image, so with barrel distortion the
   centre sets it and with pincushion the corners do).
2. :class:`DistortionResampler` maps it to the distorted image: each output
   pixel is the mean of ``supersample x supersample`` sub-pixel samples (at
   the centres of its sub-pixels), each one undistorted
   (``K^-1 -> undistort -> K_ideal``) onto the ideal film and read bilinearly
   there (``cv2.remap``). The output therefore approximates the box integral
   of the radiance over the distorted pixel, like the undistorted renderer's
   film does; without distortion and with ``fx = fy`` the sample positions
   fall on ideal pixel centres and the output is exactly the
   ``supersample``-fold binning of the ideal film.

Pixel values are radiance (what Mitsuba's film holds and what
:class:`renderer.camera_chain.SensorModel` takes), so resampling needs no
Jacobian weighting. Pure numpy/cv2: no Mitsuba import.

How ``renderer/render_dataset.py`` should use it, per camera ``cam``
(a :class:`recon.refraction.RefractiveCamera` whose ``dist`` comes from the
rig spec through :func:`recon.rig.camera_from_spec`)::

    from recon.distortion import is_identity
    from renderer.distorted_film import DistortionResampler, ideal_film

    if not is_identity(cam.dist):
        K_i, w_i, h_i = ideal_film(cam.K, cam.dist, cam.width, cam.height, supersample=2)
        # the Mitsuba sensor of this camera: camera_sensor_params(K_i, w_i, h_i)
        # (renderer/mitsuba_frames.py) and a film of w_i x h_i, same pose
        resample = DistortionResampler(K_i, w_i, h_i, cam.K, cam.dist, cam.width, cam.height, supersample=2)
        ...
        radiance = resample(ideal_radiance)   # per frame: (h_i, w_i) -> (cam.height, cam.width) float32
        dn = sensor.expose(radiance, rng)      # then the sensor model as before

Ground truth needs nothing extra: ``cam.project`` / ``cam.backproject``
include the distortion. Accuracy (tests/renderer/test_distorted_film.py:
pixel-integrated Gaussian dots, sigma 1.5 px, resampled from an analytic ideal
image, intensity centroids vs ``PinholeCamera(K, W, H, dist).project``):
max 0.012 px (rms 0.007) at ``supersample=2`` for k1 = -0.3 barrel, +0.3
pincushion, a real 5-coefficient and an 8-coefficient lens; 0.009 px at 3,
0.045 px at 1; without distortion < 1e-4 px. The residual comes from
approximating the box integral over a distorted pixel by ``supersample^2``
samples, not from ``cv2.remap``'s 1/32-pixel fixed-point weights (an exact
float64 bilinear read gives the same figures). The ideal film has ``w_i h_i / (W H)`` times as many
pixels as the output (about ``supersample^2`` for mild distortion, more for
strong pincushion, whose corners set the density), so the samples per ideal
pixel may be divided by about that factor for the same Monte-Carlo noise per
output pixel.
"""

from __future__ import annotations

import cv2
import numpy as np

from recon.camera import check_image_size, check_intrinsic_matrix
from recon.distortion import check_distortion, distortion_jacobian, is_identity, undistort

_MAG_GRID = 33  # points per side where ideal_film evaluates the local magnification


def _whole(value, lo: int, hi: float) -> bool:
    try:
        return not isinstance(value, bool) and float(value).is_integer() and lo <= value <= hi
    except (TypeError, ValueError):
        return False


def _check_supersample(supersample) -> int:
    if not _whole(supersample, 1, 16):
        raise ValueError(f"supersample: expected an integer from 1 to 16, got {supersample!r}")
    return int(supersample)


def _normalized(K: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Distorted normalized coordinates ``K^-1 [u, v, 1]`` (skew allowed), shape (N, 2)."""
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y], axis=-1)


def _undistorted_or_raise(K, dist, u, v, what: str) -> np.ndarray:
    xy = undistort(_normalized(K, u, v), dist)
    bad = ~np.isfinite(xy).all(axis=-1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{what}: the lens distortion {dist} cannot be inverted at pixel ({u[i]:.2f}, {v[i]:.2f}) "
            f"(beyond the fold of the polynomial): the model is not valid over the whole image; check dist"
        )
    return xy


def ideal_film(K, dist, width: int, height: int, supersample: int = 2, margin_px: int = 2):
    """An ideal (undistorted, square-pixel) pinhole film that covers a distorted camera's image.

    Parameters
    ----------
    K : array_like, shape (3, 3)
        Intrinsics of the distorted camera (pixels; skew allowed).
    dist : None or tuple
        OpenCV distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``.
    width, height : int
        Size of the distorted image, pixels.
    supersample : int
        Ideal pixels per output pixel along each axis (at least, everywhere).
    margin_px : int
        Ideal pixels kept between the outermost needed sample and the film edge.

    Returns
    -------
    K_ideal : numpy.ndarray, shape (3, 3)
        ``[[f, 0, cx], [0, f, cy], [0, 0, 1]]`` of the ideal film; its
        principal point lies on the ``supersample`` grid of ``K``'s, shifted by
        whole ideal pixels (so without distortion it is a plain supersampled
        film).
    w_ideal, h_ideal : int
        Ideal film size, pixels.

    Raises
    ------
    ValueError
        Bad arguments, or a distortion that cannot be inverted somewhere on
        the image (the polynomial folds inside the field of view).
    """
    K = check_intrinsic_matrix(K)
    dist = check_distortion(dist)
    width, height = check_image_size(width, height)
    s = _check_supersample(supersample)
    if not _whole(margin_px, 0, np.inf):
        raise ValueError(f"margin_px: expected an integer >= 0, got {margin_px!r}")
    A = K[:2, :2]

    # the image border through every pixel corner and edge midpoint
    us = np.arange(2 * width + 1) * 0.5 - 0.5
    vs = np.arange(2 * height + 1) * 0.5 - 0.5
    bu = np.concatenate([us, us, np.full(vs.size, -0.5), np.full(vs.size, width - 0.5)])
    bv = np.concatenate([np.full(us.size, -0.5), np.full(us.size, height - 0.5), vs, vs])
    border = _undistorted_or_raise(K, dist, bu, bv, "ideal_film")
    (xmin, ymin), (xmax, ymax) = border.min(axis=0), border.max(axis=0)

    # focal length: supersample x the largest local magnification |A J| (pixels per normalized unit)
    if is_identity(dist) and K[0, 1] == 0.0:
        mag = max(K[0, 0], K[1, 1])
    else:
        gu, gv = np.meshgrid(np.linspace(-0.5, width - 0.5, _MAG_GRID), np.linspace(-0.5, height - 0.5, _MAG_GRID))
        xy = _undistorted_or_raise(K, dist, gu.ravel(), gv.ravel(), "ideal_film")
        M = A @ distortion_jacobian(xy, dist)
        mag = float(np.linalg.svd(M, compute_uv=False)[:, 0].max())
    f = s * mag

    c0 = s * (K[0, 2] + 0.5) - 0.5, s * (K[1, 2] + 0.5) - 0.5
    cx = c0[0] + np.ceil(margin_px - f * xmin - c0[0])
    cy = c0[1] + np.ceil(margin_px - f * ymin - c0[1])
    w = int(np.ceil(f * xmax + cx + margin_px)) + 1
    h = int(np.ceil(f * ymax + cy + margin_px)) + 1
    K_ideal = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    return K_ideal, w, h


class DistortionResampler:
    """Precomputed map from an ideal pinhole film to a distorted camera image; call it per frame.

    Parameters
    ----------
    K_ideal : array_like, shape (3, 3)
        Intrinsics of the ideal film (e.g. from :func:`ideal_film`).
    w_ideal, h_ideal : int
        Ideal film size.
    K : array_like, shape (3, 3)
        Intrinsics of the distorted camera.
    dist : None or tuple
        Its OpenCV distortion coefficients.
    width, height : int
        Distorted image size.
    supersample : int
        Sub-pixel samples per output pixel along each axis (their mean is the
        output pixel).

    Raises
    ------
    ValueError
        Bad arguments, or an ideal film that does not contain every sample
        (with one ideal pixel of room for the bilinear read), naming the first
        output pixel that falls outside.

    Attributes
    ----------
    map_x, map_y : numpy.ndarray, shape (supersample * height, supersample * width), float32
        Ideal-film pixel coordinates of every sub-pixel sample (our
        convention: pixel centres at integers, which is also ``cv2.remap``'s).
    """

    def __init__(self, K_ideal, w_ideal: int, h_ideal: int, K, dist, width: int, height: int, supersample: int = 2):
        self.K_ideal = check_intrinsic_matrix(K_ideal, "K_ideal")
        self.w_ideal, self.h_ideal = check_image_size(w_ideal, h_ideal)
        self.K = check_intrinsic_matrix(K)
        self.dist = check_distortion(dist)
        self.width, self.height = check_image_size(width, height)
        s = self.supersample = _check_supersample(supersample)

        U = (np.arange(s * self.width) + 0.5) / s - 0.5  # sub-pixel centres in output pixels
        V = (np.arange(s * self.height) + 0.5) / s - 0.5
        map_x = np.empty((V.size, U.size), np.float32)
        map_y = np.empty((V.size, U.size), np.float32)
        Ki = self.K_ideal
        rows = max(1, 262144 // U.size)
        for r0 in range(0, V.size, rows):  # in row blocks: bounded memory
            uu, vv = np.meshgrid(U, V[r0:r0 + rows])
            xy = undistort(_normalized(self.K, uu.ravel(), vv.ravel()), self.dist)
            mx = Ki[0, 0] * xy[:, 0] + Ki[0, 1] * xy[:, 1] + Ki[0, 2]
            my = Ki[1, 1] * xy[:, 1] + Ki[1, 2]
            bad = ~(np.isfinite(mx) & np.isfinite(my) & (mx >= 0) & (my >= 0)
                    & (mx <= self.w_ideal - 1) & (my <= self.h_ideal - 1))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                u, v = uu.ravel()[i], vv.ravel()[i]
                where = ("cannot be undistorted (beyond the fold of the lens model)" if not np.isfinite(mx[i] + my[i])
                         else f"maps to ({mx[i]:.2f}, {my[i]:.2f}), "
                              f"outside the {self.w_ideal}x{self.h_ideal} ideal film")
                raise ValueError(f"DistortionResampler: output pixel ({u:.2f}, {v:.2f}) {where}; "
                                 f"use ideal_film() to choose K_ideal and its size")
            map_x[r0:r0 + rows] = mx.reshape(uu.shape)
            map_y[r0:r0 + rows] = my.reshape(uu.shape)
        self.map_x, self.map_y = map_x, map_y
        self._map1, self._map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)  # fixed point, as remap uses anyway

    def __call__(self, img_ideal) -> np.ndarray:
        """Resample one ideal image (h_ideal, w_ideal) into the distorted image (height, width), float32.

        A trailing channel axis (h_ideal, w_ideal, C) is resampled channel by channel.
        """
        img = np.asarray(img_ideal)
        if img.ndim not in (2, 3) or img.shape[:2] != (self.h_ideal, self.w_ideal):
            raise ValueError(f"img_ideal: expected shape ({self.h_ideal}, {self.w_ideal}) (the ideal film), "
                             f"got {img.shape}")
        img = np.ascontiguousarray(img, dtype=np.float32)
        if img.ndim == 3:
            return np.stack([self(img[..., c]) for c in range(img.shape[2])], axis=-1)
        hi = cv2.remap(img, self._map1, self._map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        s = self.supersample
        if s == 1:
            return hi
        # integer-factor INTER_AREA is the s x s block mean (float32 sums), ~50x faster than numpy's mean
        return cv2.resize(hi, (self.width, self.height), interpolation=cv2.INTER_AREA)

    apply = __call__


def distort_image(img_ideal, K_ideal, K, dist, width: int, height: int, supersample: int = 2) -> np.ndarray:
    """Resample one ideal pinhole image into the distorted image of ``(K, dist)``: (height, width) float32.

    Builds a :class:`DistortionResampler` (the film size is ``img_ideal``'s)
    and applies it; for a sequence build the resampler once instead.
    """
    img = np.asarray(img_ideal)
    if img.ndim not in (2, 3):
        raise ValueError(f"img_ideal: expected an (H, W) image, got shape {img.shape}")
    h_ideal, w_ideal = img.shape[:2]
    return DistortionResampler(K_ideal, w_ideal, h_ideal, K, dist, width, height, supersample)(img)
