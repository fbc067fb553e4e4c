"""``bsl reconstruct`` and ``bsl eval planes`` replace only their own outputs in --out: a
``scans/`` holding files that are not scans, a ``merged.ply`` that bsl did not write, a
``report/`` with a file of the user's are one line, exit 1, left as they were; ``--force``
replaces them; an earlier run's outputs are replaced as before."""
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


@pytest.mark.parametrize("plant, message", [
    (lambda out: (out / "scans").mkdir() or (out / "scans" / "calibration_notes.txt").write_text("mine"),
     "scans holds 1 file(s) that are not scans of bsl reconstruct (e.g. calibration_notes.txt)"),
    (lambda out: (out / "merged.ply").write_text("my survey cloud"), "merged.ply is not a point cloud written by bsl"),
], ids=["foreign file in scans", "foreign merged.ply"])
def test_reconstruct_refuses_outputs_it_did_not_write(ds, tmp_path, capsys, plant, message):
    out = tmp_path / "rec"
    out.mkdir()
    plant(out)
    before = _tree(out)
    assert main(["reconstruct", str(ds), "--out", str(out), "-q"]) == 1
    line = _one_line(capsys)
    assert message in line and "nothing was written" in line and "--force" in line, line
    assert _tree(out) == before
    assert main(["reconstruct", str(ds), "--out", str(out), "--force", "-q"]) == 0
    assert main(["reconstruct", str(ds), "--out", str(out), "-q"]) == 0  # its own outputs: replaced
    capsys.readouterr()
    assert sorted(p.name for p in (out / "scans").iterdir()) == [f"{i:06d}.ply" for i in range(3)]


def test_eval_planes_refuses_a_report_folder_it_did_not_write(ds, tmp_path, capsys):
    out = tmp_path / "planes"
    (out / "report").mkdir(parents=True)
    (out / "report" / "draft.docx").write_bytes(b"PK\x03\x04")
    before = _tree(out)
    assert main(["eval", "planes", str(ds), "--out", str(out), "-q"]) == 1
    line = _one_line(capsys)
    assert "report holds 1 file(s) bsl eval planes does not write (e.g. draft.docx)" in line, line
    assert _tree(out) == before
    assert main(["eval", "planes", str(ds), "--out", str(out), "--force", "-q"]) == 0
    assert main(["eval", "planes", str(ds), "--out", str(out), "-q"]) == 0  # its own outputs: replaced
    capsys.readouterr()
    assert not (out / "report" / "draft.docx").exists() and (out / "report" / "report.md").is_file()
