"""Rendering with lens distortion (renderer.distorted_film): ideal film choice and resampling; no Mitsuba.

Ground truth: an "ideal" pinhole image synthesised analytically (pixel-integrated
Gaussian dots at the ideal projections of known 3-D points, or a smooth field
whose box integrals are known), resampled into the distorted image; the dots
must land where the measurement model (PinholeCamera with ``dist``) projects
the same points.
"""

import numpy as np
import pytest
from scipy.special import ndtr

from recon.camera import PinholeCamera, intrinsic_matrix
from recon.distortion import undistort
from renderer.distorted_film import DistortionResampler, distort_image, ideal_film

W, H = 640, 512
K = intrinsic_matrix(625.0, 625.0, 319.5, 255.5)  # the bundled rig's camera at half resolution
DISTS = {
    "barrel": (-0.3, 0.0, 0.0, 0.0, 0.0),  # strong: the corners are near the fold
    "pincushion": (0.3, 0.0, 0.0, 0.0),
    "real": (-0.28, 0.09, 1e-3, -5e-4, -0.01),
    "rational": (0.1, -0.05, 2e-3, 1e-3, 0.01, 0.05, -0.02, 0.01),
}


# ------------------------------------------------------------------ helpers
def box_gauss(edges_lo, edges_hi, mu, sigma):
    return ndtr((edges_hi - mu) / sigma) - ndtr((edges_lo - mu) / sigma)


def ideal_dots(K_i, w, h, uv_ideal, sigma):
    """Sum of unit-mass isotropic Gaussians, each pixel its exact box integral."""
    img = np.zeros((h, w))
    r = int(np.ceil(6 * sigma))
    for mu, mv in uv_ideal:
        u0, v0 = int(round(mu)), int(round(mv))
        us = np.arange(max(0, u0 - r), min(w, u0 + r + 1))
        vs = np.arange(max(0, v0 - r), min(h, v0 + r + 1))
        img[np.ix_(vs, us)] += np.outer(box_gauss(vs - 0.5, vs + 0.5, mv, sigma),
                                        box_gauss(us - 0.5, us + 0.5, mu, sigma))
    return img


def centroids(img, uv, rad):
    out = np.full((len(uv), 2), np.nan)
    for k, (mu, mv) in enumerate(uv):
        u0, v0 = int(round(mu)), int(round(mv))
        if u0 - rad < 0 or v0 - rad < 0 or u0 + rad >= img.shape[1] or v0 + rad >= img.shape[0]:
            continue
        us, vs = np.arange(u0 - rad, u0 + rad + 1), np.arange(v0 - rad, v0 + rad + 1)
        win = img[np.ix_(vs, us)].astype(float)
        out[k] = (win.sum(0) @ us, win.sum(1) @ vs)
        out[k] /= win.sum()
    return out


def dot_errors(dist, supersample, sigma_px=1.5, step=(41.3, 37.7), K=K):
    """Feature-position errors (px) of dots resampled into the distorted image vs the model's projection."""
    K_i, w_i, h_i = ideal_film(K, dist, W, H, supersample)
    cam = PinholeCamera(K, W, H, dist)
    gu, gv = np.meshgrid(np.arange(8, W - 8, step[0]), np.arange(8, H - 8, step[1]))
    _, d = cam.backproject(np.column_stack([gu.ravel(), gv.ravel()]))
    P = 1.7 * d  # 3-D points whose distorted pixels cover the image
    uv_ideal = PinholeCamera(K_i, w_i, h_i).project(P)
    img = ideal_dots(K_i, w_i, h_i, uv_ideal, sigma=sigma_px * K_i[0, 0] / K[0, 0])
    out = distort_image(img.astype(np.float32), K_i, K, dist, W, H, supersample)
    uv = cam.project(P)
    err = np.hypot(*(centroids(out, uv, int(5 * sigma_px) + 2) - uv).T)
    assert np.isfinite(err).sum() > 0.8 * len(err)
    return err[np.isfinite(err)]


# ------------------------------------------------------------------ ideal_film
class TestIdealFilm:
    def test_smoke(self):
        K_i, w, h = ideal_film(K, DISTS["real"], W, H)
        assert K_i.shape == (3, 3) and isinstance(w, int) and isinstance(h, int)
        assert K_i[0, 0] == K_i[1, 1] and K_i[0, 1] == 0.0  # what Mitsuba's perspective sensor needs

    @pytest.mark.parametrize("s", [1, 2, 3])
    def test_no_distortion_is_a_supersampled_film(self, s):
        K_i, w, h = ideal_film(K, None, W, H, supersample=s, margin_px=2)
        assert K_i[0, 0] == s * K[0, 0]
        # principal point on the supersampled grid (u' = s (u + 0.5) - 0.5), moved by whole pixels
        shift = K_i[:2, 2] - (s * (K[:2, 2] + 0.5) - 0.5)
        np.testing.assert_array_equal(shift, np.round(shift))
        # the image edges (-0.5 and W - 0.5, i.e. -0.5 and s W - 0.5 on the grid) lie inside, with the margin
        assert (shift - 0.5 >= 2).all()
        assert w - 1 - (s * W - 0.5 + shift[0]) >= 2 and h - 1 - (s * H - 0.5 + shift[1]) >= 2
        assert w <= s * W + 7 and h <= s * H + 7

    @pytest.mark.parametrize("name", list(DISTS))
    def test_covers_every_pixel_corner(self, name):
        dist = DISTS[name]
        K_i, w, h = ideal_film(K, dist, W, H, margin_px=2)
        gu, gv = np.meshgrid(np.arange(W + 1) - 0.5, np.arange(H + 1) - 0.5)
        y = (gv.ravel() - K[1, 2]) / K[1, 1]
        x = (gu.ravel() - K[0, 2]) / K[0, 0]
        xy = undistort(np.column_stack([x, y]), dist)
        u = K_i[0, 0] * xy[:, 0] + K_i[0, 2]
        v = K_i[1, 1] * xy[:, 1] + K_i[1, 2]
        assert np.isfinite(u).all() and np.isfinite(v).all()
        assert u.min() >= 2 - 1e-9 and v.min() >= 2 - 1e-9
        assert u.max() <= w - 3 + 1e-9 and v.max() <= h - 3 + 1e-9
        assert min(u.min(), v.min(), w - 1 - u.max(), h - 1 - v.max()) < 3  # and not much more

    @pytest.mark.parametrize("name", list(DISTS))
    @pytest.mark.parametrize("s", [1, 2])
    def test_density(self, name, s):
        """One output pixel step spans at least ``s`` ideal pixels everywhere (1 % slack: the
        magnification is sampled on a grid)."""
        dist = DISTS[name]
        K_i, w, h = ideal_film(K, dist, W, H, supersample=s)
        R = DistortionResampler(K_i, w, h, K, dist, W, H, supersample=1)
        mx, my = R.map_x.astype(float), R.map_y.astype(float)
        du = np.hypot(np.diff(mx, axis=1), np.diff(my, axis=1))
        dv = np.hypot(np.diff(mx, axis=0), np.diff(my, axis=0))
        assert min(du.min(), dv.min()) >= 0.99 * s
        if name == "barrel":
            assert K_i[0, 0] == pytest.approx(s * K[0, 0], rel=1e-9)  # the centre sets the density
        if name == "pincushion":
            assert K_i[0, 0] > 1.2 * s * K[0, 0]  # the corners do

    def test_fold_inside_the_image_raises(self):
        with pytest.raises(ValueError, match=r"ideal_film: the lens distortion .* cannot be inverted at pixel"):
            ideal_film(intrinsic_matrix(400.0, 400.0, 319.5, 255.5), (-0.3, 0, 0, 0), W, H)

    def test_bad_arguments(self):
        with pytest.raises(ValueError, match="supersample: expected an integer from 1 to 16"):
            ideal_film(K, None, W, H, supersample=1.5)
        with pytest.raises(ValueError, match="margin_px: expected an integer >= 0"):
            ideal_film(K, None, W, H, margin_px=-1)
        with pytest.raises(ValueError, match="dist: expected 4, 5 or 8"):
            ideal_film(K, (0.1,), W, H)
        with pytest.raises(ValueError, match="width: expected a positive integer"):
            ideal_film(K, None, 0, H)


# ------------------------------------------------------------------ resampling
class TestResampler:
    def test_identity_without_distortion(self):
        """supersample 1, ideal film = the camera shifted by whole pixels: the output is the crop, exactly."""
        img = np.random.default_rng(0).random((H + 10, W + 7)).astype(np.float32)
        K_i = K.copy()
        K_i[0, 2] += 3
        K_i[1, 2] += 4
        out = distort_image(img, K_i, K, None, W, H, supersample=1)
        assert out.shape == (H, W) and out.dtype == np.float32
        np.testing.assert_array_equal(out, img[4:4 + H, 3:3 + W])

    @pytest.mark.parametrize("s", [2, 3])
    def test_binning_without_distortion(self, s):
        """With ideal_film's film and no distortion the output is the s x s binning of the ideal image."""
        K_i, w, h = ideal_film(K, (0.0,) * 5, W, H, supersample=s)
        img = np.random.default_rng(1).random((h, w)).astype(np.float32)
        out = DistortionResampler(K_i, w, h, K, None, W, H, s)(img)
        ou, ov = (int(round(c)) for c in K_i[:2, 2] - (s * (K[:2, 2] + 0.5) - 0.5))
        binned = img[ov:ov + s * H, ou:ou + s * W].reshape(H, s, W, s).mean(axis=(1, 3), dtype=np.float64)
        np.testing.assert_allclose(out, binned, rtol=0, atol=2e-6)

    def test_smooth_field_without_distortion(self):
        """A smooth ideal image (box integrals of a wide Gaussian) resamples to the output's own box integrals."""
        K_i, w, h = ideal_film(K, None, W, H, supersample=2)
        ideal = np.outer(box_gauss(np.arange(h) - 0.5, np.arange(h) + 0.5, K_i[1, 2] + 30.0, 80.0),
                         box_gauss(np.arange(w) - 0.5, np.arange(w) + 0.5, K_i[0, 2] - 50.0, 120.0)) * (80 * 120)
        out = distort_image(ideal.astype(np.float32), K_i, K, None, W, H, supersample=2)
        # the same Gaussian at the output's scale: centre (c + 0.5)/2 - 0.5 of the supersampled grid
        cu, cv = K[0, 2] - 25.0, K[1, 2] + 15.0
        ref = np.outer(box_gauss(np.arange(H) - 0.5, np.arange(H) + 0.5, cv, 40.0),
                       box_gauss(np.arange(W) - 0.5, np.arange(W) + 0.5, cu, 60.0)) * (80 * 120) / 4  # mean of 2 x 2
        np.testing.assert_allclose(out, ref, rtol=0, atol=1e-5 * ref.max())

    @pytest.mark.parametrize("name", list(DISTS))
    def test_constant_image_has_no_border(self, name):
        dist = DISTS[name]
        K_i, w, h = ideal_film(K, dist, W, H)
        out = distort_image(np.full((h, w), 3.0, np.float32), K_i, K, dist, W, H)
        np.testing.assert_array_equal(out, 3.0)

    @pytest.mark.parametrize("name", list(DISTS))
    def test_dots_land_where_the_model_projects(self, name):
        err = dot_errors(DISTS[name], supersample=2)
        assert err.max() < 0.02, f"max {err.max():.4f} px"
        assert np.sqrt(np.mean(err**2)) < 0.008

    def test_dots_without_distortion(self):
        err = dot_errors(None, supersample=2)
        assert err.max() < 0.002

    @pytest.mark.parametrize("ratio", [1.003, 1 / 1.03])
    def test_non_square_pixels(self, ratio):
        """fx != fy (every calibrated camera): the square-pixel ideal film resamples onto the true K."""
        K_ns = intrinsic_matrix(625.0 * ratio, 625.0, 319.5, 255.5)
        K_i, _, _ = ideal_film(K_ns, DISTS["real"], W, H)
        assert K_i[0, 0] == K_i[1, 1] and K_i[0, 0] >= 2 * 625.0 * min(ratio, 1.0)  # square, dense enough
        err = dot_errors(DISTS["real"], supersample=2, K=K_ns)
        assert err.max() < 0.02 and np.sqrt(np.mean(err**2)) < 0.008
        # the same dots read with the square-pixel K miss by up to (ratio - 1) * 320 px
        wrong = PinholeCamera(intrinsic_matrix(625.0, 625.0, 319.5, 255.5), W, H, DISTS["real"])
        P = np.array([[0.3, 0.0, 1.0]])
        assert abs(wrong.project(P)[0, 0] - PinholeCamera(K_ns, W, H, DISTS["real"]).project(P)[0, 0]) > 0.5

    def test_distortion_is_visible(self):
        """Sanity: placing the dots at the *undistorted* pixels instead misses them by pixels."""
        dist = DISTS["barrel"]
        K_i, w_i, h_i = ideal_film(K, dist, W, H)
        cam = PinholeCamera(K, W, H, dist)
        P = np.array([[0.35, 0.28, 1.0], [-0.3, 0.25, 1.0], [0.0, 0.0, 1.0]])
        img = ideal_dots(K_i, w_i, h_i, PinholeCamera(K_i, w_i, h_i).project(P), sigma=3.0)
        out = distort_image(img.astype(np.float32), K_i, K, dist, W, H)
        c = centroids(out, cam.project(P), 9)
        np.testing.assert_allclose(c, cam.project(P), atol=0.02)
        assert np.linalg.norm(c[0] - PinholeCamera(K, W, H).project(P[:1])[0]) > 10.0

    def test_channels(self):
        dist = DISTS["real"]
        K_i, w, h = ideal_film(K, dist, W, H)
        rng = np.random.default_rng(2)
        img = rng.random((h, w, 3)).astype(np.float32)
        R = DistortionResampler(K_i, w, h, K, dist, W, H)
        out = R(img)
        assert out.shape == (H, W, 3)
        np.testing.assert_array_equal(out[..., 1], R(img[..., 1]))
        np.testing.assert_array_equal(R.apply(img[..., 0]), out[..., 0])

    def test_float64_input(self):
        K_i, w, h = ideal_film(K, DISTS["real"], W, H)
        img = np.random.default_rng(3).random((h, w))
        R = DistortionResampler(K_i, w, h, K, DISTS["real"], W, H)
        np.testing.assert_array_equal(R(img), R(img.astype(np.float32)))

    def test_film_too_small_raises(self):
        dist = DISTS["barrel"]
        K_i, w, h = ideal_film(K, dist, W, H)
        with pytest.raises(ValueError, match=r"DistortionResampler: output pixel \(.*\) maps to .* outside the "
                                             r".* ideal film; use ideal_film\(\)"):
            DistortionResampler(K_i, w - 20, h, K, dist, W, H)
        with pytest.raises(ValueError, match="cannot be undistorted"):
            DistortionResampler(K_i, w, h, intrinsic_matrix(400.0, 400.0, 319.5, 255.5), dist, W, H)

    def test_wrong_image_shape_raises(self):
        K_i, w, h = ideal_film(K, None, W, H)
        R = DistortionResampler(K_i, w, h, K, None, W, H)
        with pytest.raises(ValueError, match=rf"img_ideal: expected shape \({h}, {w}\)"):
            R(np.zeros((h, w + 1), np.float32))
        with pytest.raises(ValueError, match=r"img_ideal: expected an \(H, W\) image"):
            distort_image(np.zeros(5), K_i, K, None, W, H)
