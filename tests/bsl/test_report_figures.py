"""The plane report agrees with itself (issue 10, point 6): each figure has one definition and one name
in Table III, the camera-model table, summary.json and the console.

Ground truth: clouds drawn on the tank scene's true planes with known Gaussian noise plus outliers,
so the RANSAC planes' inlier RMS must be about the noise sigma, and the truth-labelled fit (outliers
included) must be larger; a wide-noise "pinhole" cloud must still get its RANSAC planes (no nan).
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from bsl.cli import _print_eval
from eval.plane_eval import evaluate_planes, true_planes_L
from eval.plane_report import FIGURE_DEFINITIONS, model_comparison
from eval.tables import plane_fit_table
from scenes.loader import PACKAGE_DIR, load_scene
from tests.textnum import cells, line_with, numbers

TANK = SimpleNamespace(root=PACKAGE_DIR, scene=load_scene(PACKAGE_DIR / "tank_planes.yaml"))
NAMES = ("alpha", "beta", "gamma")


def _cloud(sigma_m, outlier_fraction, seed, n=3000):
    """Points on the true planes alpha, beta, gamma (in L): Gaussian noise along the normal, and a fraction
    displaced by 8-25 mm (outliers RANSAC drops, the truth-labelled fit keeps)."""
    rng = np.random.default_rng(seed)
    planes = true_planes_L(TANK, NAMES)
    out = []
    for name, p in planes.items():
        n_hat = p.normal
        a = np.cross(n_hat, [1.0, 0.0, 0.0] if abs(n_hat[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n_hat, a)
        c = p.offset_m * n_hat  # the plane's point nearest to the origin of L (n . x = offset)
        t = rng.uniform(-0.15, 0.15, (n, 2))
        d = rng.normal(0.0, sigma_m, n)
        k = rng.random(n) < outlier_fraction
        d[k] += rng.choice([-1.0, 1.0], k.sum()) * rng.uniform(0.008, 0.025, k.sum())
        out.append(c + t[:, :1] * a + t[:, 1:] * b + d[:, None] * n_hat)
    return np.concatenate(out)


@pytest.fixture(scope="module")
def evals():
    clouds = {"refractive": _cloud(0.0005, 0.05, 1), "pinhole_water": _cloud(0.004, 0.0, 2)}
    return clouds, {m: evaluate_planes(TANK, P, model=m) for m, P in clouds.items()}


def test_figures_have_one_definition(evals, capsys):
    clouds, ev = evals
    main = ev["refractive"]
    # independent truth: inlier RMS ~ the 0.5 mm noise; outliers only in the truth-labelled figure
    ransac, labelled = main.ransac_plane_rms_mm(), main.labelled_plane_rms_mm()
    for k in NAMES:
        assert ransac[k] == pytest.approx(0.5, rel=0.1) and labelled[k] > 1.5 * ransac[k]
    # Table III prints the RANSAC figure (cm)
    t3 = plane_fit_table(list(main.fitted), markdown=True)
    for label, k in zip(NAMES, NAMES):
        assert numbers(cells(line_with(t3, f"| {label} |"))[1])[0] == pytest.approx(ransac[k] / 10, abs=5e-4)
    assert "RANSAC inliers" in t3
    # the model table and the summary print the truth-labelled one, named so
    md, summary = model_comparison(TANK, clouds, ev)
    assert "truth-labelled plane RMS" in md
    row = cells(line_with(md, "| refractive |"))
    got = dict(zip(row[5].split()[0::2], numbers(row[5])))
    for k in NAMES:
        assert got[k] == pytest.approx(labelled[k], abs=5e-4)
        assert summary["refractive"]["labelled_plane_rms_mm"][k] == labelled[k]
        assert summary["refractive"]["ransac_plane_rms_mm"][k] == ransac[k]
    # the console names both and agrees with both tables
    _print_eval(main)
    line = capsys.readouterr().out
    r_part = line.split("RANSAC planes (Table III/IV): RMS [mm] ")[1].split(", angle")[0]
    l_part = line.split("truth-labelled planes: RMS [mm] ")[1]
    for k in NAMES:
        assert numbers(r_part.split(k)[1])[0] == pytest.approx(ransac[k], abs=5e-4)
        assert numbers(l_part.split(k)[1])[0] == pytest.approx(labelled[k], abs=5e-4)
    assert set(FIGURE_DEFINITIONS) >= {"ransac_plane_rms", "labelled_plane_rms"}


def test_no_nan_where_a_table_has_a_number(evals, capsys):
    """The wide-noise (pinhole) cloud: RANSAC with that model's inlier band finds every plane, so the
    console prints numbers, and a plane RANSAC misses prints 'none found', never nan."""
    _, ev = evals
    pin = ev["pinhole_water"]
    assert all(np.isfinite(v) for v in pin.ransac_plane_rms_mm().values())
    _print_eval(pin)
    assert "nan" not in capsys.readouterr().out
    few = evaluate_planes(TANK, _cloud(0.0005, 0.0, 3, n=30), model="refractive")  # too few points for RANSAC
    _print_eval(few)
    out = capsys.readouterr().out
    assert "nan" not in out and "none found" in out
