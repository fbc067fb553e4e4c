"""How rendering cost grows, and what a 10,000-frame dataset costs on 1, 8 and 64 machines.

1. Cost table: seconds per stereo pair (our whole frame: render, sensor model,
   PNG, truth; full frames and stripe-region sampling side by side) against
   resolution, spp, water and scene (the bundled plane, the tank of Table IV,
   a ~100k-triangle icosphere written to a temporary PLY), one factor at a
   time from 640x512 / 16 spp / clear / plane.
2. Ray's overhead per task on a local instance (2 actors): an empty task, and a
   task returning a frame's worth of bytes (the driver writes the files).
3. The driver's serial work per frame: ``DatasetWriter.write_frame`` with the
   manifest of a 10,000-frame dataset (a frame is one journal line: the cost
   no longer grows with the frames before it; see bench_manifest).
4. The model: wall(F, M) = setup + F * max(t_frame / (M * k), t_driver + t_ray),
   k = frames in flight per machine's CPUs (one machine renders one frame at
   a time with all its cores: k = 1), per-frame cost from row 1 at full
   resolution.

``python -m tests.benchmarks.bench_scaling [--quick]``. The machine was shared
with other jobs: compare the columns of one line.
"""
from __future__ import annotations

import copy
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[2]


def _scene(kind: str, scale: float, spp: int, water, tmp: Path, frames: int = 3):
    from scenes.loader import load_scene, scene_from_dict
    from tests.renderer.scenes_for_tests import plane_scene

    angles = list(np.linspace(-4, 4, frames))
    if kind == "plane":
        return plane_scene(1.0, water=water, scale=scale, spp=spp, angles=tuple(angles))
    if kind == "tank":
        d = load_scene(ROOT / "scenes" / "tank_planes.yaml").model_dump(mode="json")
    else:  # a ~100k-triangle mesh in front of the plane
        import trimesh

        mesh = trimesh.creation.icosphere(subdivisions=6, radius=0.25)
        mesh = mesh.subdivide(np.arange(len(mesh.faces) // 8))  # 81920 + 3 * 10240 = 112640 faces
        path = tmp / "sphere_100k.ply"
        mesh.export(path)
        raw = yaml.safe_load((ROOT / "scenes" / "plane_1m.yaml").read_text())
        raw["rig"] = yaml.safe_load((ROOT / "scenes" / "rigs" / "rov_scanner.yaml").read_text())
        raw["targets"].append({"type": "mesh", "name": "sphere", "file": str(path), "albedo": 0.5,
                               "pose": {"position_m": [0.07, 0.0, 0.75], "rotation_deg": [0, 0, 0]}})
        d = raw
    d = copy.deepcopy(d)
    d["water"] = water
    d["sequence"] = {"galvo_angles_deg": angles}
    d.setdefault("render", {}).update(spp=spp, resolution_scale=scale)
    return scene_from_dict(d, ROOT / "scenes" / "plane_1m.yaml")


def pair_cost(kind: str, scale: float, spp: int, water, timed: int = 2) -> dict:
    """Median seconds per frame of our whole frame, full frames and stripe sampling interleaved."""
    from renderer.mitsuba_scene import MitsubaStereo
    from renderer.render_dataset import prepare, render_frame
    from renderer.stripe_sampling import StripeSampling

    with tempfile.TemporaryDirectory() as tmp:
        scene = _scene(kind, scale, spp, water, Path(tmp), frames=timed + 1)
        t0 = time.perf_counter()
        prep = prepare(scene)
        stereo = MitsubaStereo(prep.scene_dict)
        t_setup = time.perf_counter() - t0
        n_tri = sum(len(m.faces) for m in prep.meshes)
        t = {"full": [], "stripe": []}
        c = {"full": [], "stripe": []}
        for i in range(timed + 1):
            for key, prep.sampling in (("full", None), ("stripe", StripeSampling())):
                t0, c0 = time.perf_counter(), time.process_time()
                render_frame(stereo, prep, i)
                if i:  # frame 0 compiles the kernels
                    t[key].append(time.perf_counter() - t0)
                    c[key].append(time.process_time() - c0)
    cam = prep.rig.left
    return {"scene": kind, "triangles": n_tri, "resolution": f"{cam.width}x{cam.height}", "spp": spp,
            "water": water or "none", "integrator": prep.scene_dict["integrator"]["type"], "setup_s": t_setup,
            "full_s": float(np.median(t["full"])), "stripe_s": float(np.median(t["stripe"])),
            "full_cpu_s": float(np.median(c["full"])), "stripe_cpu_s": float(np.median(c["stripe"]))}


def _noop(state, item):
    return item


def _payload(state, n):
    return b"\0" * n


def _steady_interval(task, items, **kw) -> tuple[float, float]:
    """(seconds from the call to the first result, mean seconds between later results) of one run_tasks call."""
    from renderer.parallel import run_tasks

    t0 = time.perf_counter()
    stamps = [time.perf_counter() for _ in run_tasks(task, items, **kw)]
    return stamps[0] - t0, (stamps[-1] - stamps[0]) / (len(stamps) - 1)


def ray_overhead(tasks: int = 200, payload: int = 1 << 20) -> dict:
    """Ray's cost per task on a local instance: one actor, tasks queued two deep (as render_dataset runs
    them); the steady interval between results of no-op tasks is what Ray adds to every frame task."""
    from renderer.parallel import ray_init

    ray_init("auto")
    start, empty = _steady_interval(_noop, range(tasks), workers=1, ray="auto")
    _, with_bytes = _steady_interval(_payload, [payload] * tasks, workers=1, ray="auto")
    return {"empty_task_s": empty, "payload_task_s": with_bytes, "payload_bytes": payload, "pool_start_s": start}


def driver_write_cost(frames_in_manifest: int = 10000, repeats: int = 5) -> dict:
    """Seconds of one ``write_frame`` (5 files, ~400 kB) with a manifest already holding
    ``frames_in_manifest`` frames, and with an empty one."""
    from bsl_dataset.writer import DatasetWriter

    out = {}
    rng = np.random.default_rng(0)
    files = {f"left/{{k}}.png": rng.bytes(150_000), f"right/{{k}}.png": rng.bytes(150_000),
             f"gt/{{k}}.npz": rng.bytes(100_000)}
    for n in (0, frames_in_manifest):
        with tempfile.TemporaryDirectory() as tmp:
            with DatasetWriter(Path(tmp) / "ds", {"bench": True}) as w:
                for i in range(n):
                    key = DatasetWriter.frame_key(i)
                    rels = [r.format(k=key) for r in files]
                    w.frames[key] = rels
                    for r in rels:
                        w.files[r] = "0" * 64
                best = float("inf")
                for j in range(repeats):
                    key = DatasetWriter.frame_key(n + j)
                    t0 = time.perf_counter()
                    w.write_frame(n + j, {r.format(k=key): b for r, b in files.items()})
                    best = min(best, time.perf_counter() - t0)
        out[n] = best
    return out


def model(frames: int, t_frame: float, t_write: tuple, t_task: float, t_setup: float, machines) -> dict:
    """Wall seconds of ``frames`` frames on each machine count.

    One machine: ``bsl render`` in one process, render and write in turn:
    ``sum_f (t_frame + t_write(f))``. M > 1 machines on Ray: they render in
    parallel while the driver writes one frame at a time, so each frame costs
    ``max(t_frame / M, t_write(f) + t_task)``. ``t_write(f)`` goes linearly
    from ``t_write[0]`` (empty manifest) to ``t_write[1]`` at ``frames`` (about
    equal since the writer appends a journal line per frame)."""
    f = np.arange(frames)
    tw = t_write[0] + (t_write[1] - t_write[0]) * f / max(1, frames - 1)
    out = {}
    for m in machines:
        per = t_frame + tw if m == 1 else np.maximum(t_frame / m, tw + t_task)
        out[m] = float(t_setup + per.sum())
    return out


def run(full: bool = True, rows: list | None = None, timed: int = 0) -> list[dict]:
    """Print the cost table (``rows``: (scene, resolution scale, spp, water) tuples; None: the default set),
    Ray's overhead, the driver's write cost and the 10,000-frame model."""
    print("machine: 2 cores shared with other jobs (load from other engineers' runs); ratios within a line "
          "are side by side, absolute seconds are this machine's at the time", flush=True)
    base = ("plane", 0.5, 16, "clear")
    if rows is not None:
        pass
    elif full:
        rows = [base]
        rows += [("plane", 0.25, 16, "clear"), ("plane", 1.0, 16, "clear"),
                 ("plane", 0.5, 4, "clear"), ("plane", 0.5, 64, "clear"),
                 ("plane", 0.5, 16, None), ("plane", 0.5, 16, "turbid"),
                 ("tank", 0.5, 16, "clear"), ("mesh", 0.5, 16, "clear")]
    else:
        rows = [base, ("tank", 0.25, 4, "clear"), ("mesh", 0.25, 4, "clear")]
    results = []
    print("| scene | triangles | resolution | spp | water | integrator | full frame s/pair | stripe s/pair | ratio "
          "| full CPU s | stripe CPU s | CPU ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for kind, scale, spp, water in rows:
        r = pair_cost(kind, scale, spp, water, timed=timed if timed else (1 if scale * scale * spp > 8 else 2))
        results.append(r)
        print(f"| {r['scene']} | {r['triangles']} | {r['resolution']} | {r['spp']} | {r['water']} | {r['integrator']} "
              f"| {r['full_s']:.2f} | {r['stripe_s']:.2f} | {r['full_s'] / r['stripe_s']:.1f}x "
              f"| {r['full_cpu_s']:.2f} | {r['stripe_cpu_s']:.2f} | {r['full_cpu_s'] / r['stripe_cpu_s']:.1f}x |", flush=True)
    try:
        ro = ray_overhead(tasks=200 if full else 50)
    except Exception as e:  # ray not installed
        print(f"ray overhead: not measured ({e})")
        ro = None
    dw = driver_write_cost(10000 if full else 2000)
    n_big = max(dw)
    print(f"driver write_frame: {dw[0] * 1e3:.1f} ms with an empty manifest, {dw[n_big] * 1e3:.1f} ms with "
          f"{n_big} frames in it", flush=True)
    frame640 = next((r for r in results if r["resolution"] == "640x512" and r["scene"] == "plane"
                     and r["water"] == "clear" and r["spp"] == 16), results[0])
    if ro is not None:
        print(f"ray (local instance, 1 actor, 2 tasks queued): {ro['empty_task_s'] * 1e3:.2f} ms per empty task, "
              f"{ro['payload_task_s'] * 1e3:.2f} ms per task returning {ro['payload_bytes'] >> 20} MiB, "
              f"pool start {ro['pool_start_s']:.2f} s; per frame task vs a 640x512 frame "
              f"({frame640['stripe_s']:.2f} s stripe, {frame640['full_s']:.2f} s full): "
              f"{100 * ro['payload_task_s'] / frame640['stripe_s']:.2f} % / "
              f"{100 * ro['payload_task_s'] / frame640['full_s']:.2f} %", flush=True)
    big = [r for r in results if r["resolution"] == "1280x1024"]
    ref = big[0] if big else frame640
    t_task = ro["payload_task_s"] if ro else 0.0
    t_drv = dw[n_big]
    for key in ("stripe", "full"):
        m = model(10000, ref[f"{key}_s"], (dw[0], t_drv), t_task, ref["setup_s"] + (ro["pool_start_s"] if ro else 0),
                  (1, 8, 64))
        print(f"model, 10,000 frames {ref['resolution']} {ref['spp']} spp {ref['water']} ({key}, "
              f"{ref[f'{key}_s']:.2f} s/frame on this machine): " +
              ", ".join(f"{k} machine{'s' if k > 1 else ''} {v / 3600:.2f} h" for k, v in m.items()) +
              f" (the driver writes at most {1 / (t_drv + t_task):.2f} frames/s at the end)", flush=True)
    return results


if __name__ == "__main__":
    run(full="--quick" not in sys.argv[1:])
