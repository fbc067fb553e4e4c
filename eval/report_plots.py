"""Figures for reports: stripe overlays, error histograms, error-coloured
point clouds (matplotlib with the Agg backend; pyvista off-screen)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bsl_base.fmt import fmt_num
from eval.plotting import pyplot as _plt, save_figure


def plot_stripe_pair(img_left: np.ndarray, img_right: np.ndarray, uv_left: np.ndarray, uv_right: np.ndarray,
                     path, title: str = "", vmax: float | None = None) -> Path:
    """Left/right images side by side with the extracted stripe points drawn on them."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    for ax, img, uv, name in ((axes[0], img_left, uv_left, "left"), (axes[1], img_right, uv_right, "right")):
        v = vmax if vmax is not None else max(float(np.percentile(img, 99.9)), 1.0)
        ax.imshow(img, cmap="gray", vmin=0, vmax=v, interpolation="nearest")
        if len(uv):
            ax.plot(uv[:, 0], uv[:, 1], ",", color="#ff3030", markersize=1)
        ax.set_title(f"{name}: {len(uv)} stripe points")
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px]")
    if title:
        fig.suptitle(title)
    path = save_figure(fig, path)
    return path


def plot_error_histograms(errors_mm: dict, path, title: str = "point error against the true surface") -> Path:
    """One histogram per model of signed point errors (mm)."""
    plt = _plt()
    n = len(errors_mm)
    fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 3.6), constrained_layout=True, squeeze=False)
    for ax, (name, e) in zip(axes[0], errors_mm.items()):
        e = np.asarray(e, float)
        e = e[np.isfinite(e)]
        if len(e):
            lo, hi = np.percentile(e, [0.5, 99.5])
            ax.hist(e, bins=80, range=(lo, hi) if hi > lo else None, color="#3060c0")
            ax.set_title(f"{name}\nbias {fmt_num(e.mean(), '+.3f')} mm, "
                         f"RMS {fmt_num(np.sqrt((e ** 2).mean()), '.3f')} mm")
        else:
            ax.set_title(f"{name}: no points")
        ax.set_xlabel("error [mm]")
        ax.set_ylabel("points")
    fig.suptitle(title)
    path = save_figure(fig, path)
    return path


def render_cloud(points: np.ndarray, errors_mm: np.ndarray, path, clim_mm: float | None = None,
                 timeout_s: float = 120.0) -> Path:
    """Off-screen pyvista view of a point cloud coloured by signed error (mm).

    VTK's off-screen OpenGL can crash the whole process on machines without a
    usable GL (no X, no EGL, no OSMesa), so the view is drawn in a child
    process; raises RuntimeError (with VTK's last message) if it fails."""
    import subprocess
    import sys
    import tempfile

    path = Path(path)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "cloud.npz"
        np.savez(data, points=np.asarray(points, float), errors=np.asarray(errors_mm, float),
                 clim=np.array(np.nan if clim_mm is None else clim_mm))
        r = subprocess.run([sys.executable, "-m", "eval.report_plots", str(data), str(path)],
                           capture_output=True, text=True, timeout=timeout_s,
                           cwd=str(Path(__file__).resolve().parent.parent))
    if r.returncode != 0 or not path.is_file():
        msg = (r.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"off-screen cloud view failed (exit {r.returncode}): {msg}")
    return path


def _render_cloud_here(points: np.ndarray, errors_mm: np.ndarray, path, clim_mm: float | None = None,
                       title: str = "error [mm]") -> Path:
    import pyvista as pv

    pv.OFF_SCREEN = True
    cloud = pv.PolyData(np.asarray(points, float))
    cloud[title] = np.asarray(errors_mm, float)
    c = clim_mm if clim_mm is not None else max(float(np.percentile(np.abs(errors_mm), 99)), 1e-3)
    p = pv.Plotter(off_screen=True, window_size=(1000, 800))
    p.add_points(cloud, scalars=title, cmap="coolwarm", clim=(-c, c), point_size=3)
    centre = np.asarray(points).mean(axis=0)
    p.camera.focal_point = centre
    p.camera.position = centre + np.array([-0.35, -0.45, -0.9])
    p.camera.up = (0.0, -1.0, 0.0)
    p.add_axes()
    path = Path(path)
    p.screenshot(str(path))
    p.close()
    return path


if __name__ == "__main__":
    import sys

    z = np.load(sys.argv[1])
    clim = float(z["clim"])
    _render_cloud_here(z["points"], z["errors"], sys.argv[2], None if np.isnan(clim) else clim)
