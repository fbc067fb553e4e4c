"""The dataset writer's bookkeeping per frame against the number of frames already written.

A dataset of N fake frames (3 files each, fake sha256s, as ``bsl render``
writes: left PNG, right PNG, truth ``.npz``) is put on disk as a manifest,
a :class:`bsl_dataset.writer.DatasetWriter` resumes it, and ``write_frame``
records frames N, N+1, ... with three 16-byte files. Per frame it prints:

* ``write_frame``: the whole call (the three atomic file writes included);
* ``bookkeeping``: the same call with the frame files' writes skipped
  (``atomic_write_bytes`` a no-op for every file but ``manifest.json``):
  what recording the frame costs.

Before the journal (commit 91d6e66) the writer rewrote the whole manifest
(and scanned every frame's files for owners) after every frame: O(N) per
frame. Now a frame is one fsync'd line appended to ``.manifest.journal``,
and the manifest is written once at ``finish()``; the table also gives that
``finish()`` (compaction) and a resume that replays a journal of N frames.

``python -m tests.benchmarks.bench_manifest [--quick]``. The machine is shared
with other jobs (fsync times vary with their disk use): compare the columns of
one line.
"""
from __future__ import annotations

import hashlib
import statistics
import sys
import tempfile
import time
from pathlib import Path

HEADER = {"bench": True}
FILES = ("left/{k}.png", "right/{k}.png", "gt/{k}.npz")


def populate(root: Path, n: int) -> None:
    """A dataset folder whose manifest lists ``n`` frames (fake sha256s; no frame files)."""
    from bsl_base.atomic import atomic_write_bytes
    from bsl_dataset.manifest import FORMAT, MANIFEST, _manifest_bytes

    files, frames = {}, {}
    for i in range(n):
        key = f"{i:06d}"
        rels = [r.format(k=key) for r in FILES]
        frames[key] = rels
        for r in rels:
            files[r] = hashlib.sha256(r.encode()).hexdigest()
    root.mkdir(parents=True)
    atomic_write_bytes(root / MANIFEST, _manifest_bytes({"format": FORMAT, **HEADER, "files": files,
                                                         "frames": frames, "complete": False}))


def frame_cost(n: int, repeats: int) -> dict:
    """Median seconds per frame of ``write_frame``, of its bookkeeping alone (frame files not written),
    and seconds of ``finish()``, with ``n`` frames already in the dataset."""
    import bsl_dataset.writer as dsm
    from bsl_dataset.manifest import MANIFEST

    real = dsm.atomic_write_bytes

    def manifest_only(path, data):
        if Path(path).name == MANIFEST:
            real(path, data)

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        populate(root, n)
        t_write, t_book = [], []
        with dsm.DatasetWriter(root, HEADER) as w:
            for j in range(2 * repeats):
                key = dsm.DatasetWriter.frame_key(n + j)
                files = {r.format(k=key): bytes(16) for r in FILES}
                bare = j % 2 == 1  # interleaved: both see the same load from other jobs
                dsm.atomic_write_bytes = manifest_only if bare else real
                try:
                    t0 = time.perf_counter()
                    w.write_frame(n + j, files)
                    (t_book if bare else t_write).append(time.perf_counter() - t0)
                finally:
                    dsm.atomic_write_bytes = real
            t0 = time.perf_counter()
            w.finish()
            t_finish = time.perf_counter() - t0
    return {"n": n, "write_frame_s": statistics.median(t_write), "bookkeeping_s": statistics.median(t_book),
            "finish_s": t_finish}


def resume_cost(n: int) -> float | None:
    """Seconds to open (resume) a dataset whose journal holds ``n`` frames and compact it; None when the
    writer has no journal (the code before it)."""
    import bsl_dataset.manifest as dsm
    from bsl_dataset.writer import DatasetWriter

    if not hasattr(dsm, "JOURNAL"):
        return None
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        populate(root, 0)
        lines = [dsm._journal_header(dsm.sha256_file(root / dsm.MANIFEST))]
        for i in range(n):
            key = f"{i:06d}"
            lines.append(dsm._journal_line({"frame": key, "files": [[r.format(k=key), "0" * 64] for r in FILES]}))
        (root / dsm.JOURNAL).write_bytes(b"".join(lines))
        t0 = time.perf_counter()
        with DatasetWriter(root, HEADER) as w:
            assert len(w.frames) == n
        return time.perf_counter() - t0


def run(full: bool = True) -> list[dict]:
    sizes = (100, 1000, 10000)
    repeats = {100: 20, 1000: 10, 10000: 5} if full else {100: 5, 1000: 3, 10000: 2}
    print("machine: 2 cores and one disk shared with other jobs; per frame, median of the repeats", flush=True)
    print("| frames in the dataset | write_frame ms | bookkeeping ms/frame | finish() ms | resume + compact ms |")
    print("|---|---|---|---|---|")
    out = []
    for n in sizes:
        r = frame_cost(n, repeats[n])
        r["resume_s"] = resume_cost(n)
        out.append(r)
        res = "-" if r["resume_s"] is None else f"{r['resume_s'] * 1e3:.1f}"
        print(f"| {n:,} | {r['write_frame_s'] * 1e3:.2f} | {r['bookkeeping_s'] * 1e3:.2f} "
              f"| {r['finish_s'] * 1e3:.1f} | {res} |", flush=True)
    return out


if __name__ == "__main__":
    run(full="--quick" not in sys.argv[1:])
