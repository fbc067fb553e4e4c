"""Render a scene's sequence into a dataset folder (resumable, atomic).

Layout (DESIGN.md)::

    manifest.json            scene (resolved), seed, versions, sha256 of every file
    scene.yaml               the resolved scene (rig inlined)
    cameras.json             the rendered cameras: K, size, port, T_L_R (after resolution scale)
    left/000000.png          16-bit PNG, raw DN (0 .. 2**bit_depth - 1)
    left/000000.exr          float32 radiance, W m^-2 sr^-1 (with ``render.exr``)
    right/...                the same for the right camera
    gt/pointmap_left.npy     float32 (H, W, 3): true surface point per pixel, left frame, m (NaN: none)
    gt/pointmap_right.npy    the same, right camera frame
    gt/000000.npz            per frame: stripe points_L (N,3), uv_left / uv_right (N,2, NaN hidden),
                             fan_angle (N,), target (N,), T_L_sheet (4,4), sheet_plane (4,) [n, offset],
                             mirror_angle_rad, time_s
    poses_gt.tum             T_W_L per frame (static rig): t tx ty tz qx qy qz qw

The rig is static in this version: point maps are written once.
"""
from __future__ import annotations

import io
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from recon.rig import StereoRig, rig_from_spec
from renderer.dataset import DatasetWriter, encode_exr, encode_npz, encode_png16
from renderer.groundtruth import SceneRaycaster, check_housings, point_map, true_stripe
from renderer.scene_builder import build_scene_dict, laser_to_world
from renderer.sensor import SensorModel
from scenes.geometry import scene_meshes
from scenes.loader import dump_scene
from scenes.schema import SceneSpec, SensorSpec

CAMERAS = ("left", "right")


def sensor_model(spec: SensorSpec, wavelength_m: float, resolution_scale: float = 1.0) -> SensorModel:
    """The sensor of a camera rendered at ``resolution_scale``: a scaled render
    behaves like on-chip binning (pitch / s, full well / s^2, read noise / s)."""
    s = resolution_scale
    return SensorModel(
        exposure_s=spec.exposure_s, f_number=spec.f_number, pixel_pitch_m=spec.pixel_pitch_um * 1e-6 / s,
        quantum_efficiency=spec.quantum_efficiency, read_noise_e=spec.read_noise_e / s,
        dark_current_e_per_s=spec.dark_current_e_per_s / s ** 2, full_well_e=spec.full_well_e / s ** 2,
        bit_depth=spec.bit_depth, gain_dn_per_e=None if spec.gain_dn_per_e is None else spec.gain_dn_per_e * s ** 2,
        black_level_dn=spec.black_level_dn, wavelength_m=wavelength_m)


def render_seed(scene_seed: int, frame: int, camera: int) -> int:
    """Mitsuba seed (uint32) of one frame and camera."""
    return int(np.random.SeedSequence([scene_seed, frame, camera]).generate_state(1)[0])


def noise_rng(scene_seed: int, frame: int, camera: int) -> np.random.Generator:
    return np.random.default_rng([scene_seed, frame, camera, 1])


def versions(variant: str | None) -> dict:
    import importlib.metadata as md

    out = {"python": sys.version.split()[0], "variant": variant}
    for pkg in ("bsl-workbench", "mitsuba", "drjit", "numpy", "opencv-contrib-python-headless", "trimesh"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return buf.getvalue()


def cameras_json(rig: StereoRig) -> dict:
    out = {"T_L_R": rig.T_L_R.tolist()}
    for name in CAMERAS:
        c = rig.camera(name)
        p = c.port
        out[name] = {"K": c.K.tolist(), "width": c.width, "height": c.height,
                     "port": {"normal": list(p.normal), "distance_m": p.distance_m, "thickness_m": p.thickness_m,
                              "n_air": p.n_air, "n_glass": p.n_glass, "n_water": p.n_water}}
    return out


def tum_line(t: float, T: np.ndarray) -> str:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(T[:3, :3]).as_quat()  # scipy: x y z w
    return f"{t:.9f} " + " ".join(f"{x:.9f}" for x in (*T[:3, 3], *q))


@dataclass
class Prepared:
    """Everything checked and built before the first byte is written."""

    scene: SceneSpec
    rig: StereoRig
    caster: SceneRaycaster
    scene_dict: dict
    sensors: dict
    angles: np.ndarray
    times: np.ndarray
    T_W_L: np.ndarray


def prepare(scene: SceneSpec) -> Prepared:
    """Validate geometry and build the scene description (no mitsuba, no files)."""
    rs = scene.render
    rig = rig_from_spec(scene.rig, rs.resolution_scale)
    meshes = scene_meshes(scene)
    caster = SceneRaycaster(meshes)
    T_W_L = scene.rig_pose.as_matrix()
    check_housings(rig, T_W_L, caster, names=[t.name for t in scene.targets])
    wl = scene.rig.laser.wavelength_nm * 1e-9
    sensors = {n: sensor_model(getattr(scene.rig, n).sensor, wl, rs.resolution_scale) for n in CAMERAS}
    return Prepared(scene, rig, caster, build_scene_dict(scene, 0.0, rig=rig, meshes=meshes), sensors,
                    scene.sequence.mirror_angles_rad(), scene.sequence.times_s(), T_W_L)


@dataclass
class RenderStats:
    """What a run did and how long its parts took (seconds)."""

    out: Path
    frames_rendered: int = 0
    frames_skipped: int = 0
    variant: str = ""
    t_render: float = 0.0
    t_other: float = 0.0
    t_setup: float = 0.0
    per_frame: list = field(default_factory=list)


def render_dataset(scene: SceneSpec, out, progress: bool = True) -> RenderStats:
    """Render every frame of ``scene`` into ``out``; resumes a partial run.

    Raises a :class:`bsl.errors.BslError` subclass (and writes nothing) for
    bad geometry or an ``out`` folder that holds another dataset.
    """
    from renderer.mitsuba_scene import MitsubaStereo
    from renderer.variant import choose_variant

    t0 = time.perf_counter()
    prep = prepare(scene)
    rs = scene.render
    variant = choose_variant(rs.variant)
    header = {"scene": scene.model_dump(mode="json"), "seed": scene.seed, "versions": versions(variant)}
    writer = DatasetWriter(out, header)  # raises before anything is created
    stats = RenderStats(out=Path(out), variant=variant)
    todo = [i for i in range(len(prep.angles)) if not writer.frame_done(i)]
    stats.frames_skipped = len(prep.angles) - len(todo)
    static_needed = not all(writer.file_done(p) for p in ("scene.yaml", "cameras.json", "gt/pointmap_left.npy",
                                                          "gt/pointmap_right.npy", "poses_gt.tum"))
    if static_needed:
        pm = {n: point_map(prep.rig.camera(n), prep.T_W_L @ prep.rig.T_L_C(n), prep.caster) for n in CAMERAS}
        tum = "# t tx ty tz qx qy qz qw  (T_W_L)\n" + "\n".join(tum_line(t, prep.T_W_L) for t in prep.times) + "\n"
        writer.write_static({
            "scene.yaml": dump_scene(scene).encode(),
            "cameras.json": json.dumps(cameras_json(prep.rig), indent=1).encode(),
            "gt/pointmap_left.npy": _npy(pm["left"]), "gt/pointmap_right.npy": _npy(pm["right"]),
            "poses_gt.tum": tum.encode(),
        })
    if todo:
        stereo = MitsubaStereo(prep.scene_dict, rs.variant, rs.threads)
        stats.variant = stereo.variant
    stats.t_setup = time.perf_counter() - t0
    from tqdm import tqdm

    for i in tqdm(todo, desc=f"render {Path(out).name}", unit="frame", disable=not progress, file=sys.stderr):
        files, t_r, t_o = render_frame(stereo, prep, i)
        t1 = time.perf_counter()
        writer.write_frame(i, files)
        t_o += time.perf_counter() - t1
        stats.t_render += t_r
        stats.t_other += t_o
        stats.per_frame.append((t_r, t_o))
        stats.frames_rendered += 1
    writer.finish()
    return stats


def render_frame(stereo, prep: Prepared, i: int) -> tuple[dict, float, float]:
    """Render frame ``i``: returns (files {relpath: bytes}, render seconds, other seconds)."""
    scene, rs = prep.scene, prep.scene.render
    t0 = time.perf_counter()
    angle = float(prep.angles[i])
    stereo.set_laser_pose(laser_to_world(prep.T_W_L, prep.rig, angle))
    key = DatasetWriter.frame_key(i)
    files, t_render = {}, 0.0
    for c, name in enumerate(CAMERAS):
        t1 = time.perf_counter()
        radiance = stereo.render(name, rs.spp, render_seed(scene.seed, i, c))
        t_render += time.perf_counter() - t1
        dn = prep.sensors[name].expose(radiance, noise_rng(scene.seed, i, c), noise=rs.noise)
        files[f"{name}/{key}.png"] = encode_png16(dn)
        if rs.exr:
            files[f"{name}/{key}.exr"] = encode_exr(radiance)
    st = true_stripe(prep.rig, prep.T_W_L, angle, prep.caster)
    n, off = prep.rig.laser.sheet_plane(angle)
    files[f"gt/{key}.npz"] = encode_npz(
        points_L=st.points_L, uv_left=st.uv_left, uv_right=st.uv_right, fan_angle=st.fan_angle,
        target=st.target, T_L_sheet=prep.rig.laser.T_L_sheet(angle), sheet_plane=np.array([*n, off]),
        mirror_angle_rad=np.array(angle), time_s=np.array(prep.times[i]))
    return files, t_render, time.perf_counter() - t0 - t_render
