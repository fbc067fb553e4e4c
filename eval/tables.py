"""Text and markdown tables in the layout of the paper's Tables III and IV.

* :func:`plane_fit_table` (Table III): per plane, our RMS (cm; of the RANSAC plane's inliers) and normal
  next to the paper's.
* :func:`plane_angle_table` (Table IV): per pair of planes, ground-truth
  angle, the paper's fitted angle and error rate, our fitted angle and error.

Planes are labelled alpha, beta, gamma, ... in the order given, and pairs
``(i, j)``, ``i < j``, in order (alpha-beta, alpha-gamma, beta-gamma), as in
the paper. Any number of planes works; rows without a paper figure show
``-``. Order our planes like the paper's first (e.g.
``match_planes(...).fitted_in_truth_order()``). ``markdown=False`` gives
aligned monospace columns, ``markdown=True`` a GitHub-style pipe table.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from bsl_base.fmt import fmt_num
from eval.planes import Plane, pairwise_angles_deg, plane_label

__all__ = ["PaperPlaneFit", "PaperPlaneAngle", "PAPER_TABLE_III", "PAPER_TABLE_IV", "render_table",
           "plane_fit_table", "plane_angle_table"]


@dataclass(frozen=True)
class PaperPlaneFit:
    """One row of the paper's Table III (units as printed there)."""

    label: str
    rms_cm: float
    normal: tuple[float, float, float]


@dataclass(frozen=True)
class PaperPlaneAngle:
    """One row of the paper's Table IV (units as printed there)."""

    pair: tuple[str, str]
    ground_truth_deg: float
    fitted_deg: float
    error_rate_pct: float


# The paper's Table III "Results of plane fitting" (RMS in cm, unit normals as printed).
PAPER_TABLE_III: tuple[PaperPlaneFit, ...] = (
    PaperPlaneFit("alpha", 0.104, (0.058, -0.022, -0.998)),
    PaperPlaneFit("beta", 0.137, (-0.983, -0.037, -0.178)),
    PaperPlaneFit("gamma", 0.074, (-0.003, -0.999, -0.004)),
)

# The paper's Table IV "Comparison of angle measurement results between planes":
# ground truth from physical instruments, the fitted value, and the error rate as
# printed (|fitted - truth| / truth; the beta-gamma row's 0.66 % recomputes to 0.68 %).
PAPER_TABLE_IV: tuple[PaperPlaneAngle, ...] = (
    PaperPlaneAngle(("alpha", "beta"), 84.15, 83.00, 1.37),
    PaperPlaneAngle(("alpha", "gamma"), 89.40, 88.54, 0.96),
    PaperPlaneAngle(("beta", "gamma"), 88.30, 87.70, 0.66),
)

_DASH = "-"


def render_table(headers: Sequence[str], rows: Sequence[Sequence[str]], numeric: Sequence[bool],
                 markdown: bool = False, title: str | None = None) -> str:
    """Rows of cells (already formatted) as aligned text or a markdown pipe table."""
    if markdown:
        lines = [] if title is None else [f"**{title}**", ""]
        lines.append("| " + " | ".join(headers) + " |")
        lines.append("|" + "|".join("---:" if num else ":---" for num in numeric) + "|")
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines) + "\n"
    widths = [max(len(h), *(len(r[c]) for r in rows)) if rows else len(h) for c, h in enumerate(headers)]

    def line(cells):
        return "  ".join(c.rjust(w) if num else c.ljust(w)
                         for c, w, num in zip(cells, widths, numeric)).rstrip()

    body = [line(headers), "  ".join("-" * w for w in widths)] + [line(r) for r in rows]
    width = max(len(b) for b in body)
    out = [] if title is None else [title, "=" * min(len(title), width)]
    return "\n".join(out + body) + "\n"


def _fmt_normal(n) -> str:
    return "(" + "; ".join(fmt_num(x, ".3f") for x in n) + ")"


def plane_fit_table(planes: Sequence[Plane], paper: Sequence[PaperPlaneFit] = PAPER_TABLE_III,
                    markdown: bool = False, title: str | None = "TABLE III  Results of plane fitting") -> str:
    """Table III: per plane, our RMS (cm) and normal next to the paper's.

    ``planes`` in paper order (alpha, beta, gamma, ...); ``paper[i]`` goes with
    ``planes[i]``. Extra rows on either side show ``-`` for the missing side.
    """
    planes = tuple(planes)
    paper = tuple(paper)
    headers = ["Plane", "RMS ours (cm, RANSAC inliers)", "RMS paper (cm)", "Normal ours", "Normal paper"]
    rows = []
    for i in range(max(len(planes), len(paper))):
        ours = planes[i] if i < len(planes) else None
        ref = paper[i] if i < len(paper) else None
        label = ref.label if ref is not None else plane_label(i)
        rows.append([
            label,
            fmt_num(ours.rms_m * 100, ".3f") if ours is not None else _DASH,
            fmt_num(ref.rms_cm, ".3f") if ref is not None else _DASH,
            _fmt_normal(ours.normal) if ours is not None else _DASH,
            _fmt_normal(ref.normal) if ref is not None else _DASH,
        ])
    return render_table(headers, rows, [False, True, True, False, False], markdown, title)


def plane_angle_table(planes: Sequence, truth_angles_deg: Sequence[float] | None = None,
                      paper: Sequence[PaperPlaneAngle] = PAPER_TABLE_IV, markdown: bool = False,
                      title: str | None = "TABLE IV  Angles between planes") -> str:
    """Table IV: per pair (alpha-beta, alpha-gamma, beta-gamma, ...) ground truth,
    paper fitted angle and error rate, our fitted angle, our error (deg and %).

    planes : our fitted :class:`Plane` objects (or normals (3,)) in paper order.
    truth_angles_deg : the ground-truth angle of each of our pairs, in pair order.
        Default: the paper's ground truth for the pairs it has (our synthetic
        scenes reproduce them), ``-`` for others; compute yours from true
        planes with ``pairwise_angles_deg``.
    paper : the paper's rows, matched to ours by pair label (``("alpha", "beta")``);
        paper pairs we lack are listed last.
    Our error = ours - ground truth (deg); error rate = |error| / ground truth (%),
    the paper's definition.
    """
    planes = tuple(planes)
    paper = {tuple(p.pair): p for p in paper}
    ours = pairwise_angles_deg(planes)
    names = {pair: (plane_label(pair[0]), plane_label(pair[1])) for pair in ours}
    if truth_angles_deg is not None:
        truth_list = [float(a) for a in truth_angles_deg]
        if len(truth_list) != len(ours):
            raise ValueError(f"truth_angles_deg: expected {len(ours)} angles (one per pair of "
                             f"{len(planes)} planes), got {len(truth_list)}")
    # rows: our pairs in order, then paper pairs we do not have
    rows_spec = [(names[pair], ours[pair],
                  truth_list[r] if truth_angles_deg is not None else
                  (paper[names[pair]].ground_truth_deg if names[pair] in paper else None))
                 for r, pair in enumerate(ours)]
    have = {name for name, _, _ in rows_spec}
    rows_spec += [(name, None, ref.ground_truth_deg if truth_angles_deg is None else None)
                  for name, ref in paper.items() if name not in have]
    headers = ["Angle", "Ground truth (deg)", "Paper fitted (deg)", "Paper error (%)",
               "Ours fitted (deg)", "Ours error (deg)", "Ours error (%)"]
    rows = []
    for name, mine, gt in rows_spec:
        ref = paper.get(name)
        rows.append([
            f"{name[0]}-{name[1]}",
            fmt_num(gt, ".2f") if gt is not None else _DASH,
            fmt_num(ref.fitted_deg, ".2f") if ref is not None else _DASH,
            fmt_num(ref.error_rate_pct, ".2f") if ref is not None else _DASH,
            fmt_num(mine, ".2f") if mine is not None else _DASH,
            fmt_num(mine - gt, "+.3f") if mine is not None and gt is not None else _DASH,
            fmt_num(abs(mine - gt) / gt * 100, ".3f") if mine is not None and gt else _DASH,
        ])
    return render_table(headers, rows, [False] + [True] * 6, markdown, title)
