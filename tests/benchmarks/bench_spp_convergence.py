"""Samples per pixel against image quality: PSNR and SSIM (``skimage.metrics``) of rendered radiance
against a high-spp reference of the same frame, for the laser stripe on the bundled plane scene.

The sensor is off (``noise: false``; the radiance EXR is compared), so what remains is Monte Carlo
noise. Full frame and the stripe's band (the columns within +-8 px of the true stripe pixels, where
the centreline extractor looks). ``python -m tests.benchmarks.bench_spp_convergence [--quick]``.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np


def _render(spp: int, scale: float, water: str, out: Path, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    from bsl_dataset.codecs import read_exr
    from renderer.render_dataset import render_dataset
    from tests.renderer.scenes_for_tests import plane_scene

    scene = plane_scene(1.0, water=water, scale=scale, spp=spp, angles=(2.0,), noise=False, seed=seed)
    scene = scene.model_copy(update={"render": scene.render.model_copy(update={"exr": True})})
    render_dataset(scene, out, progress=False)
    gt = np.load(out / "gt" / "000000.npz")
    return read_exr(out / "left" / "000000.exr"), gt["uv_left"]


def convergence(scale: float = 0.25, water: str = "clear", spps=(1, 4, 16, 64), ref_spp: int = 1024) -> list[dict]:
    """PSNR (dB) and SSIM of each ``spps`` render against the ``ref_spp`` one, full frame and stripe band."""
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    with tempfile.TemporaryDirectory() as d:
        ref, uv = _render(ref_spp, scale, water, Path(d) / "ref", seed=1)  # its own samples, not a superset
        band = np.zeros(ref.shape, bool)
        ok = np.isfinite(uv).all(axis=1)
        for u, v in np.round(uv[ok]).astype(int):
            if 0 <= v < ref.shape[0]:
                band[v, max(u - 8, 0):u + 9] = True
        rng = float(ref.max())
        rows = []
        for spp in spps:
            img, _ = _render(spp, scale, water, Path(d) / f"s{spp}")
            _, ssim_map = structural_similarity(ref, img, data_range=rng, full=True)
            rows.append({"spp": spp, "psnr_db": peak_signal_noise_ratio(ref, img, data_range=rng),
                         "ssim": float(ssim_map.mean()),
                         "psnr_band_db": peak_signal_noise_ratio(ref[band], img[band], data_range=rng),
                         "ssim_band": float(ssim_map[band].mean())})
    return rows


def run(quick: bool = False) -> None:
    scale, ref_spp, spps = (0.125, 256, (1, 4, 16)) if quick else (0.25, 1024, (1, 4, 16, 64))
    for water in ("clear", "turbid"):
        rows = convergence(scale, water, spps, ref_spp)
        print(f"plane scene, {water} water, {int(1280 * scale)}x{int(1024 * scale)}, sensor off, "
              f"reference {ref_spp} spp (skimage.metrics; data range = reference max):")
        print(f"{'spp':>5s} {'PSNR dB':>8s} {'SSIM':>7s} {'band PSNR dB':>13s} {'band SSIM':>10s}")
        for r in rows:
            print(f"{r['spp']:5d} {r['psnr_db']:8.2f} {r['ssim']:7.4f} {r['psnr_band_db']:13.2f} {r['ssim_band']:10.4f}")


if __name__ == "__main__":
    run(quick="--quick" in sys.argv[1:])
