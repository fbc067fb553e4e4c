"""``merged.ply`` of ``bsl reconstruct`` says its frame and is right in it: a moving rig's scans
are mapped into the world W with the true poses T_W_L (so they lie on the true world surface),
a static rig's are stacked in L as before; the header's comments say which."""
from __future__ import annotations

import numpy as np
import pytest

import bsl_studies.reconstruction as pipeline
from bsl.cli import main
from bsl_dataset.reader import open_dataset
from recon.scan import Scan, read_ply
from recon.se3 import invert_transform
from tests.bsl.fake_datasets import write_dataset

Z_WALL_W = 1.2
"""The true world surface the fake scans lie on: the plane z_W = 1.2 m."""


def _wall_scans(monkeypatch, ds_root):
    """Replace the triangulation by scans of the true wall z_W = 1.2 m seen from each frame's true pose
    (points in that frame's L), 40 points per frame, different for every frame."""
    ds = open_dataset(ds_root)
    T_W_L = {i: ds.T_W_L(i) for i in ds.frames}

    def fake(left, right, rig, params, frame, timestamp_s):
        rng = np.random.default_rng(frame)
        P_W = np.column_stack([rng.uniform(-0.3, 0.3, 40), rng.uniform(-0.2, 0.2, 40), np.full(40, Z_WALL_W)])
        T_L_W = invert_transform(T_W_L[frame])
        P_L = P_W @ T_L_W[:3, :3].T + T_L_W[:3, 3]
        uv = np.zeros((40, 2))
        return Scan(P_L, timestamp_s, uv, uv, np.zeros(40), frame)

    monkeypatch.setattr(pipeline, "reconstruct_frame", fake)
    return T_W_L


def test_moving_rig_merged_cloud_is_in_the_world_with_the_true_poses(tmp_path, monkeypatch, capsys):
    root = tmp_path / "moving"
    truth = write_dataset(root, n_frames=6, motion=True)
    T_W_L = _wall_scans(monkeypatch, root)
    np.testing.assert_array_equal(np.stack([T_W_L[i] for i in range(6)]), truth["T_W_L"])
    out = tmp_path / "rec"
    assert main(["reconstruct", str(root), "--out", str(out), "-q"]) == 0
    capsys.readouterr()
    merged = read_ply(out / "merged.ply")
    assert merged.frame == "W"
    assert any("true rig poses T_W_L" in c for c in merged.comments), merged.comments
    # on the true world surface (the poses turn the rig by up to 4 deg: in L the wall is not at z = 1.2)
    assert len(merged.points) == 6 * 40
    assert np.abs(merged.points[:, 2] - Z_WALL_W).max() < 1e-9
    # and exactly the per-scan points (in L) mapped by T_W_L
    expect = []
    for i in range(6):
        s = read_ply(out / "scans" / f"{i:06d}.ply")
        assert s.frame == "L"
        expect.append(s.points @ T_W_L[i][:3, :3].T + T_W_L[i][:3, 3])
    np.testing.assert_allclose(merged.points, np.vstack(expect), atol=1e-12)
    np.testing.assert_array_equal(merged.scalars["frame"], np.repeat(np.arange(6.0), 40))
    # the scans in L alone would not lie on the wall: the test can tell the frames apart
    stacked_L = np.vstack([read_ply(out / "scans" / f"{i:06d}.ply").points for i in range(6)])
    assert np.abs(stacked_L[:, 2] - Z_WALL_W).max() > 5e-3


def test_static_rig_merged_cloud_stays_in_L_and_says_so(tmp_path, monkeypatch, capsys):
    root = tmp_path / "static"
    write_dataset(root, n_frames=3)
    T_W_L = _wall_scans(monkeypatch, root)
    assert all(np.array_equal(T_W_L[0], T) for T in T_W_L.values())
    out = tmp_path / "rec"
    assert main(["reconstruct", str(root), "--out", str(out), "-q"]) == 0
    capsys.readouterr()
    merged = read_ply(out / "merged.ply")
    assert merged.frame == "L"
    assert any("static rig stacked in the left-camera frame L" in c for c in merged.comments), merged.comments
    stacked = np.vstack([read_ply(out / "scans" / f"{i:06d}.ply").points for i in range(3)])
    np.testing.assert_array_equal(merged.points, stacked)


def test_merge_scans_with_poses():
    from recon.scan import merge_scans

    P = np.array([[0.0, 0.0, 1.0], [np.nan, 0.0, 1.0], [0.1, 0.0, 1.0]])
    s0 = Scan(P, 0.0, np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(3), 0)
    s1 = Scan(P[:1], 0.1, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1), 1)
    T1 = np.eye(4)
    T1[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # 90 deg about y
    T1[:3, 3] = [1.0, 2.0, 3.0]
    np.testing.assert_allclose(merge_scans([s0, s1], {0: np.eye(4), 1: T1}),
                               [[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [2.0, 2.0, 3.0]])
    np.testing.assert_array_equal(merge_scans([s0, s1]), [[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="2 poses for 1 scans"):
        merge_scans([s0], [np.eye(4), T1])
