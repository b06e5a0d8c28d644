"""A study through ``--scheduler``: a Dask scheduler and two workers started as separate
processes on loopback, shut down in a finally."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.design.montecarlo import Study, run_study
from aerotri.design.runner import dask_available
from tests.design.conftest import small_design

pytestmark = pytest.mark.skipif(not dask_available(), reason="dask.distributed not installed")

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 60


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_workers(address, n):
    from dask.distributed import Client

    with Client(address, timeout=START_TIMEOUT_S) as c:
        c.wait_for_workers(n, timeout=START_TIMEOUT_S)


def test_study_through_an_external_scheduler(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    log = open(tmp_path / "dask.log", "w")
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port",
             str(port), "--no-dashboard"], env=env, stdout=log, stderr=log))
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1",
                 "--host", "127.0.0.1", "--no-dashboard"], env=env, stdout=log, stderr=log))
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            try:
                _wait_for_workers(address, 2)
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        st = Study(small_design(name="remote"), runs=4, seed=21, block_only=True)
        out = run_study(st, tmp_path / "remote", scheduler=address)
        assert (out.backend, out.computed) == ("scheduler", 4)
        ref = run_study(st, tmp_path / "serial", workers=0)
        for i in range(4):
            name = f"results/{i:06d}.json"
            assert (tmp_path / "remote" / name).read_bytes() == \
                (tmp_path / "serial" / name).read_bytes()
        assert out.summary == ref.summary
        # the same through the command line's --scheduler
        design = tmp_path / "design.toml"
        design.write_text('name = "remote-cli"\nseed = 11\nn_strips = 2\n'
                          'photos_per_strip = 5\nn_check = 6\nrelief_m = 20.0\n')
        runs = {}
        for name, opt in (("cli-remote", ["--scheduler", address]), ("cli-serial", ["--serial"])):
            r = CliRunner().invoke(cli, ["-q", "montecarlo", "--design", str(design), "--runs",
                                         "2", "--block-only", "--out", str(tmp_path / name),
                                         *opt])
            assert r.exit_code == 0, r.output
            runs[name] = json.loads((tmp_path / name / "timings.json").read_text())
        assert runs["cli-remote"]["backend"] == "scheduler"
        for f in ("results/000000.json", "results/000001.json"):
            assert (tmp_path / "cli-remote" / f).read_bytes() == \
                (tmp_path / "cli-serial" / f).read_bytes()
        # the summaries differ only in their provenance (the command lines)
        a, b = (json.loads((tmp_path / n / "summary.json").read_text())
                for n in ("cli-remote", "cli-serial"))
        assert a.pop("provenance") != b.pop("provenance") and a == b
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        log.close()
