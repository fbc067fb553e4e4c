"""Stripe centroid error against the true stripe per turbidity preset, at 16
and 64 spp (plane at 1 m, 640x512, no sensor noise, volpath as it is).

Figures are honest: raw per-row centroids suffer volpath fireflies in water;
'median5' first applies a 5-row running median along the stripe."""
from __future__ import annotations

import numpy as np

from scenes.water import WATER_PRESETS

PRESET_ORDER = tuple(WATER_PRESETS)


def run(spps=(16, 64), angles_deg=(-5.0, 0.0, 5.0)) -> list[dict]:
    from eval.stripe import row_centroid_errors
    from renderer.groundtruth import true_stripe
    from renderer.mitsuba_scene import MitsubaStereo
    from renderer.render_dataset import prepare
    from renderer.scene_builder import laser_to_world
    from tests.renderer.scenes_for_tests import plane_scene

    rows = []
    print(f"{'water':>12} {'spp':>4} {'raw MAE':>8} {'raw RMS':>8} {'raw max':>8} {'med5 MAE':>9} {'med5 RMS':>9} {'med5 max':>9} {'rows':>5}")
    for water in PRESET_ORDER:
        prep = prepare(plane_scene(1.0, water=water, scale=0.5, spp=64, angles=angles_deg))
        stereo = MitsubaStereo(prep.scene_dict)
        for spp in spps:
            raw, med = [], []
            for k, a in enumerate(np.deg2rad(angles_deg)):
                stereo.set_laser_pose(laser_to_world(prep.T_W_L, prep.rig, a))
                st = true_stripe(prep.rig, prep.T_W_L, a, prep.caster)
                img = stereo.render("left", spp, 100 + k)
                raw.append(row_centroid_errors(img, st.uv_left).errors_px)
                med.append(row_centroid_errors(img, st.uv_left, median_rows=5).errors_px)
            r, m = np.concatenate(raw), np.concatenate(med)
            row = {"water": water, "spp": spp, "raw_mae": np.abs(r).mean(), "raw_rms": np.sqrt((r ** 2).mean()),
                   "raw_max": np.abs(r).max(), "med_mae": np.abs(m).mean(), "med_rms": np.sqrt((m ** 2).mean()),
                   "med_max": np.abs(m).max(), "rows": len(r)}
            rows.append(row)
            print(f"{water:>12} {spp:>4} {row['raw_mae']:8.3f} {row['raw_rms']:8.3f} {row['raw_max']:8.2f} "
                  f"{row['med_mae']:9.3f} {row['med_rms']:9.3f} {row['med_max']:9.2f} {row['rows']:5d}", flush=True)
    return rows


if __name__ == "__main__":
    run()
