"""Running independent tasks serially or on Dask, results handed back as they come.

One task is one whole unit of work (a Monte Carlo realisation, a block of a batch): a
picklable argument and a module-level function, so a Dask worker on another machine runs it
from its own installation of aerotri.  The caller (the client process) receives every
result and does the file output, so workers need no shared file system.

Three back ends, the same results:

* serial (``workers`` 0 or 1, or dask not installed): the tasks in index order in this
  process; dask is never imported (a cluster of one worker would only add its start-up);
* an embedded ``dask.distributed.LocalCluster`` of ``workers`` processes with one thread
  each (the pipeline is single-threaded numpy and gtsam and holds the GIL: two threads run
  two realisations in the time of two serial ones, measured);
* an existing cluster (``scheduler="tcp://host:8786"``).

Nothing here depends on the order in which results arrive: the caller files them by task
index.  Every task runs with single-threaded BLAS (threadpoolctl, part of the ``dask``
extra), serially too: a spawned Dask worker starts so (``OMP_NUM_THREADS=1``), and
OpenBLAS's sums differ in the last bits with the thread count, so every back end must do
the same for the result files to be byte-identical.

Start-up of the embedded cluster: on Linux its worker processes are forked from this
process (``distributed.worker.multiprocessing-method = fork``), so they start with numpy,
gtsam, click and aerotri already imported instead of importing them again each (dask's
``spawn``: about 1 s per worker, on the cores the tasks need).  They are forked cold: the
lazy imports and first calls of a task (scipy, pyproj: about 0.45 s) are paid by each
worker in its first task, at the same time on their own cores.  Paying them here once
before the fork took as long on one core while the others waited, and the workers' first
writes to the inherited warm heap then cost them a copy of its pages (measured: 2 workers
at 8 realisations of area5, 0.95 of the serial time with the warm-up here, 0.83 without).
Elsewhere (macOS, Windows: fork is unsafe or absent) dask's ``spawn``.  The scheduler's
HTTP server (and the dashboard, with bokeh) listens on a free port, so that two studies at
once do not clash.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from aerotri.errors import AerotriError

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 30
"""How long the client waits for an existing scheduler before giving up."""


def dask_available() -> bool:
    """True when ``dask.distributed`` can be imported (the ``dask`` extra is installed)."""
    return (importlib.util.find_spec("dask") is not None
            and importlib.util.find_spec("distributed") is not None)


def single_threaded_blas():
    """A context in which BLAS uses one thread (threadpoolctl), or a no-op without
    threadpoolctl (results may then differ in the last bits from the Dask path's)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        log.debug("threadpoolctl not installed: BLAS threads not limited")
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def call_single_threaded(fn: Callable[[Any], Any], arg: Any) -> Any:
    """``fn(arg)`` with single-threaded BLAS (what every task runs)."""
    with single_threaded_blas():
        return fn(arg)


def _quiet_dask_logs() -> None:
    # distributed logs every worker start and stop at INFO: keep them for -v
    if logging.getLogger().getEffectiveLevel() > logging.INFO:
        for name in ("distributed", "distributed.scheduler", "distributed.nanny",
                     "distributed.core", "distributed.http.proxy", "distributed.worker"):
            logging.getLogger(name).setLevel(logging.WARNING)


def backend_of(workers: int | None, scheduler: str | None) -> str:
    """``"serial"``, ``"local"`` (a LocalCluster) or ``"scheduler"``.

    Raises
    ------
    AerotriError
        A scheduler address is given but dask is not installed.
    """
    if scheduler:
        if not dask_available():
            raise AerotriError("--scheduler needs dask.distributed: pip install "
                               "'aerotri[dask]' (or 'dask[distributed]')")
        return "scheduler"
    if local_workers(workers) <= 1 or not dask_available():
        return "serial"
    return "local"


def local_workers(workers: int | None) -> int:
    """Worker processes of an embedded cluster: ``workers``, default the CPU count."""
    return (os.cpu_count() or 1) if workers is None else workers


def local_start_method() -> str:
    """How the embedded cluster starts its workers: ``fork`` on Linux, else ``spawn``."""
    if sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods():
        return "fork"
    return "spawn"


def _local_cluster(workers: int | None):
    """A LocalCluster of :func:`local_workers` single-threaded processes, forked from this
    one where fork is safe."""
    import dask
    from dask.distributed import LocalCluster

    method = local_start_method()
    # forked with single-threaded BLAS, the workers keep it (no OpenBLAS pool to restart);
    # no statistical profiler: it samples every task's stack every 10 ms, for a dashboard
    # tab (5-10 % of the CPU time of an area5 realisation, measured)
    with single_threaded_blas(), dask.config.set(
            {"distributed.worker.multiprocessing-method": method,
             "distributed.worker.profile.enabled": False}):
        return LocalCluster(n_workers=local_workers(workers), threads_per_worker=1,
                            processes=True, dashboard_address=":0")


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[tuple[int, Any]], *,
              workers: int | None = None, scheduler: str | None = None,
              on_result: Callable[[int, Any], None] | None = None,
              key_prefix: str = "aerotri") -> str:
    """Run ``fn(arg)`` for every ``(index, arg)`` of ``tasks``.

    Parameters
    ----------
    fn : callable
        A module-level function (Dask pickles it by reference).  It should turn the
        failures it expects into a result; an exception it raises stops the run.
    tasks : sequence of (int, object)
        Task index and argument.
    workers : int, optional
        Worker processes of the embedded LocalCluster (default: the CPU count); 0 or 1
        runs serially in this process.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); ``workers`` is then
        ignored.
    on_result : callable, optional
        ``on_result(index, result)``, called in this process as each task finishes (in
        completion order with Dask, index order serially).
    key_prefix : str
        Prefix of the Dask task keys (shown on the dashboard).
    Returns
    -------
    str
        The back end used (see :func:`backend_of`).
    """
    backend = backend_of(workers, scheduler)
    done = on_result or (lambda i, r: None)
    if backend == "serial":
        with single_threaded_blas():
            for i, arg in tasks:
                done(i, fn(arg))
        return backend
    if not tasks:
        return backend
    from dask.distributed import Client, as_completed

    _quiet_dask_logs()
    cluster = None
    if backend == "scheduler":
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as e:
            raise AerotriError(f"cannot connect to the Dask scheduler at {scheduler} ({e}); "
                               "start one with 'dask scheduler' and workers with "
                               f"'dask worker {scheduler}'") from None
    else:
        cluster = _local_cluster(workers)
        client = Client(cluster)
    try:
        futures = {client.submit(call_single_threaded, fn, arg, key=f"{key_prefix}-{i}",
                                 pure=False): i
                   for i, arg in tasks}
        for fut in as_completed(futures):
            i = futures[fut]
            done(i, fut.result())
            fut.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return backend
