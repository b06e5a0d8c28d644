"""Cost of the GNSS/IMU factors in the bundle (docs/gnss.md, "Cost").

area1's geometry (96 photos, ~3,000 image observations) with 4 corner control points and
height chains, GNSS simulated with per-strip shifts and drifts (the study's
``GNSS_ERRORS``), with and without IMU.  ``adjust_bundle`` from the same start values
(Huber round, then snooping at w > 4), median of ``--repeat`` runs, for no GNSS and
``--gnss none`` (C++ ``GPSFactorArm``), ``shift``, ``shift-drift`` (``CustomFactor``).

    python benchmarks/bench_gnss.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

from aerotri.adjust.bundle import adjust_bundle
from aerotri.pipeline.block import start_values
from aerotri.simulation import preset, simulate
from aerotri.study.gnss import GNSS_ERRORS


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    for imu in (False, True):
        b = simulate(preset("area1", control="corners-chains", imu=imu, **GNSS_ERRORS)).block
        init = start_values(b).network
        for mode in (None, "none", "shift", "shift-drift"):
            ts = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                r = adjust_bundle(b, init, gnss=mode, robust="huber", reject_threshold=4.0)
                ts.append(time.perf_counter() - t)
            print(f"imu={imu!s:5} gnss={mode!s:11}: median {statistics.median(ts):.2f} s "
                  f"[{min(ts):.2f}-{max(ts):.2f}], {r.iterations_total} LM iterations")


if __name__ == "__main__":
    main()
