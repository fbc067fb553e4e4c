"""A tiny rendered moving-rig dataset shared by the export tests (rendered once per session)."""
from __future__ import annotations

import pytest

from scenes.loader import scene_from_dict
from tests.renderer.scenes_for_tests import plane_scene

FRAMES = 3


def moving_scene():
    """The plane scene at 1/8 resolution (160x128), 2 spp, clear water, noise on, EXR on; the rig
    (rov_scanner: IMU and DVL) moves 2 cm sideways and 10 cm back over 0.04 s; 3 frames at 100 Hz."""
    s = plane_scene(0.8, scale=0.125, spp=2, angles=(-3.0, 0.0, 3.0))
    raw = s.model_dump(mode="json")
    raw["motion"] = {"straight": {"displacement_m": [0.02, 0.0, -0.1], "duration_s": 0.04}}
    raw["render"]["exr"] = True
    return scene_from_dict(raw)


@pytest.fixture(scope="session")
def moving_dataset(tmp_path_factory):
    from renderer.render_dataset import render_dataset

    out = tmp_path_factory.mktemp("export") / "ds"
    render_dataset(moving_scene(), out, progress=False)
    return out
