"""TUM trajectory files: one pose per line, ``t tx ty tz qx qy qz qw``.

The quaternion is Hamilton, scalar last (scipy's ``quat_xyzw`` order, what
``evo`` reads). A file holds ``T_A_B`` poses of one frame pair, named in its
header comment (e.g. ``# T_W_L``): B is the file's body frame. The one
conversion between 4x4 transforms and TUM rows lives here.

Clock: the files we write put ``t`` in seconds since the Unix epoch, the
camera clock's time 0 being ``epoch_ns`` (default :data:`DEFAULT_EPOCH_NS`,
the default ``--epoch-ns`` of the EuRoC / ROS / Kalibr exports), written
exactly to the ns; the second header line says so
(``# clock: ... epoch_ns 1700000000000000000``). So ``evo`` matches a TUM
file of ours with the same run's EuRoC ground truth or ROS bag stamps
without ``--t_offset``. :func:`read_tum` finds that line and returns times
on the camera clock again (s from the dataset's time 0); a file without it
(someone else's, or written before) is read as it stands.
"""

from __future__ import annotations

import re
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bsl_base.atomic import atomic_write_bytes
from bsl_base.errors import BslError

__all__ = ["DEFAULT_EPOCH_NS", "TumError", "poses_to_tum_rows", "read_tum", "tum_rows_to_poses", "tum_text",
           "write_tum"]

DEFAULT_EPOCH_NS = 1_700_000_000 * 10 ** 9
"""Time 0 of a dataset's camera clock in the files we write for other tools (TUM trajectories and the
exports): 2023-11-14T22:13:20Z, ns since the Unix epoch (non-zero: tools treat a zero stamp as "no time")."""

_ABSOLUTE_CLOCK_S = 1e8
"""Times at or beyond this many seconds are taken to be on an absolute clock already (not shifted by an epoch)."""

_CLOCK_RE = re.compile(r"^#\s*clock:.*\bepoch_ns\s+(\d+)")


class TumError(BslError):
    """A malformed TUM file or pose array."""


def poses_to_tum_rows(t_s, T_A_B) -> np.ndarray:
    """(N,) times and (N, 4, 4) poses -> (N, 8) rows ``t tx ty tz qx qy qz qw``."""
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    T = np.asarray(T_A_B, dtype=np.float64)
    if T.shape != (t.size, 4, 4):
        raise TumError(f"poses: expected shape ({t.size}, 4, 4), got {T.shape}")
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat() if t.size else np.zeros((0, 4))
    q = q * np.where(q[:, 3:4] < 0, -1.0, 1.0)  # one sign: qw >= 0
    return np.column_stack([t, T[:, :3, 3], q])


def tum_rows_to_poses(rows) -> tuple[np.ndarray, np.ndarray]:
    """(N, 8) rows -> ((N,) times, (N, 4, 4) poses); quaternions are normalised."""
    a = np.asarray(rows, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 8:
        raise TumError(f"rows: expected shape (N, 8), got {a.shape}")
    norm = np.linalg.norm(a[:, 4:8], axis=1)
    if np.any(~np.isfinite(a)) or np.any(norm < 1e-9):
        raise TumError("rows: non-finite value or zero quaternion")
    T = np.tile(np.eye(4), (a.shape[0], 1, 1))
    if a.shape[0]:
        T[:, :3, :3] = Rotation.from_quat(a[:, 4:8] / norm[:, None]).as_matrix()
    T[:, :3, 3] = a[:, 1:4]
    return a[:, 0].copy(), T


def _check_epoch(epoch_ns) -> int:
    if isinstance(epoch_ns, bool) or not isinstance(epoch_ns, (int, np.integer)) or not 0 < epoch_ns < 2 ** 62:
        raise TumError(f"epoch: expected an integer number of ns in (0, 2**62), got {epoch_ns!r}")
    return int(epoch_ns)


def tum_text(t_s, T_A_B, frames: str = "T_W_L", epoch_ns: int | None = DEFAULT_EPOCH_NS) -> str:
    """The text of a TUM file for poses ``T_A_B`` (N, 4, 4) at camera-clock times ``t_s`` (N,, s).

    The file's times are ``epoch_ns + round(t_s * 1e9)`` ns written as seconds since the Unix epoch
    (exact to the ns), with a ``# clock:`` header line naming ``epoch_ns``; ``epoch_ns=None`` writes
    ``t_s`` as given (no clock line), and so do times already on an absolute clock (any
    ``|t| >= 1e8`` s, about 3 years: e.g. read from someone else's epoch-stamped file), which an
    epoch must not shift again."""
    rows = poses_to_tum_rows(t_s, T_A_B)
    lines = [f"# t tx ty tz qx qy qz qw  ({frames})"]
    if epoch_ns is not None:
        _check_epoch(epoch_ns)
    if epoch_ns is None or (rows.shape[0] and np.max(np.abs(rows[:, 0])) >= _ABSOLUTE_CLOCK_S):
        stamps = [f"{r[0]:.9f}" for r in rows]
    else:
        e = _check_epoch(epoch_ns)
        ns = e + np.round(rows[:, 0] * 1e9).astype(np.int64)
        if np.any(ns <= 0):
            raise TumError(f"epoch {e} ns: a stamp would be <= 0 (earliest time {rows[:, 0].min():.9g} s)")
        stamps = [f"{int(n) // 10 ** 9}.{int(n) % 10 ** 9:09d}" for n in ns]
        lines.append(f"# clock: t in s since the Unix epoch (the EuRoC / ROS exports' clock); camera time 0 = "
                     f"epoch_ns {e}")
    lines += [f"{s} " + " ".join(f"{x:.9f}" for x in r[1:]) for s, r in zip(stamps, rows)]
    return "\n".join(lines) + "\n"


def write_tum(path, t_s, T_A_B, frames: str = "T_W_L", epoch_ns: int | None = DEFAULT_EPOCH_NS) -> Path:
    """Write :func:`tum_text` to ``path`` atomically."""
    path = Path(path)
    atomic_write_bytes(path, tum_text(t_s, T_A_B, frames, epoch_ns).encode())
    return path


def _ns(token: str) -> int:
    """Exact ns of a decimal seconds token (raises ValueError)."""
    try:
        d = Decimal(token)
    except InvalidOperation:
        raise ValueError(token) from None
    if not d.is_finite():
        raise ValueError(token)
    return int((d * 10 ** 9).to_integral_value())


def read_tum(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM file -> ((N,) times, (N, 4, 4) poses). Comment lines start with #.

    A file with our ``# clock: ... epoch_ns N`` line gives camera-clock times (its stamps minus the
    epoch, exact to the ns); any other file gives its times as written."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise TumError(f"{path}: cannot read ({e.strerror})") from None
    rows = []
    epoch = None
    for line_no, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            m = _CLOCK_RE.match(s)
            if m and not rows:
                epoch = int(m.group(1))
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != 8:
            raise TumError(f"{path}:{line_no}: expected 8 values (t tx ty tz qx qy qz qw), got {len(parts)}")
        try:
            t = float(parts[0]) if epoch is None else (_ns(parts[0]) - epoch) / 1e9
            rows.append([t] + [float(x) for x in parts[1:]])
        except ValueError:
            raise TumError(f"{path}:{line_no}: not a number in {s!r}") from None
    try:
        t, T = tum_rows_to_poses(np.array(rows).reshape(-1, 8))
    except TumError as e:
        raise TumError(f"{path}: {e}") from None
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise TumError(f"{path}: timestamps must increase strictly")
    return t, T
