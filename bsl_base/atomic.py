"""Atomic file writes and output-folder replacement (a base utility every stage may use, like bsl_base.errors).

Files get the mode a plain ``open(path, "w")`` would give them (``0666``
less the umask: ``0644`` under the usual ``022``), not ``mkstemp``'s ``0600``.
A write that fails because the disk is full (``ENOSPC``, ``EDQUOT``) raises
:class:`DiskFullError`, one line naming the folder; no partial file is left.
"""
from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from pathlib import Path

from bsl_base.errors import BslError

__all__ = ["DiskFullError", "atomic_write_bytes", "current_umask", "disk_full", "fsync_dir", "replace_outputs"]

_FULL = (errno.ENOSPC, errno.EDQUOT)


class DiskFullError(BslError, OSError):
    """A write failed because the file system is full (also an ``OSError`` with ``errno`` set)."""

    def __str__(self) -> str:  # the message alone, without OSError's "[Errno 28]" prefix
        return self.strerror if self.strerror else super().__str__()


def disk_full(exc: BaseException) -> bool:
    """True if ``exc`` is an ``OSError`` meaning "no space left" (``ENOSPC`` or ``EDQUOT``)."""
    return isinstance(exc, OSError) and exc.errno in _FULL


def disk_full_error(exc: OSError, folder) -> DiskFullError:
    """The one-line :class:`DiskFullError` for a failed write into ``folder``."""
    return DiskFullError(exc.errno, f"no space left on the device of {folder} ({os.strerror(exc.errno)}); "
                                    "nothing partial was kept: free space and run the same command again")


def current_umask() -> int:
    """The process umask (read from ``/proc/self/status`` where possible, which does not change it)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # no way to read it without setting it
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically.

    The bytes go to a temporary file in the same folder, are fsynced, and the
    temporary file is ``os.replace``d onto ``path``; readers see either the
    old or the new file, never a partial one. The parent folder must exist.
    The file's mode is ``0666 & ~umask``.

    Raises
    ------
    DiskFullError
        If the file system is full (the temporary file is removed, ``path`` is untouched).
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        if disk_full(exc):
            raise disk_full_error(exc, path.parent) from None
        raise
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~current_umask())
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if disk_full(exc) and not isinstance(exc, DiskFullError):
            raise disk_full_error(exc, path.parent) from None
        raise
    fsync_dir(path.parent)  # make the rename durable


def fsync_dir(folder) -> None:
    """fsync a folder so a rename or a new file in it survives a power loss (a no-op where the
    file system does not support it)."""
    try:
        dfd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


@contextlib.contextmanager
def replace_outputs(out, names):
    """Stage a command's outputs and swap them in only when all are complete.

    Yields a staging folder inside ``out`` (``out/.staging-*``); the caller
    writes every output named in ``names`` (files or folders, relative to
    ``out``) there. When the block ends without an exception, each existing
    ``out/<name>`` is removed and replaced by the staged one, so no file of an
    earlier run (e.g. a stale ``scans/000007.ply``) stays beside the new
    outputs; anything else in ``out`` is left alone. On an exception the
    staging folder is removed and the earlier outputs are untouched; a full
    disk becomes a :class:`DiskFullError` naming ``out``.

    Parameters
    ----------
    out : str or os.PathLike
        The command's output folder (created if needed).
    names : sequence of str
        The entries of ``out`` the command owns, e.g. ``("scans", "merged.ply")``.
    """
    out = Path(out)
    names = [str(n) for n in names]
    for n in names:
        if not n or os.sep in n or n in (".", "..") or n.startswith(".staging-"):
            raise ValueError(f"replace_outputs: {n!r} must be a plain name inside {out}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(dir=out, prefix=".staging-"))
        os.chmod(stage, 0o777 & ~current_umask())
    except OSError as exc:
        if disk_full(exc):
            raise disk_full_error(exc, out) from None
        raise
    try:
        try:
            yield stage
        except OSError as exc:
            if disk_full(exc):  # named after the folder the user gave, not the staging folder
                raise disk_full_error(exc, out) from None
            raise
        trash = stage / ".old"
        trash.mkdir()
        for n in names:  # move the old outputs aside (renames: no space needed), then the new ones in
            if os.path.lexists(out / n):
                os.replace(out / n, trash / n)
        for n in names:
            if os.path.lexists(stage / n):
                os.replace(stage / n, out / n)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
