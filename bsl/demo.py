"""`bsl demo`: render the tank-planes scene, reconstruct with the refractive
model and two pinhole baselines, evaluate the planes, write a report."""
from __future__ import annotations

import time
from pathlib import Path

from bsl_base.atomic import replace_outputs
from bsl_dataset.reader import open_dataset
from bsl.pipeline import MODELS, reconstruct_dataset, save_reconstruction
from eval.plane_eval import evaluate_planes
from bsl.report import write_report
from recon.reconstruct import ReconstructionParams
from recon.scan import merge_scans
from renderer.render_dataset import render_dataset

DEMO_SCENE = Path(__file__).resolve().parent.parent / "scenes" / "tank_planes.yaml"


def reconstruct_and_report(ds, out, settings: dict, method: str = "gray_centroid", progress: bool = True):
    """Reconstruct ``ds`` with every camera model, evaluate, write the report.
    Returns (report path, {model: PlaneEvaluation}).

    ``out/recon`` and ``out/report`` replace those of an earlier run only when
    both are complete (:func:`bsl_base.atomic.replace_outputs`); a failure (a full
    disk: one :class:`bsl_base.atomic.DiskFullError` naming ``out``) leaves them as
    they were."""
    out = Path(out)
    clouds, evals, scans_by = {}, {}, {}
    with replace_outputs(out, ("recon", "report")) as stage:
        for model in MODELS:
            scans = reconstruct_dataset(ds, ReconstructionParams(model=model, method=method), progress=progress)
            save_reconstruction(scans, stage / "recon" / model)
            clouds[model] = merge_scans(scans)
            evals[model] = evaluate_planes(ds, clouds[model], model=model)
            scans_by[model] = scans
        report = write_report(ds, stage / "report", clouds, evals, scans_by, settings)
    return out / "report" / report.name, evals


def run_demo(scene, out, progress: bool = True):
    """Render (resuming), reconstruct, evaluate. Returns (report path, evals, timings)."""
    out = Path(out)
    t0 = time.perf_counter()
    stats = render_dataset(scene, out / "dataset", progress=progress)
    t1 = time.perf_counter()
    ds = open_dataset(out / "dataset")
    cam = ds.rig.left
    settings = {"resolution": f"{cam.width}x{cam.height}", "spp": scene.render.spp, "frames": ds.n_frames,
                "water": scene.water.preset if scene.water else "none", "variant": stats.variant,
                "render_s": round(t1 - t0, 1)}
    report, evals = reconstruct_and_report(ds, out, settings, progress=progress)
    settings["total_s"] = round(time.perf_counter() - t0, 1)
    return report, evals, settings


def eval_planes(dataset, out, method: str = "gray_centroid", progress: bool = True):
    """``bsl eval planes``: reconstruct a rendered dataset with every camera model, evaluate the
    planes, write the report into ``out``. Returns (report path, {model: PlaneEvaluation},
    the text of ``tables.txt``)."""
    ds = open_dataset(dataset)
    cam = ds.rig.left
    settings = {"resolution": f"{cam.width}x{cam.height}", "spp": ds.scene.render.spp, "frames": ds.n_frames}
    report, evals = reconstruct_and_report(ds, out, settings, method=method, progress=progress)
    return report, evals, (report.parent / "tables.txt").read_text()
