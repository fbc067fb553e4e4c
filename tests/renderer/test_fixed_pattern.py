"""The sensor's fixed pattern (:mod:`renderer.fixed_pattern`) measured as EMVA 1288 (release 4.0,
section 8) measures a camera: from the mean of many noisy frames, the spatial variance minus the
temporal variance left in the mean, at a uniform irradiance (PRNU) and in the dark (DSNU)."""
from __future__ import annotations

import numpy as np
import pytest

from renderer.camera_chain import SensorModel
from renderer.fixed_pattern import draw_fixed_pattern

SHAPE = (128, 160)


def _sensor(**kw):
    base = dict(exposure_s=1e-3, f_number=8.0, pixel_pitch_m=4.8e-6, quantum_efficiency=0.6, read_noise_e=2.5,
                dark_current_e_per_s=5.0, full_well_e=10500.0, bit_depth=16, wavelength_m=450e-9, gain_dn_per_e=1.0,
                black_level_dn=200)  # a black level keeps the negative half of the DSNU
    base.update(kw)
    return SensorModel(**base)


def _emva_spatial_std(frames):
    """Spatial std of the mean image with the temporal variance of that mean removed (EMVA 1288)."""
    mean = frames.mean(axis=0)
    temporal = frames.var(axis=0, ddof=1).mean() / len(frames)
    return np.sqrt(max(mean.var() - temporal, 0.0)), mean.mean()


def test_prnu_and_dsnu_as_emva_1288_measures_them():
    sensor = _sensor()
    pat = draw_fixed_pattern(SHAPE, prnu_percent=1.5, dsnu_e=6.0, hot_pixel_fraction=0.0, hot_dark_factor=1.0,
                             seed=3)
    rng = np.random.default_rng(0)
    L = 5000.0 / sensor.electrons_per_radiance  # ~5000 e- per pixel: half the full well
    bright = np.stack([sensor.expose(np.full(SHAPE, L), rng, pattern=pat).astype(float) for _ in range(32)])
    dark = np.stack([sensor.expose(np.zeros(SHAPE), rng, pattern=pat).astype(float) for _ in range(32)])
    s_dark, mu_dark = _emva_spatial_std(dark)
    s_bright, mu_bright = _emva_spatial_std(bright)
    dsnu = s_dark / sensor.gain
    prnu = np.sqrt(max(s_bright ** 2 - s_dark ** 2, 0.0)) / (mu_bright - mu_dark) * 100
    print(f"DSNU {dsnu:.2f} e- (set 6.0), PRNU {prnu:.3f} % (set 1.5)")
    assert dsnu == pytest.approx(6.0, rel=0.1)
    assert prnu == pytest.approx(1.5, rel=0.1)


def test_hot_pixels_and_seeding():
    a = draw_fixed_pattern(SHAPE, 1.0, 5.0, 1e-2, 100.0, seed=[7, 0])
    b = draw_fixed_pattern(SHAPE, 1.0, 5.0, 1e-2, 100.0, seed=[7, 0])
    c = draw_fixed_pattern(SHAPE, 1.0, 5.0, 1e-2, 100.0, seed=[7, 1])
    assert np.array_equal(a.gain, b.gain) and np.array_equal(a.hot, b.hot)
    assert abs(np.corrcoef(a.gain.ravel(), c.gain.ravel())[0, 1]) < 0.05
    n = a.hot.sum()
    assert abs(n - 0.01 * a.hot.size) < 4 * np.sqrt(0.01 * a.hot.size)
    e = a.apply(np.zeros(SHAPE), dark_e=10.0)
    assert np.all(e[a.hot] == 1000.0) and np.all(e[~a.hot] == 10.0)  # 100 x the dark signal
    with pytest.raises(ValueError, match="does not match"):
        a.apply(np.zeros((4, 4)), 1.0)


@pytest.mark.render
def test_every_frame_of_a_dataset_has_the_same_pattern():
    from renderer.mitsuba_scene import MitsubaStereo
    from renderer.render_dataset import prepare, render_images
    from tests.renderer.scenes_for_tests import plane_scene

    from scenes.loader import scene_from_dict
    from tests.renderer.scenes_for_tests import PLANE

    d = plane_scene(0.85, water=None, scale=0.25, spp=1, angles=(0.0, 5.0), noise=False,
                    fixed_pattern=True).model_dump(mode="json")
    for cam in ("left", "right"):
        d["rig"][cam]["sensor"].update(black_level_dn=64, dsnu_e=400.0)  # 100 e-, ~2.4 DN binned at scale 0.25
    prep = prepare(scene_from_dict(d, PLANE))
    stereo = MitsubaStereo(prep.scene_dict)
    f0, f1 = render_images(stereo, prep, 0)[0], render_images(stereo, prep, 1)[0]
    dark0, dark1 = f0["left"][0][:, :20].astype(float), f1["left"][0][:, :20].astype(float)
    assert dark0.std() > 0.5  # DSNU shows in the dark
    assert np.array_equal(dark0, dark1)  # and is the same in every frame
    assert not np.array_equal(f0["left"][0][:, :20], f0["right"][0][:, :20])  # each camera its own
