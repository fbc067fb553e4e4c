"""Dataset I/O: atomic writes, image encoders, manifest with sha256, resume.

Layout::

    root/manifest.json   {"format": "bsl-dataset/2", **header,
                          "files": {relpath: sha256}, "frames": {"000000": [relpath, ...]},
                          "complete": bool}
    root/<relpath>       every file listed in "files" (frame files and static files)
    root/.manifest.journal
                         only while a run is going or after one was killed: what was
                         recorded since manifest.json was last written (see below)

Every file is written atomically. A frame is recorded, once its files are
on disk, by appending one fsync'd JSON line to ``.manifest.journal``
(constant cost per frame, whatever the number of frames before it); the
manifest itself is rewritten only when the run finishes, when the writer is
closed, and when a run resumes (the journal is then folded into it and
removed). :func:`read_manifest` (and so ``bsl verify`` and
:func:`open_dataset`) reads the manifest with the journal applied, so a
dataset looks the same to readers at every moment as if the manifest were
rewritten after each frame. An interrupted frame (files written, its line not,
or half a line: kill -9, power loss) is simply redone on resume.

The journal: the first line ``{"journal": "bsl-dataset-journal/1",
"manifest_sha256": ...}`` names the manifest it continues (a journal whose
manifest was replaced, i.e. already folded in, is ignored); each further line
is ``{"frame": "000042", "files": [[relpath, sha256], ...]}`` or
``{"static": [[relpath, sha256], ...]}``. A last line without its newline or
unreadable (a write cut short) is ignored.

Format versions: ``bsl-dataset/2`` stores the PNGs MSB-aligned (``DN << (16 -
bit_depth)`` with ``sBIT`` = bit_depth, :func:`encode_png16`); ``bsl-dataset/1``
(before issue 23) stored the DN unshifted under the same ``sBIT``. Both are read
(:func:`png_msb_aligned` tells which layout a manifest's PNGs have); a
``bsl-dataset/1`` folder is not resumed by this writer. docs/dataset.md
describes every file.
"""

from __future__ import annotations

import copy
import fcntl
import hashlib
import io
import json
import math
import os
import socket
import struct
import tempfile
import time
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import cv2
import numpy as np
import OpenEXR

from bsl_base.atomic import DiskFullError, atomic_write_bytes, current_umask, disk_full, disk_full_error, fsync_dir
from bsl_base.errors import BslError

__all__ = [
    "FORMAT",
    "DatasetError",
    "DatasetLockedError",
    "DatasetWriter",
    "EXR_RADIANCE_UNITS",
    "decode_png16",
    "encode_exr",
    "encode_npz",
    "encode_png16",
    "exr_attributes",
    "png_msb_aligned",
    "png_significant_bits",
    "read_exr",
    "read_exr_attributes",
    "read_manifest",
    "sha256_file",
    "verify_dataset",
    "verify_report",
]

FORMAT = "bsl-dataset/2"
"""The manifest format this writer writes: PNG samples MSB-aligned (``DN << (16 - sBIT)``)."""
LEGACY_FORMATS = ("bsl-dataset/1",)
"""Older manifest formats still read: ``bsl-dataset/1`` stored the PNGs' DN unshifted (under ``sBIT``)."""
MANIFEST = "manifest.json"
JOURNAL = ".manifest.journal"
"""What was recorded since the manifest was last written (one JSON line per frame); not listed in it."""
JOURNAL_FORMAT = "bsl-dataset-journal/1"
LOCK = ".bsl-lock"
"""The writer's lock file in a dataset folder (not listed in the manifest)."""
_RESERVED = ("format", "files", "frames", "complete")


class DatasetError(BslError):
    """A dataset folder or file cannot be read or written as asked."""


class DatasetLockedError(DatasetError):
    """Another live run is writing the dataset folder."""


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


# ---------------------------------------------------------------------- low level
def sha256_file(path) -> str:
    """Hex sha256 of the file at ``path``."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _read_bytes(path, what: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{what} {path} does not exist") from None
    except OSError as exc:
        raise DatasetError(f"cannot read {what} {path}: {exc.strerror or exc}") from None


# ---------------------------------------------------------------------- encoders
def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png16(dn: np.ndarray, bit_depth: int | None = None) -> bytes:
    """Encode a single-channel image of digital numbers as a 16-bit PNG.

    The PNG specification's layout (section 12.5, "sample depth rescaling"): the
    ``bit_depth`` significant bits are the sample's *top* bits and ``sBIT`` says how
    many there are. So the file holds ``dn << (16 - bit_depth)`` (MSB-aligned, as a
    camera's Mono12-in-16 pixel format), viewers show the full range, and a reader
    that honours ``sBIT`` (pypng ``asDirect()``, :func:`decode_png16`) gets the DN back;
    a raw 16-bit read (OpenCV ``IMREAD_UNCHANGED``) gets ``dn << (16 - bit_depth)``.

    Parameters
    ----------
    dn : numpy.ndarray, shape (H, W), uint16
        Digital numbers.
    bit_depth : int, optional
        The sensor's ADC bits (1..16): the samples are shifted left by
        ``16 - bit_depth`` and ``bit_depth`` is written as the ``sBIT`` chunk.
        Every DN must be below ``2**bit_depth``. Without it the DN are stored as
        they are, with no ``sBIT`` (all 16 bits significant).

    Returns
    -------
    bytes
        PNG file contents (lossless, deterministic).
    """
    if not isinstance(dn, np.ndarray) or dn.dtype != np.uint16 or dn.ndim != 2:
        raise ValueError(f"encode_png16 needs a uint16 (H, W) array, got {getattr(dn, 'dtype', type(dn))} "
                         f"shape {getattr(dn, 'shape', None)}")
    shift = 0
    if bit_depth is not None:
        if isinstance(bit_depth, bool) or not isinstance(bit_depth, (int, np.integer)) or not 1 <= bit_depth <= 16:
            raise ValueError(f"encode_png16: bit_depth: expected an integer 1..16, got {bit_depth!r}")
        if dn.size and int(dn.max()) >= 1 << int(bit_depth):
            raise ValueError(f"encode_png16: DN {int(dn.max())} does not fit in bit_depth {bit_depth}")
        shift = 16 - int(bit_depth)
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(dn << np.uint16(shift) if shift else dn))
    if not ok:
        raise DatasetError("OpenCV failed to encode a PNG")
    data = buf.tobytes()
    if bit_depth is None:
        return data
    # sBIT goes before IDAT (PNG spec 11.3.3.4); right after IHDR (8-byte signature + 25-byte IHDR chunk)
    ihdr_end = 8 + 8 + struct.unpack(">I", data[8:12])[0] + 4
    return data[:ihdr_end] + _png_chunk(b"sBIT", bytes([int(bit_depth)])) + data[ihdr_end:]


def png_significant_bits(data: bytes) -> int | None:
    """The ``sBIT`` of a greyscale PNG (its bytes): significant bits per sample, None without the chunk
    (or for a file that is not a PNG: the decoder says so)."""
    pos = 8
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    while pos + 8 <= len(data):
        length = struct.unpack(">I", data[pos:pos + 4])[0]
        kind = data[pos + 4:pos + 8]
        if kind == b"sBIT" and length >= 1 and pos + 9 <= len(data):
            return data[pos + 8]
        if kind in (b"IDAT", b"IEND"):  # sBIT comes before the image data
            return None
        pos += 12 + length
    return None


def decode_png16(path, msb_aligned: bool = True) -> np.ndarray:
    """Read a 16-bit single-channel PNG as digital numbers.

    Parameters
    ----------
    path : str or os.PathLike
        PNG file.
    msb_aligned : bool
        True (the layout :func:`encode_png16` writes, the PNG specification's):
        a file with ``sBIT`` = b < 16 holds ``DN << (16 - b)``; the DN are returned
        (shifted back). False: the samples are returned as stored, ``sBIT`` ignored
        (datasets of format ``bsl-dataset/1``, which stored 12-bit DN unshifted).

    Returns
    -------
    numpy.ndarray, shape (H, W), uint16
        DN (0 .. 2**b - 1).

    Raises
    ------
    DatasetError
        If the file is missing, not a decodable image, not 16-bit single channel,
        or (``msb_aligned``) has samples whose bits below its ``sBIT`` are set (an
        unshifted ``bsl-dataset/1`` file: read it with ``open_dataset``).
    """
    raw = _read_bytes(path, "image")
    img = cv2.imdecode(np.frombuffer(raw, dtype=np.uint8), cv2.IMREAD_UNCHANGED) if raw else None
    if img is None:
        raise DatasetError(f"image {path} is corrupt or not a PNG")
    if img.dtype != np.uint16 or img.ndim != 2:
        chans = 1 if img.ndim == 2 else img.shape[2]
        raise DatasetError(f"image {path} is {img.dtype} with {chans} channel(s); expected 16-bit single channel")
    bits = png_significant_bits(raw) if msb_aligned else None
    if bits is None or not 1 <= bits < 16:
        return img
    shift = np.uint16(16 - bits)
    if np.any(img & np.uint16((1 << int(shift)) - 1)):
        raise DatasetError(f"image {path}: its sBIT says {bits} significant bits but the low {int(shift)} bits are "
                           f"set: the DN are stored unshifted (a bsl-dataset/1 file); read it through open_dataset, "
                           f"or with decode_png16(path, msb_aligned=False)")
    return img >> shift


def encode_exr(radiance: np.ndarray, attributes: dict | None = None) -> bytes:
    """Encode a float image as a single-channel ("Y", FLOAT) OpenEXR file.

    Parameters
    ----------
    radiance : numpy.ndarray, shape (H, W), float32
        Values are stored as 32-bit floats, losslessly (ZIP compression);
        other float dtypes are cast to float32 first.
    attributes : dict of str -> str or float, optional
        Header attributes (e.g. :func:`exr_attributes`: ``units``, ``frame``, the
        standard ``expTime`` and ``aperture``); floats are stored as EXR float (32 bit).

    Returns
    -------
    bytes
        EXR file contents.
    """
    a = np.asarray(radiance)
    if a.ndim != 2 or not np.issubdtype(a.dtype, np.floating):
        raise ValueError(f"encode_exr needs a float (H, W) array, got {a.dtype} shape {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for key, value in (attributes or {}).items():
        if not isinstance(key, str) or not key.isidentifier() or key in header or key in _EXR_RESERVED:
            raise ValueError(f"encode_exr: attribute name {key!r}: expected an identifier other than the "
                             f"required EXR attributes")
        if isinstance(value, str):
            header[key] = value
        elif isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
                and math.isfinite(float(value)):
            header[key] = float(value)
        else:
            raise ValueError(f"encode_exr: attribute {key!r}: expected a string or a finite number, got {value!r}")
    with tempfile.TemporaryDirectory(prefix="bsl-exr-") as d:
        tmp = os.path.join(d, "image.exr")
        with OpenEXR.File(header, {"Y": a}) as f:
            f.write(tmp)
        return Path(tmp).read_bytes()


_EXR_RESERVED = {"channels", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio",
                 "screenWindowCenter", "screenWindowWidth", "tiles", "chunkCount", "name", "version"}
EXR_RADIANCE_UNITS = "W m^-2 sr^-1"
"""The ``units`` attribute of every radiance EXR the renderer writes."""


def exr_attributes(camera: str, exposure_s: float, f_number: float, wavelength_nm: float) -> dict:
    """Header attributes of a rendered radiance EXR: ``units`` (:data:`EXR_RADIANCE_UNITS`,
    radiance reaching the lens), ``frame`` (the camera: ``L`` or ``R``, OpenCV axes, pixel
    centres at integer coordinates), the standard ``expTime`` (s) and ``aperture`` (f-number)
    of the sensor, and ``wavelength_nm``."""
    return {"units": EXR_RADIANCE_UNITS,
            "frame": f"{camera} (camera frame, OpenCV axes x right, y down, z forward; pixel (0, 0) centre "
                     f"of the top-left pixel)",
            "expTime": float(exposure_s), "aperture": float(f_number), "wavelength_nm": float(wavelength_nm)}


def read_exr_attributes(path) -> dict:
    """The non-structural header attributes of an OpenEXR file (str / float values), e.g. ``units``."""
    path = Path(path)
    try:
        with OpenEXR.File(str(path), header_only=True) as f:
            h = dict(f.header())
    except Exception as exc:
        raise DatasetError(f"EXR file {path} is corrupt or unreadable: {exc}") from None
    return {k: v for k, v in h.items() if k not in _EXR_RESERVED and k not in ("compression", "type")}


def read_exr(path) -> np.ndarray:
    """Read the "Y" channel of a single-channel OpenEXR file.

    Returns
    -------
    numpy.ndarray, shape (H, W), float32

    Raises
    ------
    DatasetError
        If the file is missing, corrupt, or has no single "Y" channel.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"EXR file {path} does not exist")
    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            if "Y" not in channels:
                raise DatasetError(f"EXR file {path} has channels {sorted(channels)}; expected one named 'Y'")
            px = np.array(channels["Y"].pixels, dtype=np.float32, copy=True)
    except DatasetError:
        raise
    except Exception as exc:  # OpenEXR raises plain RuntimeError/IOError on bad files
        raise DatasetError(f"EXR file {path} is corrupt or unreadable: {str(exc).splitlines()[0] if str(exc) else exc!r}") from None
    if px.ndim != 2:
        raise DatasetError(f"EXR file {path} channel 'Y' has shape {px.shape}; expected (H, W)")
    return px


def encode_npz(**arrays) -> bytes:
    """Encode arrays as a compressed ``.npz`` (readable by ``numpy.load``).

    Unlike ``numpy.savez_compressed`` the zip entries carry a fixed
    timestamp, so the same arrays always give the same bytes.

    Parameters
    ----------
    **arrays : array_like
        Name -> array; stored in the order given. Object arrays are refused.

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(arr), allow_pickle=False)
    return buf.getvalue()


# ---------------------------------------------------------------------- manifest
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
    raw = _read_bytes(path, "dataset manifest")  # then continues an earlier manifest and is ignored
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
    from bsl_dataset.self_check import log_problems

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


def _check_relpath(rel) -> str:
    if not isinstance(rel, str) or not rel or "\\" in rel:
        raise DatasetError(f"dataset file name {rel!r} must be a non-empty relative POSIX path")
    p = PurePosixPath(rel)
    if p.is_absolute() or ".." in p.parts or str(p) in (".", MANIFEST):
        raise DatasetError(f"dataset file name {rel!r} must be relative, inside the dataset, and not {MANIFEST}")
    return str(p)


# ---------------------------------------------------------------------- writer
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


# ---------------------------------------------------------------------- reader (bsl_dataset/reader.py)
_READER = ("Dataset", "Frame", "open_dataset")
__all__ += list(_READER)


def __getattr__(name):  # lazily, as the reader imports the helpers above
    if name in _READER:
        from bsl_dataset import reader as dataset_reader

        return getattr(dataset_reader, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
