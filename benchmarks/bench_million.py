"""The 1.12-million-observation block of issue 25: time and peak memory of `aerotri block`.

The demo block's 12 photos at their true orientations (sample_blocks/demo/truth) with
``--points`` random tie points on its terrain (the height interpolated linearly in the
truth points, nearest outside them), each measured with ``--noise-um`` of Gaussian noise
on every photo whose format holds it, kept when it is on 2 photos or more; the demo's
control and check points as given.  Start values: exterior.csv (the truth), so no relative
orientation or chaining runs.  The block is written to ``--out`` (reused when it is there
with the same settings), then ``aerotri block`` runs with the default options (or the
``--args`` given) in a fresh process, ``--repeat`` times; its wall time and peak resident
memory (``ru_maxrss`` of the child) are printed with the machine's load.

    PYTHONPATH=. python benchmarks/bench_million.py --out /tmp/million
    PYTHONPATH=. python benchmarks/bench_million.py --out /tmp/million --args "--engine gtsam"
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "sample_blocks" / "demo"


def make_block(out: Path, n_points: int, noise_um: float, seed: int) -> dict:
    """Write the block; return its counts."""
    from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

    import aerotri
    from aerotri.geometry.collinearity import project_mm
    from aerotri.geometry.rotations import opk_to_matrix

    stamp = {"points": n_points, "noise_um": noise_um, "seed": seed}
    done = out / "bench_million.json"
    if done.is_file() and json.loads(done.read_text()).get("settings") == stamp:
        return json.loads(done.read_text())["counts"]
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(DEMO, out, ignore=shutil.ignore_patterns("truth"))
    shutil.copy(DEMO / "truth" / "exterior.csv", out / "exterior.csv")
    block = aerotri.read_block(out)
    cam = next(iter(block.cameras.values()))
    e = block.exterior
    R = opk_to_matrix(*e.opk_rad.T)
    C = e.XYZ_m
    truth = np.genfromtxt(DEMO / "truth" / "points.csv", delimiter=",", names=True,
                          dtype=None, encoding="utf-8")
    txy = np.c_[truth["X"], truth["Y"]]
    lin = LinearNDInterpolator(txy, truth["Z"])
    near = NearestNDInterpolator(txy, truth["Z"])
    rng = np.random.default_rng(seed)
    lo, hi = txy.min(axis=0), txy.max(axis=0)
    xy = rng.uniform(lo, hi, (n_points, 2))
    z = lin(xy)
    z = np.where(np.isfinite(z), z, near(xy))
    X = np.c_[xy, z]
    half = np.asarray(cam.format_mm, float) / 2.0
    obs = []
    for i in range(len(e.photo_ids)):
        p, v = project_mm(R[i], C[i], X, cam.f_mm, return_ray=True)
        inside = (v[:, 2] < 0) & np.all(np.abs(p) < half, axis=1)
        k = np.flatnonzero(inside)
        obs.append((np.full(k.size, i), k, p[k] + rng.normal(0, noise_um / 1000, (k.size, 2))))
    ph = np.concatenate([o[0] for o in obs])
    pt = np.concatenate([o[1] for o in obs])
    xy_mm = np.concatenate([o[2] for o in obs])
    keep = np.bincount(pt, minlength=n_points)[pt] >= 2
    ph, pt, xy_mm = ph[keep], pt[keep], xy_mm[keep]
    old = (out / "image_points.csv").read_text().splitlines()
    with open(out / "image_points.csv", "w") as f:
        f.write("\n".join(old) + "\n")
        names = np.char.add("t", np.arange(n_points).astype(str))
        photo_names = np.array(e.photo_ids)
        rows = np.char.add(np.char.add(photo_names[ph], ","), names[pt])
        np.savetxt(f, np.c_[rows, np.char.mod("%.6f", xy_mm[:, 0]),
                            np.char.mod("%.6f", xy_mm[:, 1])], fmt="%s", delimiter=",")
    counts = {"photos": len(e.photo_ids), "tie_points": int(np.unique(pt).size),
              "observations": int(len(ph) + len(old) - 1)}
    done.write_text(json.dumps({"settings": stamp, "counts": counts}))
    return counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--points", type=int, default=400_000)
    ap.add_argument("--noise-um", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--args", default="", help="options of aerotri block (quoted)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    counts = make_block(a.out, a.points, a.noise_um, a.seed)
    print(f"# block {a.out}: {counts['photos']} photos, {counts['tie_points']} tie points, "
          f"{counts['observations']} observations; ready in {time.perf_counter() - t0:.1f} s")
    print(f"# load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"command: aerotri block {a.out} {a.args} --json <tmp>")
    for k in range(a.repeat):
        js = a.out.parent / f".{a.out.name}.{os.getpid()}.json"
        cmd = [sys.executable, "-m", "aerotri", "block", str(a.out),
               *shlex.split(a.args), "--json", str(js), "-q"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
        rep = json.loads(js.read_text()) if js.is_file() else {}
        js.unlink(missing_ok=True)
        adj = rep.get("adjustment", {})
        print(f"run {k + 1}: exit {p.returncode}, wall {wall:.1f} s, CPU {cpu:.1f} s, peak RSS "
              f"{after.ru_maxrss / 1024 ** 2:.2f} GB (largest child so far), sigma0 "
              f"{adj.get('sigma0', float('nan')):.4f}, adjustment {adj.get('elapsed_s', '-')} s, "
              f"verdict {rep.get('verdict', {}).get('status', '-')}")
        if p.returncode not in (0, 3):
            print(p.stderr[-2000:])
    return 0


if __name__ == "__main__":
    sys.exit(main())
