"""The dataset package's errors (docs/dataset.md describes the format)."""
from __future__ import annotations

from pathlib import Path

from bsl_base.errors import BslError

__all__ = ["DatasetError", "DatasetLockedError", "read_bytes"]


class DatasetError(BslError):
    """A dataset folder or file cannot be read or written as asked."""


class DatasetLockedError(DatasetError):
    """Another live run is writing the dataset folder."""


def read_bytes(path, what: str) -> bytes:
    """The bytes of the file at ``path``; a missing or unreadable file is a :class:`DatasetError` naming
    ``what`` and the path."""
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{what} {path} does not exist") from None
    except OSError as exc:
        raise DatasetError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
