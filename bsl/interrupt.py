"""Ctrl-C for the command line: one line, exit 130, within ~2 s, whatever the process is doing.

Python turns SIGINT into a KeyboardInterrupt only when the main thread runs
bytecode, so a long native call (``mi.render``) delays it until the call
returns (minutes), and an import that catches ``BaseException`` (trimesh's
optional-dependency probes) swallows it, so the command goes on. Here:

* the handler records the interrupt and raises KeyboardInterrupt (the normal
  way out: ``finally`` blocks run, the dataset lock is released);
* ``signal.set_wakeup_fd`` makes the C-level handler write a byte to a socket
  at once, whatever the main thread is doing; a watchdog thread waiting on
  it gives the main thread :data:`GRACE_S` to exit, then prints the line and
  ends the process with ``os._exit(130)``. That is safe for the files: every
  dataset write is atomic (temporary file + rename, fsync'd journal) and a
  rerun takes over the lock and resumes, as after ``kill -9``;
* :func:`interrupted` says whether an interrupt came, so the guard in
  ``bsl.cli.main`` reports ``bsl: interrupted`` even when the
  KeyboardInterrupt was turned into another exception on its way up (an
  import cut short leaves a half-initialised module: ``NameError``).
"""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys
import threading

GRACE_S = 1.5
MESSAGE = "bsl: interrupted; run the same command again to resume"
EXIT_CODE = 130

_lock = threading.Lock()
_state = {"interrupted": False, "reported": False}


def interrupted() -> bool:
    """True once SIGINT came while :func:`sigint_guard` was active."""
    return _state["interrupted"]


def report(flush: bool = True) -> int:
    """Print :data:`MESSAGE` on stderr (once per process) and return the exit code 130. ``flush``:
    flush ``sys.stderr`` first (not from the watchdog: the main thread may hold its lock)."""
    with _lock:
        if not _state["reported"]:
            _state["reported"] = True
            if flush:
                try:
                    sys.stderr.flush()
                except (OSError, ValueError):
                    pass
            try:
                os.write(2, (MESSAGE + "\n").encode())
            except OSError:
                pass
    return EXIT_CODE


def _handler(signum, frame):
    if _state["interrupted"]:  # a second Ctrl-C: no more waiting
        _exit_now()
    _state["interrupted"] = True
    raise KeyboardInterrupt


def _watchdog(sock: socket.socket, grace_s: float) -> None:
    while True:
        try:
            data = sock.recv(64)
        except OSError:
            return
        if not data:  # the guard closed the other end: the command is over
            return
        if signal.SIGINT in data:
            break
    _state["interrupted"] = True
    # The main thread's KeyboardInterrupt should end the process well within the grace time;
    # if not (a native call, a swallowed KeyboardInterrupt), end it here.
    sock.settimeout(grace_s)
    try:
        if sock.recv(64) == b"":
            return  # the guard closed the other end in time
    except (OSError, socket.timeout):
        pass
    _exit_now(flush=False)


def _exit_now(flush: bool = True) -> None:
    """End the process after an interrupt without the interpreter's finalisation: a module whose
    import was cut short (drjit's) can abort it (``Fatal Python error: PyThreadState_Get``).
    ``flush``: flush stdout and stderr first (the main thread's way out, not the watchdog's)."""
    report(flush)
    for stream in (sys.stdout, sys.stderr) if flush else ():
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(EXIT_CODE)


@contextlib.contextmanager
def sigint_guard(grace_s: float = GRACE_S, exit_at_once: bool = False):
    """Install the SIGINT handler and the watchdog for the duration of a command (main thread only;
    elsewhere, e.g. a command called from a worker thread, nothing changes). ``exit_at_once`` (the
    ``bsl`` program itself, not a test calling ``main``): after an interrupt, leave with
    ``os._exit(130)`` when the block ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _state["interrupted"] = _state["reported"] = False
    ours, theirs = socket.socketpair()
    ours.setblocking(False)
    try:
        old_fd = signal.set_wakeup_fd(ours.fileno(), warn_on_full_buffer=False)
    except (ValueError, OSError):
        ours.close()
        theirs.close()
        yield
        return
    old_handler = signal.signal(signal.SIGINT, _handler)
    thread = threading.Thread(target=_watchdog, args=(theirs, grace_s), name="bsl-sigint-watchdog", daemon=True)
    thread.start()
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old_handler)
        signal.set_wakeup_fd(old_fd)
        ours.close()  # the watchdog's recv returns b"": it ends
        thread.join(timeout=1.0)
        theirs.close()
        if exit_at_once and _state["interrupted"]:
            _exit_now()
