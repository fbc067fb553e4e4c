"""No export deletes what it did not write: ``bsl export rosbag|euroc|kalibr --out`` onto an
existing file or folder that is not an earlier export of the same kind is one line, exit 1,
and leaves it as it was; ``--force`` replaces it; an earlier export is replaced as before."""
from __future__ import annotations

import pytest

from bsl.cli import main
from tests.bsl.fake_datasets import write_dataset
from tests.cli_lines import one_error_line as _one_line, tree_bytes as _tree


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("ours") / "ds"
    write_dataset(root, n_frames=3)
    return root


def test_rosbag_onto_an_existing_file_or_folder(ds, tmp_path, capsys):
    f = tmp_path / "thesis.tex"
    f.write_text("months of work")
    assert main(["export", "rosbag", str(ds), "--out", str(f), "-q"]) == 1
    line = _one_line(capsys)
    assert f"--out {f} exists and is not a folder" in line and "--force" in line, line
    assert f.read_text() == "months of work"
    d = tmp_path / "mine"
    (d / "sub").mkdir(parents=True)
    (d / "sub" / "data.bin").write_bytes(b"\x00\x01")
    (d / "metadata.yaml").write_text("somebody else's bag\n")
    before = _tree(d)
    assert main(["export", "rosbag", str(ds), "--out", str(d), "-q"]) == 1
    assert "is not a bag bsl export rosbag wrote" in _one_line(capsys)
    assert _tree(d) == before and not [p for p in tmp_path.iterdir() if p.name.startswith(".staging")]
    # --force replaces it
    assert main(["export", "rosbag", str(ds), "--out", str(d), "--force", "-q"]) == 0
    capsys.readouterr()
    assert not (d / "sub").exists() and list(d.glob("*.mcap"))


def test_rosbag_replaces_its_own_bag_but_not_one_with_foreign_files(ds, tmp_path, capsys):
    bag = tmp_path / "bag"
    assert main(["export", "rosbag", str(ds), "--out", str(bag), "-q"]) == 0
    assert main(["export", "rosbag", str(ds), "--out", str(bag), "--storage", "sqlite3", "-q"]) == 0  # ours
    capsys.readouterr()
    assert list(bag.glob("*.db3")) and not list(bag.glob("*.mcap"))
    (bag / "notes.txt").write_text("mine")
    assert main(["export", "rosbag", str(ds), "--out", str(bag), "-q"]) == 1
    assert "holds 1 file(s) besides the bag (e.g. notes.txt)" in _one_line(capsys)
    assert (bag / "notes.txt").read_text() == "mine"


def test_euroc_onto_a_foreign_mav0(ds, tmp_path, capsys):
    out = tmp_path / "eu"
    (out / "mav0" / "cam0").mkdir(parents=True)
    (out / "mav0" / "cam0" / "data.csv").write_text("a real EuRoC recording\n")
    before = _tree(out)
    assert main(["export", "euroc", str(ds), "--out", str(out), "-q"]) == 1
    line = _one_line(capsys)
    assert f"{out / 'mav0'} exists and is not an EuRoC export of bsl" in line and "--force" in line, line
    assert _tree(out) == before
    assert main(["export", "euroc", str(ds), "--out", str(out), "--force", "-q"]) == 0
    assert (out / "mav0" / "bsl_rig.yaml").is_file()
    assert main(["export", "euroc", str(ds), "--out", str(out), "-q"]) == 0  # our own export: replaced
    capsys.readouterr()


def test_kalibr_outputs_not_ours_are_refused(tmp_path):
    """The Kalibr export's ownership check: its own YAML headers and bag (connections with its caller
    id) pass; a user's target.yaml or a bag written by another tool is refused, nothing deleted."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from bsl_dataset.reader import open_dataset
    from bsl_export.common import ExportError
    from recon.tum import DEFAULT_EPOCH_NS
    from bsl_export.kalibr import _bag_is_ours, _refuse_foreign_outputs, _write_bag
    from tests.bsl_dataset.fake_dataset import write_fake_dataset

    write_fake_dataset(tmp_path / "ds", exr=False, imu=True)
    d = open_dataset(tmp_path / "ds")
    out = tmp_path / "k"
    out.mkdir()
    _write_bag(out / "kalibr.bag", d, d.imu(), DEFAULT_EPOCH_NS, False)
    assert _bag_is_ours(out / "kalibr.bag")
    (out / "target.yaml").write_text("# Kalibr target of x (inner corners; square size, m)\n"
                                     "target_type: checkerboard\n")
    _refuse_foreign_outputs(out)  # ours: no error
    other = tmp_path / "other.bag"
    with Writer(other) as w:
        w.add_connection("/imu0", "sensor_msgs/msg/Imu", typestore=get_typestore(Stores.ROS1_NOETIC))
    assert not _bag_is_ours(other)
    assert not _bag_is_ours(out / "target.yaml")
    (out / "target.yaml").write_text("target_type: aprilgrid\n")  # the user's own target
    with pytest.raises(ExportError, match=r"target.yaml exists and was not written by bsl export kalibr.*--force"):
        _refuse_foreign_outputs(out)
    assert (out / "target.yaml").read_text() == "target_type: aprilgrid\n"


def test_kalibr_cli_refuses_a_foreign_target_yaml(tmp_path, capsys):
    ds = tmp_path / "board"
    write_dataset(ds, n_frames=4, board=True)
    out = tmp_path / "k"
    out.mkdir()
    (out / "target.yaml").write_text("target_type: aprilgrid\ntagCols: 6\n")  # the user's own Kalibr target
    before = _tree(out)
    assert main(["export", "kalibr", str(ds), "--out", str(out), "-q"]) == 1
    line = _one_line(capsys)
    assert f"{out / 'target.yaml'} exists and was not written by bsl export kalibr" in line and "--force" in line
    assert _tree(out) == before
    assert main(["export", "kalibr", str(ds), "--out", str(out), "--force", "-q"]) == 0
    assert (out / "target.yaml").read_text().startswith("# Kalibr target of")
    assert main(["export", "kalibr", str(ds), "--out", str(out), "-q"]) == 0  # our own outputs: replaced
    capsys.readouterr()
