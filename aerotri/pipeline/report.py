"""The report directory of ``aerotri block --report DIR``: the report's files, its figures
and report.html, written from a BlockRun and its JSON-ready report (no computation beyond
placing what is drawn)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from aerotri.gc_pause import gc_paused
from aerotri.io.atomic import atomic_dir, atomic_write_bytes, atomic_write_text
from aerotri.io.gnss import gnss_corrections_csv
from aerotri.network import footprints
from aerotri.pipeline.block import BlockRun
from aerotri.report.build import write_report_files
from aerotri.report.gpkg import write_geopackage
from aerotri.report.html import render_report_html
from aerotri.report.image_plot import photo_residuals_png, residual_field_png, tie_points_png
from aerotri.report.imagespace import image_residuals, photo_points
from aerotri.report.plot import (
    control_residuals_png,
    photo_rms_png,
    residuals_png,
    w_histogram_png,
)
from aerotri.report.tables import format_point_table, format_summary

log = logging.getLogger(__name__)

ALL_POINTS_MAX = 3000
"""Up to this many points ``--report`` computes the sigmas of every point by default: the
marginals of all points take ~12 ms a point on a large block (45,000 points: 9 minutes)."""


def report_covariance(block, report: bool) -> tuple[str, str | None]:
    """The default covariance of a run and why: ``all`` for a report of a block of up to
    :data:`ALL_POINTS_MAX` points, else ``check``, with a note for the user when a report
    gets the check points' sigmas only."""
    n = len(block.image.point_ids)
    if not report:
        return "check", None
    if n <= ALL_POINTS_MAX:
        return "all", None
    return "check", (f"{n} points: sigmas of the check points only (the marginals of all "
                     f"points take minutes beyond {ALL_POINTS_MAX}; --covariance all "
                     "computes them)")


@gc_paused()
def write_report_dir(run: BlockRun, block_obj, report: dict, directory, title: str,
                     reject_threshold: float | None = None, on_note=None) -> Path:
    """``--report DIR``: report.html, exterior.csv, points.csv, observations.csv,
    report.json, summary.txt, points.txt, block.gpkg and the PNG figures (docs/outputs.md),
    built beside ``directory`` and swapped in whole (:func:`aerotri.io.atomic.atomic_dir`):
    an interrupted or failed run leaves the old report or none.  ``on_note`` is called
    with each note (a Diagnostic: no CRS, no pyogrio for block.gpkg; default: logged).
    Returns the directory."""
    with atomic_dir(directory) as d:
        notes = _write_report_files(run, block_obj, report, d, title, reject_threshold)
    for n in notes:
        (on_note or (lambda x: log.info(x.message)))(n)
    return Path(directory)


def _write_report_files(run: BlockRun, block_obj, report: dict, d: Path, title: str,
                        reject_threshold: float | None) -> tuple:
    write_report_files(report, d)
    atomic_write_text(d / "summary.txt", format_summary(run, report, title))
    atomic_write_text(d / "points.txt", format_point_table(report))
    if "gnss" in report:
        atomic_write_text(d / "gnss_corrections.csv", gnss_corrections_csv(report["gnss"]))
    ids, fp = footprints(block_obj, run.result.network, frame=run.frame)
    res = image_residuals(run, block_obj)
    images = _figures(run, block_obj, report, fp, res, title, reject_threshold)
    for name, data in images.items():
        atomic_write_bytes(d / f"{name}.png", data)
    z = float(np.nanmedian(run.result.network.XYZ_m[:, 2])) if len(fp) else 0.0
    notes = write_geopackage(d / "block.gpkg", report, crs=report.get("crs") or block_obj.crs,
                             footprints=(ids, fp, _terrain_z(run, z)), image_residuals=res,
                             known_xyz=_known_xyz(block_obj))
    atomic_write_text(d / "report.html", render_report_html(report, images, title=title,
                                                            notes=notes))
    return notes


def _figures(run, block_obj, report, fp, res, title, reject_threshold) -> dict:
    """The PNG figures of report.html by key (:func:`render_report_html`)."""
    images = {"residuals": residuals_png(
        footprints_xy=fp, check_XY=run.check.known_m[:, :2], check_dXYZ=run.check.dXYZ_m,
        control_XY=_control_xy(run.control), control_roles=run.control.roles,
        rejected_XY=_rejected_xy(block_obj, report),
        n_rejected=len(report["adjustment"]["rejected"]), title=title)}
    if len(run.control):
        tests = {t["point"]: t for t in report.get("control_tests") or []}
        images["control_residuals"] = control_residuals_png(
            XY=_control_xy(run.control), dXYZ=run.control.dXYZ_m, points=run.control.ids,
            suspect=[bool(tests.get(p, {}).get("suspect") or tests.get(p, {}).get("rejected"))
                     for p in run.control.ids], footprints_xy=fp, title=title)
    w = [o["w"] for o in report["observations"] if o["w"] is not None and not o["rejected"]]
    if w:
        images["w_histogram"] = w_histogram_png(
            np.array(w, float), threshold=reject_threshold,
            title="normalised residuals of the observations kept")
    if report["strips"]:
        ph = report["photos"]
        images["photo_rms"] = photo_rms_png([p["photo"] for p in ph],
                                            [p["rms_vx_um"] for p in ph],
                                            [p["rms_vy_um"] for p in ph],
                                            strips=[p["strip"] for p in ph])
    if len(block_obj.image):
        rejected = [(r.photo, r.point) for r in run.result.rejected]
        images["tie_point_distribution"] = tie_points_png(photo_points(block_obj, rejected),
                                              title=run.block_name)
    if res is not None and len(res):
        # the run's title is the report's heading: a line that wide would shrink the panels
        images["image_residuals"] = photo_residuals_png(res, title=run.block_name)
        images["image_residual_field"] = residual_field_png(res, title=run.block_name)
    return images


def _rejected_xy(block_obj, report) -> np.ndarray:
    """Where each rejected observation is drawn: at its point, adjusted, or known when the
    point left the adjustment whole."""
    pos = {p["point"]: (p["X_m"], p["Y_m"]) for p in report["points"]}
    g = block_obj.ground
    for r in report["adjustment"]["rejected"]:
        i = g.get(r["point"]) if g is not None and r["point"] not in pos else None
        if i is not None and np.all(np.isfinite(g.XYZ_m[i, :2])):
            pos[r["point"]] = tuple(g.XYZ_m[i, :2])
    rej = [pos[r["point"]] for r in report["adjustment"]["rejected"] if r["point"] in pos]
    return np.array(rej, float).reshape(-1, 2)


def _known_xyz(block_obj) -> dict:
    g = block_obj.ground
    return {} if g is None else {p: tuple(map(float, g.XYZ_m[i])) for i, p in enumerate(g.ids)}


def _terrain_z(run, z_local: float) -> float:
    """The footprints' plane height in the CRS (the local frame's median point height)."""
    if run.frame is None or run.frame.is_identity:
        return z_local
    net = run.result.network
    c = np.nanmedian(net.XYZ_m, axis=0) if len(net.point_ids) else np.zeros(3)
    return float(run.frame.to_crs(np.array([[c[0], c[1], z_local]]))[0, 2])


def _control_xy(control):
    # vertical control has no known X, Y: draw it at its adjusted position
    return np.where(np.isfinite(control.known_m[:, :2]), control.known_m[:, :2],
                    control.XYZ_m[:, :2])
