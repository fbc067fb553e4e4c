"""Left-right stripe matching along refracted epipolar curves.

Ground truth: the laser sheet of the bundled rig cuts a tilted plane in a 3-D
line (analytic). Its images in both cameras are sampled at each camera's own
integer rows with the exact port projection, so left and right samples are
*not* corresponding points; matching + triangulation must land on the line.
"""
from __future__ import annotations

import numpy as np
import pytest

from recon.camera import PinholeCamera, intrinsic_matrix
from recon.rig import rig_from_spec
from recon.se3 import transform_from, transform_points
from recon.stereo_match import StereoMatches, match_stripe
from recon.triangulate import triangulate
from scenes.loader import RIGS_DIR, load_rig


@pytest.fixture(scope="module")
def rig():
    return rig_from_spec(load_rig(RIGS_DIR / "rov_scanner.yaml"))


def laser_line(rig, mirror_deg=3.0, plane_normal=(0.25, -0.35, -1.0), plane_point=(0.0, 0.0, 1.0)):
    """Point A and unit direction D (in L) of the laser sheet's intersection with a tilted plane."""
    n1, c1 = rig.laser.sheet_plane(np.radians(mirror_deg))
    n2 = np.asarray(plane_normal, float) / np.linalg.norm(plane_normal)
    c2 = n2 @ np.asarray(plane_point, float)
    D = np.cross(n1, n2)
    D = D / np.linalg.norm(D) * np.sign(D[1])  # pointing down the image
    A = np.linalg.solve(np.stack([n1, n2, D]), [c1, c2, D @ [0.07, 0.0, 1.0]])
    return A, D


def sample_rows(cam, T_C_L, A, D, t_range):
    """The line's image in ``cam`` at each integer row it covers in the image: uv (M, 2), line parameters t (M,)."""
    t = np.linspace(*t_range, 4001)
    v = cam.project(transform_points(T_C_L, A + t[:, None] * D))[:, 1]
    assert np.all(np.diff(v) > 0)
    rows = np.arange(max(np.ceil(v[0]), 0), min(np.floor(v[-1]), cam.height - 1) + 1)
    tr = np.interp(rows, v, t)
    for _ in range(8):  # Newton with a numerical derivative
        va = cam.project(transform_points(T_C_L, A + tr[:, None] * D))[:, 1]
        vb = cam.project(transform_points(T_C_L, A + (tr + 1e-6)[:, None] * D))[:, 1]
        tr = tr - (va - rows) * 1e-6 / (vb - va)
    uv = cam.project(transform_points(T_C_L, A + tr[:, None] * D))
    assert np.abs(uv[:, 1] - rows).max() < 1e-9
    return uv, tr


def distance_to_line(P, A, D):
    return np.linalg.norm(np.cross(P - A, D), axis=1)


@pytest.fixture(scope="module")
def stripe(rig):
    A, D = laser_line(rig)
    uv_L, t_L = sample_rows(rig.left, np.eye(4), A, D, (-0.35, 0.25))
    uv_R, _ = sample_rows(rig.right, rig.T_R_L, A, D, (-0.42, 0.32))  # longer: every left point has a partner
    # where each left point's partner really is in the right image (not a right sample)
    true_R = rig.right.project(transform_points(rig.T_R_L, A + t_L[:, None] * D))
    return dict(A=A, D=D, uv_L=uv_L, uv_R=uv_R, true_R=true_R)


class TestMatchStripe:
    def test_short_runs_are_not_matched(self, rig, stripe):
        """A 3-point fragment in the right image (noise picks where the stripe has left it)
        lies on the left points' epipolar curves but is not matched by default (min_run 5);
        a run of min_run points is; on the left side the same."""
        uv_L = stripe["uv_L"][:40]
        frag = stripe["true_R"][10:13]
        assert len(match_stripe(rig.left, rig.right, rig.T_L_R, uv_L, frag)) == 0
        m = match_stripe(rig.left, rig.right, rig.T_L_R, uv_L, frag, min_run=3)
        assert len(m) >= 1 and np.all(np.abs(m.index_L - 11) <= 2)
        assert len(match_stripe(rig.left, rig.right, rig.T_L_R, uv_L[:4], stripe["uv_R"])) == 0
        assert len(match_stripe(rig.left, rig.right, rig.T_L_R, uv_L[:5], stripe["uv_R"])) == 5
        thinned = uv_L[::3]  # a thinned left centreline (line_step 3) is one run, not single points
        assert len(match_stripe(rig.left, rig.right, rig.T_L_R, thinned, stripe["uv_R"])) == len(thinned)
        with pytest.raises(ValueError, match="min_run"):
            match_stripe(rig.left, rig.right, rig.T_L_R, uv_L, frag, min_run=0)

    def test_smoke(self, rig, stripe):
        m = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], stripe["uv_R"])
        assert isinstance(m, StereoMatches)
        assert len(m) == len(stripe["uv_L"]) > 500

    def test_shapes(self, rig, stripe):
        m = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"][:10], stripe["uv_R"])
        k = len(m)
        assert m.uv_L.shape == m.uv_R.shape == (k, 2) and m.index_R.shape == (k, 2)
        for a in (m.index_L, m.gap_m, m.depth_m, m.crossing_sin, m.n_candidates):
            assert a.shape == (k,)
        assert m.index_L.dtype == np.int64 and np.all(np.diff(m.index_L) > 0)
        empty = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], stripe["uv_R"][:1])
        assert len(empty) == 0 and empty.uv_R.shape == (0, 2)
        assert len(match_stripe(rig.left, rig.right, rig.T_L_R, np.zeros((0, 2)), stripe["uv_R"])) == 0
        # NaN left rows and a right stripe far from every epipolar curve: unmatched, no error
        uv_L = stripe["uv_L"][:5].copy()
        uv_L[2] = np.nan
        m = match_stripe(rig.left, rig.right, rig.T_L_R, uv_L, stripe["uv_R"], min_run=1)
        np.testing.assert_array_equal(m.index_L, [0, 1, 3, 4])
        far = np.c_[np.full(50, 1250.0), np.arange(900.0, 950.0)]
        assert len(match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"][:5], far)) == 0

    def test_exceptions(self, rig, stripe):
        args = (rig.left, rig.right, rig.T_L_R, stripe["uv_L"], stripe["uv_R"])
        with pytest.raises(ValueError, match="depth_range_m"):
            match_stripe(*args, depth_range_m=(1.0, 0.5))
        with pytest.raises(ValueError, match="samples"):
            match_stripe(*args, samples=1)
        with pytest.raises(ValueError, match="max_row_gap_px"):
            match_stripe(*args, max_row_gap_px=0)
        with pytest.raises(ValueError, match="ambiguous"):
            match_stripe(*args, ambiguous="first")
        with pytest.raises(ValueError, match=r"uv_R: expected shape \(N, 2\)"):
            match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], np.zeros((5, 3)))

    def test_exact_stripe(self, rig, stripe):
        """Non-corresponding integer-row samples: every left point matched, on the 3-D line to interpolation error."""
        m = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], stripe["uv_R"])
        np.testing.assert_array_equal(m.index_L, np.arange(len(stripe["uv_L"])))
        P, gap = triangulate(rig.left, rig.right, rig.T_L_R, m.uv_L, m.uv_R)
        err = distance_to_line(P, stripe["A"], stripe["D"])
        assert err.max() < 1e-4
        assert err.max() < 1e-6  # in fact: the right polyline is within micro-pixels of the curve
        np.testing.assert_allclose(m.uv_R, stripe["true_R"], atol=1e-3)
        np.testing.assert_allclose(gap, m.gap_m, atol=1e-12)
        assert m.gap_m.max() < 1e-9
        np.testing.assert_allclose(m.depth_m, np.linalg.norm(P - rig.left.backproject(m.uv_L)[0], axis=1), rtol=1e-6)
        assert np.all(m.n_candidates == 1) and m.crossing_sin.min() > 0.9
        # the right polyline endpoints bracketing each match
        np.testing.assert_array_less(stripe["uv_R"][m.index_R[:, 0], 1] - 1e-9, m.uv_R[:, 1])
        np.testing.assert_array_less(m.uv_R[:, 1], stripe["uv_R"][m.index_R[:, 1], 1] + 1e-9)

    def test_right_point_order_is_irrelevant(self, rig, stripe):
        perm = np.random.default_rng(0).permutation(len(stripe["uv_R"]))
        a = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], stripe["uv_R"])
        b = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], stripe["uv_R"][perm])
        np.testing.assert_allclose(a.uv_R, b.uv_R, atol=1e-12)
        np.testing.assert_array_equal(perm[b.index_R], a.index_R)

    def test_noise_scales(self, rig, stripe):
        """Centreline noise in u of both images: depth error linear in the noise, at the expected size."""
        rng = np.random.default_rng(7)
        z_L, z_R = rng.standard_normal(len(stripe["uv_L"])), rng.standard_normal(len(stripe["uv_R"]))
        rms = {}
        for sigma in (0.05, 0.1):
            uv_L = stripe["uv_L"] + sigma * np.c_[z_L, 0 * z_L]
            uv_R = stripe["uv_R"] + sigma * np.c_[z_R, 0 * z_R]
            m = match_stripe(rig.left, rig.right, rig.T_L_R, uv_L, uv_R)
            assert len(m) == len(uv_L)
            P, _ = triangulate(rig.left, rig.right, rig.T_L_R, m.uv_L, m.uv_R)
            rms[sigma] = np.sqrt(np.mean(distance_to_line(P, stripe["A"], stripe["D"]) ** 2))
        # ~ sigma * z^2 / (n_w f B) ~ 0.05 px * 4.6 mm/px at 0.95 m, for each image
        assert 1e-4 < rms[0.05] < 6e-4
        assert rms[0.1] / rms[0.05] == pytest.approx(2.0, rel=0.1)

    def test_hole_in_right_stripe(self, rig, stripe):
        """Left points whose partner falls in a hole of the right stripe stay unmatched; the rest are exact."""
        uv_R = stripe["uv_R"]
        keep = (uv_R[:, 1] < 400) | (uv_R[:, 1] > 450)
        m = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], uv_R[keep])
        v_true = stripe["true_R"][:, 1]
        expected = np.flatnonzero((v_true < 399) | (v_true > 451))
        np.testing.assert_array_equal(m.index_L, expected)
        P, _ = triangulate(rig.left, rig.right, rig.T_L_R, m.uv_L, m.uv_R)
        assert distance_to_line(P, stripe["A"], stripe["D"]).max() < 1e-4
        # a larger max_row_gap_px bridges the hole: the points are matched (to the interpolated bridge)
        bridged = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], uv_R[keep], max_row_gap_px=60.0)
        assert len(bridged) == len(stripe["uv_L"])

    def test_column_jump_is_not_bridged(self, rig, stripe):
        """A step of the stripe in u (a depth edge) is not joined into a segment."""
        uv_R = stripe["uv_R"].copy()
        uv_R[uv_R[:, 1] > 600, 0] += 30.0
        m = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], uv_R)
        assert not np.any((m.uv_R[:, 1] > 600) & (m.uv_R[:, 1] < 601))

    def test_depth_range_limits_matches(self, rig, stripe):
        m = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], stripe["uv_R"], depth_range_m=(0.2, 0.97))
        full = match_stripe(rig.left, rig.right, rig.T_L_R, stripe["uv_L"], stripe["uv_R"])
        assert 0 < len(m) < len(full)
        assert m.depth_m.max() <= 0.97
        np.testing.assert_allclose(m.uv_R, full.uv_R[np.isin(full.index_L, m.index_L)], atol=1e-9)

    def test_ambiguous_crossings(self):
        """Pinhole rig with a slanted baseline (epipolar lines v - u/2 = g) and a right stripe whose
        g(v) = v - u(v)/2 goes up, down (where du/dv = 3 > 2) and up again: lines with 110 < g < 150
        cross it three times, all exact."""
        cam = PinholeCamera(intrinsic_matrix(1000.0, 1000.0, 640.0, 512.0), 1280, 1024)
        T_L_R = transform_from(np.eye(3), [0.1, 0.05, 0.0])
        v = np.arange(0.0, 1024.0)
        u = np.clip(700.0 + 3.0 * (v - 500.0), 700.0, 940.0)
        uv_R = np.c_[u, v]
        uv_L = np.c_[np.full(120, 1000.0), np.arange(560.0, 680.0)]
        g = uv_L[:, 1] - 0.5 * uv_L[:, 0]
        best = match_stripe(cam, cam, T_L_R, uv_L, uv_R)
        assert len(best) == len(uv_L)
        inner, outer = (g > 111) & (g < 149), (g < 109) | (g > 151)
        assert np.all(best.n_candidates[inner] == 3) and np.all(best.n_candidates[outer] == 1)
        assert best.gap_m.max() < 1e-9
        # each match lies on the left point's epipolar line and on the stripe
        np.testing.assert_allclose(best.uv_R[:, 1] - 0.5 * best.uv_R[:, 0], g, atol=1e-6)
        np.testing.assert_allclose(best.uv_R[:, 0], np.interp(best.uv_R[:, 1], v, u), atol=1e-6)
        drop = match_stripe(cam, cam, T_L_R, uv_L, uv_R, ambiguous="drop")
        np.testing.assert_array_equal(drop.index_L, best.index_L[best.n_candidates == 1])
        assert not np.any(inner[drop.index_L])

    def test_pinhole_cameras(self):
        """Any camera with project/backproject works; with pinholes the epipolar curves are straight lines."""
        cam = PinholeCamera(intrinsic_matrix(1000.0, 1000.0, 640.0, 512.0), 1280, 1024)
        T_L_R = transform_from(np.eye(3), [0.12, 0.0, 0.0])
        A, D = np.array([0.05, 0.0, 1.2]), np.array([0.1, 1.0, 0.3]) / np.linalg.norm([0.1, 1.0, 0.3])
        uv_L, _ = sample_rows(cam, np.eye(4), A, D, (-0.4, 0.4))
        uv_R, _ = sample_rows(cam, np.linalg.inv(T_L_R), A, D, (-0.5, 0.5))
        m = match_stripe(cam, cam, T_L_R, uv_L, uv_R)
        assert len(m) == len(uv_L)
        P, _ = triangulate(cam, cam, T_L_R, m.uv_L, m.uv_R)
        assert distance_to_line(P, A, D).max() < 1e-4
