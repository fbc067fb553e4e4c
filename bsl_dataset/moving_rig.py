"""The moving-rig folder: what ``bsl map`` writes and ``bsl calibrate dvl`` reads (a rendered
moving-rig dataset holds the same stream files at its top level). File and folder names, their
paths, and the stream files' bytes; docs/dataset.md ("Moving-rig folders") describes the layout.
"""
from __future__ import annotations

from pathlib import Path

from bsl_base.atomic import atomic_write_bytes
from recon.navdata import NavStreams, dvl_csv_text, imu_csv_text, pressure_csv_text
from recon.scan import write_ply
from recon.tum import tum_text, write_tum

__all__ = [
    "DVL_DR_FILE",
    "DVL_FILE",
    "IMU_FILE",
    "MAPS_DIR",
    "NAV_DIR",
    "POSES_GT_FILE",
    "PRESSURE_FILE",
    "SCANS_DIR",
    "SCENE_FILE",
    "SUMMARY_FILE",
    "TRAJECTORIES_DIR",
    "find_stream",
    "map_path",
    "nav_stream_bytes",
    "scan_path",
    "trajectory_path",
    "write_nav_streams",
    "write_scans",
]

NAV_DIR = "nav"
"""The navigation streams and the true poses (``bsl map``; a rendered dataset has them at its top level)."""
SCANS_DIR = "scans"
"""One PLY file per scan, ``NNNNNN.ply``: points in L, the capture time in a ``comment time_s:`` line."""
MAPS_DIR = "maps"
"""``<estimator>.ply``: the mapped points in W."""
TRAJECTORIES_DIR = "trajectories"
"""``<estimator>.tum``: ``T_W_L`` of the scans an estimator placed."""
SUMMARY_FILE = "summary.json"
SCENE_FILE = "scene.yaml"
"""The resolved scene; its rig's ``T_L_D`` is the truth ``bsl calibrate dvl`` reports errors against."""
POSES_GT_FILE = "poses_gt.tum"
IMU_FILE = "imu.csv"
DVL_FILE = "dvl.csv"
DVL_DR_FILE = "dvl_dr.tum"
PRESSURE_FILE = "pressure.csv"


def scan_path(root, k: int) -> Path:
    """``root/scans/NNNNNN.ply`` of scan ``k``."""
    return Path(root) / SCANS_DIR / f"{k:06d}.ply"


def map_path(root, estimator: str) -> Path:
    """``root/maps/<estimator>.ply``."""
    return Path(root) / MAPS_DIR / f"{estimator}.ply"


def trajectory_path(root, estimator: str) -> Path:
    """``root/trajectories/<estimator>.tum``."""
    return Path(root) / TRAJECTORIES_DIR / f"{estimator}.tum"


def find_stream(root, name: str) -> Path | None:
    """The stream file ``name`` (e.g. :data:`DVL_DR_FILE`) of a folder: ``root/name`` (a rendered
    dataset) or ``root/nav/name`` (``bsl map`` output); None when neither exists."""
    root = Path(root)
    for p in (root / name, root / NAV_DIR / name):
        if p.is_file():
            return p
    return None


def write_scans(root, scans) -> None:
    """Write each scan (``points_L``, ``timestamp_s``) as ``root/scans/NNNNNN.ply``, numbered in order."""
    (Path(root) / SCANS_DIR).mkdir(exist_ok=True)
    for k, s in enumerate(scans):
        write_ply(scan_path(root, k), s.points_L, frame="L", time_s=s.timestamp_s)


def write_nav_streams(folder, streams: NavStreams, t_s, T_W_L_true) -> dict[str, Path]:
    """Write the streams and the true poses into ``folder`` (created if missing; each file atomically).

    Parameters
    ----------
    folder : path
    streams : recon.navdata.NavStreams
        None streams are skipped.
    t_s : array_like (N,)
        Times of the true poses (e.g. the camera times), s.
    T_W_L_true : array_like (N, 4, 4)
        True poses, written to ``poses_gt.tum`` (``T_W_L``).

    Returns
    -------
    dict
        file name -> path of each file written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = {POSES_GT_FILE: write_tum(folder / POSES_GT_FILE, t_s, T_W_L_true,
                                    frames="T_W_L: left camera L in world W")}
    for name, data in nav_stream_bytes(streams).items():
        atomic_write_bytes(folder / name, data)
        out[name] = folder / name
    return out


def nav_stream_bytes(streams: NavStreams) -> dict[str, bytes]:
    """``{file name: bytes}`` of the stream files (``imu.csv``, ``dvl.csv``, ``dvl_dr.tum``,
    ``pressure.csv``; None streams are skipped), as :func:`write_nav_streams` and a dataset write them."""
    out = {}
    if streams.imu is not None:
        out[IMU_FILE] = imu_csv_text(streams.imu).encode()
    if streams.dvl is not None:
        out[DVL_FILE] = dvl_csv_text(streams.dvl).encode()
    if streams.dvl_dr is not None:
        out[DVL_DR_FILE] = tum_text(streams.dvl_dr.t_s, streams.dvl_dr.T_D0_D,
                                    frames="T_D0_D: DVL frame D in D0, D at the first report").encode()
    if streams.pressure is not None:
        out[PRESSURE_FILE] = pressure_csv_text(streams.pressure).encode()
    return out
