"""The manifest (``manifest.json``: format, header, sha256 of every file, frames) and its journal
(``.manifest.journal``: what a run recorded since the manifest was last written), read as one;
the format versions. docs/dataset.md ("Manifest and journal") describes both files.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path, PurePosixPath

from bsl_dataset.errors import DatasetError, read_bytes

__all__ = [
    "FORMAT",
    "JOURNAL",
    "JOURNAL_FORMAT",
    "LEGACY_FORMATS",
    "MANIFEST",
    "png_msb_aligned",
    "read_manifest",
    "sha256_file",
]

FORMAT = "bsl-dataset/2"
"""The manifest format this writer writes: PNG samples MSB-aligned (``DN << (16 - sBIT)``)."""
LEGACY_FORMATS = ("bsl-dataset/1",)
"""Older manifest formats still read: ``bsl-dataset/1`` stored the PNGs' DN unshifted (under ``sBIT``)."""
MANIFEST = "manifest.json"
JOURNAL = ".manifest.journal"
"""What was recorded since the manifest was last written (one JSON line per frame); not listed in it."""
JOURNAL_FORMAT = "bsl-dataset-journal/1"


def sha256_file(path) -> str:
    """Hex sha256 of the file at ``path``."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _manifest_bytes(manifest: dict) -> bytes:
    return (json.dumps(manifest, indent=1, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")


def _journal_line(entry: dict) -> bytes:
    return (json.dumps(entry, separators=(",", ":"), allow_nan=False) + "\n").encode("utf-8")


def _journal_header(manifest_sha256: str) -> bytes:
    return _journal_line({"journal": JOURNAL_FORMAT, "manifest_sha256": manifest_sha256})


def _pairs(value, path: Path, line: int) -> list:
    if not isinstance(value, list) or not all(isinstance(p, list) and len(p) == 2 and isinstance(p[1], str)
                                              for p in value):
        raise DatasetError(f"{path}: line {line} lists no [file, sha256] pairs")
    return [(_check_relpath(rel), sha) for rel, sha in value]


def _journal_entries(root: Path, raw: bytes | None, manifest_sha256: str) -> list | None:
    """The entries of ``root``'s journal (``raw``: its bytes) that continue the manifest whose sha256 is
    ``manifest_sha256``: a list of ``("frame", key, pairs)`` / ``("static", None, pairs)``; None when there
    is no journal, it was cut short before its first line, or it continues an earlier manifest (one it was
    folded into)."""
    if raw is None:
        return None
    path = root / JOURNAL
    lines = raw.split(b"\n")[:-1]  # what follows the last newline is a write cut short
    parsed = []
    for i, ln in enumerate(lines):
        try:
            parsed.append(json.loads(ln.decode("utf-8")))
        except (UnicodeDecodeError, json.JSONDecodeError):
            if i == len(lines) - 1:  # the last line, garbled by a crash (e.g. zeros after a power loss)
                break
            raise DatasetError(f"{path}: line {i + 1} is not JSON (the journal is corrupt); "
                               f"delete {path} and run the same command again to redo its frames") from None
    if not parsed:
        return None
    head = parsed[0]
    if not isinstance(head, dict) or head.get("journal") != JOURNAL_FORMAT \
            or not isinstance(head.get("manifest_sha256"), str):
        raise DatasetError(f"{path}: not a {JOURNAL_FORMAT} journal")
    if head["manifest_sha256"] != manifest_sha256:
        return None
    out = []
    for i, e in enumerate(parsed[1:], start=2):
        if isinstance(e, dict) and set(e) == {"frame", "files"} and isinstance(e["frame"], str) \
                and len(e["frame"]) == 6 and e["frame"].isdigit():
            out.append(("frame", e["frame"], _pairs(e["files"], path, i)))
        elif isinstance(e, dict) and set(e) == {"static"}:
            out.append(("static", None, _pairs(e["static"], path, i)))
        else:
            raise DatasetError(f"{path}: line {i} is not a frame or static entry")
    return out


def _apply(files: dict, frames: dict, entry: tuple, owners: dict | None = None) -> None:
    """Record one journal entry in the manifest's ``files`` / ``frames`` tables (``owners``: relpath ->
    frame key, kept up to date when given). A frame's entry replaces its previous file list."""
    kind, key, pairs = entry
    if kind == "frame":
        rels = [rel for rel, _ in pairs]
        for old in frames.get(key, []):
            if old not in rels:
                files.pop(old, None)
                if owners is not None:
                    owners.pop(old, None)
        frames[key] = rels
        if owners is not None:
            owners.update((rel, key) for rel in rels)
    files.update(pairs)


def _read_optional(path: Path) -> bytes | None:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise DatasetError(f"cannot read {path}: {exc.strerror or exc}") from None


def _load(root: Path) -> tuple[dict, str, list | None, bool]:
    """(manifest with the journal applied, sha256 of manifest.json, the journal's entries or None,
    whether a journal file exists)."""
    path = root / MANIFEST
    jraw = _read_optional(root / JOURNAL)  # the journal before the manifest: a journal folded in meanwhile
    raw = read_bytes(path, "dataset manifest")  # then continues an earlier manifest and is ignored
    try:
        m = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"dataset manifest {path} is not valid JSON: {exc}") from None
    if not isinstance(m, dict) or m.get("format") not in (FORMAT, *LEGACY_FORMATS):
        got = m.get("format") if isinstance(m, dict) else type(m).__name__
        raise DatasetError(f"dataset manifest {path} has format {got!r}; expected {FORMAT!r} "
                           f"(or the older {', '.join(map(repr, LEGACY_FORMATS))})")
    if not isinstance(m.get("files"), dict) or not isinstance(m.get("frames"), dict):
        raise DatasetError(f"dataset manifest {path} lacks 'files'/'frames' tables")
    sha = hashlib.sha256(raw).hexdigest()
    entries = _journal_entries(root, jraw, sha)
    for e in entries or ():
        _apply(m["files"], m["frames"], e)
        m["complete"] = False
    return m, sha, entries, jraw is not None


def read_manifest(root) -> dict:
    """Load and check ``root/manifest.json``, with what a run recorded since in ``root/.manifest.journal``.

    Returns
    -------
    dict
        The manifest ("format", header fields, "files", "frames", "complete"),
        as the manifest file will be once the run finishes or resumes.

    Raises
    ------
    DatasetError
        If it is missing, not JSON, or not a "bsl-dataset/2" (or "bsl-dataset/1") manifest, or the
        journal is corrupt.
    """
    return _load(Path(root))[0]


def png_msb_aligned(manifest: dict) -> bool:
    """True if the PNGs of the dataset with this manifest hold ``DN << (16 - sBIT)`` (format
    ``bsl-dataset/2``), False if they hold the DN unshifted (``bsl-dataset/1``)."""
    return manifest.get("format") not in LEGACY_FORMATS


def _file_ok(root: Path, relpath: str, sha: str | None) -> bool:
    p = root / relpath
    return sha is not None and p.is_file() and sha256_file(p) == sha


def _check_relpath(rel) -> str:
    if not isinstance(rel, str) or not rel or "\\" in rel:
        raise DatasetError(f"dataset file name {rel!r} must be a non-empty relative POSIX path")
    p = PurePosixPath(rel)
    if p.is_absolute() or ".." in p.parts or str(p) in (".", MANIFEST):
        raise DatasetError(f"dataset file name {rel!r} must be relative, inside the dataset, and not {MANIFEST}")
    return str(p)
