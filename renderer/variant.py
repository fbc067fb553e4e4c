"""Choose and set the Mitsuba variant: the one place that imports mitsuba first.

Order for ``auto``: ``cuda_ad_mono`` when an NVIDIA GPU is visible,
``llvm_ad_mono`` when a libLLVM >= 16 is found, else ``scalar_rgb`` with one
warning. LLVM 15 aborts the whole process on the first min/max kernel
(``LLVM ERROR: Cannot select: fminimum``), so we never let Dr.Jit pick an LLVM
by itself: we point ``DRJIT_LIBLLVM_PATH`` at a good one before importing.
"""
from __future__ import annotations

import glob
import os
import re
import shutil
import warnings

from bsl_base.errors import BslError

MIN_LLVM = 16
_LLVM_GLOBS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.*", "/usr/lib/x86_64-linux-gnu/libLLVM-*.so",
    "/usr/lib/aarch64-linux-gnu/libLLVM.so.*", "/usr/lib/aarch64-linux-gnu/libLLVM-*.so",
    "/usr/lib/llvm-*/lib/libLLVM.so*", "/usr/lib/llvm-*/lib/libLLVM-*.so",
    "/usr/local/lib/libLLVM*.so*", "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
)
_state: dict = {}


class VariantWarning(UserWarning):
    """Mitsuba runs a slower variant than asked for."""


class VariantError(BslError):
    """The variant asked for cannot run on this machine (one line, before anything is written)."""


CUDA_HINT = "use --variant auto or llvm_ad_mono (scene: render.variant)"


def llvm_version_of(path: str) -> int | None:
    """Major version from a libLLVM file name (``libLLVM.so.19.1`` -> 19)."""
    m = re.search(r"libLLVM[-.](?:so\.)?(\d+)", os.path.basename(path))
    return int(m.group(1)) if m else None


def find_libllvm(min_version: int = MIN_LLVM) -> str | None:
    """Path of the newest libLLVM >= ``min_version`` on this machine, or None.
    An explicit ``DRJIT_LIBLLVM_PATH`` is honoured if its version is good."""
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env and os.path.exists(env) and (llvm_version_of(env) or 0) >= min_version:
        return env
    found = []
    for pattern in _LLVM_GLOBS:
        for p in glob.glob(pattern):
            v = llvm_version_of(p)
            if v is not None and v >= min_version:
                found.append((v, p))
    return max(found)[1] if found else None


def _has_cuda() -> bool:
    return shutil.which("nvidia-smi") is not None and os.path.exists("/dev/nvidia0")


def thread_count(requested: int = 0) -> int:
    """Threads to use: ``requested`` if > 0, else the CPUs this process may run on."""
    if requested > 0:
        return requested
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS
        return max(1, os.cpu_count() or 1)


def choose_variant(requested: str = "auto") -> str:
    """The variant to use for ``requested`` on this machine (no import). ``cuda_ad_mono`` asked
    for on a machine without an NVIDIA GPU and driver is a :class:`VariantError`."""
    if requested == "cuda_ad_mono" and not _has_cuda():
        raise VariantError("the cuda_ad_mono variant needs an NVIDIA GPU and driver: none found on this machine "
                           f"(no nvidia-smi or no /dev/nvidia0); {CUDA_HINT}")
    if requested == "cuda_ad_mono" or (requested == "auto" and _has_cuda()):
        return "cuda_ad_mono"
    if requested in ("auto", "llvm_ad_mono"):
        lib = find_libllvm()
        if lib is not None:
            os.environ["DRJIT_LIBLLVM_PATH"] = lib
            return "llvm_ad_mono"
        warnings.warn(
            f"no libLLVM >= {MIN_LLVM} found (Debian: apt-get install libllvm19); "
            "using Mitsuba's scalar_rgb variant, 3-4x slower", VariantWarning, stacklevel=2)
        return "scalar_rgb"
    return requested


def set_variant(requested: str = "auto", threads: int = 0):
    """Import mitsuba, set the variant (once per process) and the thread count;
    returns the ``mitsuba`` module. Later calls return the same variant."""
    if "variant" not in _state:
        name = choose_variant(requested)
        import mitsuba as mi

        try:
            mi.set_variant(name)
        except (ImportError, AttributeError) as e:
            if name == "cuda_ad_mono" and requested == "auto":
                name = choose_variant("llvm_ad_mono")
                mi.set_variant(name)
            elif name == "cuda_ad_mono":  # a GPU is there but CUDA does not start (driver, libcuda)
                raise VariantError(f"the cuda_ad_mono variant needs an NVIDIA GPU and driver: Mitsuba could "
                                   f"not start CUDA ({type(e).__name__}: {' '.join(str(e).split())[:200]}); "
                                   f"{CUDA_HINT}") from None
            else:
                raise
        _state["variant"] = name
        quiet_mitsuba_log(mi)
        from renderer.pinhole_sensor import register

        register(mi)  # the non-square-pixel camera (fx != fy)
    import drjit as dr
    import mitsuba as mi

    n = thread_count(threads)
    if _state.get("threads") != n:
        dr.set_thread_count(n)
        _state["threads"] = n
    return mi


def quiet_mitsuba_log(mi) -> None:
    """Mitsuba's log shows errors only: its warnings (``WARN [HDRFilm] Monochrome mode enabled``
    at every start, in colour, on stdout, even with ``-q``) are nothing a user can act on; its
    errors raise exceptions anyway. ``BSL_MITSUBA_LOG=warn`` (or ``info``, ``debug``) shows more."""
    level = {"trace": mi.LogLevel.Trace, "debug": mi.LogLevel.Debug, "info": mi.LogLevel.Info,
             "warn": mi.LogLevel.Warn, "error": mi.LogLevel.Error}.get(
        os.environ.get("BSL_MITSUBA_LOG", "error").strip().lower(), mi.LogLevel.Error)
    logger = mi.logger() if hasattr(mi, "logger") else mi.Thread.thread().logger()
    logger.set_log_level(level)


def active_variant() -> str | None:
    """The variant set by :func:`set_variant`, or None before."""
    return _state.get("variant")


def is_mono() -> bool:
    return (_state.get("variant") or "").endswith("mono")
