"""Scans (one triangulated laser stripe) and PLY point-cloud files.

A :class:`Scan` is what one stereo frame yields: the triangulated points in
the left camera frame ``L`` (= the scan frame ``S``), the pixel pairs they came
from and the ray gaps. :func:`merge_scans` stacks scans of a static rig (all
in the same ``L``); moving rigs are registered by the mapping stage.

PLY files are written as ``binary_little_endian 1.0`` with one ``vertex``
element: ``x, y, z`` (double, metres), optional ``red, green, blue`` (uchar)
and optional named scalar properties. The header's comments name the units,
the frame of the points (``comment frame: L ...``) and, for one scan, its
capture time (``comment time_s: ...``); :func:`read_ply` returns them as
``PlyData.comments`` / ``.frame`` / ``.time_s``. Writes are atomic (temporary
file in the target folder, then ``os.replace``), so an interrupted write
leaves either the old file or none, never half of one.

Reading uses trimesh's PLY parser (:func:`trimesh.exchange.ply.load_ply`:
binary either endian, ASCII, any element after ``vertex``). The writer is
ours: trimesh writes a point cloud as float32 with an alpha channel and
neither per-point scalar properties nor comments
(tests/recon/test_scan_ply.py shows each).
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bsl_base.atomic import atomic_write_bytes

from recon.camera import as_array_last

# numpy dtypes -> PLY scalar types.
_NUMPY_TO_PLY = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
                 "f4": "float", "f8": "double"}
_RESERVED = {"x", "y", "z", "red", "green", "blue"}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True, eq=False)
class Scan:
    """One frame's triangulated stripe.

    Attributes
    ----------
    points_L : numpy.ndarray, shape (N, 3)
        Points in the left camera frame, m.
    timestamp_s : float
        Capture time, s.
    uv_L, uv_R : numpy.ndarray, shape (N, 2)
        The matched left and right pixels of each point.
    gap_m : numpy.ndarray, shape (N,)
        Closest-approach distance of the two water rays, m.
    frame : int
        Frame number in the sequence.

    Raises
    ------
    ValueError
        If the array shapes disagree or the timestamp is not finite.
    """

    points_L: np.ndarray
    timestamp_s: float
    uv_L: np.ndarray
    uv_R: np.ndarray
    gap_m: np.ndarray
    frame: int

    def __post_init__(self):
        P = _array(self.points_L, (3,), "Scan.points_L")
        n = P.shape[0]
        fields = {"uv_L": (2,), "uv_R": (2,), "gap_m": ()}
        for name, tail in fields.items():
            a = _array(getattr(self, name), tail, f"Scan.{name}")
            if a.shape[0] != n:
                raise ValueError(f"Scan.{name}: expected {n} rows (one per point), got {a.shape[0]}")
            object.__setattr__(self, name, a)
        object.__setattr__(self, "points_L", P)
        t = float(self.timestamp_s)
        if not np.isfinite(t):
            raise ValueError(f"Scan.timestamp_s: expected a finite time in s, got {self.timestamp_s!r}")
        object.__setattr__(self, "timestamp_s", t)
        if isinstance(self.frame, bool) or not isinstance(self.frame, (int, np.integer)):
            raise ValueError(f"Scan.frame: expected an integer frame number, got {self.frame!r}")
        object.__setattr__(self, "frame", int(self.frame))

    def __len__(self) -> int:
        return int(self.points_L.shape[0])


def _array(x, tail: tuple[int, ...], name: str) -> np.ndarray:
    a = np.array(x, dtype=np.float64)
    if a.ndim != 1 + len(tail) or a.shape[1:] != tail:
        want = "(N, " + ", ".join(map(str, tail)) + ")" if tail else "(N,)"
        raise ValueError(f"{name}: expected shape {want}, got {a.shape}")
    a.flags.writeable = False
    return a


def merge_scans(scans, T_W_L=None) -> np.ndarray:
    """Points of all scans stacked, (N, 3); rows with NaN are left out.

    Without ``T_W_L``: in L, as they are (right for a static rig only: a moving
    rig's scans are each in their own L). With ``T_W_L`` (one (4, 4) pose per
    scan, or a mapping frame -> pose): each scan mapped into the world,
    ``p_W = T_W_L @ p_L``."""
    return merge_scans_with_frames(scans, T_W_L)[0]


def merge_scans_with_frames(scans, T_W_L=None) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`merge_scans` points (N, 3), the frame number of each point (N,) float)."""
    scans = list(scans)
    if not scans:
        return np.zeros((0, 3)), np.zeros(0)
    if T_W_L is not None:
        poses = [T_W_L[s.frame] for s in scans] if isinstance(T_W_L, dict) else list(T_W_L)
        if len(poses) != len(scans):
            raise ValueError(f"merge_scans: {len(poses)} poses for {len(scans)} scans")
        parts = []
        for s, T in zip(scans, poses):
            T = np.asarray(T, float)
            if T.shape != (4, 4) or not np.isfinite(T).all():
                raise ValueError(f"merge_scans: the pose of frame {s.frame} is not a finite (4, 4) transform")
            parts.append(s.points_L @ T[:3, :3].T + T[:3, 3])
    else:
        parts = [s.points_L for s in scans]
    P = np.concatenate(parts)
    F = np.concatenate([np.full(len(s.points_L), s.frame, float) for s in scans])
    keep = np.isfinite(P).all(axis=1)
    return P[keep], F[keep]


# ------------------------------------------------------------------ PLY
FRAMES = {"L": "left camera; OpenCV axes x right, y down, z forward", "W": "world"}
"""Frame names written into PLY comments, with what they mean (DESIGN.md frames)."""


@dataclass(frozen=True, eq=False)
class PlyData:
    """Vertices read from a PLY file: points (N, 3) float64, colors (N, 3) uint8 or None, scalars by name,
    the header's comments (in order), and the frame / capture time those comments name (None if absent)."""

    points: np.ndarray
    colors: np.ndarray | None
    scalars: dict[str, np.ndarray]
    comments: tuple[str, ...] = field(default=())
    frame: str | None = None
    time_s: float | None = None


def _colors(colors, n: int) -> np.ndarray:
    c = np.asarray(colors)
    if c.shape != (n, 3):
        raise ValueError(f"write_ply: colors: expected shape ({n}, 3), got {c.shape}")
    if np.issubdtype(c.dtype, np.floating):
        if not (np.isfinite(c).all() and c.min(initial=0.0) >= 0.0 and c.max(initial=0.0) <= 1.0):
            raise ValueError("write_ply: float colors must lie in [0, 1] (or pass uint8 0-255)")
        return np.round(c * 255.0).astype(np.uint8)
    if np.issubdtype(c.dtype, np.integer) or c.dtype == bool:
        if c.size and (c.min() < 0 or c.max() > 255):
            raise ValueError("write_ply: integer colors must lie in 0-255")
        return c.astype(np.uint8)
    raise ValueError(f"write_ply: colors: expected numbers, got dtype {c.dtype}")


def _scalar(name: str, values, n: int) -> np.ndarray:
    if not isinstance(name, str) or not _NAME.match(name) or name in _RESERVED:
        raise ValueError(f"write_ply: scalar name {name!r}: expected an identifier other than {sorted(_RESERVED)}")
    a = np.asarray(values)
    if a.shape != (n,):
        raise ValueError(f"write_ply: scalar {name!r}: expected shape ({n},), got {a.shape}")
    if a.dtype == bool:
        a = a.astype(np.uint8)
    elif np.issubdtype(a.dtype, np.integer) and a.dtype.itemsize > 4:
        info = np.iinfo(np.int32)
        if a.size and (a.min() < info.min or a.max() > info.max):
            raise ValueError(f"write_ply: scalar {name!r}: 64-bit integers outside the int32 range (PLY has no int64)")
        a = a.astype(np.int32)
    elif not (np.issubdtype(a.dtype, np.integer) or a.dtype in (np.float32, np.float64)):
        a = a.astype(np.float64)
    return a.astype(a.dtype.newbyteorder("<"))


def write_ply(path, points, colors=None, scalars: dict | None = None, *, frame: str | None = None,
              time_s: float | None = None, comments=()) -> Path:
    """Write points as a binary little-endian PLY file, atomically.

    Parameters
    ----------
    path : str or Path
        Output file; its folder must exist.
    points : array_like, shape (N, 3)
        Points, metres; stored as double (NaN rows are written as they are).
    colors : array_like, shape (N, 3), optional
        uint8 0-255, or floats in [0, 1] (scaled and rounded).
    scalars : dict of str -> array_like (N,), optional
        Extra per-point properties, e.g. ``{"gap_m": ..., "frame": ...}``;
        float32/float64 and integers up to 32 bits keep their type, bool is
        stored as uchar, int64 as int (if in range).
    frame : str, optional
        The points' frame, written as ``comment frame: <frame> (<meaning>)``
        (meanings in :data:`FRAMES`; another name is written as it is).
    time_s : float, optional
        Capture time of a single scan, s: ``comment time_s: <repr>`` (exact round trip).
    comments : iterable of str
        Further one-line comments.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        For malformed input (nothing is written).
    """
    path = Path(path)
    P = as_array_last(points, 3, "write_ply: points")
    if P.ndim != 2:
        raise ValueError(f"write_ply: points: expected shape (N, 3), got {P.shape}")
    n = P.shape[0]
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    columns = {"x": P[:, 0], "y": P[:, 1], "z": P[:, 2]}
    if colors is not None:
        c = _colors(colors, n)
        for i, ch in enumerate(("red", "green", "blue")):
            fields.append((ch, "u1"))
            columns[ch] = c[:, i]
    for name, values in (scalars or {}).items():
        a = _scalar(name, values, n)
        fields.append((name, a.dtype.str))
        columns[name] = a
    rec = np.empty(n, dtype=np.dtype(fields))
    for name, col in columns.items():
        rec[name] = col
    notes = ["bsl-workbench point cloud", "units: m (x, y, z)"]
    if frame is not None:
        if not isinstance(frame, str) or not _NAME.match(frame):
            raise ValueError(f"write_ply: frame {frame!r}: expected a frame name such as 'L' or 'W'")
        notes.append(f"frame: {frame}" + (f" ({FRAMES[frame]})" if frame in FRAMES else ""))
    if time_s is not None:
        t = float(time_s)
        if not np.isfinite(t):
            raise ValueError(f"write_ply: time_s: expected a finite time in s, got {time_s!r}")
        notes.append(f"time_s: {t!r}")
    for c in comments:
        if not isinstance(c, str) or "\n" in c or "\r" in c or not c.isascii():
            raise ValueError(f"write_ply: comment {c!r}: expected one line of ASCII text")
        notes.append(c)
    header = ["ply", "format binary_little_endian 1.0"] + [f"comment {c}" for c in notes] + [f"element vertex {n}"]
    header += [f"property {_NUMPY_TO_PLY[np.dtype(dt).str[1:]]} {name}" for name, dt in fields]
    header.append("end_header")
    data = ("\n".join(header) + "\n").encode("ascii") + rec.tobytes()

    if not path.parent.is_dir():
        raise ValueError(f"write_ply: folder {str(path.parent)!r} does not exist")
    atomic_write_bytes(path, data)
    return path


def _header_comments(raw: bytes) -> tuple[str, ...]:
    end = raw.find(b"end_header")
    lines = raw[:end].decode("ascii", errors="replace").splitlines()
    return tuple(ln.split(None, 1)[1] if len(ln.split(None, 1)) > 1 else "" for ln in lines
                 if ln.split()[:1] == ["comment"])


def read_ply(path) -> PlyData:
    """Read the vertices of a PLY file (binary little/big endian or ASCII) with trimesh's parser.

    ``x, y, z`` become ``points`` (float64), ``red, green, blue`` become
    ``colors`` (uint8) when all three are present, every other vertex property
    goes to ``scalars`` with its stored type (native byte order). Other
    elements (e.g. faces) are ignored. The header's comments are returned, and
    the ``frame:`` / ``time_s:`` ones parsed.

    Raises
    ------
    ValueError
        Naming the file and what is wrong with it.
    """
    from trimesh.exchange.ply import load_ply

    path = Path(path)
    with open(path, "rb") as f:
        raw = f.read()
    if not raw.startswith(b"ply") or raw.find(b"end_header") < 0:
        raise ValueError(f"{path}: not a PLY file (missing 'ply' magic or 'end_header')")
    try:
        loaded = load_ply(io.BytesIO(raw))
        vertex = loaded["metadata"]["_ply_raw"].get("vertex")
    except Exception as e:  # trimesh raises several types for malformed files
        raise ValueError(f"{path}: unreadable PLY file (truncated or malformed: {type(e).__name__}: {e})") from None
    if vertex is None or not {"x", "y", "z"} <= set(vertex["properties"]):
        raise ValueError(f"{path}: no vertex element with x, y, z")
    props = vertex["properties"]
    if any("$LIST" in str(dt) for dt in props.values()):
        raise ValueError(f"{path}: vertex element with list properties is not supported")
    count = int(vertex["length"])
    data = vertex.get("data")
    if data is None and count == 0:  # trimesh's ASCII parser gives no data for 0 vertices: an empty cloud
        data = {name: np.zeros(0, np.dtype(dt)) for name, dt in props.items()}
    elif data is None:
        raise ValueError(f"{path}: not a PLY point cloud (no vertex data)")

    def column(name):
        a = np.asarray(data[name]).reshape(-1)
        if a.shape[0] != count:
            raise ValueError(f"{path}: file is truncated ({count} vertices declared, {a.shape[0]} read)")
        return a.astype(np.dtype(props[name]).newbyteorder("="))

    points = np.stack([column(c).astype(np.float64) for c in ("x", "y", "z")], axis=1).reshape(count, 3)
    colors = None
    if {"red", "green", "blue"} <= set(props):
        colors = np.stack([column(c).astype(np.uint8) for c in ("red", "green", "blue")], axis=1)
    scalars = {p: column(p) for p in props if p not in _RESERVED}
    comments = _header_comments(raw)
    frame = time_s = None
    for c in comments:
        if c.startswith("frame:") and c.split()[1:]:
            frame = c.split()[1]
        elif c.startswith("time_s:"):
            try:
                time_s = float(c.split(None, 1)[1])
            except (IndexError, ValueError):
                raise ValueError(f"{path}: comment {c!r}: expected 'time_s: <seconds>'") from None
    return PlyData(points, colors, scalars, comments, frame, time_s)


__all__ = ["FRAMES", "Scan", "PlyData", "merge_scans", "merge_scans_with_frames", "write_ply", "read_ply"]
