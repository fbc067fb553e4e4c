"""The dataset writer: atomic writes, manifest and journal, resume, lock, full disks (and verify_dataset)."""

import json

import numpy as np
import pytest

from bsl_base.atomic import atomic_write_bytes
from bsl_base.errors import BslError
from bsl_dataset.codecs import encode_npz, encode_png16
from bsl_dataset.errors import DatasetError
from bsl_dataset.manifest import read_manifest, sha256_file
from bsl_dataset.verify import verify_dataset
from bsl_dataset.writer import DatasetWriter

HEADER = {"scene": {"name": "tank", "turbidity": 0.1}, "seed": 7, "versions": {"bsl": "0.1.0"}}


def frame_files(i):
    dn = np.full((4, 5), 100 + i, dtype=np.uint16)
    return {f"left/{i:06d}.png": encode_png16(dn), f"right/{i:06d}.png": encode_png16(dn + 1)}


def test_atomic_write_leaves_no_temp_files(tmp_path):
    p = tmp_path / "a.bin"
    atomic_write_bytes(p, b"one")
    atomic_write_bytes(p, b"two")
    assert p.read_bytes() == b"two"
    assert [x.name for x in tmp_path.iterdir()] == ["a.bin"]
    with pytest.raises(TypeError):
        atomic_write_bytes(p, "not bytes")
    assert p.read_bytes() == b"two"
    assert [x.name for x in tmp_path.iterdir()] == ["a.bin"]


def test_sha256_file(tmp_path):
    (tmp_path / "f").write_bytes(b"abc")
    assert sha256_file(tmp_path / "f") == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"


def test_nothing_left_without_a_write(tmp_path):
    root = tmp_path / "out"
    with DatasetWriter(root, HEADER) as w:
        assert [p.name for p in root.iterdir()] == [".bsl-lock"]  # only the lock, while it is open
        assert not w.frame_done(0)
    assert not root.exists()  # a writer that wrote nothing leaves nothing
    with DatasetWriter(root, HEADER) as w:
        w.write_frame(0, frame_files(0))
        assert (root / "manifest.json").is_file()
    assert sorted(p.name for p in root.iterdir()) == ["left", "manifest.json", "right"]  # lock removed


def test_manifest_layout(tmp_path):
    root = tmp_path / "ds"
    w = DatasetWriter(root, HEADER)
    w.write_static({"gt/points.npz": encode_npz(p=np.zeros((2, 3))), "scene.yaml": b"a: 1\n"})
    w.write_frame(0, frame_files(0))
    m = read_manifest(root)
    assert m["format"] == "bsl-dataset/2" and m["seed"] == 7 and m["scene"] == HEADER["scene"]
    assert m["complete"] is False
    assert m["frames"] == {"000000": ["left/000000.png", "right/000000.png"]}
    assert set(m["files"]) == {"gt/points.npz", "scene.yaml", "left/000000.png", "right/000000.png"}
    assert m["files"]["scene.yaml"] == sha256_file(root / "scene.yaml")
    w.finish()  # the journal folded into the manifest file
    m = read_manifest(root)
    assert m["complete"] is True and not (root / ".manifest.journal").exists()
    raw = (root / "manifest.json").read_text()
    assert raw == json.dumps(m, indent=1, sort_keys=True) + "\n"
    assert verify_dataset(root) == []
    assert not [p for p in root.rglob("*.tmp")]


def test_resume_after_interruption(tmp_path):
    root = tmp_path / "ds"
    w = DatasetWriter(root, HEADER)
    for i in range(3):
        w.write_frame(i, frame_files(i))
    w.close()  # the interrupted run is gone (its lock with it)
    # Simulate interruption: the manifest only got as far as 2 frames, frame 2's
    # files are on disk but unrecorded; frame 1 has a corrupted file.
    m = read_manifest(root)
    for rel in m["frames"].pop("000002"):
        m["files"].pop(rel)
    (root / "manifest.json").write_text(json.dumps(m, indent=1, sort_keys=True))
    (root / "left/000001.png").write_bytes(b"truncated")

    w2 = DatasetWriter(root, dict(HEADER))
    assert w2.resumed
    assert [w2.frame_done(i) for i in range(4)] == [True, False, False, False]
    (root / "right/000000.png").unlink()
    assert not w2.frame_done(0)

    for i in range(3):
        if not w2.frame_done(i):
            w2.write_frame(i, frame_files(i))
    w2.finish()
    assert all(w2.frame_done(i) for i in range(3))
    assert verify_dataset(root) == []
    assert read_manifest(root)["complete"] is True


def test_different_header_is_refused(tmp_path):
    root = tmp_path / "ds"
    with DatasetWriter(root, HEADER) as w:
        w.write_frame(0, frame_files(0))
    with pytest.raises(DatasetError, match="different scene or seed"):
        DatasetWriter(root, {**HEADER, "seed": 8})
    with pytest.raises(BslError):
        DatasetWriter(root, {**HEADER, "scene": {"name": "other"}})


def test_non_empty_folder_without_manifest_is_refused(tmp_path):
    (tmp_path / "junk.txt").write_text("x")
    with pytest.raises(DatasetError, match="no manifest.json"):
        DatasetWriter(tmp_path, HEADER)
    DatasetWriter(tmp_path / "empty_ok", HEADER)
    (tmp_path / "empty").mkdir()
    DatasetWriter(tmp_path / "empty", HEADER)  # empty folder: fresh dataset


def test_bad_inputs(tmp_path):
    with pytest.raises(DatasetError, match="reserved"):
        DatasetWriter(tmp_path / "a", {"files": {}})
    with pytest.raises(DatasetError, match="JSON"):
        DatasetWriter(tmp_path / "a", {"seed": object()})
    w = DatasetWriter(tmp_path / "a", HEADER)
    for bad in ("../escape.png", "/abs.png", "manifest.json", ""):
        with pytest.raises(DatasetError):
            w.write_frame(0, {bad: b"x"})
    with pytest.raises(DatasetError):
        w.write_frame(-1, {"x.png": b"x"})
    w.close()
    assert not (tmp_path / "a").exists()


def test_verify_dataset_finds_corruption(tmp_path):
    root = tmp_path / "ds"
    w = DatasetWriter(root, HEADER)
    w.write_static({"scene.yaml": b"a: 1\n"})
    for i in range(2):
        w.write_frame(i, frame_files(i))
    w.finish()
    assert verify_dataset(root) == []
    (root / "right/000001.png").write_bytes(b"corrupt")
    (root / "scene.yaml").unlink()
    assert verify_dataset(root) == ["right/000001.png", "scene.yaml"]
    with pytest.raises(DatasetError, match="manifest"):
        verify_dataset(tmp_path / "nothing")


# ---------------------------------------------------------------------- lock, replacement, full disk (issue 10)
import errno  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from bsl_base.atomic import DiskFullError  # noqa: E402
from bsl_dataset.errors import DatasetLockedError  # noqa: E402
from bsl_dataset.writer import LOCK  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
_HOLDER = ("import sys; from bsl_dataset.writer import DatasetWriter; "
           "w = DatasetWriter(sys.argv[1], {'seed': 7}); print('locked', flush=True); sys.stdin.readline()")


def _holder(root):
    """A real second process holding the writer's lock on ``root`` until its stdin closes."""
    p = subprocess.Popen([sys.executable, "-c", _HOLDER, str(root)], cwd=ROOT, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "locked"
    return p


def test_second_writer_is_refused_naming_the_lock_and_pid(tmp_path):
    root = tmp_path / "ds"
    p = _holder(root)
    try:
        with pytest.raises(DatasetLockedError) as ei:
            DatasetWriter(root, HEADER)
        msg = str(ei.value)
        assert str(root / LOCK) in msg and f"pid {p.pid}" in msg and "\n" not in msg
    finally:
        p.stdin.close()
        p.wait(timeout=30)
        p.stdout.close()
    with DatasetWriter(root, HEADER) as w:  # released: a new run goes ahead
        assert w.took_over_from is None
        w.write_frame(0, frame_files(0))


def test_stale_lock_of_a_killed_run_is_taken_over(tmp_path):
    root = tmp_path / "ds"
    with DatasetWriter(root, HEADER) as w:
        w.write_frame(0, frame_files(0))
    p = _holder(root / "other")  # a second folder, then kill -9 its owner mid-run
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=30)
    p.stdin.close()
    p.stdout.close()
    assert (root / "other" / LOCK).is_file()  # the dead run's lock file stays behind
    with DatasetWriter(root / "other", {"seed": 7}) as w:
        assert w.took_over_from == p.pid
        w.write_frame(0, frame_files(0))
    assert not (root / "other" / LOCK).exists()


def test_a_dataset_without_frames_is_replaced_by_another_scene(tmp_path):
    root = tmp_path / "ds"
    with DatasetWriter(root, HEADER) as w:  # a run that failed in its first frame
        w.write_static({"scene.yaml": b"spp: 65536\n", "gt/pointmap_left.npy": b"x" * 100})
    fixed = {**HEADER, "seed": 8}
    with DatasetWriter(root, fixed) as w:
        assert w.replaced and not w.resumed
        assert not (root / "gt/pointmap_left.npy").exists()
        w.write_static({"scene.yaml": b"spp: 16\n"})
        w.write_frame(0, frame_files(0))
        w.finish()
    m = read_manifest(root)
    assert m["seed"] == 8 and set(m["files"]) == {"scene.yaml", "left/000000.png", "right/000000.png"}
    assert verify_dataset(root) == []
    # with a completed frame the other scene's data is kept: refused, nothing removed
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    with pytest.raises(DatasetError, match=r"different scene or seed \(1 frame"):
        DatasetWriter(root, HEADER)
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == before


def test_temporary_files_of_an_interrupted_write_are_removed(tmp_path):
    root = tmp_path / "ds"
    with DatasetWriter(root, HEADER) as w:
        w.write_frame(0, frame_files(0))
    (root / "left" / ".000001.png.abc123.tmp").write_bytes(b"half")  # kill -9 inside atomic_write_bytes
    with DatasetWriter(root, HEADER) as w:
        w.write_frame(1, frame_files(1))
    assert not list(root.rglob("*.tmp"))
    assert verify_dataset(root) == []


def test_full_disk_mid_run_keeps_the_frames_and_resumes(tmp_path, monkeypatch):
    import bsl_base.atomic

    root = tmp_path / "ds"
    real = bsl_base.atomic.os.replace
    state = {"full": False}

    def replace(src, dst):
        if state["full"] and Path(dst).parent.name == "right":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(src, dst)

    monkeypatch.setattr(bsl_base.atomic.os, "replace", replace)
    with DatasetWriter(root, HEADER) as w:
        w.write_frame(0, frame_files(0))
        w.write_frame(1, frame_files(1))
        state["full"] = True
        with pytest.raises(DiskFullError) as ei:
            w.write_frame(2, frame_files(2))
    msg = str(ei.value)
    assert str(root) in msg and "frame 000002" in msg and "2 frame(s) already written are kept" in msg
    assert "\n" not in msg and isinstance(ei.value, BslError)
    m = read_manifest(root)
    assert sorted(m["frames"]) == ["000000", "000001"] and verify_dataset(root) == []
    assert not list(root.rglob("*.tmp"))  # nothing half-written
    state["full"] = False  # space is back: the same run resumes
    with DatasetWriter(root, HEADER) as w:
        assert w.frame_done(1) and not w.frame_done(2)
        w.write_frame(2, frame_files(2))
        w.finish()
    assert verify_dataset(root) == [] and sorted(read_manifest(root)["frames"]) == ["000000", "000001", "000002"]


# ---------------------------------------------------------------------- the journal: O(1) per frame, kill -9
from bsl_dataset.manifest import JOURNAL  # noqa: E402

_WRITER = ("import sys; from tests.bsl_dataset.test_writer import HEADER, frame_files; "
           "from bsl_dataset.writer import DatasetWriter; w = DatasetWriter(sys.argv[1], HEADER); "
           "[w.write_frame(i, frame_files(i)) for i in range(int(sys.argv[2]))]; "
           "print('written', flush=True); sys.stdin.readline()")


def _killed_after(root, n):
    """A real process that writes frames 0..n-1 into ``root``, then is killed with SIGKILL (no close)."""
    p = subprocess.Popen([sys.executable, "-c", _WRITER, str(root), str(n)], cwd=ROOT, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "written"
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        p.stdin.close()
        p.stdout.close()
    assert p.returncode == -signal.SIGKILL


def _tree(root):
    return {q.relative_to(root).as_posix(): q.read_bytes() for q in sorted(root.rglob("*")) if q.is_file()}


def _uninterrupted(root, n):
    with DatasetWriter(root, HEADER) as w:
        for i in range(n):
            w.write_frame(i, frame_files(i))
        w.finish()
    return _tree(root)


def test_the_manifest_file_is_not_rewritten_per_frame(tmp_path):
    root = tmp_path / "ds"
    with DatasetWriter(root, HEADER) as w:
        w.write_frame(0, frame_files(0))
        ino = os.stat(root / "manifest.json").st_ino  # atomic_write_bytes replaces it: a new inode
        for i in range(1, 4):
            w.write_frame(i, frame_files(i))
        assert os.stat(root / "manifest.json").st_ino == ino
        assert len((root / JOURNAL).read_bytes().splitlines()) == 1 + 4  # its header, a line per frame
        assert sorted(read_manifest(root)["frames"]) == [f"{i:06d}" for i in range(4)]  # readers see them
        assert verify_dataset(root) == []
    assert not (root / JOURNAL).exists()  # folded in by close()
    assert sorted(json.loads((root / "manifest.json").read_text())["frames"]) == [f"{i:06d}" for i in range(4)]


def test_kill_9_with_a_truncated_last_journal_line_resumes_to_the_same_bytes(tmp_path):
    reference = _uninterrupted(tmp_path / "ref", 5)
    root = tmp_path / "ds"
    _killed_after(root, 3)
    raw = (root / JOURNAL).read_bytes()
    assert len(raw.splitlines()) == 4 and raw.endswith(b"\n")
    assert json.loads((root / "manifest.json").read_text())["frames"] == {}  # only the journal has them
    (root / JOURNAL).write_bytes(raw[:-25])  # frame 2's line cut short (killed inside the append)
    m = read_manifest(root)
    assert sorted(m["frames"]) == ["000000", "000001"] and not m["complete"]
    assert verify_dataset(root) == []
    with DatasetWriter(root, HEADER) as w:
        assert w.resumed and w.took_over_from is not None
        assert not (root / JOURNAL).exists()  # folded into the manifest on resume
        assert sorted(json.loads((root / "manifest.json").read_text())["frames"]) == ["000000", "000001"]
        assert [w.frame_done(i) for i in range(5)] == [True, True, False, False, False]
        for i in range(2, 5):
            w.write_frame(i, frame_files(i))
        w.finish()
    got = _tree(root)
    assert sorted(got) == sorted(reference) and [k for k in got if got[k] != reference[k]] == []


@pytest.mark.parametrize("tail", [b"\x00" * 40, b"\x00" * 40 + b"\n", b'{"frame":"0000'])
def test_a_garbled_last_journal_line_is_ignored(tmp_path, tail):
    root = tmp_path / "ds"
    _killed_after(root, 2)
    with open(root / JOURNAL, "ab") as f:
        f.write(tail)  # e.g. zeros where the data of a power loss never arrived
    assert sorted(read_manifest(root)["frames"]) == ["000000", "000001"]
    with DatasetWriter(root, HEADER) as w:
        assert [w.frame_done(i) for i in range(3)] == [True, True, False]
        w.write_frame(2, frame_files(2))
        w.finish()
    assert verify_dataset(root) == [] and sorted(read_manifest(root)["frames"]) == ["000000", "000001", "000002"]


def test_a_corrupt_journal_line_before_the_last_is_one_line_naming_it(tmp_path):
    root = tmp_path / "ds"
    _killed_after(root, 3)
    lines = (root / JOURNAL).read_bytes().splitlines(keepends=True)
    lines[2] = b"not json\n"
    (root / JOURNAL).write_bytes(b"".join(lines))
    for call in (lambda: read_manifest(root), lambda: DatasetWriter(root, HEADER)):
        with pytest.raises(DatasetError) as ei:
            call()
        assert str(root / JOURNAL) in str(ei.value) and "line 3" in str(ei.value) and "\n" not in str(ei.value)


def test_a_journal_already_folded_into_the_manifest_is_ignored(tmp_path):
    """Killed between writing the final manifest and removing the journal: the journal names the earlier
    manifest, so readers and the next run ignore it (applying it again would be harmless too)."""
    root = tmp_path / "ds"
    w = DatasetWriter(root, HEADER)
    for i in range(3):
        w.write_frame(i, frame_files(i))
    stale = (root / JOURNAL).read_bytes()
    w.finish()
    w.close()
    final = (root / "manifest.json").read_bytes()
    (root / JOURNAL).write_bytes(stale)
    m = read_manifest(root)
    assert m["complete"] is True and sorted(m["frames"]) == ["000000", "000001", "000002"]
    with DatasetWriter(root, HEADER) as w:
        assert all(w.frame_done(i) for i in range(3)) and not (root / JOURNAL).exists()
        w.finish()
    assert (root / "manifest.json").read_bytes() == final


def test_a_failed_journal_append_records_nothing(tmp_path, monkeypatch):
    """A full disk while appending a frame's line: cut back off the journal, the frame is not recorded,
    the frames before it are kept, a rerun resumes."""
    import bsl_dataset.writer as dsm

    root = tmp_path / "ds"
    real = dsm.os.write
    with DatasetWriter(root, HEADER) as w:
        w.write_frame(0, frame_files(0))
        before = (root / JOURNAL).read_bytes()

        def short_write(fd, data):  # half the line gets out, then the disk is full
            if fd == w._journal_fd:
                monkeypatch.setattr(dsm.os, "write", lambda fd, data: (_ for _ in ()).throw(
                    OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))))
                return real(fd, bytes(data)[: len(data) // 2])
            return real(fd, data)
        monkeypatch.setattr(dsm.os, "write", short_write)
        with pytest.raises(DiskFullError) as ei:
            w.write_frame(1, frame_files(1))
        monkeypatch.setattr(dsm.os, "write", real)
        assert "frame 000001" in str(ei.value) and "1 frame(s) already written are kept" in str(ei.value)
        assert (root / JOURNAL).read_bytes() == before and sorted(w.frames) == ["000000"]
    assert sorted(read_manifest(root)["frames"]) == ["000000"]
    with DatasetWriter(root, HEADER) as w:
        assert w.frame_done(0) and not w.frame_done(1)
