"""aerotri measure + aerotri block against pycolmap's incremental SfM on the same features.

Usage (docs/measure.md, "Beside pycolmap's structure from motion"):

    aerotri measure IMAGES OUT --workdir WD
    aerotri block OUT --json OUT.json
    python benchmarks/bench_measure_sfm.py IMAGES OUT OUT.json WD/database.db \
        [--sfm-dir DIR] [--reuse SECONDS] [--markdown]

The SfM runs on a copy of the database ``aerotri measure`` wrote (the same SIFT features
and the same verified pairs of the flight plan), so the two differ in what they do with the
matches only: tracks, tie points in the standard positions and a GNSS-aided
self-calibrating bundle (two cameras, four parameters each), against COLMAP's incremental
mapping (its own track building, triangulation, a SIMPLE_RADIAL camera per image and
repeated bundle adjustments, no GNSS).

Both sides' figures are computed here the same way: observations and points are those
kept by the final adjustment; the image residual RMS is per coordinate and of the vector
(sqrt(vx^2 + vy^2)), in pixels of the full image (aerotri's residuals in um over the
camera's pixel pitch; COLMAP's reprojection of every kept observation). The SfM's photo
centres are carried onto aerotri's by a 7-parameter similarity
(:func:`aerotri.geometry.similarity.fit_similarity`), and both sets onto the EXIF GNSS
antenna positions of gnss.csv, which neither the SfM nor the similarity uses otherwise.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from aerotri.geometry.similarity import fit_similarity
from aerotri.io.reader import read_block


def run_sfm(images: Path, database: Path, sfm_dir: Path, refine_focal: bool = False):
    """pycolmap's incremental mapping on a copy of ``database``: (reconstructions, s).

    The database holds one SIMPLE_RADIAL camera per image with the EXIF focal length as
    its prior (``aerotri.measure.features``).  By default the mapping keeps that focal
    length, as aerotri's bundle keeps the principal distance (``refine_focal``: COLMAP's
    default, refined per image; on odm_dji_block the focal lengths then drift from 1387
    px to 300-2804 px and the centres deform by tens of metres, docs/measure.md)."""
    import pycolmap

    sfm_dir.mkdir(parents=True, exist_ok=True)
    db = sfm_dir / "database.db"
    shutil.copy(database, db)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.ba_refine_focal_length = refine_focal
    t = time.perf_counter()
    recs = pycolmap.incremental_mapping(str(db), str(images), str(sfm_dir / "sparse"),
                                        options=opts)
    return recs, time.perf_counter() - t


def _cam_from_world(image):
    c = image.cam_from_world
    return c() if callable(c) else c


def sfm_residuals_px(rec) -> np.ndarray:
    """Measured minus reprojected of every observation of a triangulated point, shape
    (n, 2), pixels; one batched projection per image."""
    out = []
    for im in rec.images.values():
        if not im.has_pose:
            continue
        obs = [(p.xy, p.point3D_id) for p in im.points2D if p.has_point3D()]
        if not obs:
            continue
        xy = np.array([o[0] for o in obs], float)
        X = np.array([rec.points3D[o[1]].xyz for o in obs], float)
        q = _cam_from_world(im) * X            # world -> camera, (n, 3)
        uv = rec.cameras[im.camera_id].img_from_cam(q)
        out.append(xy - np.asarray(uv, float)[:, :2])
    return np.vstack(out) if out else np.zeros((0, 2))


def _rms(v) -> tuple[float, float, float]:
    v = np.asarray(v, float)
    return (float(np.sqrt(np.mean(v[:, 0] ** 2))), float(np.sqrt(np.mean(v[:, 1] ** 2))),
            float(np.sqrt(np.mean(np.sum(v ** 2, axis=1)))))


def _centres_fit(source: dict, target: dict):
    """The similarity of ``source`` centres onto ``target``'s (photo id -> XYZ) over the
    photos of both: (photos, fit)."""
    common = sorted(set(source) & set(target))
    fit = fit_similarity(np.array([source[p] for p in common]),
                         np.array([target[p] for p in common]))
    return common, fit


def _fmt_fit(common, fit) -> str:
    v = fit.residuals
    rms = np.sqrt(np.mean(v ** 2, axis=0))
    return (f"RMS X Y Z {rms[0]:.3f}, {rms[1]:.3f}, {rms[2]:.3f} m, largest "
            f"{np.max(np.linalg.norm(v, axis=1)):.3f} m ({len(common)} photos)")


def focal_px(rec) -> np.ndarray:
    """The focal length of every registered image's camera, pixels."""
    return np.array([rec.cameras[im.camera_id].params[0] for im in rec.images.values()
                     if im.has_pose])


def compare(block_dir: Path, block_json: Path, rec, n_models: int, sfm_seconds: float,
            aerotri_seconds: float | None) -> list[tuple[str, str, str]]:
    """The rows of the table: (what, aerotri, pycolmap)."""
    block = read_block(block_dir)
    rep = json.loads(block_json.read_text())
    adj = rep["adjustment"]
    pitch_um = {c: 1000.0 * cam.model.pixel_size_mm for c, cam in block.cameras.items()}
    obs = [o for o in rep["observations"] if not o["rejected"]]
    cam = [block.photo_camera[o["photo"]] for o in obs]
    v_px = np.array([[o["vx_um"], o["vy_um"]] for o in obs], float) / np.array(
        [pitch_um[c] for c in cam])[:, None]
    ours_rms = _rms(v_px)
    theirs_rms = _rms(sfm_residuals_px(rec))
    ours = {p["photo"]: np.array([p["X_m"], p["Y_m"], p["Z_m"]]) for p in rep["photos"]}
    theirs = {Path(im.name).stem: np.asarray(im.projection_center(), float)
              for im in rec.images.values() if im.has_pose}
    nav = block.navigation
    gnss = dict(zip(nav.gnss.photo_ids, np.asarray(nav.gnss.XYZ_m, float))) \
        if nav is not None else {}
    rays = np.bincount(np.unique([o["point"] for o in obs], return_inverse=True)[1])
    sfm_tracks = np.array([p.track.length() for p in rec.points3D.values()])
    rows = [
        ("photos oriented", f"{len(ours)} of {len(block.image.photo_ids)} (one block)",
         f"{rec.num_reg_images()} of {len(block.image.photo_ids)} (largest of {n_models} "
         "model(s))"),
        ("tie points / observations kept",
         f"{len(rays):,} / {len(obs):,} ({len(obs) / len(rays):.1f} rays a point)",
         f"{rec.num_points3D():,} / {int(sfm_tracks.sum()):,} "
         f"({sfm_tracks.mean():.1f} rays a point)"),
        ("image residual RMS x, y; vector (px)",
         f"{ours_rms[0]:.2f}, {ours_rms[1]:.2f}; {ours_rms[2]:.2f} (sigma0 "
         f"{adj['sigma0']:.2f} of 0.5 px)",
         f"{theirs_rms[0]:.2f}, {theirs_rms[1]:.2f}; {theirs_rms[2]:.2f}"),
        ("wall time after the shared features and matching",
         f"{aerotri_seconds:.0f} s" if aerotri_seconds else "-", f"{sfm_seconds:.0f} s"),
    ]
    f = focal_px(rec)
    f_ours = sorted({f"{cam.f_mm / cam.model.pixel_size_mm:.0f}" for cam in
                     block.cameras.values()})
    rows.append(("focal length (px)", f"{', '.join(f_ours)} (EXIF, kept)",
                 f"{f.min():.0f} (EXIF, kept)" if np.ptp(f) < 0.5 else
                 f"{f.min():.0f}-{f.max():.0f} over the images (refined per image)"))
    common, fit = _centres_fit(theirs, ours)
    rows.append(("photo centres, SfM onto aerotri's by a similarity", "-",
                 f"{_fmt_fit(common, fit)}; scale {fit.transform.scale:.4f}"))
    if gnss:
        c1, f1 = _centres_fit(ours, gnss)
        c2, f2 = _centres_fit(theirs, gnss)
        rows.append(("photo centres onto the EXIF GNSS by a similarity", _fmt_fit(c1, f1),
                     _fmt_fit(c2, f2)))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("images", type=Path)
    ap.add_argument("block", type=Path, help="the block aerotri measure wrote")
    ap.add_argument("block_json", type=Path, help="aerotri block BLOCK --json")
    ap.add_argument("database", type=Path, help="WD/database.db of aerotri measure")
    ap.add_argument("--sfm-dir", type=Path, default=Path("sfm_bench"))
    ap.add_argument("--reuse", type=float, metavar="SECONDS",
                    help="read the models in SFM_DIR/sparse (an earlier run that took SECONDS)")
    ap.add_argument("--refine-focal", action="store_true",
                    help="let COLMAP refine each image's focal length (its default)")
    ap.add_argument("--aerotri-seconds", type=float,
                    help="wall time of measure (with its features and matches reused) + block")
    a = ap.parse_args()
    if a.reuse is not None:
        import pycolmap

        recs = {int(d.name): pycolmap.Reconstruction(str(d))
                for d in sorted((a.sfm_dir / "sparse").iterdir()) if d.is_dir()}
        secs = a.reuse
    else:
        recs, secs = run_sfm(a.images, a.database, a.sfm_dir, a.refine_focal)
    rec = max(recs.values(), key=lambda r: r.num_reg_images())
    rows = compare(a.block, a.block_json, rec, len(recs), secs, a.aerotri_seconds)
    print("| | aerotri measure + block | pycolmap incremental SfM |")
    print("|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")


if __name__ == "__main__":
    main()
