"""A dataset reconstructed into a folder (``bsl reconstruct``): one scan per frame
(:func:`recon.reconstruct.reconstruct_frame`), saved as PLY files, replacing only outputs an
earlier run wrote; the reconstruction step of the plane report and the calibration study."""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np

from bsl_base.atomic import replace_outputs
from bsl_base.errors import BslError
from recon.reconstruct import ReconstructionParams, reconstruct_frame
from recon.scan import Scan, merge_scans_with_frames, write_ply
from bsl_dataset.reader import Dataset

MODELS = ("refractive", "pinhole_water", "pinhole_air")
"""The camera models the plane report reconstructs with (``bsl eval planes``, ``bsl demo``)."""


class OutputExistsError(BslError):
    """``--out`` holds files this command did not write (it replaces only its own outputs)."""


def reconstruct_dataset(ds: Dataset, params: ReconstructionParams = ReconstructionParams(),
                        progress: bool = True) -> list[Scan]:
    """One Scan per frame (points in L)."""
    from bsl_base.progress import tqdm  # tqdm on a terminal, a few plain lines in a log

    scans = []
    for i in tqdm(ds.frames, desc=f"reconstruct ({params.model})", unit="frame", disable=not progress, file=sys.stderr):
        scans.append(reconstruct_frame(ds.image("left", i), ds.image("right", i), ds.rig, params, frame=i,
                                       timestamp_s=ds.time_s(i)))
    return scans


def _static_poses(T_W_L: dict) -> bool:
    """True if every frame has the same true pose (a static rig, or a moving one that held still)."""
    poses = [np.asarray(T, float) for T in T_W_L.values()]
    return all(np.allclose(T, poses[0], rtol=0.0, atol=1e-12) for T in poses[1:])


def save_reconstruction(scans: list[Scan], out, T_W_L: dict | None = None, notes=()) -> Path:
    """scans/000000.ply per frame (points in L) and merged.ply under ``out``.

    ``merged.ply``: with the true poses ``T_W_L`` ({frame: (4, 4)}) of a rig that
    moves, every scan mapped into the world W (``p_W = T_W_L @ p_L``; header
    ``comment frame: W`` and a comment saying the true poses placed them); of a
    static rig (all poses equal) the scans stacked in L, as the rig sees them
    (``comment frame: L`` and a comment saying so); without poses, stacked in L
    and the header says no poses were applied. ``notes``: further header comments.

    They replace the ``scans/`` and ``merged.ply`` of an earlier run as a whole
    (:func:`bsl_base.atomic.replace_outputs`: written into a staging folder, swapped
    in when complete), so no stale scan stays beside the new ones and a failure
    (a full disk: one :class:`bsl_base.atomic.DiskFullError`) leaves the earlier
    outputs as they were. Other files in ``out`` are left alone."""
    out = Path(out)
    n = len(scans)
    if T_W_L is not None and not _static_poses({s.frame: T_W_L[s.frame] for s in scans}):
        pts, frame = merge_scans_with_frames(scans, T_W_L)
        ply_frame = "W"
        how = (f"merged: {n} scans mapped into the world frame W with the true rig poses T_W_L of the dataset "
               f"(ground truth, not an estimate); scans/*.ply hold each scan in its own L")
    else:
        pts, frame = merge_scans_with_frames(scans)
        ply_frame = "L"
        how = (f"merged: {n} scans of a static rig stacked in the left-camera frame L (every frame has the same "
               f"true pose T_W_L)" if T_W_L is not None else
               f"merged: {n} scans stacked in the left-camera frame L as they are (no poses applied: "
               f"right for a static rig only)")
    with replace_outputs(out, ("scans", "merged.ply")) as stage:
        (stage / "scans").mkdir()
        for s in scans:
            write_ply(stage / "scans" / f"{s.frame:06d}.ply", s.points_L, scalars={"gap_m": s.gap_m}, frame="L",
                      time_s=s.timestamp_s)
        write_ply(stage / "merged.ply", pts, scalars={"frame": frame}, frame=ply_frame,
                  comments=(how, *notes))
    return out / "merged.ply"


_SCAN_NAME = re.compile(r"^[0-9]{6}\.ply$")


def _is_bsl_ply(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return head.startswith(b"ply\n") and b"\ncomment bsl-workbench point cloud\n" in head


def _reconstruction_outputs_ours(out: Path) -> str | None:
    """None if ``out``'s ``scans/`` and ``merged.ply`` (those present) look like an earlier
    ``bsl reconstruct``'s; else what is not."""
    scans, merged = out / "scans", out / "merged.ply"
    if os.path.lexists(scans):
        if scans.is_symlink() or not scans.is_dir():
            return f"{scans} is not a folder of scans"
        other = sorted(p.name for p in scans.iterdir() if not (_SCAN_NAME.match(p.name) and p.is_file()))
        if other:
            return f"{scans} holds {len(other)} file(s) that are not scans of bsl reconstruct (e.g. {other[0]})"
    if os.path.lexists(merged) and (merged.is_symlink() or not merged.is_file() or not _is_bsl_ply(merged)):
        return f"{merged} is not a point cloud written by bsl"
    return None


def check_outputs_replaceable(out, kind: str = "reconstruct", force: bool = False) -> None:
    """Refuse (one :class:`OutputExistsError` line) to replace outputs in ``out`` that this
    command did not write, unless ``force``: ``reconstruct``: ``scans/`` (only NNNNNN.ply files)
    and ``merged.ply`` (a bsl PLY); ``planes`` (``bsl eval planes``): ``recon/`` (one such folder
    per camera model) and ``report/`` (the report's files)."""
    if force:
        return
    out = Path(out)
    if os.path.lexists(out) and not out.is_dir():
        raise OutputExistsError(f"--out {out} exists and is not a folder; choose another --out, "
                                "or pass --force to replace it")
    if kind == "reconstruct":
        why = _reconstruction_outputs_ours(out)
    else:
        why = None
        recon, report = out / "recon", out / "report"
        if os.path.lexists(recon):
            if recon.is_symlink() or not recon.is_dir():
                why = f"{recon} is not a folder of reconstructions"
            else:
                for p in sorted(recon.iterdir()):
                    why = (f"{p} is not a camera model's reconstruction of bsl eval planes"
                           if p.name not in MODELS or not p.is_dir() else _reconstruction_outputs_ours(p))
                    if why:
                        break
        if why is None and os.path.lexists(report):
            ours = {"report.md", "tables.txt", "summary.json", "stripe_pair.png", "error_hist.png",
                    "cloud_error.png", "cloud_error.txt"}
            if report.is_symlink() or not report.is_dir():
                why = f"{report} is not a report folder"
            else:
                other = sorted(p.name for p in report.iterdir() if p.name not in ours)
                if other:
                    why = f"{report} holds {len(other)} file(s) bsl eval planes does not write (e.g. {other[0]})"
    if why:
        raise OutputExistsError(f"{why}: not replaced (nothing was written); choose another --out, "
                                "or pass --force to replace it")


def _moving_poses(ds: Dataset) -> dict:
    return {i: ds.T_W_L(i) for i in ds.frames}


def reconstruct_to_folder(dataset, out, params: ReconstructionParams = ReconstructionParams(), rig=None,
                          progress: bool = True, partial: bool = False,
                          force: bool = False) -> tuple[Path, list[Scan], str | None]:
    """``bsl reconstruct``: open ``dataset`` (with the rig file ``rig`` mapped onto its images when
    given), reconstruct one scan per frame, save them (:func:`save_reconstruction`; a moving rig's
    merged cloud in W with the true poses). A dataset missing frames of its sequence is refused
    unless ``partial`` (:func:`bsl_dataset.reader.require_all_frames`); outputs in ``out``
    that bsl reconstruct did not write are refused unless ``force``
    (:func:`check_outputs_replaceable`). Returns (the merged PLY's path, the scans, the partial
    dataset's line to print or None)."""
    from bsl_dataset.reader import open_dataset, require_all_frames
    from scenes.loader import load_rig

    ds = open_dataset(dataset, rig=load_rig(rig) if rig else None)
    note = require_all_frames(ds, partial)
    check_outputs_replaceable(out, "reconstruct", force)
    scans = reconstruct_dataset(ds, params, progress=progress)
    notes = (f"partial dataset: {len(ds.frames)} of {ds.scene.sequence.n_frames()} frames",) if note else ()
    return save_reconstruction(scans, out, T_W_L=_moving_poses(ds), notes=notes), scans, note


def check_dataset_frames(dataset, partial: bool = False) -> str | None:
    """``bsl eval planes``: refuse a dataset missing frames of its sequence unless ``partial``
    (then the line to print; :func:`bsl_dataset.reader.require_all_frames`)."""
    from bsl_dataset.reader import open_dataset, require_all_frames

    return require_all_frames(open_dataset(dataset), partial)
