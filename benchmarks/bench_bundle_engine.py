"""The bundle's engines side by side: gtsam, the Schur engine, and Ceres (pycolmap).

Blocks:

* ``sim1000``: the simulated 1,000-photo block of ``bench_block_scaling.py`` (20 strips of
  50 photos, 16-point models, perimeter control, ``--n-check`` check points, default 2,000
  as in issue 25; chained initial values).  Rows: the bare
  adjustment (``adjust_bundle`` with ``robust="none"``, ``reject_threshold=None``,
  ``covariance="none"``; ``AdjustmentResult.elapsed_s``) per engine; the default adjustment of
  ``aerotri block`` (Huber round, data snooping, check-point sigmas: ``adjust_bundle`` with
  ``AdjustOptions()``) per engine; pycolmap's bundle adjustment on the same observations and
  initial values, timed as build (the ``Reconstruction``) + solve;
* ``trafalgar``, ``ladybug``: the two real BAL problems of ``../shared/realdata/
  bal_trafalgar_ladybug`` with f, k1, k2 fixed at the file's values (k1, k2 removed from the
  observations by :func:`aerotri.exchange.bal.import_bal`), 1 px sigma, no gauge prior (the
  three solvers are Levenberg-Marquardt and damp the 7 free degrees of freedom), the
  observations behind their camera left out (as COLMAP does).  Rows: gtsam's LM on the
  graph of :mod:`aerotri.adjust.bundle` (points-first ordering), the Schur engine, Ceres.

Every repeat runs the rows one after the other (interleaved), so a change of the load hits
them alike; the table gives medians [min-max] and the ratios of medians.  Ceres is given the
same relative function tolerance as aerotri's LM (1e-8) and uses both cores.  The solutions
are compared (largest point difference, relative parameter difference, final costs).

    python benchmarks/bench_bundle_engine.py [--blocks sim1000,trafalgar,ladybug] [--repeat 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Timing, header, optional, ratio, table  # noqa: E402

BAL_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "realdata" / \
    "bal_trafalgar_ladybug"
BAL_FILES = {"trafalgar": "problem-21-11315-pre.txt", "ladybug": "problem-49-7776-pre.txt"}
PIXEL_UM = 10.0
D = np.diag([1.0, -1.0, -1.0])       # photo frame (z up) <-> COLMAP camera frame (z forward)


# ---------------------------------------------------------------------------------------
# pycolmap, generic: one camera per distinct f
# ---------------------------------------------------------------------------------------
def colmap_build(op, oq, xy_mm, f_mm, R, C, X, const=None):
    import pycolmap

    pix = PIXEL_UM / 1000.0
    rec = pycolmap.Reconstruction()
    cams = {}
    w = h = 20000
    for f in f_mm:
        if float(f) not in cams:
            cid = len(cams) + 1
            fpx = float(f) / pix
            cam = pycolmap.Camera(model="SIMPLE_PINHOLE", width=w, height=h,
                                  params=[fpx, w / 2, h / 2], camera_id=cid)
            rec.add_camera_with_trivial_rig(cam)
            cams[float(f)] = cid
    uv = np.column_stack([xy_mm[:, 0] / pix + w / 2, -xy_mm[:, 1] / pix + h / 2])
    order = np.argsort(op, kind="stable")
    starts = np.searchsorted(op[order], np.arange(len(R) + 1))
    obs_idx = np.empty(len(op), np.int64)
    for i in range(len(R)):
        rows = order[starts[i]:starts[i + 1]]
        obs_idx[rows] = np.arange(len(rows))
        Rcw = D @ R[i].T
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(Rcw), -Rcw @ C[i])
        im = pycolmap.Image(name=str(i), keypoints=uv[rows], camera_id=cams[float(f_mm[i])],
                            image_id=i + 1)
        rec.add_image_with_trivial_frame(im, pose)
    by_pt = np.argsort(oq, kind="stable")
    pstarts = np.searchsorted(oq[by_pt], np.arange(len(X) + 1))
    p3d = np.zeros(len(X), np.int64)
    for j in range(len(X)):
        rows = by_pt[pstarts[j]:pstarts[j + 1]]
        if rows.size == 0:
            continue
        tr = pycolmap.Track()
        for r in rows:
            tr.add_element(int(op[r]) + 1, int(obs_idx[r]))
        p3d[j] = rec.add_point3D(X[j], tr)
    cfg = pycolmap.BundleAdjustmentConfig()
    for i in rec.reg_image_ids():
        cfg.add_image(i)
    for c in cams.values():
        cfg.set_constant_cam_intrinsics(c)
    if const is not None:
        for j in np.flatnonzero(const):
            if p3d[j]:
                cfg.add_constant_point(int(p3d[j]))
    return rec, cfg, p3d


def colmap_solve(rec, cfg):
    import pycolmap

    opts = pycolmap.BundleAdjustmentOptions()
    opts.refine_focal_length = False
    opts.refine_principal_point = False
    opts.refine_extra_params = False
    opts.print_summary = False
    opts.ceres.solver_options.function_tolerance = 1e-8
    ba = pycolmap.create_default_bundle_adjuster(opts, cfg, rec)
    return ba.solve()


def colmap_points(rec, p3d):
    X = np.full((len(p3d), 3), np.nan)
    for j, pid in enumerate(p3d):
        if pid:
            X[j] = rec.point3D(int(pid)).xyz
    return X


# ---------------------------------------------------------------------------------------
# the simulated block
# ---------------------------------------------------------------------------------------
def sim_block(n_photos, seed, n_check):
    import tempfile

    from bench_block_scaling import ColmapProblem, config

    from aerotri.io.reader import read_block
    from aerotri.io.writer import write_block
    from aerotri.pipeline import ro_options_for
    from aerotri.pipeline.block import start_values
    from aerotri.simulation import simulate

    sim = simulate(config(n_photos, seed, n_check))
    with tempfile.TemporaryDirectory() as tmp:
        block = read_block(write_block(sim.block, Path(tmp) / "block"))
    net = start_values(block, ro_options_for(block)).network
    return block, net, ColmapProblem(block, net, sim.truth)


def bench_sim(n_photos, repeat, seed, colmap, n_check=2000):
    from aerotri.adjust import adjust_bundle
    from aerotri.adjust.options import AdjustOptions

    block, net, cp = sim_block(n_photos, seed, n_check)
    n_obs = len(block.image.photo_idx)
    n_chk = sum(r == "check" for r in block.ground.roles)
    print(f"# sim{n_photos}: {len(block.photos)} photos, {len(block.image.point_ids)} points "
          f"({n_chk} check), {n_obs} image points", flush=True)
    bare = dict(reject_threshold=None, covariance="none", robust="none")
    t = {k: [] for k in ("bare gtsam", "bare schur", "default gtsam", "default schur",
                         "ceres build", "ceres solve", "ceres build+solve")}
    cpu = {k: [] for k in t}
    res = {}

    def run(key, options):
        c0 = time.process_time()
        r = adjust_bundle(block, net, options)
        cpu[key].append(time.process_time() - c0)
        t[key].append(r.elapsed_s)
        res[key] = r

    for _ in range(repeat):
        for eng in ("gtsam", "schur"):
            run(f"bare {eng}", AdjustOptions(engine=eng, **bare))
        if colmap is not None:
            rec, p3d, summ = _timed_ceres(
                lambda: colmap_build(cp.op, cp.oq, cp.xy_mm, np.full(len(cp.R), cp.f_mm),
                                     cp.R, cp.C, cp.X, cp.const), t, cpu)
            res["ceres"] = (summ, colmap_points(rec, p3d))
        for eng in ("gtsam", "schur"):
            run(f"default {eng}", AdjustOptions(engine=eng))
    rows = []
    ref = {"bare": Timing(tuple(t["bare gtsam"])).median,
           "default": Timing(tuple(t["default gtsam"])).median}
    ceres = Timing(tuple(t["ceres build+solve"])).median if t["ceres build+solve"] else None
    for k, v in t.items():
        if not v:
            continue
        tm = Timing(tuple(v))
        r = res.get(k)
        it = r.iterations_total if r is not None and hasattr(r, "iterations_total") else ""
        if k.startswith("ceres"):
            it = res["ceres"][0].ceres_summary.num_successful_steps if k == "ceres solve" else ""
        rows.append((k, tm.fmt("s"), f"{Timing(tuple(cpu[k])).median:.3g}", it,
                     ratio(tm.median, ref.get(k.split()[0], np.nan)), ratio(tm.median, ceres)))
    print(table(rows, (f"sim{n_photos}", "wall seconds", "CPU s", "iterations",
                       "/ gtsam", "/ ceres")))
    for mode in ("bare", "default"):
        a, b = res[f"{mode} gtsam"], res[f"{mode} schur"]
        dX = np.max(np.abs(a.network.XYZ_m - b.network.XYZ_m))
        dC = np.max(np.abs(a.network.C_m - b.network.C_m))
        ds = (np.nanmax(np.abs(a.predicted_sigma_m - b.predicted_sigma_m) / a.predicted_sigma_m)
              if a.predicted_sigma_m.size else float("nan"))
        print(f"{mode}: schur vs gtsam: largest point difference {dX:.2e} m, centre {dC:.2e} m; "
              f"sigma0 {a.sigma0:.9f} / {b.sigma0:.9f}; final error {a.final_error:.9g} / "
              f"{b.final_error:.9g}; check-point sigmas relative {ds:.1e}; rejected "
              f"{len(a.rejected)} / {len(b.rejected)}")
    if "ceres" in res:
        Xc = res["ceres"][1]
        a = res["bare schur"].network
        Xa = dict(zip(a.point_ids, a.XYZ_m))
        common = [j for j, p in enumerate(cp.point_ids) if p in Xa and not cp.const[j]]
        dXc = np.nanmax(np.abs(np.array([Xa[cp.point_ids[j]] for j in common]) - Xc[common]))
        print(f"ceres vs schur (Ceres holds control fixed, aerotri weights it): largest tie "
              f"point difference {dXc:.3f} m")


# ---------------------------------------------------------------------------------------
# BAL
# ---------------------------------------------------------------------------------------
def bal_problem(path):
    from aerotri.exchange.bal import import_bal
    from aerotri.geometry.collinearity import photo_ray

    imp = import_bal(path, pixel_size_um=PIXEL_UM, sigma_mm=PIXEL_UM / 1000.0)
    blk = imp.block
    img = blk.image
    ex = blk.exterior
    from aerotri.geometry.rotations import opk_to_matrix

    photo_ids = tuple(blk.photos)
    opk = np.array([ex.opk_rad[ex.get(p)] for p in photo_ids])
    R = opk_to_matrix(opk[:, 0], opk[:, 1], opk[:, 2])
    C = np.array([ex.XYZ_m[ex.get(p)] for p in photo_ids])
    pmap = {p: i for i, p in enumerate(photo_ids)}
    op = np.array([pmap[p] for p in img.photo_ids])[img.photo_idx]
    pt_index = {p: j for j, p in enumerate(imp.point_ids)}
    oq = np.array([pt_index[p] for p in img.point_ids])[img.point_idx]
    X = np.asarray(imp.XYZ_m, float)
    xy = blk.image_xy_reduced(np.arange(len(op)))
    front = photo_ray(R[op], C[op], X[oq])[:, 2] < 0
    op, oq, xy = op[front], oq[front], xy[front]
    f = np.array([blk.camera_of(p).f_mm for p in photo_ids])
    return SimpleNamespace(photo_ids=photo_ids, R=R, C=C, X=X, op=op, oq=oq, xy=xy, f=f,
                           n_behind=int((~front).sum()))


def gtsam_bal(bp, max_iter=100):
    from aerotri.adjust import bundle as B

    prob = SimpleNamespace(photo_cam=[str(v) for v in bp.f], photo_f=bp.f,
                           photo_sigma=np.full(len(bp.f), PIXEL_UM / 1000.0), xy_mm=bp.xy,
                           obs_photo=bp.op, obs_point=bp.oq, photo_ids=bp.photo_ids,
                           control=[])
    t0 = time.perf_counter()
    graph = B._build_graph(prob, np.ones(len(bp.op), bool), "none", [], None)
    alive = np.ones(len(bp.X), bool)
    values = B._values(bp.R, bp.C, bp.X, alive)
    vals, it, e0, e1 = B._optimise(graph, values, len(bp.R), alive, max_iter)
    R, C, X = B._unpack(vals, len(bp.R), alive, bp.X)
    return time.perf_counter() - t0, it, e0, e1, X


def schur_bal(bp, max_iter=100):
    from aerotri.adjust.bundle import REL_ERROR_TOL
    from aerotri.adjust.engine import SchurEngine

    t0 = time.perf_counter()
    eng = SchurEngine(bp.op, bp.oq, bp.xy, bp.f, np.full(len(bp.f), PIXEL_UM / 1000.0),
                      len(bp.X))
    eng.set_problem(np.ones(len(bp.op), bool), [])
    run = eng.adjust(bp.R, bp.C, bp.X, max_iter=max_iter, rel_tol=REL_ERROR_TOL)
    return time.perf_counter() - t0, run.iterations, run.initial_error, run.final_error, run.X


def bench_bal(name, repeat, colmap, gtsam_repeat=None):
    path = BAL_DIR / BAL_FILES[name]
    if not path.exists():
        print(f"[skip] {path} is absent")
        return
    bp = bal_problem(path)
    print(f"# {name}: {len(bp.R)} cameras, {len(bp.X)} points, {len(bp.op)} observations in "
          f"front ({bp.n_behind} behind left out)", flush=True)
    t = {"gtsam LM": [], "schur": [], "ceres build": [], "ceres solve": [],
         "ceres build+solve": []}
    out = {}
    cpu = {k: [] for k in t}
    for rep in range(repeat):
        for key, fn in (("gtsam LM", gtsam_bal), ("schur", schur_bal)):
            if key == "gtsam LM" and gtsam_repeat is not None and rep >= gtsam_repeat:
                continue
            c0 = time.process_time()
            s, *out[key] = fn(bp)
            cpu[key].append(time.process_time() - c0)
            t[key].append(s)
        if colmap is not None:
            rec, p3d, summ = _timed_ceres(
                lambda: colmap_build(bp.op, bp.oq, bp.xy, bp.f, bp.R, bp.C, bp.X), t, cpu)
            cs = summ.ceres_summary
            out["ceres"] = (cs.num_successful_steps, cs.initial_cost, cs.final_cost,
                            colmap_points(rec, p3d))
    ceres = Timing(tuple(t["ceres build+solve"])).median if t["ceres build+solve"] else None
    gt = Timing(tuple(t["gtsam LM"])).median
    rows = []
    for k, v in t.items():
        if not v:
            continue
        tm = Timing(tuple(v))
        key = "ceres" if k.startswith("ceres") else k
        it, e0, e1 = (out[key][:3] if key in out else ("", np.nan, np.nan))
        show = k in ("gtsam LM", "schur", "ceres solve")
        rows.append((k, tm.fmt("s"), f"{Timing(tuple(cpu[k])).median:.3g}",
                     it if show else "", f"{e0:.6f}" if show else "",
                     f"{e1:.6f}" if show else "", ratio(tm.median, gt), ratio(tm.median, ceres)))
    print(table(rows, (name, "wall seconds", "CPU s", "iterations", "initial cost",
                       "final cost", "/ gtsam", "/ ceres")))
    Xg, Xs = out["gtsam LM"][3], out["schur"][3]
    scale = np.max(np.abs(Xg))
    print(f"schur vs gtsam: largest point difference {np.max(np.abs(Xg - Xs)):.2e} "
          f"(coordinates up to {scale:.3g}); final costs relative "
          f"{abs(out['gtsam LM'][2] - out['schur'][2]) / out['gtsam LM'][2]:.1e}")


def _timed_ceres(build, t, cpu):
    """Build a pycolmap problem (``build()`` -> reconstruction, config, point ids) and
    solve it with Ceres, appending the wall and CPU seconds of the build, the solve and
    both to ``t`` and ``cpu``; returns the reconstruction, point ids and summary."""
    c0, t0 = time.process_time(), time.perf_counter()
    rec, cfg, p3d = build()
    c1, t1 = time.process_time(), time.perf_counter()
    summ = colmap_solve(rec, cfg)
    c2, t2 = time.process_time(), time.perf_counter()
    for key, a, b, ca, cb in (("ceres build", t0, t1, c0, c1), ("ceres solve", t1, t2, c1, c2),
                              ("ceres build+solve", t0, t2, c0, c2)):
        t[key].append(b - a)
        cpu[key].append(cb - ca)
    return rec, p3d, summ


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--blocks", default="sim1000,trafalgar,ladybug")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-colmap", action="store_true")
    ap.add_argument("--gtsam-repeat", type=int, default=None,
                    help="runs of gtsam on the BAL problems (Ladybug takes it 92 iterations)")
    ap.add_argument("--n-check", type=int, default=2000,
                    help="check points of the simulated block (issue 25: 2,000)")
    a = ap.parse_args(argv)
    header("bundle engines: gtsam, Schur, Ceres (pycolmap); interleaved runs")
    colmap = None if a.no_colmap else optional("pycolmap")
    for b in a.blocks.split(","):
        if b.startswith("sim"):
            bench_sim(int(b[3:]), a.repeat, a.seed, colmap, a.n_check)
        else:
            bench_bal(b, a.repeat, colmap, a.gtsam_repeat)
        print(flush=True)


if __name__ == "__main__":
    main()
