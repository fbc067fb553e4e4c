"""Progress bars that suit where stderr goes.

``tqdm`` redraws its bar with ``\\r`` many times a second: on a terminal that
is one changing line, in a log file (``bsl render ... 2> log``, a CI job, a
batch queue) it is hundreds of updates on one physical line. :func:`tqdm`
here takes tqdm's arguments and gives tqdm's bar when the stream is a
terminal, else :class:`PlainProgress`: a plain line at the start, one per
~10 % of the total and one at the end::

    render ds: 0/40 frames
    render ds: 4/40 frames (10%), 9.1 s, ~82 s left
    ...
    render ds: 40/40 frames (100%), 90.3 s

Every progress bar of the project comes from here
(``from bsl_base.progress import tqdm``); ``tqdm.write`` prints a line between
updates as tqdm's does.
"""
from __future__ import annotations

import sys
import time

STEP = 0.1  # a plain line per this fraction of the total


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class PlainProgress:
    """The part of tqdm's interface the project uses (iterate, ``update``, ``close``, context
    manager), printing whole lines: at the start, at each further ~``step`` of ``total``, at the end."""

    def __init__(self, iterable=None, desc=None, total=None, unit="it", disable=False, file=None,
                 step: float = STEP, **_ignored):
        if total is None and iterable is not None:
            try:
                total = len(iterable)
            except TypeError:
                total = None
        self.iterable, self.desc, self.total, self.unit = iterable, desc or "", total, unit
        self.disable, self.file, self.step = disable, file, step
        self.n, self._printed, self._closed = 0, None, False
        self._t0 = time.monotonic()
        self._next = 0
        self._line()

    def _units(self) -> str:
        return self.unit if self.unit.endswith("s") else self.unit + "s"

    def _line(self) -> None:
        if self.disable or self._printed == self.n:
            return
        head = f"{self.desc}: " if self.desc else ""
        if self.total:
            text = f"{head}{self.n}/{self.total} {self._units()}"
            if self.n:
                dt = time.monotonic() - self._t0
                text += f" ({100 * self.n / self.total:.0f}%), {dt:.1f} s"
                if self.n < self.total:
                    text += f", ~{dt * (self.total - self.n) / self.n:.0f} s left"
            self._next = self.n + max(1, int(round(self.step * self.total)))
        else:
            text = f"{head}{self.n} {self._units()}"
            if self.n:
                text += f", {time.monotonic() - self._t0:.1f} s"
            self._next = None
        print(text, file=self.file if self.file is not None else sys.stderr, flush=True)
        self._printed = self.n

    def update(self, n: int = 1) -> None:
        self.n += n
        if self._next is not None and self.n >= self._next:
            self._line()

    def __iter__(self):
        for item in self.iterable if self.iterable is not None else ():
            yield item
            self.update(1)
        self.close()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._line()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def set_postfix(self, *args, **kwargs) -> None:
        pass

    def set_description(self, desc=None, refresh=True) -> None:
        self.desc = desc or ""

    def refresh(self) -> None:
        pass


def tqdm(iterable=None, desc=None, total=None, unit="it", disable=False, file=None, **kwargs):
    """``tqdm.tqdm(...)`` on a terminal; :class:`PlainProgress` (a few whole lines) when ``file``
    (default stderr) is not one, e.g. a log file or a pipe."""
    stream = file if file is not None else sys.stderr
    if disable or not _isatty(stream):
        return PlainProgress(iterable, desc=desc, total=total, unit=unit, disable=disable, file=stream)
    from tqdm import tqdm as _tqdm

    return _tqdm(iterable, desc=desc, total=total, unit=unit, file=file, **kwargs)


def _write(s, file=None, end="\n", nolock=False) -> None:
    """A line between progress updates (tqdm's ``tqdm.write``)."""
    from tqdm import tqdm as _tqdm

    _tqdm.write(s, file=file, end=end, nolock=nolock)


tqdm.write = _write
