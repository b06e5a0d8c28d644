"""Block adjustment scaling: aerotri (gtsam) beside pycolmap (Ceres) on the same blocks.

Simulated blocks (aerotri.simulation design: f = 100 mm, 180 mm frame, H = 800 m by default,
60 / 30 % overlap, 16-point models, i.e. ~56 image coordinates per photo, perimeter
control = layout ``block``, sigma 5 um) of 160 / 1,000 / 5,000 / 20,000 photos.

For each size the script times, median [min-max] of ``--repeat`` runs where marked:

* ``sim``: making the block (see "generator" below);
* the ``aerotri block`` path, from the block directory on disk to the written report, split
  into ``read`` (read_block), ``chain`` (RO of every model + strip and block chaining =
  initial values), ``adjust`` (run_block with the command's defaults: rejection at w > 4,
  check-point covariances) and ``report`` (summary, JSON, CSV, PNG of --report), plus the
  whole command in a fresh process (``aerotri block DIR --report OUT``, Python start-up
  included);
* ``aerotri LM`` (repeated): ``adjust_bundle`` alone from the same initial values with no
  rejection and no covariance -- the like-for-like number for a Ceres bundle adjustment;
* ``pycolmap BA`` (repeated): ``pycolmap.bundle_adjustment`` (Ceres, default solver
  choice) on a Reconstruction holding the same observations and the same initial values:
  one PINHOLE camera in 10 um pixels, intrinsics constant, every control point (any role)
  held constant at its known coordinates (the unknown component of a horizontal or
  vertical point at its true value: pycolmap has no per-axis point prior), tie and
  check points free.  Building the
  Reconstruction is timed apart (``colmap build``).

Peak memory is the resident set of the process sampled during each call (C++ included):
the whole process (block, initial values, earlier stages' leftovers), not the call's own
increase; the RSS before the LM call is printed as the baseline.  The growth exponent is the slope
of log(time) on log(photos) over the sizes run.

Generator: ``aerotri.simulation.simulate`` (each point projected only into the photos near it,
about linear in time and memory).

Run:  python benchmarks/bench_block_scaling.py [--sizes 160,1000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from common import Timing, fit_exponent, header, optional, peak_rss_during, ratio, table

PIXEL_MM = 0.01
SHAPES = {160: (8, 20), 1000: (20, 50), 5000: (50, 100), 20000: (100, 200)}
D = np.diag([1.0, -1.0, -1.0])        # photo frame (z up) <-> COLMAP camera frame (z forward)


def shape_of(n_photos: int) -> tuple[int, int]:
    """(strips, photos per strip) of a block of about n_photos photos, 2.5 photos per
    strip for every strip (a block about as long as wide on the ground)."""
    if n_photos in SHAPES:
        return SHAPES[n_photos]
    s = max(2, round(np.sqrt(n_photos / 2.5)))
    return s, max(2, round(n_photos / s))


def config(n_photos: int, seed: int = 1, n_check: int = 20):
    from aerotri.simulation import SimulationConfig

    ns, pp = shape_of(n_photos)
    return SimulationConfig(name=f"scaling{ns * pp}", seed=seed, n_strips=ns,
                            photos_per_strip=pp, tie_points=16, control="block",
                            n_check=n_check, sigma_mm=0.005)


# ---------------------------------------------------------------------------------------
# pycolmap
# ---------------------------------------------------------------------------------------
class ColmapProblem:
    """The observations and initial values of one block in pycolmap's terms."""

    def __init__(self, block, initial, truth=None):
        img = block.image
        ph_index = {p: i for i, p in enumerate(initial.photo_ids)}
        pt_index = {p: j for j, p in enumerate(initial.point_ids)}
        op = np.array([ph_index.get(p, -1) for p in img.photo_ids])[img.photo_idx]
        oq = np.array([pt_index.get(p, -1) for p in img.point_ids])[img.point_idx]
        keep = (op >= 0) & (oq >= 0)
        rays = np.bincount(oq[keep], minlength=len(initial.point_ids))
        keep &= (oq >= 0) & (rays[np.maximum(oq, 0)] >= 2)
        self.rows = np.flatnonzero(keep)
        self.op, self.oq = op[self.rows], oq[self.rows]
        self.xy_mm = block.image_xy_reduced(self.rows)
        self.f_mm = block.camera_of(initial.photo_ids[0]).f_mm
        self.R, self.C = initial.R_photo_to_frame, initial.C_m
        X = np.array(initial.XYZ_m, float, copy=True)
        const = np.zeros(len(X), bool)
        g = block.ground
        true_of = dict(zip(truth.point_ids, truth.XYZ_m)) if truth is not None else {}
        for k, (pid, r) in enumerate(zip(g.ids, g.roles)):
            j = pt_index.get(pid)
            if j is None or r == "check":
                continue
            known = np.isfinite(g.XYZ_m[k])
            X[j, known] = g.XYZ_m[k, known]
            if pid in true_of and not known.all():
                # pycolmap has no per-axis point prior: the component a horizontal or
                # vertical control point lacks is held at its true value
                X[j, ~known] = true_of[pid][~known]
            const[j] = True
        self.X, self.const = X, const
        self.point_ids = initial.point_ids

    def reconstruction(self):
        import pycolmap

        rec = pycolmap.Reconstruction()
        fpx = self.f_mm / PIXEL_MM
        w = h = int(180 / PIXEL_MM)
        cam = pycolmap.Camera(model="PINHOLE", width=w, height=h,
                              params=[fpx, fpx, w / 2, h / 2], camera_id=1)
        rec.add_camera_with_trivial_rig(cam)
        uv = np.column_stack([self.xy_mm[:, 0] / PIXEL_MM + w / 2,
                              -self.xy_mm[:, 1] / PIXEL_MM + h / 2])
        order = np.argsort(self.op, kind="stable")
        starts = np.searchsorted(self.op[order], np.arange(len(self.R) + 1))
        obs_idx = np.empty(len(self.op), np.int64)        # point2D index within its image
        for i in range(len(self.R)):
            rows = order[starts[i]:starts[i + 1]]
            obs_idx[rows] = np.arange(len(rows))
            Rcw = D @ self.R[i].T
            pose = pycolmap.Rigid3d(pycolmap.Rotation3d(Rcw), -Rcw @ self.C[i])
            im = pycolmap.Image(name=str(i), keypoints=uv[rows], camera_id=1,
                                image_id=i + 1)
            rec.add_image_with_trivial_frame(im, pose)
        by_pt = np.argsort(self.oq, kind="stable")
        pstarts = np.searchsorted(self.oq[by_pt], np.arange(len(self.X) + 1))
        self.p3d = np.zeros(len(self.X), np.int64)
        for j in range(len(self.X)):
            rows = by_pt[pstarts[j]:pstarts[j + 1]]
            if rows.size == 0:
                continue
            tr = pycolmap.Track()
            for r in rows:
                tr.add_element(int(self.op[r]) + 1, int(obs_idx[r]))
            self.p3d[j] = rec.add_point3D(self.X[j], tr)
        return rec

    def config(self, rec):
        import pycolmap

        cfg = pycolmap.BundleAdjustmentConfig()
        for i in rec.reg_image_ids():
            cfg.add_image(i)
        cfg.set_constant_cam_intrinsics(1)
        for j in np.flatnonzero(self.const):
            if self.p3d[j]:
                cfg.add_constant_point(int(self.p3d[j]))
        return cfg

    def points(self, rec):
        X = np.full((len(self.X), 3), np.nan)
        for j, pid in enumerate(self.p3d):
            if pid:
                X[j] = rec.point3D(int(pid)).xyz
        return X


def colmap_adjust(prob, rec):
    """Ceres bundle adjustment of ``rec`` in place; returns the summary."""
    import pycolmap

    opts = pycolmap.BundleAdjustmentOptions()
    opts.refine_focal_length = False
    opts.refine_principal_point = False
    opts.refine_extra_params = False
    opts.print_summary = False
    ba = pycolmap.create_default_bundle_adjuster(opts, prob.config(rec), rec)
    return ba.solve()


# ---------------------------------------------------------------------------------------
def perturbed_network(sim, seed, sigma_C_m=0.5, sigma_angle_arcsec=20.0, sigma_X_m=0.3):
    """Initial values without chaining (for sizes where chaining is too slow to wait for):
    the true photos and points with normal errors of about the size chaining leaves."""
    from aerotri.geometry.rotations import opk_to_matrix
    from aerotri.network import Network

    rng = np.random.default_rng(seed + 1000)
    t = sim.truth
    n = len(t.photo_ids)
    w = np.radians(sigma_angle_arcsec / 3600.0) * rng.standard_normal((n, 3))
    dR = opk_to_matrix(w[:, 0], w[:, 1], w[:, 2])
    R = np.einsum("nij,njk->nik", t.R_photo_to_ground, dR)
    C = t.C_m + sigma_C_m * rng.standard_normal((n, 3))
    X = t.XYZ_m + sigma_X_m * rng.standard_normal(t.XYZ_m.shape)
    return Network(t.photo_ids, R, C, t.point_ids, X, frame="ground")


def profile_stages(block, opts, net, top=12):
    """cProfile of chaining and of the LM adjustment; prints the top entries."""
    import cProfile
    import pstats

    from aerotri.adjust import adjust_bundle
    from aerotri.pipeline.block import start_values

    for label, fn in (("chaining (start_values)", lambda: start_values(block, opts)),
                      ("LM adjustment (adjust_bundle, no rejection, no covariance)",
                       lambda: adjust_bundle(block, net, reject_threshold=None,
                                             covariance="none", robust="none"))):
        pr = cProfile.Profile()
        pr.enable()
        fn()
        pr.disable()
        print(f"\nprofile of {label}, {len(block.photos)} photos (top {top} by internal time)")
        pstats.Stats(pr, stream=sys.stdout).strip_dirs().sort_stats("tottime").print_stats(top)


def rms_vs_truth(ids, XYZ, truth):
    t = truth.point_xyz(ids)
    return float(np.sqrt(np.nanmean(np.sum((np.asarray(XYZ) - t) ** 2, 1))))


def measure(n_photos, a, colmap, rows, notes):
    from aerotri.adjust import adjust_bundle
    from aerotri.io.reader import read_block
    from aerotri.io.writer import write_block
    from aerotri.pipeline import ro_options_for
    from aerotri.pipeline.block import run_block, start_values
    from aerotri.simulation import simulate

    cfg = config(n_photos, a.seed, a.n_check)
    t0 = time.perf_counter()
    sim = simulate(cfg)
    t_sim = time.perf_counter() - t0
    n_ph = len(sim.block.photos)
    n_obs = len(sim.block.image.photo_idx)
    print(f"# {n_ph} photos ({cfg.n_strips} x {cfg.photos_per_strip}), "
          f"{len(sim.block.image.point_ids)} points ({cfg.n_check} check), {n_obs} image points = "
          f"{2 * n_obs / n_ph:.1f} coordinates per photo; generated in {t_sim:.2f} s",
          flush=True)
    work = Path(tempfile.mkdtemp(prefix="bench_block_"))
    try:
        bdir = write_block(sim.block, work / "block")
        # -- the aerotri block path, stage by stage -------------------------------------
        t0 = time.perf_counter()
        block = read_block(bdir)
        t_read = time.perf_counter() - t0
        opts = ro_options_for(block)
        nan = float("nan")
        t_chain = t_adj_cli = t_report = cli_total = t_proc = peak_c = nan
        warn = ()
        if a.init == "perturbed":
            net = perturbed_network(sim, a.seed)
            print("#   initial values: truth perturbed (no chaining, no block path)",
                  flush=True)
        else:
            peak_c, _, start = peak_rss_during(lambda: start_values(block, opts))
            net, warn = start.network, start.warnings
            t_chain = time.perf_counter() - t0 - t_read
            print(f"#   read {t_read:.2f} s, chain {t_chain:.2f} s", flush=True)
            t1 = time.perf_counter()
            run = run_block(block, ro=opts, initial=net, engine=a.engine)
            t_adj_cli = time.perf_counter() - t1
            print(f"#   adjust (CLI defaults) {t_adj_cli:.2f} s ({run.result.iterations_total} LM "
                  f"iterations, {len(run.result.rejected)} rejected)", flush=True)
            t1 = time.perf_counter()
            try:
                from aerotri.pipeline.report import write_report_dir
                from aerotri.report.tables import format_summary

                # what `aerotri block DIR --report OUT` writes: the directory holds
                # report.json (a separate --json would encode it a second time)
                title = f"{block.name}: benchmark"
                rep = run.report(block)
                format_summary(run, rep, title)
                write_report_dir(run, block, rep, work / "report", title)
                t_report = time.perf_counter() - t1
            except Exception as exc:  # noqa: BLE001 - keep the other measurements
                notes.append(f"report step failed at {n_ph} photos: {type(exc).__name__}: {exc}")
                t_report = float("nan")
            cli_total = t_read + t_chain + t_adj_cli + t_report
            print(f"#   report {t_report:.2f} s", flush=True)
            t_proc = float("nan")
            if a.cli_process:
                t1 = time.perf_counter()
                exe = shutil.which("aerotri", path=os.path.dirname(sys.executable)) or "aerotri"
                cp = subprocess.run([exe, "block", str(bdir), "--report", str(work / "report_cli"),
                                     "--engine", a.engine],
                                    check=False, capture_output=True, text=True)
                t_proc = time.perf_counter() - t1
                if cp.returncode != 0:
                    notes.append(f"aerotri block failed at {n_ph} photos: "
                                 f"{cp.stderr.strip()[-300:]}")
                    t_proc = float("nan")
        # -- like for like: the LM adjustment alone ----------------------------------------
        runs, res, peak_a = [], None, 0.0
        for _ in range(a.repeat):
            t1 = time.perf_counter()
            pk, bs, res = peak_rss_during(lambda: adjust_bundle(block, net, reject_threshold=None,
                                                                covariance="none", robust="none",
                                                                engine=a.engine))
            runs.append(time.perf_counter() - t1)
            peak_a = max(peak_a, pk)
            base_a = bs
        t_lm = Timing(tuple(runs))
        rms_a = rms_vs_truth(res.network.point_ids, res.network.XYZ_m, sim.truth)
        print(f"#   aerotri LM {t_lm.fmt('s')}, {res.iterations} iterations, sigma0 "
              f"{res.sigma0:.3f}, peak RSS {peak_a:.0f} MB (before {base_a:.0f} MB)", flush=True)
        row = {"photos": n_ph, "obs": n_obs, "sim": t_sim, "read": t_read, "chain": t_chain,
               "adjust_cli": t_adj_cli, "report": t_report, "cli_total": cli_total,
               "process": t_proc, "lm": t_lm, "lm_iter": res.iterations, "lm_mem": peak_a,
               "chain_mem": peak_c, "base": base_a, "rms_a": rms_a, "colmap": None, "build": nan,
               "colmap_mem": nan, "colmap_iter": None, "rms_c": nan, "dX": nan}
        # -- pycolmap ---------------------------------------------------------------------
        if colmap is not None:
            t1 = time.perf_counter()
            prob = ColmapProblem(block, net, sim.truth)
            prob.reconstruction()
            row["build"] = time.perf_counter() - t1
            runs, peak_p = [], 0.0
            for _ in range(a.repeat):
                rec = prob.reconstruction()
                t1 = time.perf_counter()
                pk, bs, summ = peak_rss_during(lambda r=rec: colmap_adjust(prob, r))
                runs.append(time.perf_counter() - t1)
                peak_p = max(peak_p, pk)
            row["colmap"] = Timing(tuple(runs))
            row["colmap_mem"] = peak_p
            cs = summ.ceres_summary
            row["colmap_iter"] = cs.num_successful_steps
            solver = str(cs.linear_solver_type_used).split(".")[-1]
            Xc = prob.points(rec)
            row["rms_c"] = rms_vs_truth(prob.point_ids, Xc, sim.truth)
            Xa = {p: x for p, x in zip(res.network.point_ids, res.network.XYZ_m)}
            common = [j for j, p in enumerate(prob.point_ids) if p in Xa and not prob.const[j]]
            row["dX"] = float(np.nanmax(np.abs(np.array([Xa[prob.point_ids[j]]
                                                         for j in common]) - Xc[common])))
            print(f"#   pycolmap BA {row['colmap'].fmt('s')} (build {row['build']:.2f} s), "
                  f"peak RSS {peak_p:.0f} MB; {cs.num_successful_steps} steps, {solver}, "
                  f"{cs.num_threads_used} threads, {str(cs.termination_type).split('.')[-1]}",
                  flush=True)
        rows.append(row)
        if a.profile:
            profile_stages(block, opts, net)
        if warn:
            notes.append(f"{n_ph} photos, chaining warnings: {'; '.join(map(str, warn))[:300]}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="160,1000",
                    help="photos per block, comma separated (160,1000,5000,20000)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each adjustment")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--n-check", type=int, default=20,
                    help="check points of each block (their marginal covariances are part of "
                         "the default adjustment; e.g. 2000 at 1,000 photos)")
    ap.add_argument("--no-cli-process", dest="cli_process", action="store_false",
                    help="do not also time `aerotri block` in a fresh process")
    ap.add_argument("--no-colmap", action="store_true")
    ap.add_argument("--engine", choices=("auto", "gtsam", "schur"), default="auto",
                    help="the bundle's solver (AdjustOptions.engine) of the aerotri rows")
    ap.add_argument("--init", choices=("chain", "perturbed"), default="chain",
                    help="initial values: aerotri's chaining (and the whole block path), or "
                         "the truth perturbed (LM vs Ceres only; for 20,000 photos)")
    ap.add_argument("--profile", action="store_true",
                    help="cProfile chaining and the LM adjustment at every size")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",") if s]
    colmap = None if a.no_colmap else optional("pycolmap")
    header("block adjustment scaling: aerotri (gtsam LM) vs pycolmap (Ceres)")
    notes = []
    rows = []
    for n in sizes:
        measure(n, a, colmap, rows, notes)

    def s(v):
        return "-" if v is None or not np.isfinite(v) else f"{v:.2f}"

    def share(r):
        ok = np.isfinite(r["cli_total"])
        return f"{100 * r['chain'] / r['cli_total']:.0f} %" if ok else "-"

    print()
    print("aerotri block path (one run each; seconds): read / chain (RO + chaining = initial "
          "values) / adjust (defaults: rejection, check covariances) / report; process = the "
          "whole command in a fresh Python")
    print(table([(r["photos"], r["obs"], s(r["sim"]), s(r["read"]), s(r["chain"]),
                  s(r["adjust_cli"]), s(r["report"]), s(r["cli_total"]), s(r["process"]),
                  share(r), s(r["chain_mem"]))
                 for r in rows],
                ("photos", "image pts", "sim", "read", "chain", "adjust", "report", "total",
                 "process", "chain share", "chain RSS MB")))
    print()
    print(f"bundle adjustment alone, same observations and initial values (median [min-max] of "
          f"{a.repeat} runs; MB = peak RSS of the process during the call; base = RSS before the "
          f"aerotri LM call; RMS = 3D point error vs truth, m; "
          f"max|dX| = largest aerotri-pycolmap difference of a free point, m)")
    print(table([(r["photos"], r["lm"].fmt("s"), r["lm_iter"], f"{r['base']:.0f}",
                  f"{r['lm_mem']:.0f}",
                  r["colmap"].fmt("s") if r["colmap"] else "-", r["colmap_iter"] or "-",
                  s(r["colmap_mem"]) if r["colmap"] else "-",
                  ratio(r["lm"].median, r["colmap"].median if r["colmap"] else None),
                  ratio(r["cli_total"], r["colmap"].median if r["colmap"] else None),
                  f"{r['rms_a']:.3f}", s(r["rms_c"]), f"{r['dX']:.1e}")
                 for r in rows],
                ("photos", "aerotri LM", "iter", "base MB", "MB", "pycolmap BA", "steps", "MB",
                 "LM/BA", "block path/BA", "RMS a", "RMS c", "max|dX|")))
    if len(rows) > 1:
        ph = [r["photos"] for r in rows]
        print()
        print("growth exponent (time ~ photos^k, fitted over the sizes run): "
              f"aerotri LM {fit_exponent(ph, [r['lm'].median for r in rows]):.2f}, "
              f"aerotri block path {fit_exponent(ph, [r['cli_total'] for r in rows]):.2f}, "
              f"chaining {fit_exponent(ph, [r['chain'] for r in rows]):.2f}"
              + (f", pycolmap BA {fit_exponent(ph, [r['colmap'].median for r in rows]):.2f}"
                 if all(r["colmap"] for r in rows) else ""))
    for n in notes:
        print("# note: " + n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
