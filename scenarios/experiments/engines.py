"""Where the points are computed: in this process, a local process pool, or a Dask cluster.

Every engine runs the same function, :func:`run_chunk`, on chunks of consecutive ``(point,
seed)`` jobs (consecutive points share their model, so a worker's :class:`.point.ModelCache`
serves them), and yields each chunk's rows as it finishes, in any order: the rows carry their
keys, and the table is the same row for row whichever engine made it.

* ``serial``: in this process (tests, debugging).
* ``local`` (the default): a :mod:`multiprocessing` pool of ``workers`` processes (default one
  per core), started by a fork server that has imported etswarm once, one BLAS thread each; the
  workers ignore SIGINT, so Ctrl-C reaches this process only, which ends the pool.
* ``dask``: an existing Dask distributed cluster (``scheduler="tcp://HOST:PORT"``), or a
  ``LocalCluster`` of ``workers`` processes on 127.0.0.1; the spec is scattered to every worker
  once, and a task lost with a worker is run again elsewhere by the scheduler. Dask is the
  optional extra ``etswarm[cluster]``.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from etswarm.protocol.errors import SpecError
from etswarm.scenarios.experiments.point import ExperimentSpec, ModelCache, compute_job

__all__ = ["ENGINES", "Chunk", "ChunkResult", "run_chunk", "make_chunks", "run_engine",
           "default_workers", "DASK_MISSING"]

ENGINES = ("local", "dask", "serial")
#: the message when Dask is asked for and not installed
DASK_MISSING = ("needs Dask, an optional extra: pip install 'etswarm[cluster]' (or pip install "
                "'dask[distributed]'); or use --engine local")

Chunk = list[tuple[int, int]]
ChunkResult = list[tuple[dict[str, Any], list[dict[str, Any]]]]

#: per worker process: the caches of each experiment (by its spec's digest)
_CACHES: dict[str, ModelCache] = {}
_SPEC: ExperimentSpec | None = None


def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:       # not Linux
        return max(1, os.cpu_count() or 1)


def run_chunk(spec: ExperimentSpec, chunk: Chunk) -> ChunkResult:
    """The rows of ``chunk``'s jobs, with this process's cache for ``spec``."""
    key = spec.digest()
    cache = _CACHES.get(key)
    if cache is None:
        _CACHES.clear()                 # one experiment at a time per worker
        cache = _CACHES[key] = ModelCache()
    return [compute_job(spec, point, seed, cache) for point, seed in chunk]


def make_chunks(jobs: Sequence[tuple[int, int]], workers: int, *, target: int = 8,
                largest: int = 64) -> list[Chunk]:
    """Consecutive jobs in chunks: about ``target`` chunks per worker, at most ``largest`` jobs
    each (a chunk is what a lost worker costs again)."""
    if not jobs:
        return []
    size = max(1, min(largest, math.ceil(len(jobs) / (workers * target))))
    return [list(jobs[i:i + size]) for i in range(0, len(jobs), size)]


def _init_worker(spec: ExperimentSpec) -> None:
    global _SPEC
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _SPEC = spec


def _pool_chunk(chunk: Chunk) -> ChunkResult:
    assert _SPEC is not None
    return run_chunk(_SPEC, chunk)


#: one BLAS thread per worker: many small matrices, one worker per core (OpenBLAS threads
#: oversubscribe the cores and spin: expm of a 4 x 4 matrix took 7 ms instead of 0.1 ms)
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def _main_without_a_file() -> Iterator[None]:
    """Hide ``__main__.__file__`` while the fork server starts when it names no file (a script
    read from stdin): the server would import it, fail, and the pool would restart its workers
    for ever. Nothing of ``__main__`` is needed: the tasks live in this module."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if main is None or path is None or os.path.isfile(path):
        yield
        return
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


def _local(spec: ExperimentSpec, chunks: list[Chunk], workers: int) -> Iterator[ChunkResult]:
    for var in BLAS_THREADS:          # read by the fork server when it imports numpy
        os.environ.setdefault(var, "1")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["etswarm.scenarios.experiments.point"])
    with _main_without_a_file():
        pool = ctx.Pool(workers, initializer=_init_worker, initargs=(spec,))
    try:
        yield from pool.imap_unordered(_pool_chunk, chunks)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def _dask(spec: ExperimentSpec, chunks: list[Chunk], workers: int, scheduler: str | None
          ) -> Iterator[ChunkResult]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise SpecError(DASK_MISSING, field="--engine dask") from None
    cluster = None
    try:
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=20)
            except (OSError, TimeoutError) as exc:
                raise SpecError(f"cannot reach the Dask scheduler at {scheduler} ({exc}); "
                                "start one (dask scheduler) or check the address",
                                field="--scheduler") from None
        with client:
            # the spec goes with each task, not scattered: scattered data has no recipe, so
            # a worker killed while it held the only copy (one that joined after the scatter
            # has none) cancels every task that needs it ("already forgotten")
            futs = [client.submit(run_chunk, spec, ch, pure=False, retries=2)
                    for ch in chunks]
            try:
                for fut in as_completed(futs):
                    yield fut.result()
            finally:
                client.cancel(futs)
    finally:
        if cluster is not None:
            cluster.close()


def run_engine(engine: str, spec: ExperimentSpec, jobs: Sequence[tuple[int, int]], *,
               workers: int | None = None, scheduler: str | None = None
               ) -> Iterator[ChunkResult]:
    """Compute ``jobs`` on ``engine``; yield each chunk's rows as it finishes."""
    if engine not in ENGINES:
        raise SpecError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}",
                        field="--engine")
    w = workers or default_workers()
    chunks = make_chunks(jobs, w if engine != "serial" else 1)
    if engine == "serial":
        return (run_chunk(spec, ch) for ch in chunks)
    if engine == "local":
        return _local(spec, chunks, w)
    return _dask(spec, chunks, w, scheduler)
