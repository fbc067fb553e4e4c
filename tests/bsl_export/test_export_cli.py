"""bsl export rosbag | euroc | kalibr: parse, call the library, print; bad input is one line and exit 1."""
from __future__ import annotations

import pytest

from bsl.cli import main

pytestmark = pytest.mark.render


def test_export_commands(moving_dataset, tmp_path, capsys):
    assert main(["export", "rosbag", str(moving_dataset), "--out", str(tmp_path / "bag"), "--storage", "sqlite3",
                 "--epoch-ns", "1000000000000000000", "-q"]) == 0
    out = capsys.readouterr().out
    assert "/left/image_raw" in out and "sqlite3" in out
    assert list((tmp_path / "bag").glob("*.db3")) and (tmp_path / "bag" / "metadata.yaml").is_file()
    assert main(["export", "euroc", str(moving_dataset), "--out", str(tmp_path / "eu"), "-q"]) == 0
    assert (tmp_path / "eu" / "mav0" / "cam1" / "data.csv").is_file()


@pytest.mark.parametrize("argv, message", [
    (["export", "rosbag", "{missing}", "--out", "{tmp}/b"], "no such dataset folder"),
    (["export", "rosbag", "{ds}", "--out", "{tmp}/b", "--epoch-ns", "0"], "epoch"),
    (["export", "kalibr", "{ds}", "--out", "{tmp}/k"], "exactly one board"),
])
def test_bad_input_is_one_line(moving_dataset, tmp_path, capsys, argv, message):
    argv = [a.format(missing=tmp_path / "nothing", tmp=tmp_path, ds=moving_dataset) for a in argv]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bsl: error:") and message in err[0]
    assert not (tmp_path / "b").exists() and not (tmp_path / "k" / "kalibr.bag").exists()
