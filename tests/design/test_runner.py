"""The task runner: which back end a worker count picks, the warm-up before an embedded
cluster forks its workers, and results filed by index whatever the completion order."""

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


def test_serial_runs_in_index_order_without_warm_up():
    got, warm = [], []
    assert run_tasks(_square, [(2, 3), (0, 5)], workers=1, on_result=lambda i, r:
                     got.append((i, r)), warm_up=lambda: warm.append(1)) == "serial"
    assert got == [(2, 9), (0, 25)] and warm == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork on Linux only")
def test_workers_are_forked_on_linux():
    assert local_start_method() == "fork"


@needs_dask
def test_local_cluster_warms_up_here_then_runs_in_other_processes():
    warm, got = [], {}
    backend = run_tasks(_pid, [(i, i) for i in range(4)], workers=2,
                        on_result=got.__setitem__, warm_up=lambda: warm.append(os.getpid()))
    assert backend == "local"
    assert warm == [os.getpid()] if local_start_method() == "fork" else warm == []
    assert sorted(got) == [0, 1, 2, 3] and os.getpid() not in got.values()
