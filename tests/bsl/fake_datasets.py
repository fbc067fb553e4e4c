"""Small datasets written with the dataset writer from known arrays (no rendering), for the
partial-dataset, --force and merged-cloud tests: a run killed after some frames (the writer
closed without ``finish``), and a rig that moves (true poses with rotation in ``gt/*.npz``)."""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bsl_dataset.codecs import encode_npz, encode_png16
from bsl_dataset.reader import cameras_json
from bsl_dataset.writer import DatasetWriter
from recon.navdata import ImuStream, write_imu_csv
from recon.rig import rig_from_spec
from recon.tum import tum_text
from scenes.loader import load_scene, scene_from_dict
from tests.renderer.scenes_for_tests import plane_scene

SCALE = 0.125
ROOT = Path(__file__).resolve().parents[2]


def moving_poses(n: int) -> np.ndarray:
    """(n, 4, 4) T_W_L: the rig turning about y (up to 4 deg) and about x while it slides."""
    T = np.repeat(np.eye(4)[None], n, axis=0)
    for i in range(n):
        T[i, :3, :3] = Rotation.from_euler("yx", [0.8 * i, -0.5 * i], degrees=True).as_matrix()
        T[i, :3, 3] = [0.004 * i, -0.002 * i, -0.02 * i]
    return T


def board_scene(n_frames: int = 4):
    """scenes/calib_imu_checkerboard.yaml (a moving rig with an IMU before a checkerboard), ``n_frames``
    frames, 1/8 resolution: what ``bsl export kalibr`` takes."""
    raw = load_scene(ROOT / "scenes" / "calib_imu_checkerboard.yaml").model_dump(mode="json")
    raw["sequence"]["frames"] = n_frames
    raw["motion"]["random"].update(duration_s=2.0, ramp_s=0.2)
    raw["render"].update(resolution_scale=SCALE, spp=1)
    return scene_from_dict(raw, base_dir=ROOT / "scenes")


def write_dataset(root, n_frames: int = 6, n_written: int | None = None, motion: bool = False,
                  board: bool = False) -> dict:
    """A dataset of ``n_frames`` (the scene's sequence) of which the first ``n_written`` are written
    (all by default; fewer: the writer is closed without ``finish``, as a killed ``bsl render``
    leaves it). ``motion``: the scene has a motion section and the true poses move; else every
    frame has the scene's rig pose. ``board``: the checkerboard camera-IMU scene (:func:`board_scene`,
    moving poses, a random ``imu.csv``). Returns {"scene", "T_W_L" (n_frames, 4, 4), "t"}."""
    n_written = n_frames if n_written is None else n_written
    if board:
        s = board_scene(n_frames)
        motion = True
    else:
        raw = plane_scene(scale=SCALE, angles=(0.0,) * n_frames, noise=False).model_dump(mode="json")
        if motion:
            raw["motion"] = {"straight": {"displacement_m": [0.02, 0.0, -0.1], "duration_s": 0.01 * n_frames}}
        s = scene_from_dict(raw)
    rig = rig_from_spec(s.rig, SCALE)
    h, w = rig.left.height, rig.left.width
    t = s.sequence.times_s()
    T = moving_poses(n_frames) if motion else np.repeat(s.rig_pose.as_matrix()[None], n_frames, axis=0)
    rng = np.random.default_rng(3)
    wr = DatasetWriter(root, {"scene": s.model_dump(mode="json"), "seed": 0})
    static = {"cameras.json": json.dumps(cameras_json(rig), indent=1).encode(), "poses_gt.tum": tum_text(t, T).encode()}
    if board:
        ti = np.arange(0.0, t[-1] + 0.05, 1 / 200)
        with tempfile.TemporaryDirectory() as tmp:
            static["imu.csv"] = write_imu_csv(Path(tmp) / "imu.csv", ImuStream(
                ti, rng.normal(size=(ti.size, 3)), rng.normal(size=(ti.size, 3)))).read_bytes()
    wr.write_static(static)
    for i in range(n_written):
        files = {f"{cam}/{i:06d}.png": encode_png16(rng.integers(0, 4096, size=(h, w), dtype=np.uint16))
                 for cam in ("left", "right")}
        files[f"gt/{i:06d}.npz"] = encode_npz(T_W_L=T[i], time_s=np.array(t[i]))
        wr.write_frame(i, files)
    if n_written == n_frames:
        wr.finish()
    else:
        wr.close()
    return {"scene": s, "T_W_L": T, "t": t}
