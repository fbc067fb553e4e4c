"""Kalibr round trip without Kalibr: render a short checkerboard camera-IMU sequence
(scenes/calib_imu_checkerboard.yaml), export it (bsl_export.kalibr), then calibrate from the
exported files only, as Kalibr would: images and IMU from the ROS 1 bag (rosbags), the
board from target.yaml, the intrinsics from camchain_truth.yaml; OpenCV checkerboard
corners + PnP give T_W_L, calib.imu gives T_L_I and the time offset, compared with the
truth in camchain_truth.yaml (T_cam_imu, no time shift).

Run: ``python -m tests.benchmarks.bench_kalibr_roundtrip``. Prints figures; asserts nothing.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[2]


def _scene(duration_s: float, rate_hz: float, scale: float, spp: int):
    from scenes.loader import load_scene, scene_from_dict

    raw = load_scene(ROOT / "scenes" / "calib_imu_checkerboard.yaml").model_dump(mode="json")
    raw["sequence"] = {"sine": {"amplitude_deg": 0.0, "frame_rate_hz": rate_hz}, "frames": int(duration_s * rate_hz)}
    raw["motion"]["random"].update(duration_s=duration_s, ramp_s=0.5)
    raw["navigation"]["rates_hz"]["camera"] = rate_hz
    raw["render"].update(resolution_scale=scale, spp=spp)
    return scene_from_dict(raw, base_dir=ROOT / "scenes")


def _read(out: Path):
    from rosbags.rosbag1 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    imgs, imu = [], []
    with Reader(out / "kalibr.bag") as r:
        for con, t, raw in r.messages():
            m = ts.deserialize_ros1(raw, con.msgtype)
            if con.topic == "/cam0/image_raw":
                imgs.append((t, m.data.reshape(m.height, m.width)))
            elif con.topic == "/imu0":
                imu.append((t, [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z],
                            [m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]))
    return imgs, imu


def run(duration_s: float = 6.0, rate_hz: float = 20.0, scale: float = 0.25, spp: int = 4,
        knot_spacing_s: float = 0.25) -> dict:
    from bsl_export.kalibr import export_kalibr
    from calib.imu import calibrate_camera_imu
    from renderer.render_dataset import render_dataset

    scene = _scene(duration_s, rate_hz, scale, spp)
    board = scene.targets[0]
    T_W_B = board.pose.as_matrix()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        render_dataset(scene, Path(tmp) / "ds", progress=False)
        t_render = time.perf_counter() - t0
        out = Path(tmp) / "kalibr"
        export_kalibr(Path(tmp) / "ds", out, progress=False)
        target = yaml.safe_load((out / "target.yaml").read_text())
        cc = yaml.safe_load((out / "camchain_truth.yaml").read_text())["cam0"]
        imu_yaml = yaml.safe_load((out / "imu_truth.yaml").read_text())
        imgs, imu = _read(out)
        from recon.tum import read_tum

        _, T_W_L_true = read_tum(Path(tmp) / "ds" / "poses_gt.tum")
    cols, rows, sq = target["targetCols"], target["targetRows"], target["rowSpacingMeters"]
    fu, fv, pu, pv = cc["intrinsics"]
    K = np.array([[fu, 0, pu], [0, fv, pv], [0, 0, 1.0]])
    obj = np.array([[i * sq, j * sq, 0.0] for j in range(1, rows + 1) for i in range(1, cols + 1)])  # corners in B
    t_cam, T_W_L, corner_err = [], [], []
    for k, (t, img) in enumerate(imgs):
        ok, c = cv2.findChessboardCorners(img, (cols, rows))
        if not ok:
            continue
        c = cv2.cornerSubPix(img, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
        c = c.reshape(-1, 2)
        if c[0, 0] > c[-1, 0]:  # a checkerboard's 180 deg ambiguity: first corner at the image's left
            c = c[::-1]
        T_L_B_true = np.linalg.inv(T_W_L_true[k]) @ T_W_B  # the detected corners against the true projection
        p = K @ (T_L_B_true[:3, :3] @ obj.T + T_L_B_true[:3, 3:4])
        corner_err.append(np.linalg.norm(c - (p[:2] / p[2]).T, axis=1))
        ok, rvec, tvec = cv2.solvePnP(obj, c, K, None)
        T_L_B = np.eye(4)
        T_L_B[:3, :3], T_L_B[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        t_cam.append(t * 1e-9)
        T_W_L.append(T_W_B @ np.linalg.inv(T_L_B))
    t_imu = np.array([t for t, _, _ in imu]) * 1e-9
    t0_s = t_imu[0]
    est = calibrate_camera_imu(np.array(t_cam) - t0_s, np.array(T_W_L), t_imu - t0_s,
                               np.array([g for _, g, _ in imu]), np.array([a for _, _, a in imu]),
                               gyro_noise_density=imu_yaml["gyroscope_noise_density"],
                               accel_noise_density=imu_yaml["accelerometer_noise_density"],
                               sigma_position_m=2e-4, sigma_rotation_rad=np.radians(0.05),
                               knot_spacing_s=knot_spacing_s)
    T_true = np.array(cc["T_cam_imu"])
    dR = est.T_L_I[:3, :3].T @ T_true[:3, :3]
    corner_err = np.concatenate(corner_err)
    res = {"frames": len(imgs), "board_found": len(t_cam), "imu_samples": len(imu),
           "corner_median_px": float(np.median(corner_err)), "corner_p95_px": float(np.percentile(corner_err, 95)),
           "rotation_deg": float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))),
           "translation_mm": float(1e3 * np.linalg.norm(est.T_L_I[:3, 3] - T_true[:3, 3])),
           "time_offset_ms": float(1e3 * est.time_offset_s), "render_s": t_render, "converged": bool(est.converged)}
    print(f"checkerboard camera-IMU sequence, {duration_s:g} s, cameras {rate_hz:g} Hz at "
          f"{int(1280 * scale)}x{int(1024 * scale)}, {spp} spp, sensor noise on, in air; IMU 200 Hz with noise; "
          f"spline knots every {knot_spacing_s:g} s")
    print(f"board found in {res['board_found']}/{res['frames']} frames; {res['imu_samples']} IMU samples; "
          f"render {t_render:.0f} s")
    print(f"corners (target.yaml grid, camchain_truth intrinsics) vs the true projection: median "
          f"{res['corner_median_px']:.3f} px, 95th percentile {res['corner_p95_px']:.3f} px")
    print(f"T_L_I from the exported bag vs camchain_truth.yaml: rotation {res['rotation_deg']:.3f} deg, "
          f"translation {res['translation_mm']:.2f} mm, time offset {res['time_offset_ms']:.2f} ms (truth 0), "
          f"converged {res['converged']}")
    return res


if __name__ == "__main__":
    run()
