"""A small dataset written with the dataset writer from known arrays (no rendering):
every value read back has a known truth."""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from bsl_dataset.codecs import encode_exr, encode_npz, encode_png16
from bsl_dataset.reader import cameras_json
from bsl_dataset.writer import DatasetWriter
from recon.navdata import DvlStream, ImuStream, PressureStream, write_dvl_csv, write_imu_csv, write_pressure_csv
from recon.rig import rig_from_spec
from recon.tum import tum_text
from scenes.loader import scene_from_dict
from tests.renderer.scenes_for_tests import plane_scene

SCALE = 0.125
N = 3


def _poses():
    T = np.repeat(np.eye(4)[None], N, axis=0)
    T[:, 0, 3] = [0.0, 0.01, 0.03]
    return T


def write_fake_dataset(root: Path, exr: bool = True, imu: bool = True, dvl: bool = False) -> dict:
    """A 3-frame dataset of known random images; returns what was written."""
    s = plane_scene(scale=SCALE, angles=(0.0,) * N)
    raw = s.model_dump(mode="json")
    raw["render"]["exr"] = exr
    s = scene_from_dict(raw)
    rig = rig_from_spec(s.rig, SCALE)
    h, w = rig.left.height, rig.left.width
    rng = np.random.default_rng(7)
    T = _poses()
    t = s.sequence.times_s()
    wr = DatasetWriter(root, {"scene": s.model_dump(mode="json"), "seed": 0})
    static = {"cameras.json": json.dumps(cameras_json(rig), indent=1).encode(),
              "poses_gt.tum": tum_text(t, T).encode()}
    truth = {"dn": {}, "rad": {}, "T": T, "t": t}
    if imu:
        ti = np.arange(0.0, 0.03, 1 / 400)
        stream = ImuStream(ti, rng.normal(size=(ti.size, 3)), rng.normal(size=(ti.size, 3)))
        with tempfile.TemporaryDirectory() as tmp:
            static["imu.csv"] = write_imu_csv(Path(tmp) / "imu.csv", stream).read_bytes()
        truth["imu"] = stream
    if dvl:
        td = np.arange(0.0, 0.03, 1 / 100)
        v = rng.normal(size=(td.size, 3))
        ok = np.arange(td.size) != 1  # one drop-out
        streams = {"dvl.csv": (write_dvl_csv, DvlStream(td, v, ok)),
                   "pressure.csv": (write_pressure_csv, PressureStream(td, 101325.0 + 1e3 * rng.random(td.size)))}
        with tempfile.TemporaryDirectory() as tmp:
            for rel, (write, stream) in streams.items():
                static[rel] = write(Path(tmp) / rel, stream).read_bytes()
                truth[rel.removesuffix(".csv")] = stream
    wr.write_static(static)
    for i in range(N):
        files = {}
        for cam in ("left", "right"):
            dn = rng.integers(0, 4096, size=(h, w), dtype=np.uint16)
            rad = rng.random((h, w), dtype=np.float32) * 50
            truth["dn"][cam, i], truth["rad"][cam, i] = dn, rad
            files[f"{cam}/{i:06d}.png"] = encode_png16(dn)
            if exr:
                files[f"{cam}/{i:06d}.exr"] = encode_exr(rad)
        files[f"gt/{i:06d}.npz"] = encode_npz(T_W_L=T[i], time_s=np.array(t[i]))
        wr.write_frame(i, files)
    wr.finish()
    return truth
