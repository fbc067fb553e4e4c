"""Checking a dataset folder: every file against the manifest's sha256, the frames' render
self-checks, completeness (``bsl verify``). docs/dataset.md describes the files.
"""
from __future__ import annotations

import fcntl
import json
import os
from dataclasses import dataclass
from pathlib import Path

from bsl_dataset.manifest import MANIFEST, _file_ok, read_manifest, sha256_file
from bsl_dataset.self_check import log_problems
from bsl_dataset.writer import LOCK, _lock_owner

__all__ = ["VerifyReport", "verify_dataset", "verify_report"]


def verify_dataset(root) -> list[str]:
    """Relpaths listed in the manifest that are missing or whose sha256 differs.

    Returns
    -------
    list of str
        Sorted relpaths; empty when the dataset is intact.
    """
    root = Path(root)
    m = read_manifest(root)
    listed = dict(m["files"])
    for rels in m["frames"].values():
        for rel in rels:
            listed.setdefault(rel, None)
    return sorted(rel for rel, sha in listed.items() if not _file_ok(root, rel, sha))


@dataclass(frozen=True)
class VerifyReport:
    """What :func:`verify_report` found: one line per problem (each names the file)."""

    root: Path
    problems: tuple
    n_files: int
    n_frames: int
    complete: bool

    @property
    def ok(self) -> bool:
        return not self.problems


def _live_writer(root: Path) -> str | None:
    """'pid N ...' of the live run holding ``root``'s lock, None if nobody holds it."""
    try:
        fd = os.open(root / LOCK, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        owner = _lock_owner(fd)
        return f"pid {owner.get('pid')}, lock {root / LOCK}" if owner else f"lock {root / LOCK}"
    except OSError:
        return None
    finally:
        os.close(fd)
    return None


def _self_check_problems(root: Path, manifest: dict) -> list[str]:
    """The lines of :func:`bsl_dataset.self_check.log_problems` for every frame log (``log/<frame>.json``)
    that is intact: frames whose image stripe disagrees with their ground truth."""
    lines = []
    for key in sorted(manifest["frames"]):
        rel = f"log/{key}.json"
        if rel in manifest["frames"][key] and _file_ok(root, rel, manifest["files"].get(rel)):
            try:
                log = json.loads((root / rel).read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                continue  # listed with a matching sha256: cannot happen short of a race
            lines += log_problems(log, str(root / rel))
    return lines


def verify_report(root) -> VerifyReport:
    """Check every file the manifest lists (frame and static files) against its sha256.

    Returns
    -------
    VerifyReport
        ``problems``: one line per missing file, per file whose sha256 differs
        (corrupt, truncated or edited), per frame file without a sha256, per frame
        and camera whose image stripe lies more than the threshold from its ground
        truth (the frame's ``log/<frame>.json``, :mod:`bsl_dataset.self_check`), and one
        if the dataset is not marked complete; sorted by file.

    Raises
    ------
    DatasetError
        If ``root/manifest.json`` is missing or unreadable.
    """
    root = Path(root)
    m = read_manifest(root)
    listed = dict(m["files"])
    owner = {}
    for key, rels in m["frames"].items():
        for rel in rels:
            listed.setdefault(rel, None)
            owner[rel] = key
    problems = []
    for rel in sorted(listed):
        sha, p = listed[rel], root / rel
        if sha is None:
            problems.append(f"{p}: listed by frame {owner[rel]} but has no sha256 in the manifest")
        elif not p.is_file():
            problems.append(f"{p}: missing (the manifest lists it)")
        elif sha256_file(p) != sha:
            problems.append(f"{p}: sha256 differs from the manifest (corrupt, truncated or edited)")
    problems += _self_check_problems(root, m)
    if not m.get("complete", False):
        writer = _live_writer(root)
        problems.append(f"{root / MANIFEST}: incomplete ({len(m['frames'])} frame(s) written); "
                        + (f"being written now ({writer})" if writer else "run the same `bsl render` again to finish it"))
    return VerifyReport(root, tuple(problems), len(listed), len(m["frames"]), bool(m.get("complete", False)))
