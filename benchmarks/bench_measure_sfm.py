"""aerotri measure + aerotri block against pycolmap's incremental SfM on the same images.

Usage (docs/measure.md, "Beside pycolmap's structure from motion"):

    aerotri measure IMAGES OUT --workdir WD
    aerotri block OUT --calibrate brown:k1,k2,p1,p2 --json OUT.json
    python benchmarks/bench_measure_sfm.py IMAGES WD/database.db OUT.json [--sfm-dir DIR]

The SfM runs on a copy of the database ``aerotri measure`` wrote (the same SIFT features
and the same verified pairs), so the two differ in what they do with the matches only:
tracks and tie points in standard positions plus a GNSS-aided self-calibrating bundle,
against COLMAP's incremental mapping (its own track building, triangulation, SIMPLE_RADIAL
camera per image and bundle adjustments).  Photo centres are compared after a
7-parameter similarity (Umeyama) of the SfM centres onto aerotri's.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np


def similarity(src: np.ndarray, dst: np.ndarray):
    """Scale, rotation, translation with dst ~ s R src + t (Umeyama 1991)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, sv, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.diag([1, 1, np.sign(np.linalg.det(u @ vt))])
    r = u @ d @ vt
    s = np.trace(np.diag(sv) @ d) / (a ** 2).sum(1).mean()
    return s, r, md - s * r @ ms


def run_sfm(images: Path, database: Path, sfm_dir: Path):
    import pycolmap

    sfm_dir.mkdir(parents=True, exist_ok=True)
    db = sfm_dir / "database.db"
    shutil.copy(database, db)
    opts = pycolmap.IncrementalPipelineOptions()
    t = time.perf_counter()
    recs = pycolmap.incremental_mapping(str(db), str(images), str(sfm_dir / "sparse"),
                                        options=opts)
    return recs, time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("images", type=Path)
    ap.add_argument("database", type=Path)
    ap.add_argument("block_json", type=Path)
    ap.add_argument("--sfm-dir", type=Path, default=Path("sfm_bench"))
    ap.add_argument("--reuse", type=float, metavar="SECONDS",
                    help="read the models in SFM_DIR/sparse (an earlier run that took SECONDS)")
    ap.add_argument("--aerotri-seconds", type=float, help="wall time of measure + block")
    a = ap.parse_args()
    if a.reuse is not None:
        import pycolmap

        recs = {int(d.name): pycolmap.Reconstruction(str(d))
                for d in sorted((a.sfm_dir / "sparse").iterdir()) if d.is_dir()}
        secs = a.reuse
    else:
        recs, secs = run_sfm(a.images, a.database, a.sfm_dir)
    rec = max(recs.values(), key=lambda r: r.num_reg_images())
    rep = json.loads(a.block_json.read_text())
    ours = {p["photo"]: np.array([p["X_m"], p["Y_m"], p["Z_m"]]) for p in rep["photos"]}
    theirs = {Path(im.name).stem: im.projection_center() for im in rec.images.values()
              if im.has_pose}
    common = sorted(set(ours) & set(theirs))
    s, r, t = similarity(np.array([theirs[p] for p in common]),
                         np.array([ours[p] for p in common]))
    res = np.array([s * r @ theirs[p] + t - ours[p] for p in common])
    adj = rep["adjustment"]
    print("| | aerotri measure + block | pycolmap incremental SfM |")
    print("|---|---|---|")
    print(f"| photos oriented | {len(ours)} | {rec.num_reg_images()} (in {len(recs)} "
          "model(s)) |")
    print(f"| points / observations | {len(rep['points'])} / {adj['observations']} | "
          f"{rec.num_points3D()} / {rec.compute_num_observations()} |")
    print(f"| image residual RMS | vx {adj['rms_vx_um']:.2f} um, vy {adj['rms_vy_um']:.2f} um"
          f" | mean reprojection error {rec.compute_mean_reprojection_error():.2f} px |")
    ours_s = f"{a.aerotri_seconds:.0f} s" if a.aerotri_seconds else "-"
    print(f"| wall time after the matching | {ours_s} | {secs:.0f} s |")
    print(f"| photo centres after a similarity ({len(common)} photos) | - | RMS X Y Z "
          f"{np.sqrt((res ** 2).mean(0)).round(3).tolist()} m, max "
          f"{np.abs(res).max():.3f} m (scale {s:.4f}) |")


if __name__ == "__main__":
    main()
