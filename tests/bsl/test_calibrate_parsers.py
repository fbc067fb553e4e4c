"""`bsl calibrate`: one parser per procedure; a flag another procedure takes is argparse's error (exit 2),
a flag that does not apply to the inputs given is one line (exit 1); nothing is written."""
from __future__ import annotations

import pytest

from bsl.cli import build_parser, main


@pytest.mark.parametrize("argv", [
    ["dvl", "DS", "--out", "X", "--tangential", "--views-air", "3"],
    ["dvl", "DS", "--out", "X", "--air", "rig.yaml"],
    ["dvl", "--out", "X"],  # dvl needs its DATASET
    ["imu", "--out", "X", "--tangential"],
    ["imu", "DS", "--out", "X"],
    ["study", "--out", "X", "--air", "rig.yaml"],
    ["study", "--out", "X", "--left", "L"],
    ["stereo", "DS", "--out", "X", "--air-dataset", "AIR"],
    ["stereo", "DS", "--out", "X", "--holds", "dvl"],
    ["port", "DS", "--out", "X", "--views-water", "3"],
    ["port", "DS", "--out", "X", "--template", "rig.yaml"],
])
def test_a_flag_of_another_procedure_is_argparses_error(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(["calibrate", *argv])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err and ("unrecognized arguments" in err or "required" in err)
    assert not (tmp_path / "X").exists()


def test_each_procedure_lists_only_its_options():
    sub = next(a for a in build_parser()._subparsers._group_actions[0].choices["calibrate"]._actions
               if a.dest == "what").choices
    flags = {name: {s for a in p._actions for s in a.option_strings} for name, p in sub.items()}
    assert flags["dvl"] == {"-h", "--help", "--out", "--scans", "--init", "--holds", "--time-offset", "--no-scale"}
    assert flags["imu"] == {"-h", "--help", "--out", "--air"}
    assert flags["study"] == {"-h", "--help", "--out", "--views-air", "--views-water", "--tangential"}
    assert "--template" in flags["stereo"] and "--template" not in flags["port"]
    assert "--air-dataset" in flags["port"] and "--air" not in flags["stereo"]


@pytest.mark.parametrize("argv, says", [
    (["stereo", "DS", "--out", "X", "--template", "rig.yaml"], "--template: for calibration from image folders"),
    (["stereo", "DS", "--out", "X", "--black-level", "64"], "--black-level: for calibration from image folders"),
    (["port", "DS", "--out", "X", "--tangential"], "--tangential: for port with --air-dataset"),
    (["stereo", "--out", "X"], "needs a DATASET folder or --left/--right/--board"),
    (["port", "--out", "X", "--left", "L", "--right", "R"], "needs --left, --right and --board"),
    (["stereo", "DS", "--out", "X", "--left", "L", "--right", "R", "--board", "B"], "not both"),
])
def test_a_flag_that_does_not_apply_to_the_inputs_is_one_line(argv, says, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["calibrate", *argv]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("bsl:")]
    assert len(err) == 1 and says in err[0], err
    assert not (tmp_path / "X").exists()
