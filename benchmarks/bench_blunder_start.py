"""Image blunders with the whole default path: start values from chaining (or block growing
where chaining fails), then ``run_block``'s default adjustment.

``bench_reliability.py`` starts its adjustments from the truth to compare the blunder
strategies; here the start values are the pipeline's own, as a user gets them.  Blocks:
``bench_block_scaling.config`` (perimeter control, 20 check points, sigma 5 um) with
``blunder_rate`` of the image points moved by ``blunder_mm`` in a random direction.  Each
row: how the start values were made, the initial photo-centre error against the truth
(median / max, m), the check RMS (m_x, m_y, m_z, cm) and its 3-D RMS relative to the
clean block of the same seed, the observations rejected, LM iterations and time.

    PYTHONPATH=. python benchmarks/bench_blunder_start.py [--photos 1000] [--seeds 1,2]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
from bench_block_scaling import config

from aerotri.accuracy import accuracy
from aerotri.pipeline import ro_options_for
from aerotri.pipeline.block import run_block, start_values
from aerotri.simulation import simulate


def one(n_photos: int, seed: int, rate: float, size_mm: float):
    cfg = replace(config(n_photos, seed), blunder_rate=rate, blunder_mm=size_mm)
    sim = simulate(cfg)
    block = sim.block
    opts = ro_options_for(block)
    t0 = time.perf_counter()
    start = start_values(block, opts)
    net, warn = start.network, start.warnings
    grown = any("block growing" in w for w in warn)
    true_c = dict(zip(sim.truth.photo_ids, sim.truth.C_m))
    dc = np.linalg.norm([net.C_m[i] - true_c[p] for i, p in enumerate(net.photo_ids)], axis=1)
    run = run_block(block, ro=opts, initial=net)
    a = accuracy(run.check)
    # the check points without a blunder on their own rays (a blunder along the base of
    # a two-ray point moves it with redundancy 0: no test sees it)
    bad = {b.point for b in sim.truth.blunders}
    d = np.asarray(run.check.dXYZ_m, float)[[p not in bad for p in run.check.ids]]
    own = float(np.sqrt(np.nanmean(np.sum(d ** 2, axis=1)))) if len(d) else float("nan")
    return dict(own=own, start="grown" if grown else "chained", dc_med=float(np.median(dc)),
                dc_max=float(dc.max()), m=(a.m_x, a.m_y, a.m_z),
                rms3=float(np.sqrt(np.nanmean(np.sum(np.asarray(run.check.dXYZ_m, float) ** 2,
                                                     axis=1)))),
                rejected=len(run.result.rejected), iters=run.result.iterations_total,
                t=time.perf_counter() - t0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photos", type=int, default=1000)
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--rates", default="0.01,0.03,0.05")
    ap.add_argument("--sizes-mm", default="0.1,0.5")
    a = ap.parse_args(argv)
    print("photos seed  rate    mm  start     dC med/max m   m_x   m_y   m_z cm  3-D/clean"
          " (own rays clean)  rejected  iter      s")
    for seed in map(int, a.seeds.split(",")):
        cases = [(0.0, 0.1)] + [(float(r), float(s)) for r in a.rates.split(",")
                                for s in a.sizes_mm.split(",")]
        clean = None
        for rate, size in cases:
            r = one(a.photos, seed, rate, size)
            clean = (r["rms3"], r["own"]) if clean is None else clean
            print(f"{a.photos:6d} {seed:4d} {rate:5.2f} {size:5.2f}  {r['start']:8} "
                  f"{r['dc_med']:7.1f}/{r['dc_max']:<9.1f} "
                  + " ".join(f"{100 * m:5.1f}" for m in r["m"])
                  + f"  {r['rms3'] / clean[0]:5.2f}x / {r['own'] / clean[1]:4.2f}x"
                  f"  {r['rejected']:8d}  {r['iters']:4d}"
                  f"  {r['t']:5.1f}", flush=True)


if __name__ == "__main__":
    main()
