"""Helpers for CLI tests: the one-line error a bad input must give, and a folder's bytes."""
from __future__ import annotations


def one_error_line(capsys) -> str:
    """The single ``bsl: error: ...`` line on stderr (asserted: one line, no traceback)."""
    c = capsys.readouterr()
    lines = c.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("bsl: error: ") and "Traceback" not in c.err, c.err
    return lines[0]


def tree_bytes(root) -> list:
    """``[(relative path, bytes or None for a folder), ...]`` of everything under ``root``, sorted."""
    return sorted((str(p.relative_to(root)), p.read_bytes() if p.is_file() else None) for p in root.rglob("*"))
