"""Render speed: seconds per stereo pair and our per-frame overhead over a
bare ``mi.render`` of the same scene dict (target: overhead < 10 %)."""
from __future__ import annotations

import tempfile
import time

import numpy as np


def _bench(scale: float, water: str, spp: int = 16, frames: int = 3) -> dict:
    from renderer.dataset import DatasetWriter
    from renderer.mitsuba_scene import MitsubaStereo
    from renderer.render_dataset import prepare, render_frame
    from tests.renderer.scenes_for_tests import plane_scene

    scene = plane_scene(1.0, water=water, scale=scale, spp=spp, angles=tuple(np.linspace(-5, 5, frames + 1)))
    prep = prepare(scene)
    stereo = MitsubaStereo(prep.scene_dict)
    mi = stereo.mi
    sensors = {s.id(): s for s in stereo.scene.sensors()}
    t_ours, t_bare = [], []
    with tempfile.TemporaryDirectory() as tmp:
        writer = DatasetWriter(f"{tmp}/ds", {"bench": True})
        render_frame(stereo, prep, 0)  # warm-up: kernel compilation
        for i in range(1, frames + 1):  # interleaved, same loaded scene: machine load hits both alike
            t0 = time.perf_counter()
            for j, name in enumerate(("left", "right")):
                np.array(mi.render(stereo.scene, sensor=sensors[name], spp=spp, seed=10 * i + j))
            t_bare.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            files, _, _ = render_frame(stereo, prep, i)
            writer.write_frame(i, files)
            t_ours.append(time.perf_counter() - t0)
    ours, bare = float(np.median(t_ours)), float(np.median(t_bare))
    cam = prep.rig.left
    return {"resolution": f"{cam.width}x{cam.height}", "water": water, "spp": spp, "variant": stereo.variant,
            "pair_s_bare": bare, "pair_s_ours": ours, "overhead_pct": 100.0 * (ours / bare - 1.0)}


def run(full: bool = True) -> list[dict]:
    rows = []
    for scale in ((0.5, 1.0) if full else (0.5,)):
        for water in ("clear", "turbid"):
            r = _bench(scale, water)
            rows.append(r)
            print(f"render {r['resolution']:>9} {r['water']:>6} {r['spp']} spp ({r['variant']}): "
                  f"bare mi.render {r['pair_s_bare']:.2f} s/pair, bsl per frame {r['pair_s_ours']:.2f} s "
                  f"-> overhead {r['overhead_pct']:+.1f} %", flush=True)
    return rows


if __name__ == "__main__":
    run()
