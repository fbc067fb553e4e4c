"""Centreline accuracy against the renderer's true stripe pixels.

Plane at 0.8 m, 640x512, 16 spp, three galvo angles, left camera; clear and
turbid water; two noise levels: the rig's sensor ('default') and a 4x shorter
exposure with 4x the read noise ('low SNR'). Prints MAE / RMS (px) per
method; the target is RMS <= 0.05 px on clear water at the default noise."""
from __future__ import annotations

import dataclasses

import numpy as np


def run(angles_deg=(-5.0, 0.0, 5.0)) -> list[dict]:
    from eval.stripe import true_u_per_row
    from recon.centreline import extract_centreline
    from renderer.groundtruth import true_stripe
    from renderer.mitsuba_scene import MitsubaStereo
    from renderer.render_dataset import noise_rng, prepare
    from renderer.scene_builder import laser_to_world
    from tests.renderer.scenes_for_tests import plane_scene

    rows = []
    print(f"{'water':>7} {'noise':>8} {'method':>14} {'points':>6} {'MAE px':>7} {'RMS px':>7} {'p99 px':>7}")
    for water in ("clear", "turbid"):
        prep = prepare(plane_scene(0.8, water=water, scale=0.5, spp=16, angles=angles_deg))
        stereo = MitsubaStereo(prep.scene_dict)
        imgs, truths = [], []
        for k, a in enumerate(np.deg2rad(angles_deg)):
            stereo.set_laser_pose(laser_to_world(prep.T_W_L, prep.rig, a))
            imgs.append(stereo.render("left", 16, 200 + k))
            truths.append(true_stripe(prep.rig, prep.T_W_L, a, prep.caster).uv_left)
        base = prep.sensors["left"]
        sensors = {"default": base,
                   "low SNR": dataclasses.replace(base, exposure_s=base.exposure_s / 4, read_noise_e=base.read_noise_e * 4)}
        for noise, sensor in sensors.items():
            for method in ("gray_centroid", "steger"):
                errs = []
                for k, (img, uv) in enumerate(zip(imgs, truths)):
                    dn = sensor.expose(img, noise_rng(0, k, 0))
                    cl = extract_centreline(dn, method, axis="rows")
                    r, u = true_u_per_row(uv, dn.shape[0])
                    lut = dict(zip(r.tolist(), u))
                    v = np.round(cl.uv[:, 1]).astype(int)
                    keep = np.array([vi in lut for vi in v], bool)
                    errs.append(cl.uv[keep, 0] - np.array([lut[vi] for vi in v[keep]]))
                e = np.concatenate(errs)
                row = {"water": water, "noise": noise, "method": method, "n": len(e),
                       "mae": float(np.abs(e).mean()), "rms": float(np.sqrt((e ** 2).mean())),
                       "p99": float(np.percentile(np.abs(e), 99))}
                rows.append(row)
                print(f"{water:>7} {noise:>8} {method:>14} {row['n']:6d} {row['mae']:7.3f} {row['rms']:7.3f} {row['p99']:7.3f}",
                      flush=True)
    return rows


if __name__ == "__main__":
    run()
