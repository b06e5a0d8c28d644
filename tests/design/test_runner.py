"""The task runner: which back end a worker count picks, an embedded cluster's workers
forked from this process, and results filed by index whatever the completion order."""

from __future__ import annotations

import os
import sys

import pytest

from aerotri.design import runner
from aerotri.design.runner import backend_of, dask_available, local_start_method, run_tasks

needs_dask = pytest.mark.skipif(not dask_available(), reason="dask.distributed not installed")


def _square(x):
    return x * x


def _pid(_):
    return os.getpid()


@needs_dask
@pytest.mark.parametrize("workers, backend", [(0, "serial"), (1, "serial"), (2, "local"),
                                              (3, "local")])
def test_one_worker_runs_in_this_process(workers, backend):
    assert backend_of(workers, None) == backend


@needs_dask
def test_default_worker_count_is_the_cpu_count(monkeypatch):
    monkeypatch.setattr(runner.os, "cpu_count", lambda: 1)
    assert backend_of(None, None) == "serial"
    monkeypatch.setattr(runner.os, "cpu_count", lambda: 4)
    assert backend_of(None, None) == "local"


def test_serial_runs_in_index_order_in_this_process():
    got = []
    assert run_tasks(_pid, [(2, 3), (0, 5)], workers=1,
                     on_result=lambda i, r: got.append((i, r))) == "serial"
    assert got == [(2, os.getpid()), (0, os.getpid())]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork on Linux only")
def test_workers_are_forked_on_linux():
    assert local_start_method() == "fork"


def _imported_here(_):
    """Where the task ran, and whether it sees state set in this process before the run
    (a forked worker inherits it; a spawned one imports this module afresh)."""
    return os.getpid(), _MARK.get("set", False)


_MARK: dict = {}


@needs_dask
def test_local_cluster_runs_in_other_processes_forked_from_this_one():
    _MARK["set"] = True     # state a forked worker inherits, a spawned one does not
    got = {}
    try:
        backend = run_tasks(_imported_here, [(i, i) for i in range(4)], workers=2,
                            on_result=got.__setitem__)
    finally:
        _MARK.clear()
    assert backend == "local"
    assert sorted(got) == [0, 1, 2, 3]
    assert os.getpid() not in {pid for pid, _ in got.values()}
    forked = local_start_method() == "fork"
    assert all(inherited == forked for _, inherited in got.values())
