"""Speed (and accuracy) of the laser centreline extractors on a 1280x1024 frame, one core.

Run: ``python -m tests.benchmarks.bench_centreline``. Prints figures; asserts nothing.
Targets (not asserted): >= 1000 frames/s gray centroid, >= 200 frames/s Steger.

The frame: a slightly tilted and curved vertical stripe (Gaussian profile,
sigma 1.2 px, 1000 DN peak, pixel-integrated), black level 32 DN, Poisson
noise at 1 DN/e- plus 5 DN read noise, uint16; scanned by rows as a caller
who knows the rig does (``axis="rows"``). The auto-detected axis costs an extra
:func:`recon.centreline.detect_axis`, timed separately.
"""

from __future__ import annotations

import os

# one thread for the BLAS calls (small matrix products) where numpy is imported here first
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy.special import erf  # noqa: E402

from recon.centreline import detect_axis, extract_centreline  # noqa: E402


def synthetic_frame(width: int = 1280, height: int = 1024, seed: int = 0):
    """The benchmark frame (uint16 (H, W)) and the true stripe centre per row (H,)."""
    rng = np.random.default_rng(seed)
    v = np.arange(height, dtype=np.float64)
    u = 0.47 * width + 0.05 * (v - height / 2) + 2e-5 * (v - height / 2) ** 2
    k = np.arange(width, dtype=np.float64)
    sigma, amp, s = 1.2, 1000.0, np.sqrt(2.0) * 1.2
    signal = amp * sigma * np.sqrt(np.pi / 2) * (erf((k[None] + 0.5 - u[:, None]) / s)
                                                 - erf((k[None] - 0.5 - u[:, None]) / s))
    dn = 32 + rng.poisson(signal) + rng.normal(0.0, 5.0, signal.shape)
    return np.clip(np.rint(dn), 0, 65535).astype(np.uint16), u


def _best_time(fn, repeats: int, number: int) -> float:
    """Best over ``repeats`` of the mean time of ``number`` calls (s)."""
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def run(repeats: int = 7, number: int = 20, seed: int = 0) -> dict:
    """Time both methods on a 1280x1024 uint16 frame.

    Returns
    -------
    dict
        ``gray_centroid_fps``, ``steger_fps`` (best of ``repeats`` x ``number``
        calls, ``axis="rows"``), ``detect_axis_ms``, and per method the RMS
        error against the true centres (``*_rms_px``) and the number of points.
    """
    img, u = synthetic_frame(seed=seed)
    result: dict = {"width": img.shape[1], "height": img.shape[0]}
    for method in ("gray_centroid", "steger"):
        dt = _best_time(lambda m=method: extract_centreline(img, method=m, axis="rows"), repeats, number)
        cl = extract_centreline(img, method=method, axis="rows")
        err = cl.uv[:, 0] - u[cl.line_index]
        result[f"{method}_fps"] = 1.0 / dt
        result[f"{method}_points"] = len(cl)
        result[f"{method}_rms_px"] = float(np.sqrt(np.mean(err ** 2)))
    result["detect_axis_ms"] = 1e3 * _best_time(lambda: detect_axis(img), repeats, number)
    print(
        f"centreline {img.shape[1]}x{img.shape[0]} uint16, one core: "
        f"gray centroid {result['gray_centroid_fps']:.0f} frames/s "
        f"(RMS {result['gray_centroid_rms_px']:.3f} px, {result['gray_centroid_points']} points), "
        f"Steger {result['steger_fps']:.0f} frames/s "
        f"(RMS {result['steger_rms_px']:.3f} px, {result['steger_points']} points), "
        f"axis detection {result['detect_axis_ms']:.2f} ms"
    )
    return result


if __name__ == "__main__":
    run()
