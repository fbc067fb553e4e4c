"""Trajectory figures (matplotlib, Agg backend), written atomically as PNG.

* :func:`figure_paths_xy`: top-down XY paths of the truth and the estimates
  (the paper's Fig. 12(c)).
* :func:`figure_axis_errors`: X, Y, Z position error against time, one panel
  per axis, each estimate with its RMSE (Fig. 12(e)-(g)).
* :func:`write_trajectory_plots`: both for a set of :class:`eval.trajectory.TrajectoryErrors`.

Positions are in W (metres), times in seconds.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from eval.plotting import pyplot as _plt, save_figure

__all__ = ["figure_paths_xy", "figure_axis_errors", "write_trajectory_plots"]

TRUTH_STYLE = {"color": "black", "linewidth": 2.0, "linestyle": "--"}
_COLOURS = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b")


def _xyz(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0:
        raise ValueError(f"{name}: expected a non-empty (N, 3) array of positions, got shape {a.shape}")
    return a


def figure_paths_xy(truth_W, estimates_W: Mapping[str, np.ndarray], title: str = ""):
    """Figure of the XY paths seen from above (z up, so x right and y up, equal scales).

    truth_W : (N, 3) true positions; estimates_W : name -> (M, 3) estimated positions.
    The truth is dashed black; each path's start is a circle, its end a square.
    """
    plt = _plt()
    truth = _xyz(truth_W, "truth_W")
    fig, ax = plt.subplots(figsize=(6.5, 6.0), constrained_layout=True)
    ax.plot(truth[:, 0], truth[:, 1], label="truth", **TRUTH_STYLE)
    for k, (name, p) in enumerate(estimates_W.items()):
        p = _xyz(p, f"estimate {name!r}")
        ax.plot(p[:, 0], p[:, 1], color=_COLOURS[k % len(_COLOURS)], linewidth=1.2, label=name)
    for p, c in [(truth, "black")] + [(_xyz(p, n), _COLOURS[k % len(_COLOURS)])
                                      for k, (n, p) in enumerate(estimates_W.items())]:
        ax.plot(p[0, 0], p[0, 1], "o", color=c, markersize=6, markerfacecolor="none")
        ax.plot(p[-1, 0], p[-1, 1], "s", color=c, markersize=5, markerfacecolor="none")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title or "XY trajectory (top view; o start, [] end)")
    return fig


def figure_axis_errors(errors: Mapping[str, object], title: str = ""):
    """Figure of the X, Y, Z position errors (est - truth, m) over time, one panel per axis.

    errors : name -> :class:`eval.trajectory.TrajectoryErrors` (its ``t_s``, ``error_W_m``,
    ``rmse_xyz_m``). Times are shown from the earliest matched time.
    """
    plt = _plt()
    if not errors:
        raise ValueError("errors: need at least one trajectory")
    t0 = min(float(e.t_s[0]) for e in errors.values())
    fig, axes = plt.subplots(3, 1, figsize=(9.0, 7.5), sharex=True, constrained_layout=True)
    for i, (ax, axis) in enumerate(zip(axes, "XYZ")):
        ax.axhline(0.0, color="black", linewidth=0.8)
        for k, (name, e) in enumerate(errors.items()):
            ax.plot(np.asarray(e.t_s) - t0, np.asarray(e.error_W_m)[:, i], color=_COLOURS[k % len(_COLOURS)],
                    linewidth=1.0, label=f"{name} (RMSE {e.rmse_xyz_m[i]:.3f} m)")
        ax.set_ylabel(f"{axis} error [m]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel(f"time [s] (from {t0:.3f} s)")
    fig.suptitle(title or "position error per axis (estimate - truth)")
    return fig


def write_trajectory_plots(out_dir, errors: Mapping[str, object], prefix: str = "trajectory") -> dict[str, Path]:
    """Write ``<prefix>_xy.png`` and ``<prefix>_errors.png`` into ``out_dir`` (created).

    errors : name -> :class:`eval.trajectory.TrajectoryErrors`; the truth drawn in the XY
    figure is that of the first entry. Returns ``{"xy": path, "errors": path}``.
    """
    if not errors:
        raise ValueError("errors: need at least one trajectory")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    first = next(iter(errors.values()))
    xy = figure_paths_xy(np.asarray(first.T_W_true)[:, :3, 3],
                         {n: np.asarray(e.T_W_est)[:, :3, 3] for n, e in errors.items()})
    return {"xy": save_figure(xy, out / f"{prefix}_xy.png"),
            "errors": save_figure(figure_axis_errors(errors), out / f"{prefix}_errors.png")}
