"""End to end on a small rendered dataset: reconstruct, evaluate, bad input."""
from __future__ import annotations

import numpy as np
import pytest

from bsl.cli import main
from bsl_studies.reconstruction import reconstruct_dataset
from bsl_dataset.errors import DatasetError
from bsl_dataset.reader import open_dataset
from eval.plane_eval import evaluate_planes, surface_errors
from recon.reconstruct import ReconstructionParams, reconstruct_frame
from recon.scan import merge_scans
from renderer.render_dataset import render_dataset
from tests.renderer.scenes_for_tests import plane_scene

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "plane"
    render_dataset(plane_scene(0.8, water="clear", scale=0.5, spp=8, angles=(-6.0, 0.0, 6.0)), out, progress=False)
    return out


@pytest.mark.slow  # the module's dataset takes ~75 s to render on 2 busy cores
def test_reconstruction_lies_on_the_true_plane(dataset):
    ds = open_dataset(dataset)
    scans = reconstruct_dataset(ds, progress=False)
    assert [s.frame for s in scans] == [0, 1, 2]
    P = merge_scans(scans)
    assert len(P) > 0.8 * 3 * ds.rig.left.height
    err = surface_errors(ds, P)
    assert abs(err.mean()) < 2e-4 and np.sqrt((err ** 2).mean()) < 1e-3  # < 0.2 mm bias, < 1 mm RMS
    # independent truth: the plane is z = 0.8 m in L
    assert np.abs(P[:, 2] - 0.8).max() < 5e-3


@pytest.mark.slow  # the module's dataset takes ~75 s to render on 2 busy cores
def test_pinhole_in_air_is_centimetres_off(dataset):
    ds = open_dataset(dataset)
    scans = reconstruct_dataset(ds, ReconstructionParams(model="pinhole_air"), progress=False)
    err = surface_errors(ds, merge_scans(scans))
    assert np.abs(err).mean() > 0.01


@pytest.mark.slow  # the module's dataset takes ~75 s to render on 2 busy cores
def test_no_stripe_gives_an_empty_scan(dataset):
    ds = open_dataset(dataset)
    black = np.full((ds.rig.left.height, ds.rig.left.width), 32, np.uint16)
    scan = reconstruct_frame(black, black, ds.rig)
    assert len(scan.points_L) == 0


@pytest.mark.slow  # the module's dataset takes ~75 s to render on 2 busy cores
def test_corrupt_or_missing_image_is_one_clear_error(dataset, tmp_path, capsys):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(dataset, bad)
    (bad / "left/000001.png").write_bytes(b"not a png")
    ds = open_dataset(bad)
    with pytest.raises(DatasetError, match="corrupt"):
        ds.image("left", 1)
    (bad / "right/000002.png").unlink()
    assert main(["reconstruct", str(bad), "--out", str(tmp_path / "rec"), "-q"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bsl: error:") and "corrupt" in err[0]


@pytest.mark.slow  # the module's dataset takes ~75 s to render on 2 busy cores
def test_rig_that_does_not_match_the_images(dataset, tmp_path, capsys):
    import yaml

    rig = yaml.safe_load((dataset / "scene.yaml").read_text())["rig"]
    rig["left"]["width"], rig["left"]["cx_px"] = 1000, 499.5
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    assert main(["reconstruct", str(dataset), "--rig", str(path), "--out", str(tmp_path / "r"), "-q"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    # the rig's 1000x1024 left camera is no scaled copy of the 640x512 images: refused, naming the rig file
    assert len(err) == 1 and err[0].startswith(f"bsl: error: {path}: rig: the left camera is 1000x1024")
    assert "640x512" in err[0]


@pytest.mark.slow  # the module's dataset takes ~75 s to render on 2 busy cores
def test_evaluate_planes_on_plane_scene(dataset):
    ds = open_dataset(dataset)
    P = merge_scans(reconstruct_dataset(ds, progress=False))
    ev = evaluate_planes(ds, P, names=("wall",))
    assert ev.fitted[0] is not None
    assert ev.fitted[0].rms_m < 1e-3
    n = ev.fitted[0].normal
    assert np.degrees(np.arccos(abs(n[2]))) < 0.1  # the true normal is the z axis


def test_static_evaluations_refuse_a_moving_rig():
    """Plane evaluation merges scans in L: a moving rig's scans are in different frames, so it refuses."""
    from types import SimpleNamespace

    import numpy as np

    from eval.plane_eval import MovingRigError, surface_errors, true_planes_L
    from scenes.loader import PACKAGE_DIR, load_scene

    ds = SimpleNamespace(root=PACKAGE_DIR, scene=load_scene(PACKAGE_DIR / "motion_pool.yaml"))
    with pytest.raises(MovingRigError, match="the rig moves"):
        true_planes_L(ds)
    with pytest.raises(MovingRigError, match="bsl map"):
        surface_errors(ds, np.zeros((3, 3)))
