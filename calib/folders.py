"""Calibration of real cameras from plain image folders (``bsl calibrate stereo|port --left --right --board``).

A user with a real rig has two folders (or glob patterns) of board images and
the board's geometry, not our dataset. The images go through the same
detection (:func:`calib.detect.detect_board`) and the same fits as rendered
datasets: :func:`calib.stereo.calibrate_stereo` for the air stage and
:func:`calib.port.calibrate_port_robust` per camera for the underwater stage
(with the air stage's rig). Nothing here knows about manifests or truth.

Inputs
------
- ``left``, ``right``: a folder (its image files: ``.png .tif .tiff .jpg
  .jpeg .bmp .pgm .ppm``) or a glob pattern (``'cam0/*.png'``). Left and right
  are paired by file name when both sides have the same names, else in sorted
  order when both have as many images; 8 or 16 bit, grey or colour (converted
  to grey), all of one size.
- ``board``: a board YAML (:func:`scenes.loader.load_board`: the scene
  schema's board target fields ``pattern``, ``squares``, ``square_m``,
  ``marker_m``, ``dictionary``).
"""
from __future__ import annotations

import glob
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bsl_base.atomic import atomic_write_bytes
from calib.detect import detect_board
from calib.errors import CalibrationError

__all__ = ["IMAGE_SUFFIXES", "FolderPortResult", "FolderStereoResult", "detect_image_pairs", "list_images",
           "pair_images", "read_grey", "run_port_folders", "run_stereo_folders"]

IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".pgm", ".ppm")


def list_images(spec) -> list[Path]:
    """The image files of a folder, or those matching a glob pattern, sorted by name."""
    p = Path(spec)
    if p.is_dir():
        files = [f for f in p.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES]
        where = f"folder {p}"
    else:
        files = [Path(f) for f in glob.glob(str(spec)) if Path(f).is_file()]
        where = f"pattern {spec!r}"
    if not files:
        raise CalibrationError(f"{where}: no images (expected files ending in {', '.join(IMAGE_SUFFIXES)})")
    return sorted(files, key=lambda f: f.name)


def pair_images(left, right) -> list[tuple[Path, Path]]:
    """(left, right) image pairs: by file name when both sides have the same names, else in sorted order."""
    L, R = list_images(left), list_images(right)
    names_l, names_r = [f.name for f in L], [f.name for f in R]
    if names_l == names_r:
        return list(zip(L, R))
    if len(L) != len(R):
        raise CalibrationError(f"{len(L)} left images ({left}) but {len(R)} right images ({right}), and their file "
                               f"names differ: give one image per camera per board view")
    return list(zip(L, R))


def read_grey(path) -> np.ndarray:
    """(H, W) grey image, uint8 or uint16 as stored (colour converted with OpenCV's BGR->grey)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise CalibrationError(f"{path}: not a readable image")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
        raise CalibrationError(f"{path}: expected an 8- or 16-bit grey or colour image, got {img.dtype} {img.shape}")
    return img


def detect_image_pairs(pairs, board, black_level: float = 0.0, progress: bool = True):
    """Board detections ``{'left': [...], 'right': [...]}`` and the image size ``(width, height)``."""
    from bsl_base.progress import tqdm  # tqdm on a terminal, a few plain lines in a log

    dets = {"left": [], "right": []}
    size = None
    for pl, pr in tqdm(pairs, desc="detect board", unit="pair", disable=not progress, file=sys.stderr):
        for cam, path in (("left", pl), ("right", pr)):
            img = read_grey(path)
            s = (img.shape[1], img.shape[0])
            if size is None:
                size, first = s, path
            elif s != size:
                raise CalibrationError(f"{path}: {s[0]}x{s[1]} px, but {first} is {size[0]}x{size[1]}: every image "
                                       f"must have the same size")
            try:
                dets[cam].append(detect_board(img, board, black_level=black_level))
            except (ValueError, CalibrationError) as e:
                raise CalibrationError(f"{path}: {e}") from None
    return dets, size


def _counts(dets) -> dict:
    return {cam: {"views_detected": int(sum(bool(d) for d in lst)), "views": len(lst),
                  "corners": int(sum(len(d.ids) for d in lst if d))} for cam, lst in dets.items()}


# ----------------------------------------------------------------------------- stereo (air stage)


@dataclass(frozen=True, eq=False)
class FolderStereoResult:
    """``calibration``: the :class:`calib.stereo.StereoCalibration`; ``pairs``: the image pairs;
    ``detection``: per camera views detected / views / corners; ``files``: what was written."""

    calibration: object
    pairs: list
    detection: dict
    files: dict = field(default_factory=dict)

    def table(self) -> str:
        c = self.calibration
        det = ", ".join(f"{k} {v['views_detected']}/{v['views']} views ({v['corners']} corners)"
                        for k, v in self.detection.items())
        return f"board detected: {det}\n{c.summary()}"


def run_stereo_folders(left, right, board, out_dir, *, template_rig=None, black_level: float = 0.0,
                       zero_tangent: bool = True, progress: bool = True) -> FolderStereoResult:
    """``bsl calibrate stereo --left L --right R --board B.yaml``: the air stage on image folders.

    Parameters
    ----------
    left, right : folder or glob pattern of each camera's images (see the module docstring).
    board : board YAML path.
    out_dir : receives ``rig_calibrated.yaml`` (intrinsics, distortion, ``T_L_R``; laser,
        sensors, ports and extrinsics of ``template_rig``, default the bundled ROV-Scanner rig),
        ``stereo_opencv.yaml`` and ``camchain_kalibr.yaml``; written only after the fit succeeds.
    black_level : sensor offset subtracted before detection, DN.
    zero_tangent : radial distortion only (k1, k2), as for rendered datasets.
    """
    from calib.rig_files import export_kalibr_camchain, export_opencv_stereo, export_rig_yaml
    from calib.stereo import calibrate_stereo
    from scenes.loader import RIGS_DIR, load_board, load_rig

    b = load_board(board)
    template = load_rig(template_rig if template_rig is not None else RIGS_DIR / "rov_scanner.yaml")
    pairs = pair_images(left, right)
    dets, size = detect_image_pairs(pairs, b, black_level, progress)
    cal = calibrate_stereo(dets["left"], dets["right"], b, size, zero_tangent=zero_tangent)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"rig": out / "rig_calibrated.yaml", "opencv": out / "stereo_opencv.yaml",
             "kalibr": out / "camchain_kalibr.yaml"}
    export_rig_yaml(files["rig"], cal, template, source=f"calib.folders: air stage on images {left} / {right}")
    export_opencv_stereo(files["opencv"], cal)
    export_kalibr_camchain(files["kalibr"], cal)
    return FolderStereoResult(cal, pairs, _counts(dets), files)


# ----------------------------------------------------------------------------- port (underwater stage)


@dataclass(frozen=True, eq=False)
class FolderPortResult:
    """``calibrations``: per camera the :class:`calib.port.PortCalibration` (air intrinsics fixed);
    ``outlier_corners``: corners dropped per camera; ``detection``; ``files``."""

    calibrations: dict
    outlier_corners: dict
    pairs: list
    detection: dict
    files: dict = field(default_factory=dict)

    def table(self) -> str:
        det = ", ".join(f"{k} {v['views_detected']}/{v['views']} views ({v['corners']} corners)"
                        for k, v in self.detection.items())
        lines = [f"board detected: {det}"]
        for cam, c in self.calibrations.items():
            p = c.port
            lines.append(f"{cam}: port distance {p.distance_m * 1e3:.3f} mm (1-sigma "
                         f"{c.diagnostics.std['distance_mm']:.3f}), normal {np.round(p.normal_vector, 5).tolist()}, "
                         f"n_water {p.n_water:.4f}, rms {c.rms_px:.3f} px, "
                         f"{self.outlier_corners[cam]} outlier corners dropped")
        return "\n".join(lines)


def run_port_folders(left, right, board, air_rig, out_dir, *, black_level: float = 0.0,
                     progress: bool = True) -> FolderPortResult:
    """``bsl calibrate port --left L --right R --board B.yaml --air RIG.yaml``: each camera's flat port
    from underwater board images, with the air stage's intrinsics and distortion fixed.

    The glass thickness and the air / glass indices are the air rig's port values (the housing's
    nominal figures); the port distance, normal and water index are estimated. The air rig's K is
    mapped onto the images' size (:func:`recon.rig.rig_for_images`). Writes ``rig_calibrated.yaml``
    (the air rig with both ports replaced) into ``out_dir`` after both fits succeed.
    """
    from calib.port import calibrate_port_robust
    from calib.rig_files import rig_yaml_text
    from recon.rig import rig_for_images
    from scenes.loader import load_board, load_rig
    from scenes.schema import RigSpec

    if air_rig is None:
        raise CalibrationError("bsl calibrate port on image folders needs --air RIG.yaml (the air-stage rig: "
                               "'bsl calibrate stereo --left ... --right ... --board ...' writes one)")
    b = load_board(board)
    spec = load_rig(air_rig)
    pairs = pair_images(left, right)
    dets, size = detect_image_pairs(pairs, b, black_level, progress)
    rig = rig_for_images(spec, {"left": size, "right": size}, str(air_rig))
    cals, n_out = {}, {}
    for cam in ("left", "right"):
        c = rig.camera(cam)
        p = getattr(spec, cam).port
        cals[cam], _, n_out[cam] = calibrate_port_robust(c.K, getattr(c, "dist", None), dets[cam], b, p.thickness_m,
                                                         p.n_glass, p.n_air)
    d = spec.model_dump(mode="json")
    for cam in ("left", "right"):
        d[cam]["port"] = cals[cam].port.as_dict()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"rig": out / "rig_calibrated.yaml"}
    atomic_write_bytes(files["rig"], rig_yaml_text(RigSpec.model_validate(d)).encode())
    return FolderPortResult(cals, n_out, pairs, _counts(dets), files)
