"""A killed or unfinished ``bsl render`` (4 of its 6 frames written) is not used as complete:
``bsl reconstruct``, ``bsl eval planes`` and ``bsl export`` refuse it in one line naming the
missing frames, nothing written; with ``--partial`` they use the 4 frames and say so."""
from __future__ import annotations

import pytest

from bsl.cli import main
from recon.scan import read_ply
from tests.bsl.fake_datasets import write_dataset
from tests.cli_lines import one_error_line as _one_line

MESSAGE = "incomplete: 4 of 6 frames written (missing 000004, 000005); run the same bsl render again to finish it, " \
          "or pass --partial"


@pytest.fixture(scope="module")
def partial_ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("partial") / "ds"
    write_dataset(root, n_frames=6, n_written=4)
    return root


@pytest.mark.parametrize("argv", [
    ["reconstruct", "{ds}", "--out", "{out}"],
    ["eval", "planes", "{ds}", "--out", "{out}"],
    ["export", "rosbag", "{ds}", "--out", "{out}"],
    ["export", "euroc", "{ds}", "--out", "{out}"],
    ["export", "kalibr", "{ds}", "--out", "{out}"],
], ids=lambda a: " ".join(a[:2]))
def test_a_partial_dataset_is_refused_naming_the_missing_frames(partial_ds, tmp_path, capsys, argv):
    out = tmp_path / "out"
    argv = [a.format(ds=partial_ds, out=out) for a in argv] + ["-q"]
    assert main(argv) == 1
    line = _one_line(capsys)
    assert line == f"bsl: error: {partial_ds}: {MESSAGE}", line
    assert not out.exists()  # nothing written


def test_reconstruct_partial_uses_the_frames_written_and_says_so(partial_ds, tmp_path, capsys):
    out = tmp_path / "rec"
    assert main(["reconstruct", str(partial_ds), "--out", str(out), "--partial", "-q"]) == 0
    stdout = capsys.readouterr().out
    assert f"{partial_ds}: partial dataset: 4 of 6 frames used (missing 000004, 000005)" in stdout
    assert "from 4 frames" in stdout
    assert sorted(p.name for p in (out / "scans").iterdir()) == [f"{i:06d}.ply" for i in range(4)]
    assert "partial dataset: 4 of 6 frames" in read_ply(out / "merged.ply").comments


def test_export_rosbag_partial_writes_the_frames_written(partial_ds, tmp_path, capsys):
    out = tmp_path / "bag"
    assert main(["export", "rosbag", str(partial_ds), "--out", str(out), "--partial", "-q"]) == 0
    stdout = capsys.readouterr().out
    assert f"{partial_ds}: partial dataset: 4 of 6 frames used" in stdout
    counts = {ln.split()[0]: int(ln.split()[1]) for ln in stdout.splitlines() if len(ln.split()) == 2}
    assert counts["/left/image_raw"] == 4 and counts["/right/image_raw"] == 4


def test_export_euroc_partial(partial_ds, tmp_path, capsys):
    out = tmp_path / "eu"
    assert main(["export", "euroc", str(partial_ds), "--out", str(out), "--partial", "-q"]) == 0
    assert "4 of 6 frames used" in capsys.readouterr().out
    rows = (out / "mav0" / "cam0" / "data.csv").read_text().splitlines()[1:]
    assert len(rows) == 4


def test_a_finished_dataset_needs_no_flag(tmp_path, capsys):
    ds = tmp_path / "ds"
    write_dataset(ds, n_frames=3)
    assert main(["reconstruct", str(ds), "--out", str(tmp_path / "rec"), "-q"]) == 0
    stdout = capsys.readouterr().out
    assert "partial" not in stdout and "from 3 frames" in stdout


def test_eval_planes_partial_says_how_many_frames(partial_ds, tmp_path, capsys):
    out = tmp_path / "planes"
    assert main(["eval", "planes", str(partial_ds), "--out", str(out), "--partial", "-q"]) == 0
    assert f"{partial_ds}: partial dataset: 4 of 6 frames used (missing 000004, 000005)" in capsys.readouterr().out
    assert "frames 4" in (out / "report" / "report.md").read_text()


def test_export_kalibr_of_a_partial_board_dataset(tmp_path, capsys):
    ds = tmp_path / "board"
    write_dataset(ds, n_frames=6, n_written=4, board=True)
    out = tmp_path / "k"
    assert main(["export", "kalibr", str(ds), "--out", str(out), "-q"]) == 1
    assert _one_line(capsys) == f"bsl: error: {ds}: {MESSAGE}"
    assert not out.exists()
    assert main(["export", "kalibr", str(ds), "--out", str(out), "--partial", "-q"]) == 0
    stdout = capsys.readouterr().out
    assert f"{ds}: partial dataset: 4 of 6 frames used" in stdout
    assert any(ln.split()[:2] == ["/cam0/image_raw", "4"] for ln in stdout.splitlines()), stdout
