"""Independent tasks (frames, sweep points) across local processes or a Ray cluster.

:func:`run_tasks` is the one engine: ``bsl render --workers N / --ray`` runs
frames on it (:func:`renderer.render_dataset.frame_results`), and sweeps (the turbidity study,
calibration Monte Carlo over render seeds) can run their points on it too::

    from renderer.parallel import run_tasks

    def setup(scene_path):            # once per worker: what is costly to build
        return load_everything(scene_path)

    def task(state, item):            # once per item; return something small (bytes, numbers)
        return evaluate(state, item)

    for index, result in run_tasks(task, items, setup=setup, setup_args=(path,), workers=4):
        ...                           # results arrive in completion order, written by the caller

Workers only compute and return their results; whatever writes files (the
dataset writer and its folder lock) stays in the calling process. ``task``
and ``setup`` must be module-level functions (workers import them by name),
their arguments and results picklable.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from bsl_base.errors import BslError


class ParallelSetupError(BslError):
    """Workers cannot be started (Ray missing, a cluster unreachable, a bad worker count)."""


_STATE: dict = {}


def _local_init(setup, setup_args, threads: int) -> None:
    if threads > 0:
        os.environ["BSL_WORKER_THREADS"] = str(threads)
    _STATE["state"] = setup(*setup_args) if setup is not None else None


def _local_run(task, index, item):
    return index, task(_STATE["state"], item)


def worker_threads(default: int = 0) -> int:
    """Render threads a worker should use: the share of the CPUs :func:`run_tasks` gave it
    (``BSL_WORKER_THREADS``), else ``default`` (0: all CPUs this process may use)."""
    try:
        return int(os.environ.get("BSL_WORKER_THREADS", default))
    except ValueError:
        return default


def cpu_count() -> int:
    """CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def run_tasks(task: Callable[[Any, Any], Any], items: Iterable, *, setup: Callable[..., Any] | None = None,
              setup_args: tuple = (), workers: int = 0, ray: str | None = None,
              cpus_per_worker: int = 0) -> Iterator[tuple[int, Any]]:
    """Run ``task(state, item)`` for every item; yield ``(index, result)`` as results arrive.

    Parameters
    ----------
    task : module-level function ``(state, item) -> result``; ``result`` picklable.
    items : the task inputs (picklable); ``index`` is an item's position in it.
    setup : module-level function ``(*setup_args) -> state``, called once per
        worker (None: ``state`` is None). Build costly things here (a loaded scene).
    setup_args : its arguments (picklable).
    workers : number of workers. Without ``ray``: 0 or 1 runs everything in this
        process (no pickling); N > 1 starts N local processes (``spawn``), each
        with ``cpu_count() // N`` render threads (:func:`worker_threads`).
        With ``ray``: N Ray actors (0: cluster CPUs // ``cpus_per_worker``).
    ray : None (no Ray), ``"auto"`` (the cluster of ``RAY_ADDRESS`` or of a
        ``ray start`` on this machine, else a new local instance) or a cluster
        address (``"10.0.0.1:6379"``, ``"ray://head:10001"``).
    cpus_per_worker : Ray CPUs (and render threads) per actor; 0: cluster CPUs // ``workers``,
        or 2 without ``workers``. The actors are capped at what the cluster's CPUs can place.

    Yields
    ------
    (int, object) : item index and its result, in completion order; an exception
    raised by a task is re-raised here (remaining work is cancelled).
    """
    items = list(items)
    if workers < 0 or cpus_per_worker < 0:
        raise ParallelSetupError(f"workers ({workers}) and cpus_per_worker ({cpus_per_worker}) must be >= 0")
    if not items:
        return
    if ray is not None:
        yield from _run_ray(task, items, setup, setup_args, workers, ray, cpus_per_worker)
    elif workers <= 1:
        state = setup(*setup_args) if setup is not None else None
        for i, item in enumerate(items):
            yield i, task(state, item)
    else:
        yield from _run_local(task, items, setup, setup_args, min(workers, len(items)))


def _run_local(task, items, setup, setup_args, workers: int):
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    threads = max(1, cpu_count() // workers)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=_local_init, initargs=(setup, setup_args, threads))
    try:
        pending = {pool.submit(_local_run, task, i, item) for i, item in enumerate(items)}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield f.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def ray_init(address: str = "auto"):
    """Connect to (or start) Ray and return the ``ray`` module.

    ``"auto"``: ``RAY_ADDRESS`` or a cluster started with ``ray start`` on this
    machine, else a new local instance; otherwise the given cluster address."""
    try:
        import ray
    except ImportError:
        raise ParallelSetupError("--ray needs Ray: pip install 'bsl-workbench[ray]'") from None
    _check_reachable(address)  # also when this process already runs Ray (a local instance)
    if not ray.is_initialized():
        try:
            ray.init(address=None if address in (None, "", "auto", "local") else address,
                     include_dashboard=False, log_to_driver=False, logging_level="ERROR")
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise ParallelSetupError(f"cannot connect to the Ray cluster at {address!r}: {e}") from None
    return ray


def _check_reachable(address: str | None, timeout_s: float = 5.0) -> None:
    """A ``host:port`` address must accept a TCP connection (Ray itself waits minutes on a wrong one)."""
    import socket

    if address in (None, "", "auto", "local") or "://" in address or ":" not in address:
        return
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except (OSError, ValueError) as e:
        raise ParallelSetupError(f"cannot reach the Ray cluster at {address!r}: {e}") from None


class _RayWorker:
    """A Ray actor holding one worker's ``state``."""

    def __init__(self, setup, setup_args, threads: int):
        _local_init(setup, setup_args, threads)

    def run(self, task, index, item):
        return _local_run(task, index, item)

    def ping(self):
        return os.getpid()


def _run_ray(task, items, setup, setup_args, workers: int, address: str, cpus_per_worker: int):
    ray = ray_init(address)
    total = max(1, int(ray.cluster_resources().get("CPU", 1)))
    if workers:
        cpw = cpus_per_worker or max(1, total // workers)
    else:
        cpw = cpus_per_worker or min(2, total)
    # never more actors than the cluster can place: a pending actor would hold its queued tasks forever
    n = min(workers or total // cpw, max(1, total // cpw), len(items))
    actor = ray.remote(num_cpus=cpw)(_RayWorker)
    task_ref = ray.put(task)
    actors = [actor.remote(setup, setup_args, cpw) for _ in range(n)]
    try:
        queue = list(enumerate(items))
        running = {}
        for a in actors:  # one task in flight per actor, the next one queued behind it
            for _ in range(2):
                if queue:
                    i, item = queue.pop(0)
                    running[a.run.remote(task_ref, i, item)] = a
        while running:
            done, _ = ray.wait(list(running), num_returns=1)
            a = running.pop(done[0])
            try:
                result = ray.get(done[0])
            except ray.exceptions.RayTaskError as e:
                cause = e.cause if getattr(e, "cause", None) is not None else e
                raise cause from None
            if queue:
                i, item = queue.pop(0)
                running[a.run.remote(task_ref, i, item)] = a
            yield result
    finally:
        for a in actors:
            ray.kill(a)

