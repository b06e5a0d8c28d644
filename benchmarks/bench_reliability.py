"""Check RMS of simulated blocks with image blunders under several blunder strategies.

Prints the table of docs/reliability.md: for each area preset, blunder rate and blunder
size, the check-point RMS (3-D, metres) relative to the clean block of the same geometry,
(least squares, nothing rejected), the number of rejected observations that were not
blunders (``g``) and the time of the adjustment; the second ratio counts only the check
points without a blunder on their own rays (a blunder on a two-ray check point moves it
undetectably).  The adjustments start from the truth:
the strategies are compared, not the start values.

    PYTHONPATH=. python benchmarks/bench_reliability.py [--areas area1,area5]
    PYTHONPATH=. python benchmarks/bench_reliability.py --control-blunders
        [--method independent-models]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from aerotri.accuracy import point_differences
from aerotri.adjust.bundle import adjust_bundle
from aerotri.network import Network
from aerotri.pipeline.block import run_block
from aerotri.simulation import preset, simulate

STRATEGIES = {
    "none/4": dict(robust="none", reject_threshold=4.0),
    "huber/4": dict(robust="huber", reject_threshold=4.0, robust_rounds="all"),
    "cauchy/4": dict(robust="cauchy", reject_threshold=4.0, robust_rounds="all"),
    "huber/none": dict(robust="huber", reject_threshold=None),
    "huber1/4": dict(robust="huber", reject_threshold=4.0, robust_rounds="first"),
    "cauchy1/4": dict(robust="cauchy", reject_threshold=4.0, robust_rounds="first"),
}
"""robust kernel / threshold; ``1``: the kernel in the first round only, then least
squares (``robust_rounds="first"``, the default of run_block with Huber)."""
REFERENCE = dict(robust="none", reject_threshold=None)
"""The clean block's reference: least squares, nothing rejected."""


def _rms3(sim, res, clean_only=False):
    """3-D RMS of the check points (only those without a blunder on their own rays)."""
    net = res.network
    bad = {b.point for b in sim.truth.blunders} if clean_only else set()
    ids = [p for p in net.point_ids if p not in bad]
    d = point_differences(ids, net.XYZ_m[[net.point_index(p) for p in ids]],
                          sim.block.ground).dXYZ_m
    return float(np.sqrt(np.nanmean(np.sum(np.asarray(d, float) ** 2, axis=1))))


def truth_network(sim) -> Network:
    """The simulation's truth as initial values (the strategies, not the start, are
    compared; chaining fails on some of these blocks)."""
    t = sim.truth
    return Network(t.photo_ids, t.R_photo_to_ground, t.C_m, t.point_ids, t.XYZ_m,
                   frame="ground")


def _adjust(method: str, sim, **kw):
    """The adjustment of ``method`` from the truth: the bundle with run_block's default
    kernel (Huber first), or run_block's independent models (their relative orientations
    and models from the block, no kernel)."""
    if method == "bundle":
        return adjust_bundle(sim.block, truth_network(sim), covariance="none",
                             robust="huber" if kw.get("reject_threshold") else "none", **kw)
    return run_block(sim.block, method=method, initial=truth_network(sim), covariance="none",
                     **kw).result


def control_table(areas, seeds=(0, 1, 2), method: str = "bundle"):
    """Control blunders (2 m, one point, in Z and in plan): found, named, check RMS."""
    print("area   seed axis  blunder  found  rejected  named  check RMS / clean (plain LS)")
    for area in areas:
        for seed in seeds:
            base = preset(area)
            clean = simulate(replace(base, seed=base.seed + seed, blunder_rate=0.0,
                                     control="block"))
            ref = _rms3(clean, _adjust(method, clean, reject_threshold=4.0))
            for axis in ("z", "xy"):
                sim = simulate(replace(base, seed=base.seed + seed, blunder_rate=0.0,
                                       control="block", control_blunders=1,
                                       control_blunder_m=2.0, control_blunder_axis=axis))
                (bad,) = sim.truth.control_blunders
                res = _adjust(method, sim, reject_threshold=4.0)
                plain = _adjust(method, sim, reject_threshold=None)
                t = {c.point: c for c in res.control_tests}[bad.point]
                named = any(w.startswith(f"control point {bad.point} ") for w in res.warnings)
                others = [c.point for c in res.control_tests if c.suspect and c.point != bad.point]
                print(f"{area:6} {seed:4d} {axis:4} {bad.point:>8}  {str(t.suspect):5}  "
                      f"{t.rejected or '-':8}  {str(named):5}  "
                      f"{_rms3(sim, res) / ref:5.2f}x ({_rms3(sim, plain) / ref:5.2f}x)"
                      f"{'  also suspect: ' + ', '.join(others) if others else ''}",
                      flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--areas", default="area1,area5")
    ap.add_argument("--rates", default="0,0.01,0.03,0.05")
    ap.add_argument("--sizes-mm", default="0.1,0.3")
    ap.add_argument("--strategies", default=",".join(STRATEGIES))
    ap.add_argument("--legacy", action="store_true",
                    help="for a tree before robust_rounds existed (all rounds robust)")
    ap.add_argument("--control-blunders", action="store_true",
                    help="the control-blunder table instead")
    ap.add_argument("--method", default="bundle", choices=("bundle", "independent-models"),
                    help="adjustment of the control-blunder table")
    a = ap.parse_args(argv)
    if a.control_blunders:
        control_table(a.areas.split(","), method=a.method)
        return
    strategies = a.strategies.split(",")
    print("area   rate  mm   " + "  ".join(f"{s:>23}" for s in strategies))
    for area in a.areas.split(","):
        clean = {}
        for rate in map(float, a.rates.split(",")):
            for mm in map(float, a.sizes_mm.split(",")):
                if rate == 0 and mm != float(a.sizes_mm.split(",")[0]):
                    continue
                sim = simulate(preset(area, blunder_rate=rate, blunder_mm=mm))
                if rate == 0:
                    ref = _rms3(sim, adjust_bundle(sim.block, truth_network(sim),
                                                   covariance="none", **REFERENCE))
                bad = {(b.photo, b.point) for b in sim.truth.blunders}
                cells = []
                for s in strategies:
                    t0 = time.perf_counter()
                    kw = dict(STRATEGIES[s])
                    if a.legacy:
                        kw.pop("robust_rounds", None)
                    res = adjust_bundle(sim.block, truth_network(sim), covariance="none",
                                        **kw)
                    dt = time.perf_counter() - t0
                    rms = _rms3(sim, res)
                    rms_c = _rms3(sim, res, clean_only=True)
                    if rate == 0:
                        clean[s] = rms
                    good_rej = sum((r.photo, r.point) not in bad for r in res.rejected)
                    cells.append(f"{rms / ref:5.2f}x {rms_c / ref:5.2f}x {good_rej:3d}g {dt:4.1f}s")
                print(f"{area:6} {rate:4.2f} {mm:4.2f} " + "  ".join(f"{c:>23}" for c in cells),
                      flush=True)
        print(f"{area} clean 3-D check RMS (m): least squares {ref:.3f}, "
              + ", ".join(f"{s} {v:.3f}" for s, v in clean.items()), flush=True)


if __name__ == "__main__":
    main()
