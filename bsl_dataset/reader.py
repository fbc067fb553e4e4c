"""Reading a dataset folder: :func:`open_dataset`, the :class:`Dataset` and its :class:`Frame` views,
``cameras.json`` (:func:`cameras_json` writes it), and the check for frames a killed run left out
(:func:`missing_frames`, :func:`require_all_frames`). docs/dataset.md describes every file.

:func:`open_dataset` checks the manifest, and every file it reads (images,
radiance, ground truth, ``cameras.json``, ``poses_gt.tum``, the navigation
streams) is checked against its sha256 in the manifest first, so a corrupt,
edited or mismatched dataset is one clear error naming the file
(:class:`bsl_dataset.errors.DatasetError`), never a silent wrong result.

Example::

    from bsl_dataset.reader import open_dataset

    ds = open_dataset("out/pool")
    print(len(ds), ds.rig.left.K)          # frames; the rendered cameras (recon.rig.StereoRig)
    for f in ds:                           # or ds[0], ds[-1]
        dn = f.left                        # (H, W) uint16 raw DN
        L = f.left_radiance                # (H, W) float32 W m^-2 sr^-1 (datasets rendered with render.exr)
        print(f.index, f.time_s, f.T_W_L[:3, 3], sorted(f.truth))
    imu = ds.imu()                         # recon.navdata.ImuStream in I (None: the rig has no IMU)
"""
from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bsl_dataset.codecs import decode_png16, read_exr
from bsl_dataset.errors import DatasetError
from bsl_dataset.manifest import png_msb_aligned, read_manifest, sha256_file
from recon.navdata import (DvlDeadReckoning, DvlStream, ImuStream, PressureStream, read_dvl_csv, read_imu_csv,
                           read_pressure_csv)
from recon.refraction import FlatPort, RefractiveCamera
from recon.rig import StereoRig, rig_for_images, rig_from_spec, scaled_intrinsics
from recon.tum import read_tum
from scenes.loader import scene_from_dict
from scenes.schema import RigSpec, SceneSpec

__all__ = ["CAMERAS", "CameraValues", "Dataset", "Frame", "SameForBothCameras", "cameras_json", "missing_frames",
           "open_dataset", "require_all_frames"]

CAMERAS = ("left", "right")


def _check_camera(cam) -> str:
    if cam not in CAMERAS:
        raise DatasetError(f"no camera {cam!r} in a dataset; the cameras are {', '.join(CAMERAS)}")
    return cam


class CameraValues(dict):
    """A per-camera value of a :class:`Dataset` whose cameras differ: ``{"left": v, "right": v}``;
    ``ds.bit_depth["left"]``, or (the older form) ``ds.bit_depth("left")``."""

    def __call__(self, cam: str):
        return self[cam]

    def __missing__(self, cam):
        _check_camera(cam)
        raise KeyError(cam)

    def __int__(self):
        raise DatasetError(f"the cameras differ ({', '.join(f'{k} {v}' for k, v in self.items())}); "
                           "ask for one camera: ds.bit_depth['left']")


class SameForBothCameras(int):
    """A per-camera integer of a :class:`Dataset` both cameras share: the value itself
    (``ds.bit_depth == 12``), also indexable and callable by camera name like :class:`CameraValues`
    (``ds.bit_depth["left"]``, ``ds.bit_depth("left")``), so code written for either form works."""

    def __new__(cls, per_camera: dict):
        obj = super().__new__(cls, next(iter(per_camera.values())))
        obj._per_camera = dict(per_camera)
        return obj

    def __getitem__(self, cam: str) -> int:
        return int(self._per_camera[_check_camera(cam)])

    __call__ = __getitem__

    def __repr__(self) -> str:
        return repr(int(self))


def _per_camera(values: dict):
    return SameForBothCameras(values) if len(set(values.values())) == 1 else CameraValues(values)


def _camera_from_json(d: dict) -> RefractiveCamera:
    p = d["port"]
    return RefractiveCamera(K=np.array(d["K"], float), port=FlatPort(**p), width=int(d["width"]), height=int(d["height"]),
                            dist=tuple(d["dist"]) if d.get("dist") is not None else None)


def _checked_path(root: Path, manifest: dict, rel: str) -> Path:
    """``root / rel`` after checking it exists with the manifest's sha256."""
    path = root / rel
    sha = manifest["files"].get(rel)
    if sha is None:
        raise DatasetError(f"{path}: not listed in the manifest")
    if not path.is_file():
        raise DatasetError(f"{path}: missing (the manifest lists it); re-run `bsl render` to complete the dataset")
    if sha256_file(path) != sha:
        raise DatasetError(f"{path}: corrupt or edited (sha256 does not match the manifest)")
    return path


def cameras_json(rig: StereoRig) -> dict:
    """The ``cameras.json`` of a dataset (its writer; :func:`_read_cameras_json` its reader):
    per camera K (px), size, Brown-Conrady distortion and port (in that camera's frame), and ``T_L_R``."""
    out = {"T_L_R": rig.T_L_R.tolist()}
    for name in ("left", "right"):
        c = rig.camera(name)
        p = c.port
        out[name] = {"K": c.K.tolist(), "width": c.width, "height": c.height,
                     "dist": list(c.dist) if getattr(c, "dist", None) is not None else None,
                     "port": p.as_dict()}
    return out


def _read_cameras_json(root: Path, manifest: dict, scene: SceneSpec) -> StereoRig:
    path = _checked_path(root, manifest, "cameras.json")
    try:
        d = json.loads(path.read_text())
        return StereoRig(left=_camera_from_json(d["left"]), right=_camera_from_json(d["right"]),
                         T_L_R=np.array(d["T_L_R"], float),
                         laser=rig_from_spec(scene.rig, scene.render.resolution_scale).laser)
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: not a valid cameras file ({type(exc).__name__}: {exc})") from None


@dataclass(frozen=True)
class Frame:
    """One frame of a :class:`Dataset`: a lazy view, each attribute reads (and
    checks) its file when asked.

    Attributes
    ----------
    index : int
        Frame index (the ``NNNNNN`` of the file names).
    left, right : numpy.ndarray, shape (H, W), uint16
        Raw DN (0 .. 2**bit_depth - 1; ``black_level`` included).
    left_radiance, right_radiance : numpy.ndarray, shape (H, W), float32
        Radiance at the film, W m^-2 sr^-1 (only datasets rendered with
        ``render.exr``; otherwise a DatasetError).
    truth : dict of str -> numpy.ndarray
        ``gt/NNNNNN.npz`` (every key in docs/dataset.md), plus ``target_name``
        (N,) str beside the stripe's ``target`` index (the target's ``name``, or
        ``targets.<k>`` for an unnamed one).
    T_W_L : numpy.ndarray, shape (4, 4)
        True rig pose (left camera in the world), m.
    time_s : float
        Frame time on the camera clock, s.
    """

    dataset: "Dataset" = field(repr=False)
    index: int

    @property
    def left(self) -> np.ndarray:
        return self.dataset.image("left", self.index)

    @property
    def right(self) -> np.ndarray:
        return self.dataset.image("right", self.index)

    @property
    def left_radiance(self) -> np.ndarray:
        return self.dataset.radiance("left", self.index)

    @property
    def right_radiance(self) -> np.ndarray:
        return self.dataset.radiance("right", self.index)

    @property
    def truth(self) -> dict:
        return self.dataset.truth(self.index)

    @property
    def T_W_L(self) -> np.ndarray:
        return self.dataset.T_W_L(self.index)

    @property
    def time_s(self) -> float:
        return self.dataset.time_s(self.index)


@dataclass(frozen=True)
class Dataset:
    """An opened dataset: the scene, the cameras it was rendered with (or an
    override rig), and checked access to images, ground truth and the
    navigation streams.

    ``len(ds)``, ``iter(ds)`` and ``ds[k]`` (k-th rendered frame, negative
    from the end) give :class:`Frame` views; ``frames`` holds the frame
    indices. ``rig`` is the :class:`recon.rig.StereoRig` of the rendered
    images (intrinsics after the resolution scale, ports, ``T_L_R``);
    :attr:`rig_spec` the scene's rig (full resolution, with ``T_L_I``,
    ``T_L_D``).
    """

    root: Path
    manifest: dict = field(repr=False)
    scene: SceneSpec = field(repr=False)
    rig: StereoRig = field(repr=False)
    frames: tuple[int, ...] = ()

    # ------------------------------------------------------------ frames
    @property
    def n_frames(self) -> int:
        return len(self.frames)

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[Frame]:
        return (Frame(self, i) for i in self.frames)

    def __getitem__(self, k: int) -> Frame:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise TypeError(f"dataset indices are integers, got {type(k).__name__}")
        try:
            return Frame(self, self.frames[int(k)])
        except IndexError:
            raise IndexError(f"{self.root}: frame position {k} out of range (the dataset has {len(self)} frames)") \
                from None

    @property
    def black_level(self) -> "SameForBothCameras | CameraValues":
        """Sensor black level (DN, the offset of a dark pixel): an int when both cameras agree, else
        ``{"left": ..., "right": ...}``; ``ds.black_level["left"]`` and ``ds.black_level("left")`` always work."""
        return _per_camera({c: int(getattr(self.scene.rig, c).sensor.black_level_dn) for c in CAMERAS})

    @property
    def bit_depth(self) -> "SameForBothCameras | CameraValues":
        """Sensor bit depth (the DN range is 0 .. 2**bit_depth - 1): an int when both cameras agree,
        else ``{"left": ..., "right": ...}``; ``ds.bit_depth["left"]`` and ``ds.bit_depth("left")`` always work."""
        return _per_camera({c: int(getattr(self.scene.rig, c).sensor.bit_depth) for c in CAMERAS})

    @property
    def png_msb_aligned(self) -> bool:
        """True if the PNGs hold ``DN << (16 - bit_depth)`` (format bsl-dataset/2), False for the DN
        unshifted (bsl-dataset/1); :meth:`image` returns DN either way."""
        return png_msb_aligned(self.manifest)

    @property
    def target_names(self) -> tuple[str, ...]:
        """The scene's targets in order (what the truth's ``target`` indexes): each ``name``, or
        ``targets.<k>`` for an unnamed one."""
        return tuple(t.name or f"targets.{k}" for k, t in enumerate(self.scene.targets))

    def _checked(self, rel: str) -> Path:
        return _checked_path(self.root, self.manifest, rel)

    def has_file(self, rel: str) -> bool:
        """True if the manifest lists ``rel`` (e.g. "imu.csv", "left/000000.exr")."""
        return rel in self.manifest["files"]

    def image(self, cam: str, frame: int) -> np.ndarray:
        """uint16 (H, W) raw DN of ``cam`` at ``frame`` (0 .. 2**bit_depth - 1, black level included;
        shifted back from the PNG's MSB-aligned samples)."""
        rel = f"{_check_camera(cam)}/{frame:06d}.png"
        img = decode_png16(self._checked(rel), msb_aligned=self.png_msb_aligned)
        c = self.rig.camera(cam)
        if img.shape != (c.height, c.width):
            raise DatasetError(f"{self.root / rel}: image is {img.shape[1]}x{img.shape[0]} but the rig's {cam} camera "
                               f"is {c.width}x{c.height}; use the rig the dataset was rendered with")
        return img

    def radiance(self, cam: str, frame: int) -> np.ndarray:
        """float32 (H, W) radiance of ``cam`` at ``frame``, W m^-2 sr^-1 (``render.exr`` datasets)."""
        rel = f"{cam}/{frame:06d}.exr"
        if not self.has_file(rel):
            raise DatasetError(f"{self.root / rel}: no radiance in this dataset (it was rendered without "
                               "render.exr: true); re-render with it to get float radiance")
        return read_exr(self._checked(rel))

    def truth(self, frame: int) -> dict:
        """Ground truth arrays of ``frame`` (docs/dataset.md lists every key), with ``target_name``
        (N,) str beside the stripe's ``target`` index."""
        with np.load(self._checked(f"gt/{frame:06d}.npz")) as z:
            out = {k: z[k] for k in z.files}
        if "target" in out and "target_name" not in out:
            names = np.array(self.target_names + ("",), dtype=str)  # "" for an index outside the scene's targets
            idx = np.asarray(out["target"], np.int64)
            out["target_name"] = names[np.where((idx >= 0) & (idx < len(self.target_names)), idx, -1)]
        return out

    def pointmap(self, cam: str) -> np.ndarray:
        """float32 (H, W, 3) true surface point seen by each pixel of ``cam``, in that camera's frame, m
        (NaN: no surface). Only datasets of a static rig with static targets have point maps."""
        rel = f"gt/pointmap_{_check_camera(cam)}.npy"
        if not self.has_file(rel):
            if self.scene.moving_board() is not None:
                why = "its calibration board moves; "
            elif self.scene.motion is not None or "trajectory_sha256" in self.manifest:
                why = "its rig moves; "
            else:
                why = ""
            raise DatasetError(f"{self.root / rel}: this dataset has no point maps ({why}they are written only "
                               "when the rig and every target are static): use each frame's truth instead "
                               "(ds[k].truth: points_L and uv_left / uv_right of the stripe, corners_L and "
                               "corners_uv_left / corners_uv_right of a board)")
        return np.load(self._checked(rel))

    def time_s(self, frame: int) -> float:
        return float(self.scene.sequence.times_s()[frame])

    def T_W_L(self, frame: int) -> np.ndarray:
        """(4, 4) true rig pose at ``frame``: the frame's ``T_W_L`` (moving rig) or the scene's ``rig_pose``."""
        gt = self.truth(frame)
        return np.array(gt["T_W_L"], float) if "T_W_L" in gt else self.scene.rig_pose.as_matrix()

    # ------------------------------------------------------------ streams
    def poses_gt(self) -> tuple[np.ndarray, np.ndarray]:
        """``poses_gt.tum``: times (F,) s and true poses ``T_W_L`` (F, 4, 4)."""
        return read_tum(self._checked("poses_gt.tum"))

    def _stream(self, rel: str, reader):
        return reader(self._checked(rel)) if self.has_file(rel) else None

    def imu(self) -> ImuStream | None:
        """``imu.csv`` (gyro rad/s, specific force m/s^2, in I); None when the dataset has none."""
        return self._stream("imu.csv", read_imu_csv)

    def dvl(self) -> DvlStream | None:
        """``dvl.csv`` (velocity in D, m/s, and validity); None when the dataset has none."""
        return self._stream("dvl.csv", read_dvl_csv)

    def pressure(self) -> PressureStream | None:
        """``pressure.csv`` (absolute pressure, Pa); None when the dataset has none."""
        return self._stream("pressure.csv", read_pressure_csv)

    def dvl_dead_reckoning(self) -> DvlDeadReckoning | None:
        """``dvl_dr.tum`` (``T_D0_D``); None when the dataset has none."""
        out = self._stream("dvl_dr.tum", read_tum)
        return None if out is None else DvlDeadReckoning(*out)

    # ------------------------------------------------------------ rig
    @property
    def rig_spec(self) -> RigSpec:
        """The scene's rig (full-resolution cameras, sensors, extrinsics)."""
        return self.scene.rig

    @property
    def T_L_I(self) -> np.ndarray | None:
        """(4, 4) IMU -> left camera, or None (no IMU)."""
        return None if self.scene.rig.T_L_I is None else self.scene.rig.T_L_I.as_matrix()

    @property
    def T_L_D(self) -> np.ndarray | None:
        """(4, 4) DVL -> left camera, or None (no DVL)."""
        return None if self.scene.rig.T_L_D is None else self.scene.rig.T_L_D.as_matrix()

    @property
    def T_L_P(self) -> np.ndarray:
        """(4, 4) pressure sensor -> left camera (only its origin matters)."""
        return self.scene.rig.pressure_sensor_pose()


def open_dataset(root, rig: RigSpec | None = None) -> Dataset:
    """Open a dataset folder. ``rig`` replaces the cameras it was rendered
    with (e.g. a calibrated rig), mapped onto the dataset's images
    (:func:`recon.rig.rig_for_images`: a rig calibrated on these images, or
    one at full resolution)."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset folder")
    manifest = read_manifest(root)
    for key in ("scene", "frames", "files"):
        if key not in manifest:
            raise DatasetError(f"{root / 'manifest.json'}: not a bsl dataset manifest (no '{key}')")
    scene = scene_from_dict(manifest["scene"], root / "manifest.json", base_dir=root)
    if rig is not None:
        # the given rig mapped onto this dataset's images, whatever size the rig's K refers to
        # (a rig calibrated on these images, or the full-resolution camera)
        sizes = {n: scaled_intrinsics(getattr(scene.rig, n), scene.render.resolution_scale)[1:]
                 for n in ("left", "right")}
        stereo = rig_for_images(rig, sizes, "rig")
    else:
        stereo = _read_cameras_json(root, manifest, scene)
    frames = tuple(sorted(int(k) for k in manifest["frames"]))
    if not frames:
        raise DatasetError(f"{root}: the dataset has no rendered frames")
    return Dataset(root=root, manifest=manifest, scene=scene, rig=stereo, frames=frames)


def missing_frames(ds: Dataset) -> tuple[int, tuple[int, ...]]:
    """(frames the scene's sequence has, the indices of those not written) of an opened dataset:
    ``(6, (4, 5))`` for a killed run that wrote 4 of 6 frames; ``(n, ())`` when all are there.
    A dataset the manifest marks complete has nothing missing."""
    expected = int(ds.scene.sequence.n_frames())
    if ds.manifest.get("complete", False):
        return max(expected, len(ds.frames)), ()
    written = set(ds.frames)
    return expected, tuple(i for i in range(expected) if i not in written)


def _frame_list(frames, most: int = 6) -> str:
    names = [f"{i:06d}" for i in frames]
    return ", ".join(names if len(names) <= most else names[:most - 1] + [f"... {names[-1]}"])


def require_all_frames(ds: Dataset, partial: bool = False) -> str | None:
    """Refuse a dataset that lacks frames of its sequence (a killed or unfinished ``bsl render``):
    a :class:`bsl_dataset.errors.DatasetError` naming the missing frames, unless ``partial``; then
    (and only when frames are missing) the line to print: how many frames are used. None when
    nothing is missing."""
    expected, missing = missing_frames(ds)
    if not missing:
        return None
    n = len(ds.frames)
    if not partial:
        raise DatasetError(f"{ds.root}: incomplete: {n} of {expected} frames written (missing "
                           f"{_frame_list(missing)}); run the same bsl render again to finish it, or pass --partial")
    return f"{ds.root}: partial dataset: {n} of {expected} frames used (missing {_frame_list(missing)})"
