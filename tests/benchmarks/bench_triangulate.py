"""Speed of refractive triangulation and stripe matching on the bundled ROV-Scanner rig.

Run: ``python -m tests.benchmarks.bench_triangulate``. Prints figures; asserts nothing.

One core: numpy's element-wise work is single-threaded; BLAS threads are
limited to one when this module is the first to import numpy (a multi-threaded
OpenBLAS is slower, not faster, on these (N, 3) shapes).
"""

from __future__ import annotations

import os
import sys

if "numpy" not in sys.modules:
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")


import numpy as np  # noqa: E402

from recon.rig import rig_from_spec  # noqa: E402
from recon.se3 import transform_points  # noqa: E402
from recon.stereo_match import match_stripe  # noqa: E402
from recon.triangulate import _rotate, triangulate, triangulate_rays  # noqa: E402
from scenes.loader import RIGS_DIR, load_rig  # noqa: E402
from tests.benchmarks.timing import best_time as _best_time  # noqa: E402


def _stripe(rig, n_rows: int):
    """Left/right centrelines (integer rows, not corresponding) of the laser sheet on a tilted plane."""
    n1, c1 = rig.laser.sheet_plane(np.radians(3.0))
    n2 = np.array([0.25, -0.35, -1.0]) / np.linalg.norm([0.25, -0.35, -1.0])
    D = np.cross(n1, n2)
    D *= np.sign(D[1]) / np.linalg.norm(D)
    A = np.linalg.solve(np.stack([n1, n2, D]), [c1, n2 @ [0, 0, 1.0], D @ [0.07, 0.0, 1.0]])

    def rows(cam, T_C_L):
        t = np.linspace(-0.6, 0.6, 20001)
        uv = cam.project(transform_points(T_C_L, A + t[:, None] * D))
        r = np.arange(cam.height, dtype=float)
        return np.c_[np.interp(r, uv[:, 1], uv[:, 0]), r]

    return rows(rig.left, np.eye(4))[:n_rows], rows(rig.right, rig.T_R_L)


def run(n_points: int = 1_000_000, n_match: int = 1000, repeats: int = 5, seed: int = 0) -> dict:
    """Time :func:`triangulate` on ``n_points`` precomputed pixel pairs and :func:`match_stripe` on ``n_match`` points.

    Returns
    -------
    dict
        ``triangulate_points_per_s`` (pixels in, incl. both backprojections),
        ``triangulate_rays_points_per_s`` (rays in L in, Eq. 9 only),
        ``backproject_points_per_s`` (one camera), ``triangulate_max_error_m``,
        ``match_s`` and ``match_points`` (matching ``n_match`` left points against a
        full-height right stripe, then triangulating them), best of ``repeats``.
    """
    rig = rig_from_spec(load_rig(RIGS_DIR / "rov_scanner.yaml"))
    rng = np.random.default_rng(seed)
    uv_L = rng.uniform([-0.5, -0.5], [1279.5, 1023.5], size=(n_points, 2))
    o, d = rig.left.backproject(uv_L)
    P = o + rng.uniform(0.3, 3.0, (n_points, 1)) * d
    uv_R = rig.right.project(transform_points(rig.T_R_L, P))
    ok = np.isfinite(uv_R).all(axis=1)
    uv_L, uv_R, P = uv_L[ok], uv_R[ok], P[ok]
    n = len(P)
    o_R, d_R = rig.right.backproject(uv_R)
    R, t = rig.T_L_R[:3, :3], rig.T_L_R[:3, 3]
    o_R, d_R = _rotate(R, o_R) + t, _rotate(R, d_R)
    o, d = o[ok], d[ok]

    t_tri = _best_time(lambda: triangulate(rig.left, rig.right, rig.T_L_R, uv_L, uv_R), repeats)
    t_rays = _best_time(lambda: triangulate_rays(o, d, o_R, d_R), repeats)
    t_back = _best_time(lambda: rig.left.backproject(uv_L), repeats)
    P_t, _ = triangulate(rig.left, rig.right, rig.T_L_R, uv_L, uv_R)

    s_L, s_R = _stripe(rig, n_match)
    t_match = _best_time(lambda: match_stripe(rig.left, rig.right, rig.T_L_R, s_L, s_R), repeats)
    t_match_tri = _best_time(
        lambda: triangulate(rig.left, rig.right, rig.T_L_R, *(lambda m: (m.uv_L, m.uv_R))(
            match_stripe(rig.left, rig.right, rig.T_L_R, s_L, s_R))), repeats)
    matched = len(match_stripe(rig.left, rig.right, rig.T_L_R, s_L, s_R))

    result = {
        "n_points": n,
        "triangulate_points_per_s": n / t_tri,
        "triangulate_rays_points_per_s": n / t_rays,
        "backproject_points_per_s": n / t_back,
        "triangulate_max_error_m": float(np.linalg.norm(P_t - P, axis=1).max()),
        "match_points": int(len(s_L)),
        "matched": int(matched),
        "match_s": t_match,
        "match_and_triangulate_s": t_match_tri,
    }
    print(
        f"triangulate: {result['triangulate_points_per_s']:.3g} points/s from pixels "
        f"(backproject {result['backproject_points_per_s']:.3g} points/s per camera; "
        f"Eq. 9 on rays {result['triangulate_rays_points_per_s']:.3g} points/s), "
        f"max error {result['triangulate_max_error_m']:.2g} m ({n} points)\n"
        f"match_stripe: {len(s_L)} left points vs {len(s_R)} right: {t_match * 1e3:.1f} ms "
        f"({matched} matched; {t_match_tri * 1e3:.1f} ms with triangulation)"
    )
    return result


if __name__ == "__main__":
    run()
