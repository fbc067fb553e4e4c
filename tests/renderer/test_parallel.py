"""Frames as independent tasks (renderer.parallel): local processes and a local Ray instance give the bytes
of a serial render, through the same manifest, and resume."""
from __future__ import annotations

import importlib.util
import json
import os

import pytest

from tests.renderer.scenes_for_tests import plane_scene


def square_plus(state, x):
    """A task for run_tasks: module level, so worker processes import it by name."""
    return x * x + state


def offset_setup(k):
    return k + os.getpid() * 0  # state built once per worker


def failing(state, x):
    if x == 3:
        raise ValueError("item 3 is bad")
    return x


@pytest.mark.parametrize("workers", [0, 2])
def test_run_tasks_every_item_once(workers):
    from renderer.parallel import run_tasks

    got = dict(run_tasks(square_plus, range(7), setup=offset_setup, setup_args=(10,), workers=workers))
    assert got == {i: i * i + 10 for i in range(7)}


def test_run_tasks_reraises_a_task_error():
    from renderer.parallel import ParallelSetupError, run_tasks

    with pytest.raises(ValueError, match="item 3 is bad"):
        list(run_tasks(failing, range(5), workers=2))
    with pytest.raises(ParallelSetupError):
        list(run_tasks(square_plus, [1], workers=-1))


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and not p.name.startswith(".")}


def _scene():
    return plane_scene(1.0, water="clear", scale=0.125, spp=4, angles=(-3.0, 0.0, 3.0), seed=5)


@pytest.mark.render
@pytest.mark.slow
def test_workers_and_ray_are_byte_identical_to_serial(tmp_path):
    from bsl_dataset.manifest import MANIFEST
    from renderer.render_dataset import render_dataset

    scene = _scene()
    render_dataset(scene, tmp_path / "serial", progress=False, sampling="stripe")
    serial = _files(tmp_path / "serial")
    m = json.loads(serial[MANIFEST])
    assert m["complete"] and len(m["frames"]) == 3 and m["sampling"]["mode"] == "stripe"

    stats = render_dataset(scene, tmp_path / "procs", progress=False, sampling="stripe", workers=2)
    assert stats.frames_rendered == 3
    assert _files(tmp_path / "procs") == serial

    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (pip install '.[ray]'): the --ray path is not tested")
    # resume on a local Ray instance: frames 0 and 2 lost (one file each) are rendered by two actors, frame 1
    # is kept, and the dataset ends byte for byte as the serial one
    (tmp_path / "ray").mkdir()
    for rel, data in serial.items():
        (tmp_path / "ray" / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "ray" / rel).write_bytes(data)
    (tmp_path / "ray" / "left" / "000000.png").unlink()
    (tmp_path / "ray" / "gt" / "000002.npz").write_bytes(b"torn")
    stats = render_dataset(scene, tmp_path / "ray", progress=False, sampling="stripe", ray="auto", workers=2)
    assert (stats.frames_rendered, stats.frames_skipped) == (2, 1)
    assert _files(tmp_path / "ray") == serial


@pytest.mark.render
@pytest.mark.slow
def test_full_frame_switch_differs_from_stripe(tmp_path):
    """sampling='full' is recorded as such (no 'sampling' key) and renders other bytes than 'stripe'."""
    from bsl_dataset.manifest import MANIFEST
    from renderer.render_dataset import render_dataset

    scene = plane_scene(1.0, water=None, scale=0.125, spp=4, angles=(0.0,), seed=5)
    render_dataset(scene, tmp_path / "full", progress=False, sampling="full")
    render_dataset(scene, tmp_path / "stripe", progress=False, sampling="stripe")
    full, stripe = _files(tmp_path / "full"), _files(tmp_path / "stripe")
    assert "sampling" not in json.loads(full[MANIFEST])
    assert json.loads(stripe[MANIFEST])["sampling"] == {"mode": "stripe", "margin_px": 14, "background_spp": 1}
    assert full["left/000000.png"] != stripe["left/000000.png"]
    assert full["gt/000000.npz"] == stripe["gt/000000.npz"]


def test_unreachable_ray_cluster_is_one_error_and_no_output(tmp_path):
    pytest.importorskip("ray", reason="ray is not installed (pip install '.[ray]')")
    from renderer.parallel import ParallelSetupError
    from renderer.render_dataset import render_dataset

    with pytest.raises(ParallelSetupError, match="cannot reach the Ray cluster at '127.0.0.1:1'"):
        render_dataset(_scene(), tmp_path / "ds", progress=False, ray="127.0.0.1:1")
    assert not (tmp_path / "ds").exists()
