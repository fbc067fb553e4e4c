"""Writing a dataset folder frame by frame: atomic files, one journal line per frame, the writer's
lock, resume of an interrupted run. docs/dataset.md ("Manifest and journal") describes the files.
"""

from __future__ import annotations

import copy
import fcntl
import hashlib
import json
import os
import socket
import time
from pathlib import Path

import numpy as np

from bsl_base.atomic import DiskFullError, atomic_write_bytes, current_umask, disk_full, disk_full_error, fsync_dir
from bsl_base.errors import BslError
from bsl_dataset.errors import DatasetError, DatasetLockedError
from bsl_dataset.manifest import (FORMAT, JOURNAL, MANIFEST, _apply, _check_relpath, _file_ok, _journal_header,
                                  _journal_line, _load, _manifest_bytes)

__all__ = ["LOCK", "DatasetWriter"]

LOCK = ".bsl-lock"
"""The writer's lock file in a dataset folder (not listed in the manifest)."""
_RESERVED = ("format", "files", "frames", "complete")


def _pid_alive(pid) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _lock_owner(fd: int) -> dict | None:
    """The owner record of an open lock file ({"pid", "host", "started_utc"}), None if empty or unreadable."""
    try:
        raw = os.pread(fd, 4096, 0)
        d = json.loads(raw.decode("utf-8")) if raw.strip() else None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return d if isinstance(d, dict) else None


def _locked_message(root: Path, lock: Path, owner: dict | None) -> str:
    if owner is None:
        who = "another process (its pid is not recorded yet)"
    else:
        pid, host = owner.get("pid"), owner.get("host")
        who = f"pid {pid}" + (f" on {host}" if host and host != socket.gethostname() else "")
        if host in (None, socket.gethostname()) and not _pid_alive(pid):
            who += " (exited; a process it started still holds the lock open)"
        if owner.get("started_utc"):
            who += f", since {owner['started_utc']}"
    return (f"{root} is being written by another run: lock {lock} is held by {who}; "
            "wait for it to finish or choose another --out")



def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _datasync(fd: int) -> None:
    (getattr(os, "fdatasync", None) or os.fsync)(fd)


class DatasetWriter:
    """Write a dataset folder frame by frame, resuming an interrupted run.

    The constructor takes the folder's lock (``root/.bsl-lock``: an
    ``flock`` held until :meth:`close`, holding the owner's pid; the kernel
    drops it when the owner dies, so a killed run's lock is taken over), removes
    the temporary files of interrupted writes, inspects ``root`` and decides
    the mode:

    * ``root`` absent, or an empty folder -> fresh dataset;
    * ``root/manifest.json`` with the same header -> resume (``frame_done``
      tells which frames are already intact);
    * a manifest with a different header but no frame written (a run that
      failed in its first frame) -> its files are removed, fresh dataset
      (``replaced``);
    * a manifest with a different header and frames, or a non-empty folder
      without a manifest -> ``DatasetError``;
    * the lock held by a live run -> :class:`DatasetLockedError` (naming the
      lock and the owner's pid).

    Each frame is recorded by one fsync'd line of ``root/.manifest.journal``
    (its cost does not grow with the frames before it); the manifest is
    rewritten with the journal folded in on resume (a killed run's journal),
    by :meth:`finish` and by :meth:`close`.

    Use it as a context manager (or call :meth:`close`): a folder it created
    and never wrote to is removed again. A write that finds the disk full
    raises :class:`bsl_base.atomic.DiskFullError` naming the folder and frame;
    the frames already recorded stay intact, and a rerun resumes.

    Parameters
    ----------
    root : str or os.PathLike
        Dataset folder.
    header : dict
        JSON-serialisable description of the run, e.g.
        ``{"scene": {...}, "seed": 0, "versions": {...}}``; must not use the
        keys "format", "files", "frames", "complete". Compared after a JSON
        round trip (tuples equal lists).
    """

    def __init__(self, root, header: dict) -> None:
        self.root = Path(root)
        if not isinstance(header, dict):
            raise DatasetError(f"dataset header must be a dict, got {type(header).__name__}")
        clash = [k for k in _RESERVED if k in header]
        if clash:
            raise DatasetError(f"dataset header must not define the reserved key(s) {clash}")
        try:
            self.header = {"format": FORMAT, **json.loads(json.dumps(header, allow_nan=False))}
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"dataset header is not JSON-serialisable: {exc}") from None
        self.files: dict[str, str] = {}
        self.frames: dict[str, list[str]] = {}
        self.complete = False
        self.resumed = False
        self._owners: dict[str, str] = {}  # frame file -> its frame's key
        self._manifest_sha: str | None = None  # of manifest.json as this writer last wrote or read it
        self._journal_fd: int | None = None
        self._unfolded = 0  # journal entries not yet folded into manifest.json

        self.replaced = False
        self.took_over_from: int | None = None
        self._lock_fd: int | None = None
        self._created_root = False
        self._closed = False

        if self.root.exists() and not self.root.is_dir():
            raise DatasetError(f"dataset output {self.root} exists and is not a folder")
        self._acquire_lock()
        try:
            self._inspect()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ lock
    def _acquire_lock(self) -> None:
        self._created_root = not self.root.exists()
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            if disk_full(exc):
                raise disk_full_error(exc, self.root.parent) from None
            raise DatasetError(f"cannot create the dataset folder {self.root}: {exc.strerror or exc}") from None
        path = self.root / LOCK
        while True:
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666 & ~current_umask())
            except OSError as exc:
                self._remove_created_root()
                raise DatasetError(f"cannot create the lock {path}: {exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = _lock_owner(fd)
                os.close(fd)
                raise DatasetLockedError(_locked_message(self.root, path, owner)) from None
            except OSError:  # a file system without flock (some network mounts): go on unlocked
                os.close(fd)
                fd = None
                try:
                    os.unlink(path)
                except OSError:
                    pass
                break
            try:  # the lock file may have been removed (and re-created) by its releasing owner meanwhile
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        if fd is not None:
            prev = _lock_owner(fd)
            if prev is not None and prev.get("pid") != os.getpid():
                self.took_over_from = prev.get("pid")  # a killed run's lock: nobody holds it any more
            info = {"pid": os.getpid(), "host": socket.gethostname(),
                    "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(info, allow_nan=False) + "\n").encode(), 0)
        self._lock_fd = fd

    def _remove_created_root(self) -> None:
        if getattr(self, "_created_root", False):
            try:
                self.root.rmdir()  # only if still empty
            except OSError:
                pass

    def close(self) -> None:
        """Fold the journal into the manifest (when it can: a full disk leaves the journal, which
        readers and the next run apply), release the lock (removing the lock file); a folder this
        writer created and never wrote to is removed. Idempotent; also on ``with`` exit."""
        if not getattr(self, "_closed", True) and getattr(self, "_unfolded", 0):
            try:
                self._save()
            except (OSError, BslError):
                pass
        self._closed = True
        self._close_journal()
        fd, self._lock_fd = getattr(self, "_lock_fd", None), None
        if fd is not None:
            try:  # unlink while still holding it: a waiting opener re-checks the inode
                os.unlink(self.root / LOCK)
            except OSError:
                pass
            os.close(fd)
        self._remove_created_root()

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ what is there
    def _inspect(self) -> None:
        for tmp in self.root.rglob(".*.tmp"):  # an interrupted atomic write (kill -9) leaves these
            if tmp.is_file():
                tmp.unlink()
        if (self.root / MANIFEST).exists():
            m, sha, entries, journal = _load(self.root)
            old_header = {k: v for k, v in m.items() if k not in ("files", "frames", "complete")}
            if m["format"] != FORMAT and m["frames"]:
                raise DatasetError(f"{self.root} holds a {m['format']} dataset (PNG DN stored unshifted, written "
                                   f"by an older bsl-workbench); it cannot be resumed as {FORMAT}: choose another "
                                   "--out or delete it (it can still be read)")
            if old_header != self.header and m["frames"]:
                n = len(m["frames"])
                raise DatasetError(f"{self.root} holds a dataset of a different scene or seed ({n} frame(s) "
                                   "written); choose another --out or delete it")
            if old_header != self.header:  # no frame was ever completed (a failed first frame): replace it
                for rel in m["files"]:
                    p = self.root / _check_relpath(rel)
                    if p.is_file():
                        p.unlink()
                (self.root / MANIFEST).unlink()
                self._remove_journal()
                self.replaced = True
                return
            self.files = dict(m["files"])
            self.frames = {k: list(v) for k, v in m["frames"].items()}
            self._owners = {r: k for k, rs in self.frames.items() for r in rs}
            self.complete = bool(m.get("complete", False))
            self._manifest_sha = sha
            self.resumed = True
            if entries:  # a killed run's journal: fold it in (the manifest as it would have been)
                self._save()
            elif journal:  # cut short before its first entry, or already folded in
                self._remove_journal()
        elif any(p.name != LOCK for p in self.root.iterdir()):
            raise DatasetError(f"{self.root} is not empty and holds no {MANIFEST}; "
                               "choose another --out or delete it")

    @staticmethod
    def frame_key(index: int) -> str:
        """Manifest key of frame ``index``: six-digit zero-padded, e.g. "000042"."""
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise DatasetError(f"frame index must be an integer >= 0, got {index!r}")
        return f"{int(index):06d}"

    def manifest(self) -> dict:
        """The manifest as it would be written now (a deep copy)."""
        return copy.deepcopy({**self.header, "files": self.files, "frames": self.frames,
                              "complete": self.complete})

    def file_done(self, relpath: str) -> bool:
        """True if ``relpath`` is recorded and exists on disk with its recorded sha256."""
        return _file_ok(self.root, relpath, self.files.get(relpath))

    def frame_done(self, index: int) -> bool:
        """True if frame ``index`` is in the manifest and all its files are intact."""
        rels = self.frames.get(self.frame_key(index))
        return rels is not None and all(self.file_done(r) for r in rels)

    def _write_files(self, files: dict, owner: str | None) -> list[tuple[str, str]]:
        """Write ``files`` atomically; their (relpath, sha256) pairs, to be recorded by :meth:`_record`."""
        if not isinstance(files, dict) or not files:
            raise DatasetError("nothing to write: files must be a non-empty dict {relpath: bytes}")
        rels = [_check_relpath(r) for r in files]
        for rel in rels:
            if self._owners.get(rel, owner) != owner:
                raise DatasetError(f"dataset file {rel} already belongs to frame {self._owners[rel]}")
        for rel, data in zip(rels, files.values()):
            if not isinstance(data, (bytes, bytearray, memoryview)):
                raise DatasetError(f"dataset file {rel}: expected bytes, got {type(data).__name__}")
        if self._closed:
            raise DatasetError(f"the dataset writer of {self.root} is closed")
        pairs = []
        try:
            if not (self.root / MANIFEST).exists():  # every file on disk belongs to a manifest's folder
                self._save()
            for rel, data in zip(rels, files.values()):
                path = self.root / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(path, bytes(data))
                pairs.append((rel, hashlib.sha256(data).hexdigest()))
        except OSError as exc:
            if not disk_full(exc):
                raise
            raise self._full(exc, owner) from None
        return pairs

    def _full(self, exc: OSError, owner: str | None) -> DiskFullError:
        what = f"frame {owner}" if owner is not None else "the dataset's static files"
        done = sum(1 for k in self.frames if k != owner)
        return DiskFullError(exc.errno, f"{self.root}: {what} not written: no space left on the device "
                             f"({os.strerror(exc.errno)}); the {done} frame(s) already written are kept: "
                             "free space and run the same command again to resume")

    # ------------------------------------------------------------------ journal
    def _record(self, entry: tuple, owner: str | None) -> None:
        """Append ``entry`` (files already on disk) to the journal, fsync'd, then apply it in memory.
        A failed append is cut back off the journal: the entry is not recorded."""
        kind, key, pairs = entry
        line = _journal_line({"frame": key, "files": [list(p) for p in pairs]} if kind == "frame"
                             else {"static": [list(p) for p in pairs]})
        try:
            fd = self._open_journal()
            size = os.fstat(fd).st_size
            try:
                _write_all(fd, line)
                _datasync(fd)
            except BaseException:
                try:
                    os.ftruncate(fd, size)
                except OSError:
                    pass
                raise
        except OSError as exc:
            if not disk_full(exc):
                raise
            raise self._full(exc, owner) from None
        _apply(self.files, self.frames, entry, self._owners)
        self.complete = False
        self._unfolded += 1

    def _open_journal(self) -> int:
        if self._journal_fd is not None:
            return self._journal_fd
        if self._manifest_sha is None or not (self.root / MANIFEST).exists():
            self._save()
        path = self.root / JOURNAL
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND | os.O_CLOEXEC,
                     0o666 & ~current_umask())
        try:
            _write_all(fd, _journal_header(self._manifest_sha))
            _datasync(fd)
            fsync_dir(self.root)
        except BaseException:
            os.close(fd)
            try:
                os.unlink(path)
            except OSError:
                pass
            raise
        self._journal_fd = fd
        return fd

    def _close_journal(self) -> None:
        fd, self._journal_fd = getattr(self, "_journal_fd", None), None
        if fd is not None:
            os.close(fd)

    def _remove_journal(self) -> None:
        self._close_journal()
        try:
            os.unlink(self.root / JOURNAL)
        except FileNotFoundError:
            pass
        self._unfolded = 0

    def _save(self) -> None:
        """Write the manifest (atomically) as the journal has it so far, then remove the journal."""
        self._created_root = False  # it holds a dataset now
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            data = _manifest_bytes(self.manifest())
            atomic_write_bytes(self.root / MANIFEST, data)
            self._manifest_sha = hashlib.sha256(data).hexdigest()
            self._remove_journal()  # a crash before this: the journal names the old manifest, ignored
        except OSError as exc:
            if not disk_full(exc):
                raise
            raise DiskFullError(exc.errno, f"{self.root / MANIFEST} not updated: no space left on the device "
                                f"({os.strerror(exc.errno)}); free space and run the same command again "
                                "to resume") from None

    def write_frame(self, index: int, files: dict) -> None:
        """Write one frame's files atomically, then record them (one journal line: constant cost).

        Parameters
        ----------
        index : int
            Frame index (>= 0).
        files : dict of str -> bytes
            Relative POSIX path (e.g. "left/000000.png"; subfolders are
            created) -> file contents. Replaces the frame's previous file list.
        """
        key = self.frame_key(index)
        pairs = self._write_files(files, owner=key)
        self._record(("frame", key, pairs), key)

    def write_static(self, files: dict) -> None:
        """Write per-dataset files (ground truth, scene.yaml, ...), recorded in "files" only.

        Parameters
        ----------
        files : dict of str -> bytes
            Relative POSIX path -> file contents.
        """
        pairs = self._write_files(files, owner=None)
        self._record(("static", None, pairs), None)

    def finish(self) -> None:
        """Mark the dataset complete: rewrites the manifest with ``complete=True``, the journal folded in
        (and removed)."""
        self.complete = True
        self._save()
