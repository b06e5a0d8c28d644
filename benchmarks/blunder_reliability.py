"""Masking of image blunders: found, good rejected, check RMS over the clean-ray check points.

For each block (the sample areas' presets area1..area6 and a 3-strip x 8-photo block) and
each blunder rate, a fixed list of seeds: ``round(rate * n)`` image observations are moved
by a size drawn uniformly in ``[--min-mm, --max-mm]`` (default 0.1-0.5 mm, as in issue 23)
in a random direction (the simulation's own blunders, rescaled from a stream of their own
seed), and the block is adjusted with ``run_block``'s default options, started at the
truth (``--start truth``: the blunder handling, not the start values, is measured) or with
the pipeline's own start values (``--start default``, as a user runs it).  Per case:

* ``found``: blunders on points with 3 or more rays rejected / all of them;
* ``good``: good observations rejected (points removed whole included);
* ``ratio``: 3-D check RMS over the check points whose own rays carry no blunder, over the
  clean block's (same seed, rate 0, same options and start) on the same points.

    PYTHONPATH=. python benchmarks/blunder_reliability.py [--blocks b3x8,area1,...]
        [--rates 0,0.01,0.03,0.05] [--seeds 1,2,3] [--start truth|default|both]

The last lines summarise each block and start: blunders missed (of them: under the
threshold even alone on the clean block, and not separable from another ray of their
point there, by :func:`alone`), good rejected, worst ratio.  ``--json FILE`` writes every
row; ``--markdown`` prints the table of docs/reliability.md (``--compare BEFORE.json``: a
run of the tree before beside it; ``--from-json FILE`` prints it without running):

    PYTHONPATH=. python benchmarks/blunder_reliability.py --start both --json after.json
    PYTHONPATH=. python benchmarks/blunder_reliability.py --from-json after.json \
        --compare before.json --markdown
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np

from aerotri.accuracy import CHECK_ROLES, point_differences
from aerotri.network import Network
from aerotri.pipeline.block import run_block
from aerotri.simulation import SimulationConfig, preset, simulate

THRESHOLD = 4.0
"""run_block's default rejection threshold."""
BLOCKS = ("b3x8", "area1", "area2", "area3", "area4", "area5", "area6")


def config(block: str, seed: int, rate: float) -> SimulationConfig:
    """The simulation of ``block`` with seed offset ``seed`` and blunder rate ``rate``
    (size 1 mm: rescaled by :func:`sized`)."""
    if block == "b3x8":
        return SimulationConfig(name="b3x8", n_strips=3, photos_per_strip=8, seed=seed,
                                sigma_mm=0.005, blunder_rate=rate, blunder_mm=1.0)
    base = preset(block)
    return replace(base, seed=base.seed + seed, blunder_rate=rate, blunder_mm=1.0)


def sized(sim, seed: int, lo: float, hi: float):
    """The block with each blunder's displacement scaled to a size uniform in [lo, hi] mm
    (the direction kept); returns (block, {(photo, point): size mm})."""
    img = sim.block.image
    if not sim.truth.blunders:
        return sim.block, {}
    rng = np.random.default_rng([seed, 23])
    pid = {p: i for i, p in enumerate(img.photo_ids)}
    qid = {q: j for j, q in enumerate(img.point_ids)}
    key = img.photo_idx * len(img.point_ids) + img.point_idx
    row_of = dict(zip(key.tolist(), range(len(key))))
    b = sim.truth.blunders
    rows = np.array([row_of[pid[x.photo] * len(img.point_ids) + qid[x.point]] for x in b])
    d = np.array([[x.dx_mm, x.dy_mm] for x in b])
    size = rng.uniform(lo, hi, len(b))
    xy = np.array(img.xy_mm, float)
    xy[rows] += d * (size / np.linalg.norm(d, axis=1) - 1.0)[:, None]
    block = replace(sim.block, image=replace(img, xy_mm=xy))
    return block, {(x.photo, x.point): float(s) for x, s in zip(b, size)}


def truth_network(truth) -> Network:
    return Network(truth.photo_ids, truth.R_photo_to_ground, truth.C_m, truth.point_ids,
                   truth.XYZ_m, frame="ground")


def adjust(block, sim, start: str):
    """run_block with default options, from the truth or from its own start values."""
    init = truth_network(sim.truth) if start == "truth" else None
    return run_block(block, initial=init, covariance="none")


def _check_d(run, block, ids):
    net = run.result.network
    keep = [p for p in ids if p in set(net.point_ids)]
    d = point_differences(keep, net.XYZ_m[[net.point_index(p) for p in keep]],
                          block.ground, roles=CHECK_ROLES)
    return dict(zip(d.ids, np.asarray(d.dXYZ_m, float)))


def rms(d: dict, ids) -> float:
    v = np.array([d[p] for p in ids if p in d])
    return float(np.sqrt(np.nanmean(np.sum(v ** 2, axis=1)))) if len(v) else float("nan")


def alone(block_name: str, seed: int, block, missed, clean_sim):
    """For each missed blunder, its test on the clean block with only that blunder, least
    squares from the truth, nothing rejected: (w of its ray, largest w of the point's
    other rays).  Below the threshold it cannot be found by any test at that threshold
    (it is under the block's minimal detectable blunder there); at or under the others'
    it cannot be told from them."""
    from aerotri.adjust.bundle import adjust_bundle
    img = clean_sim.block.image
    pid = {p: i for i, p in enumerate(img.photo_ids)}
    qid = {q: j for j, q in enumerate(img.point_ids)}
    out = []
    for p, q in missed:
        row = int(np.flatnonzero((img.photo_idx == pid[p]) & (img.point_idx == qid[q]))[0])
        xy = np.array(img.xy_mm, float)
        xy[row] = block.image.xy_mm[row]
        one = replace(clean_sim.block, image=replace(img, xy_mm=xy))
        res = adjust_bundle(one, truth_network(clean_sim.truth), covariance="none",
                            robust="none", reject_threshold=None)
        rows = [k for k, (a, b) in enumerate(zip(res.residual_photo, res.residual_point))
                if b == q]
        mine = [k for k in rows if res.residual_photo[k] == p][0]
        others = max((res.w[k] for k in rows if k != mine), default=0.0)
        out.append((float(res.w[mine]), float(others)))
    return out


def case(block_name: str, seed: int, rate: float, start: str, lo: float, hi: float,
         clean_d=None):
    sim = simulate(config(block_name, seed, rate))
    block, bl = sized(sim, seed, lo, hi)
    t0 = time.perf_counter()
    run = adjust(block, sim, start)
    dt = time.perf_counter() - t0
    img = block.image
    rays = np.bincount(img.point_idx, minlength=len(img.point_ids))
    n_rays = {q: int(rays[j]) for j, q in enumerate(img.point_ids)}
    rej = {(r.photo, r.point) for r in run.result.rejected}
    b3 = [k for k in bl if n_rays[k[1]] >= 3]
    missed = [k for k in b3 if k not in rej]
    good = [k for k in rej if k not in bl]
    d = _check_d(run, block, list(img.point_ids))
    bad_pts = {k[1] for k in bl}
    own_clean = [p for p in d if p not in bad_pts]
    out = dict(block=block_name, seed=seed, rate=rate, start=start, n_obs=len(img.xy_mm),
               n_blunders=len(bl), b3=len(b3), found=len(b3) - len(missed),
               missed=[f"{p}/{q} ({bl[(p, q)]:.2f} mm, {n_rays[q]} rays)" for p, q in missed],
               good=len(good), rejected=len(rej), rms_own=rms(d, own_clean),
               sigma0=float(run.result.sigma0), t=dt, d=d, own_clean=own_clean)
    if clean_d is not None:
        out["ratio"] = out["rms_own"] / rms(clean_d, own_clean)
    if missed:
        clean_sim = simulate(config(block_name, seed, 0.0))
        out["alone"] = alone(block_name, seed, block, missed, clean_sim)
        out["missed"] = [f"{m} alone w {w:.1f} / {o:.1f}"
                         for m, (w, o) in zip(out["missed"], out["alone"])]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", default=",".join(BLOCKS))
    ap.add_argument("--rates", default="0,0.01,0.03,0.05")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--start", default="truth", choices=("truth", "default", "both"))
    ap.add_argument("--min-mm", type=float, default=0.1)
    ap.add_argument("--max-mm", type=float, default=0.5)
    ap.add_argument("--json", default=None, help="write every row to this file")
    ap.add_argument("--markdown", action="store_true", help="print the table of "
                    "docs/reliability.md")
    ap.add_argument("--compare", default=None, help="with --markdown: the --json file of "
                    "a run on the tree before, beside")
    ap.add_argument("--from-json", default=None, help="no run: the rows of this --json "
                    "file (with --markdown)")
    a = ap.parse_args(argv)
    starts = ("truth", "default") if a.start == "both" else (a.start,)
    rates = [float(r) for r in a.rates.split(",")]
    if a.from_json:
        rows = json.load(open(a.from_json))
        before = json.load(open(a.compare)) if a.compare else None
        print(markdown(rows, before))
        return
    rows = []
    print("block  start    seed  rate  blunders  >=3 rays found  good rej  check RMS own-clean"
          " cm  ratio  sigma0      s  missed")
    for name in a.blocks.split(","):
        for start in starts:
            for seed in map(int, a.seeds.split(",")):
                clean = case(name, seed, 0.0, start, a.min_mm, a.max_mm)
                for rate in rates:
                    r = clean if rate == 0 else case(name, seed, rate, start, a.min_mm,
                                                     a.max_mm, clean["d"])
                    if rate == 0:
                        r = dict(r, ratio=1.0)
                    rows.append({k: v for k, v in r.items() if k not in ("d", "own_clean")})
                    print(f"{name:6} {start:8} {seed:4d} {rate:5.2f} {r['n_blunders']:9d}"
                          f"  {r['found']:6d}/{r['b3']:<6d}  {r['good']:8d}"
                          f"  {100 * r['rms_own']:19.1f}  {r['ratio']:5.2f}x"
                          f"  {r['sigma0']:6.2f} {r['t']:6.1f}  {', '.join(r['missed'])}",
                          flush=True)
    print()
    print("summary: block, start, rate: missed / blunders on >=3-ray points, good rejected,"
          " worst ratio")
    for name in a.blocks.split(","):
        for start in starts:
            for rate in rates:
                sel = [r for r in rows if r["block"] == name and r["start"] == start
                       and r["rate"] == rate]
                al = [x for r in sel for x in r.get("alone", [])]
                print(f"  {name:6} {start:8} {rate:4.2f}: "
                      f"{sum(r['b3'] - r['found'] for r in sel)}/{sum(r['b3'] for r in sel)}"
                      f" missed ({sum(w < THRESHOLD for w, _ in al)} under w {THRESHOLD:g}"
                      f" alone, {sum(w >= THRESHOLD and o >= 0.95 * w for w, o in al)} not"
                      f" separable), {sum(r['good'] for r in sel)} good rejected, worst "
                      f"{max(r['ratio'] for r in sel):.2f}x")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    if a.markdown:
        before = json.load(open(a.compare)) if a.compare else None
        print()
        print(markdown(rows, before))


def _agg(sel):
    """(found, total on >=3-ray points, good rejected, worst ratio, (missed under the
    threshold alone, not separable alone, the rest))."""
    b3, found = sum(r["b3"] for r in sel), sum(r["found"] for r in sel)
    al = [x for r in sel for x in r.get("alone", [])]
    under = sum(w < THRESHOLD for w, _ in al)
    tied = sum(w >= THRESHOLD and o >= 0.95 * w for w, o in al)
    return (found, b3, sum(r["good"] for r in sel), max(r["ratio"] for r in sel),
            (under, tied, b3 - found - under - tied))


def markdown(rows, before=None) -> str:
    """The tables of docs/reliability.md, one per start: per block and rate over the
    seeds, found / total, the missed ones by kind, good rejected, worst ratio (with
    ``before``: the same of the tree before, as ``before -> now``)."""
    out = []
    for start in dict.fromkeys(r["start"] for r in rows):
        out += ["", f"Start: {start}.", "",
                "| block | rate | seeds | found | missed: under w 4 alone / not separable "
                "/ other | good rejected | worst ratio |", "|---|---|---|---|---|---|---|"]
        keys = list(dict.fromkeys((r["block"], r["rate"]) for r in rows
                                  if r["start"] == start))
        for blk, rate in keys:
            sel = [r for r in rows if (r["block"], r["start"], r["rate"]) == (blk, start, rate)]
            f, n, g, q, why = _agg(sel)
            cells = [f"{f}/{n}", " / ".join(map(str, why)) if f < n else "-", str(g),
                     f"{q:.2f}x"]
            if before is not None:
                old = [r for r in before if (r["block"], r["start"], r["rate"])
                       == (blk, start, rate) and r["seed"] in {x["seed"] for x in sel}]
                if old:
                    fo, no, go, qo, _ = _agg(old)
                    cells = [f"{fo}/{no} -> {f}/{n}", cells[1], f"{go} -> {g}",
                             f"{qo:.2f}x -> {q:.2f}x"]
            seeds = ",".join(str(r["seed"]) for r in sel)
            out.append(f"| {blk} | {100 * rate:g} % | {seeds} | " + " | ".join(cells) + " |")
    return "\n".join(out)


if __name__ == "__main__":
    main()
