"""Speed (and round-trip accuracy) of the flat-port camera on 100k points.

Run: ``python -m tests.benchmarks.bench_refraction``. Prints figures; asserts nothing.
"""

from __future__ import annotations


import numpy as np

from recon.camera import intrinsic_matrix
from recon.refraction import FlatPort, RefractiveCamera
from tests.benchmarks.timing import best_time as _best_time


def run(n_points: int = 100_000, repeats: int = 5, seed: int = 0) -> dict:
    """Time ``backproject`` and ``project`` on ``n_points`` pixels inside a 1280x1024 image.

    Returns
    -------
    dict
        ``n_points``, ``backproject_points_per_s``, ``project_points_per_s`` (best of
        ``repeats``, one core) and ``round_trip_max_px`` (pixel -> point 0.2-3 m along the
        water ray -> pixel).
    """
    rng = np.random.default_rng(seed)
    port = FlatPort(normal=(0.05, -0.03, 1.0), distance_m=0.02, thickness_m=0.01)
    cam = RefractiveCamera(K=intrinsic_matrix(1200.0, 1200.0, 650.0, 500.0), port=port, width=1280, height=1024)
    uv = rng.uniform([-0.5, -0.5], [1279.5, 1023.5], size=(n_points, 2))
    origins, dirs = cam.backproject(uv)
    P = origins + rng.uniform(0.2, 3.0, (n_points, 1)) * dirs

    t_back = _best_time(lambda: cam.backproject(uv), repeats)
    t_proj = _best_time(lambda: cam.project(P), repeats)
    result = {
        "n_points": n_points,
        "backproject_points_per_s": n_points / t_back,
        "project_points_per_s": n_points / t_proj,
        "round_trip_max_px": float(np.abs(cam.project(P) - uv).max()),
    }
    print(
        f"refraction: backproject {result['backproject_points_per_s']:.3g} points/s, "
        f"project {result['project_points_per_s']:.3g} points/s, "
        f"round trip max {result['round_trip_max_px']:.2g} px ({n_points} points)"
    )
    return result


if __name__ == "__main__":
    run()
