"""Throughput of the batched relative orientation.

Prints medians over several runs: models per second for a batch of 10,000 models of
12 points (5 um noise, tilts <= 2 deg, swings <= 5 deg), and the latency of one model.

    python benchmarks/bench_ro.py [--models 10000] [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aerotri.relative import (ROOptions, solve_batch, solve_batch_arrays,  # noqa: E402
                              solve_pair)
from tests.relative.synth import make_pair, random_theta1  # noqa: E402


def make_stack(m, n=12, seed=0):
    rng = np.random.default_rng(seed)
    L, R = [], []
    for _ in range(m):
        xl, xr, _ = make_pair(random_theta1(rng, 2.0, 5.0), n=n, rng=rng)
        L.append(xl)
        R.append(xr)
    L = np.array(L) + rng.normal(0, 0.005, (m, n, 2))
    R = np.array(R) + rng.normal(0, 0.005, (m, n, 2))
    return L, R


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", type=int, default=10_000)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args(argv)
    L, R = make_stack(a.models)
    configs = [
        ("lpi, propagated, tolerance, dorozhinsky (defaults)", ROOptions()),
        ("lpi, equal, no rejection, zero", ROOptions(weights="equal", reject="none",
                                                     init="zero")),
        ("lobanov, equal, no rejection, zero", ROOptions(method="lobanov", weights="equal",
                                                         reject="none", init="zero")),
        ("lpi, propagated, snooping, closed-form", ROOptions(reject="snooping",
                                                            init="closed-form")),
    ]
    print(f"{a.models} models of 12 points, median of {a.runs} runs")
    for name, opts in configs:
        times = []
        for _ in range(a.runs):
            t = time.perf_counter()
            res = solve_batch(L, R, 100.0, opts)
            times.append(time.perf_counter() - t)
        med = statistics.median(times)
        its = np.mean([r.iterations for r in res])
        arr = []
        for _ in range(a.runs):
            t = time.perf_counter()
            sol = solve_batch_arrays(L, R, 100.0, opts)
            arr.append(time.perf_counter() - t)
        mar = statistics.median(arr)
        print(f"  {name:52s} list of ROResult {a.models / med:8.0f} models/s "
              f"({med * 1e3:6.0f} ms); arrays {a.models / mar:8.0f} models/s "
              f"({mar * 1e3:6.0f} ms); {its:.2f} iterations, {int(sol.ok.sum())} ok")
    lat = []
    for i in range(max(20, a.runs)):
        t = time.perf_counter()
        solve_pair(L[i], R[i], 100.0, ROOptions())
        lat.append(time.perf_counter() - t)
    print(f"  latency of one model (defaults): {statistics.median(lat) * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
