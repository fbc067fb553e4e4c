"""Render speed, measured side by side in one run (machine load hits every column alike).

1. Per-frame overhead: bare ``mi.render`` of both cameras (two launches, and one
   launch through the ``batch`` sensor) against our whole frame (laser pose,
   render, sensor model, PNG, true stripe, atomic writes, manifest) with full
   frames and with stripe-region sampling. Target: overhead < 10 % over the bare
   render of the same work.
2. Stripe-region sampling against full frames at equal stripe noise: seconds
   per stereo pair and the grey-centroid centreline error against the true
   stripe pixels (sensor noise on), full resolution, clear and turbid water (the
   scene's integrator: sheet_volpath in water). Targets: >= 10x (clear),
   >= 4x (turbid) at equal centreline noise.

``python -m tests.benchmarks.bench_render [--quick]``.
"""
from __future__ import annotations

import sys
import tempfile
import time

import numpy as np


def _stereo(scene):
    from renderer.mitsuba_scene import MitsubaStereo
    from renderer.render_dataset import prepare

    prep = prepare(scene)
    return prep, MitsubaStereo(prep.scene_dict)


def overhead(scale: float, water: str, spp: int = 16, frames: int = 3) -> dict:
    """Median seconds per pair: bare two launches, bare batch launch, bsl full frame, bsl stripe frame."""
    from bsl_dataset.writer import DatasetWriter
    from renderer.render_dataset import render_frame
    from renderer.stripe_sampling import StripeSampling
    from tests.renderer.scenes_for_tests import plane_scene

    scene = plane_scene(1.0, water=water, scale=scale, spp=spp, angles=tuple(np.linspace(-5, 5, frames + 1)))
    prep, stereo = _stereo(scene)
    mi = stereo.mi
    sensors = {n: stereo.sensor(n) for n in ("left", "right")}
    stripe = StripeSampling()
    t = {"bare_two": [], "bare_batch": [], "full": [], "stripe": []}
    c = {k: [] for k in t}  # CPU seconds of this process (all its threads): less sensitive to other jobs
    with tempfile.TemporaryDirectory() as tmp:
        with DatasetWriter(f"{tmp}/ds", {"bench": True}) as writer:
            for prep.sampling in (None, stripe):  # warm-up: kernel compilation of both paths
                render_frame(stereo, prep, 0)
            for i in range(1, frames + 1):  # interleaved on the same loaded scene
                t0, c0 = time.perf_counter(), time.process_time()
                for j, name in enumerate(("left", "right")):
                    np.array(mi.render(stereo.scene, sensor=sensors[name], spp=spp, seed=10 * i + j))
                t["bare_two"].append(time.perf_counter() - t0)
                c["bare_two"].append(time.process_time() - c0)
                t0, c0 = time.perf_counter(), time.process_time()
                np.array(mi.render(stereo.scene, sensor=stereo.batch, spp=spp, seed=10 * i + 5))
                t["bare_batch"].append(time.perf_counter() - t0)
                c["bare_batch"].append(time.process_time() - c0)
                for key, prep.sampling in (("full", None), ("stripe", stripe)):
                    t0, c0 = time.perf_counter(), time.process_time()
                    files, _, _ = render_frame(stereo, prep, i)
                    writer.write_frame(i, files)
                    t[key].append(time.perf_counter() - t0)
                    c[key].append(time.process_time() - c0)
    med = {k: float(np.median(v)) for k, v in t.items()}
    med.update({f"{k}_cpu": float(np.median(v)) for k, v in c.items()})
    cam = prep.rig.left
    return {"resolution": f"{cam.width}x{cam.height}", "water": water, "spp": spp, "variant": stereo.variant,
            "integrator": prep.scene_dict["integrator"]["type"], **med,
            "overhead_pct": 100.0 * (med["full"] / med["bare_batch"] - 1.0),
            "overhead_vs_two_pct": 100.0 * (med["full"] / med["bare_two"] - 1.0),
            "overhead_cpu_pct": 100.0 * (med["full_cpu"] / med["bare_batch_cpu"] - 1.0)}


def _centreline_errors(dn: np.ndarray, uv_true: np.ndarray) -> np.ndarray:
    """Grey-centroid centreline minus the true stripe column, per row found (px)."""
    from recon.centreline import extract_centreline

    uv = uv_true[np.all(np.isfinite(uv_true), axis=1)]
    if len(uv) < 2:
        return np.empty(0)
    order = np.argsort(uv[:, 1])
    uv = uv[order]
    c = extract_centreline(dn, axis="rows")
    v = c.uv[:, 1]
    keep = (v >= uv[0, 1]) & (v <= uv[-1, 1])
    return c.uv[keep, 0] - np.interp(v[keep], uv[:, 1], uv[:, 0])


def stripe_vs_full(water: str, scale: float = 1.0, spp: int = 16, frames: int = 2) -> dict:
    """Seconds per pair and centreline RMS error (both cameras, sensor noise on) of full frames and
    stripe-region sampling, interleaved frame by frame."""
    from renderer.render_dataset import noise_rng, render_radiance
    from renderer.scene_builder import laser_to_world
    from renderer.stripe_sampling import StripeSampling
    from tests.renderer.scenes_for_tests import plane_scene

    angles = tuple(np.linspace(-4, 4, frames + 1))
    prep, stereo = _stereo(plane_scene(1.0, water=water, scale=scale, spp=spp, angles=angles))
    stripe = StripeSampling()
    t = {"full": [], "stripe": []}
    cpu = {"full": [], "stripe": []}
    err = {"full": [], "stripe": []}
    for i in range(frames + 1):
        stereo.set_laser_pose(laser_to_world(prep.T_W_L, prep.rig, float(prep.angles[i])))
        st = prep.stripe_at(i)
        for key, prep.sampling in (("full", None), ("stripe", stripe)):
            t0, c0 = time.perf_counter(), time.process_time()
            rad = render_radiance(stereo, prep, i)
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            if i == 0:
                continue  # warm-up frame: kernel compilation
            t[key].append(dt)
            cpu[key].append(dc)
            for c, (name, uv) in enumerate((("left", st.uv_left), ("right", st.uv_right))):
                dn = prep.sensors[name].expose(rad[name], noise_rng(prep.scene.seed, i, c), noise=True)
                err[key].append(_centreline_errors(dn, uv))
    out = {"water": water, "spp": spp, "integrator": prep.scene_dict["integrator"]["type"],
           "resolution": f"{prep.rig.left.width}x{prep.rig.left.height}", "variant": stereo.variant}
    for key in t:
        e = np.concatenate(err[key])
        out[f"{key}_s"] = float(np.median(t[key]))
        out[f"{key}_cpu_s"] = float(np.median(cpu[key]))
        out[f"{key}_rms_px"] = float(np.sqrt(np.mean(e ** 2))) if len(e) else float("nan")
        out[f"{key}_rows"] = int(len(e))
    out["speedup"] = out["full_s"] / out["stripe_s"]
    out["speedup_cpu"] = out["full_cpu_s"] / out["stripe_cpu_s"]
    return out


def run(full: bool = True) -> list[dict]:
    rows = []
    print("machine shared with other jobs: compare the columns of one line, not lines of different runs")
    for scale in ((0.5, 1.0) if full else (0.5,)):
        for water in ("clear", "turbid"):
            r = overhead(scale, water)
            rows.append(r)
            print(f"overhead {r['resolution']:>9} {r['water']:>6} {r['spp']} spp ({r['variant']}, {r['integrator']}): "
                  f"bare 2 x mi.render {r['bare_two']:.2f} s, bare batch {r['bare_batch']:.2f} s | "
                  f"bsl full frame {r['full']:.2f} s -> overhead {r['overhead_pct']:+.1f} % over batch "
                  f"({r['overhead_vs_two_pct']:+.1f} % over 2 launches) | bsl stripe {r['stripe']:.2f} s || CPU s: "
                  f"bare 2 x {r['bare_two_cpu']:.2f}, batch {r['bare_batch_cpu']:.2f}, bsl full {r['full_cpu']:.2f} "
                  f"-> overhead {r['overhead_cpu_pct']:+.1f} %, bsl stripe {r['stripe_cpu']:.2f}", flush=True)
    for water in ("clear", "turbid"):
        r = stripe_vs_full(water, scale=1.0 if full else 0.5)
        rows.append(r)
        print(f"stripe vs full {r['resolution']:>9} {r['water']:>6} {r['spp']} spp ({r['variant']}, {r['integrator']}): "
              f"full {r['full_s']:.2f} s/pair (centreline RMS {r['full_rms_px']:.3f} px, {r['full_rows']} rows), "
              f"stripe {r['stripe_s']:.2f} s/pair (RMS {r['stripe_rms_px']:.3f} px, {r['stripe_rows']} rows) "
              f"-> {r['speedup']:.1f}x faster (CPU s {r['full_cpu_s']:.2f} / {r['stripe_cpu_s']:.2f}: "
              f"{r['speedup_cpu']:.1f}x)", flush=True)
    return rows


if __name__ == "__main__":
    run(full="--quick" not in sys.argv[1:])
