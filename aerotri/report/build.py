"""The JSON-ready reports and the CSV files of aerotri (every field: docs/outputs.md).

* :func:`differences_report`: point differences of groups (``aerotri strip``: one group
  per strip).  A *group* is a :class:`GroupDifferences`: an id, the check-point and the
  control-point differences (adjusted minus known, :class:`aerotri.accuracy.PointDifferences`)
  and free extra fields (number of models, rejected points, ...).  Layout (metres, ground
  CRS, ``d = adjusted - known``, NaN written as null)::

    {"check_points": {"n": N, "m_x_m": .., "m_y_m": .., "m_z_m": .., "mean_x_m": .., ...,
                      "max_xy_m": .., "max_xy_point": ID, "max_z_m": .., "max_z_point": ID},
     "control_points": {...},
     "strips": [{"id": .., <extra fields>, "check_points": {...},
                 "control_points": {...}}, ...],
     "points": [{"point": ID, "role": .., "strip": ID, "X_m": .., "Y_m": .., "Z_m": ..,
                 "dX_m": .., "dY_m": .., "dZ_m": ..}, ...]}

  The overall statistics stack the groups: a point present in several groups (a check
  point seen in several strips) is listed and counted once per group.
* :func:`block_report`: the complete report of a block adjustment (schema
  ``aerotri.block/2``) and :func:`write_report_files`, its CSV files.
* :func:`ro_report`: ``aerotri ro --json`` (schema ``aerotri.ro/2``).

Keys carry their unit (``_m``, ``_deg``, ``_um``, ``_mm``, ``_rad``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import repeat
from operator import itemgetter, or_
from pathlib import Path

import numpy as np

from aerotri.accuracy import PointDifferences, accuracy, concat, summarize
from aerotri.diagnostics import Diagnostic, as_records
from aerotri.gc_pause import gc_paused
from aerotri.geometry.rotations import matrix_to_opk
from aerotri.io.atomic import atomic_write_text
from aerotri.io.gnss import gnss_section
from aerotri.io.text import spreadsheet_safe
from aerotri.relative.elements import ANGLE_MASK, NAMES, photogrammetric_elements
from aerotri.report.calibration import with_conventional_units
from aerotri.report.rows import flat_rows_csv, flat_rows_json

POINT_FIELDS = ("point", "role", "strip", "X_m", "Y_m", "Z_m", "dX_m", "dY_m", "dZ_m")


@dataclass(frozen=True)
class GroupDifferences:
    """Differences of one group of points (a strip, or a block).

    Attributes
    ----------
    id : str
    check : PointDifferences
    control : PointDifferences
    extra : dict
        JSON-ready fields written into the group's entry before the statistics (e.g.
        ``{"models": 11, "rejected": [...]}``).
    """

    id: str
    check: PointDifferences
    control: PointDifferences
    extra: dict = field(default_factory=dict)


def json_ready(v):
    """``v`` ready for ``json.dumps(allow_nan=False)``: NaN/inf -> None (null), numpy
    scalars -> Python, tuples -> lists, Diagnostics -> their records, recursively (every JSON
    file of aerotri, reports and design studies alike)."""
    if isinstance(v, dict):
        return {k: json_ready(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_ready(x) for x in v]
    if isinstance(v, Diagnostic):
        return json_ready(v.as_dict())
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def point_rows(groups: Sequence[GroupDifferences], group_field: str = "strip") -> list[dict]:
    """One row per point and group: check points first, then control, group order kept."""
    rows = []
    for g in groups:
        for d in (g.check, g.control):
            for i, p in enumerate(d.ids):
                X, dX = d.XYZ_m[i], d.dXYZ_m[i]
                rows.append({"point": p, "role": d.roles[i], group_field: g.id,
                             "X_m": float(X[0]), "Y_m": float(X[1]), "Z_m": float(X[2]),
                             "dX_m": float(dX[0]), "dY_m": float(dX[1]),
                             "dZ_m": float(dX[2])})
    return rows


def differences_report(groups: Sequence[GroupDifferences], *, group_key: str = "strips",
                       group_field: str = "strip", extra: dict | None = None) -> dict:
    """The JSON-ready report of point differences (see the module docstring).

    Parameters
    ----------
    groups : sequence of GroupDifferences
    group_key : str
        Key of the list of groups (``"strips"``).
    group_field : str
        Name of the group column in ``points`` (``"strip"``).
    extra : dict, optional
        Top-level fields added first (block name, method, options...).
    """
    groups = list(groups)
    out = dict(extra or {})
    out["check_points"] = _stats(concat([g.check for g in groups]))
    out["control_points"] = _stats(concat([g.control for g in groups]))
    out[group_key] = [{"id": g.id, **g.extra, "check_points": _stats(g.check),
                       "control_points": _stats(g.control)} for g in groups]
    out["points"] = point_rows(groups, group_field)
    return json_ready(out)


def _encode(v, level: int = 0) -> str:
    """JSON of ``v``: nested objects indented, an object of scalars and a list of
    scalars on one line, a list of objects one object a line (a report of 140,000
    observations stays readable line by line, and writes in half the time of indent=2)."""
    pad = "  " * level
    if isinstance(v, dict) and any(isinstance(x, (dict, list)) for x in v.values()):
        items = [f"{pad}  {json.dumps(k)}: {_encode(x, level + 1)}" for k, x in v.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(v, list) and v and (set(map(type, v)) <= {dict, list}
                                      or all(isinstance(x, (dict, list)) for x in v)):
        # long lists of flat rows (observations, points) column by column, same text
        flat = flat_rows_json(v)
        items = flat if flat is not None else (_encode(x, level + 1) for x in v)
        return f"[\n{pad}  " + f",\n{pad}  ".join(items) + f"\n{pad}]"
    return json.dumps(v, allow_nan=False)


@gc_paused()
def to_json_text(report: dict) -> str:
    """JSON text of a report (NaN as null; layout of :func:`_encode`); a report already
    JSON-ready (as :func:`block_report` returns) is written without a second cleaning."""
    try:
        return _encode(report) + "\n"
    except (TypeError, ValueError):    # numpy scalars, NaN: clean first
        return _encode(json_ready(report)) + "\n"


def write_output(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, or to standard output for ``"-"``."""
    if str(path) == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        atomic_write_text(path, text)


def write_json(report: dict, path) -> None:
    """Write a report as JSON, atomically (``"-"``: standard output)."""
    write_output(path, to_json_text(report))


def points_csv_text(groups: Sequence[GroupDifferences], group_field: str = "strip") -> str:
    """CSV of :func:`point_rows` (header ``point,role,strip,X_m,Y_m,Z_m,dX_m,dY_m,dZ_m``),
    empty cells where a role knows no coordinate."""
    buf = io.StringIO()
    fields = [group_field if f == "strip" else f for f in POINT_FIELDS]
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(fields)
    for r in point_rows(groups, group_field):
        w.writerow([r[f] if isinstance(r[f], str) else
                    ("" if not math.isfinite(r[f]) else f"{r[f]:.4f}") for f in fields])
    return spreadsheet_safe(buf.getvalue())


def write_points_csv(groups: Sequence[GroupDifferences], path, group_field: str = "strip"):
    """Write :func:`points_csv_text`, atomically (``"-"``: standard output)."""
    write_output(path, points_csv_text(groups, group_field))


# --------------------------------------------------------------------------------------
# the complete report of a block adjustment (schema aerotri.block/2, docs/outputs.md)
# --------------------------------------------------------------------------------------

BLOCK_SCHEMA = "aerotri.block/2"
"""Schema of ``aerotri block --json`` and of a report directory's report.json."""

STRIP_SCHEMA = "aerotri.strip/2"
"""Schema of ``aerotri strip --json`` (the layout of :func:`differences_report`)."""

RO_SCHEMA = "aerotri.ro/2"
"""Schema of ``aerotri ro --json``."""

EXTERIOR_COLUMNS = ("photo", "strip", "X_m", "Y_m", "Z_m", "omega_deg", "phi_deg",
                    "kappa_deg", "sX_m", "sY_m", "sZ_m", "somega_deg", "sphi_deg",
                    "skappa_deg", "n_obs", "n_rejected", "rms_vx_um", "rms_vy_um")
POINT_COLUMNS = ("point", "role", "X_m", "Y_m", "Z_m", "dX_m", "dY_m", "dZ_m", "sX_m",
                 "sY_m", "sZ_m", "sX_apriori_m", "sY_apriori_m", "sZ_apriori_m", "rays")
IMAGE_OBS_COLUMNS = ("photo", "point", "role", "vx_um", "vy_um", "r", "w", "rejected")
MODEL_OBS_COLUMNS = ("model", "point", "role", "vX_model", "vY_model", "vZ_model", "r", "w",
                     "rejected")


def _stats(d: PointDifferences) -> dict:
    """Statistics of differences with units in the keys, and the points of the maxima."""
    s = summarize(d)
    out = {k if k.startswith("n") else f"{k}_m": v for k, v in s.items()}
    dx = np.asarray(d.dXYZ_m, float).reshape(-1, 3)
    for key, v in (("max_xy_point", np.hypot(dx[:, 0], dx[:, 1])), ("max_z_point",
                                                                     np.abs(dx[:, 2]))):
        ok = np.isfinite(v)
        out[key] = d.ids[int(np.flatnonzero(ok)[np.argmax(v[ok])])] if ok.any() else None
    return out


def _rms(a) -> float:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def _photo_strip(block) -> dict:
    out: dict = {}
    for s in block.strips:
        for p in s.photos:
            out.setdefault(p, s.id)
    return out


def image_sigma_um(block) -> float:
    """A-priori image sigma of the block, um (the RMS over the observations' cameras)."""
    img = block.image
    if not len(img):
        return float("nan")
    s = np.array([block.camera_of(p).sigma_mm for p in img.photo_ids])[img.photo_idx]
    return 1000.0 * float(np.sqrt(np.mean(s * s)))


def observation_rows(run, block) -> list[dict]:
    """One row per observation of the last adjustment: residuals, redundancy number r,
    normalised residual w, and whether it was rejected.

    Bundle: ``photo, point, role, vx_um, vy_um`` (image residuals measured - computed,
    micrometres).  Independent models: ``model, point, role, vX_model, vY_model,
    vZ_model`` (model residuals, model units; the projection-centre rows have the point
    ``"centre:<photo>"`` or as the adjustment names them).  ``r`` and ``w`` are None where
    the adjustment did not compute them.
    """
    r = run.result
    v = np.asarray(r.residuals, float)
    if v.ndim != 2:
        return []
    n = len(v)
    rn = np.asarray(r.redundancy_numbers, float)
    w = np.asarray(r.w, float)
    rn = rn if len(rn) == n else np.full(n, np.nan)
    w = w if len(w) == n else np.full(n, np.nan)
    rejected = {(j.photo, j.point) for j in r.rejected}
    bundle = r.method == "bundle"
    bad = ~np.all(np.isfinite(v), axis=1)
    if bundle:
        names, cols = ("vx_um", "vy_um"), [_values(1000.0 * v[:, 0]), _values(1000.0 * v[:, 1])]
    else:
        names, cols = ("vX_model", "vY_model", "vZ_model"), [_values(v[:, j]) for j in range(3)]
    cols += [_values(rn), _values(w)]
    names += ("r", "w")
    role = {p: block.point_role(p) for p in dict.fromkeys(r.residual_point)}
    roles = list(map(role.__getitem__, r.residual_point))
    gone = bad.tolist()
    if rejected:
        gone = list(map(or_, gone, map(rejected.__contains__, zip(r.residual_photo,
                                                                  r.residual_point))))
    keys = ("photo" if bundle else "model", "point", "role", *names, "rejected")
    # column by column, one dict per row at the end (no Python work per cell)
    return _dict_rows(keys, (r.residual_photo, r.residual_point, roles, *cols, gone))


def _dict_rows(keys, columns) -> list[dict]:
    """One dict per row of ``columns`` (sequences of equal length) with ``keys``."""
    return list(map(dict, map(zip, repeat(keys), zip(*columns))))


def _values(a) -> list:
    """An array as a list of Python floats, None for NaN and inf (JSON-ready, fast)."""
    a = np.asarray(a, float)
    out = a.tolist()
    for i in np.flatnonzero(~np.isfinite(a)).tolist():
        out[i] = None
    return out


def photo_rms_rows(run, block, obs=None) -> tuple[list[dict], list[dict]]:
    """RMS image residuals (um) per photo and per strip of a bundle adjustment.

    Returns
    -------
    photos, strips : list of dict
        ``{"photo"|"strip": id, "n_obs": int, "n_rejected": int, "rms_vx_um": ..,
        "rms_vy_um": ..}``; empty for independent models (no image residuals).
    """
    if run.result.method != "bundle":
        return [], []
    obs = observation_rows(run, block) if obs is None else obs
    strip_of = _photo_strip(block)
    # the columns by one C-level pass each (None -> NaN)
    photo = list(map(itemgetter("photo"), obs))
    kept = ~np.fromiter(map(itemgetter("rejected"), obs), bool, len(obs))
    v = np.array(list(map(itemgetter("vx_um", "vy_um"), obs)), float).reshape(-1, 2)

    def rms_of(key, ids, group_of_obs):
        # the observations of each group in their order (a stable sort): the same sums
        # as a list per group
        index = {k: i for i, k in enumerate(ids)}
        g = np.fromiter(map(index.get, group_of_obs, repeat(-1)), int, len(group_of_obs))
        order = np.argsort(g, kind="stable")
        starts = np.searchsorted(g[order], np.arange(len(ids) + 1))
        out = []
        for i, k in enumerate(ids):
            rows = order[starts[i]:starts[i + 1]]
            rows_kept = rows[kept[rows]]
            out.append({key: k, "n_obs": len(rows_kept),
                        "n_rejected": len(rows) - len(rows_kept),
                        "rms_vx_um": _rms(v[rows_kept, 0]), "rms_vy_um": _rms(v[rows_kept, 1])})
        return out

    strip = [strip_of.get(p, "-") for p in photo]
    have = set(strip)
    photos = rms_of("photo", list(run.result.network.photo_ids), photo)
    strips = rms_of("strip", [s.id for s in block.strips if s.id in have], strip)
    return photos, strips


def exterior_rows(run, block, photo_rms=None) -> list[dict]:
    """Adjusted exterior orientation with a-posteriori sigmas, one row per photo.

    X, Y, Z (m) and omega, phi, kappa (degrees) in the block's CRS when the run has a
    local frame (angles relative to the CRS's axes at each projection centre); sigmas are
    the a-priori marginals times sigma0 (None where not computed), in the adjustment's
    frame (its axes differ from the CRS's by the meridian convergence, a fraction of a
    degree).
    """
    net = run.result.network
    if not len(net.photo_ids):
        return []
    frame = run.frame
    opk = matrix_to_opk(net.R_photo_to_frame)
    C = net.C_m
    if frame is not None and not frame.is_identity:
        opk = frame.opk_to_crs(opk, C)
        C = frame.to_crs(C)
    opk = np.degrees(opk)
    ps = np.asarray(run.result.photo_sigma, float)
    if ps.shape != (len(net.photo_ids), 6):
        ps = np.full((len(net.photo_ids), 6), np.nan)
    s0 = float(run.result.sigma0)
    ps = ps * (s0 if math.isfinite(s0) else np.nan)
    ps[:, 3:] = np.degrees(ps[:, 3:])
    strip_of = _photo_strip(block)
    rms = {r["photo"]: r for r in (photo_rms or [])}
    rows = []
    for i, p in enumerate(net.photo_ids):
        row = {"photo": p, "strip": strip_of.get(p, "-"), "camera": block.photo_camera.get(p)}
        row.update(zip(("X_m", "Y_m", "Z_m"), map(float, C[i])))
        row.update(zip(("omega_deg", "phi_deg", "kappa_deg"), map(float, opk[i])))
        row.update(zip(("sX_m", "sY_m", "sZ_m", "somega_deg", "sphi_deg", "skappa_deg"),
                       map(float, ps[i])))
        q = rms.get(p, {})
        row.update(n_obs=q.get("n_obs"), n_rejected=q.get("n_rejected"),
                   rms_vx_um=q.get("rms_vx_um"), rms_vy_um=q.get("rms_vy_um"))
        rows.append(row)
    return rows


def adjusted_point_rows(run, block) -> list[dict]:
    """Every adjusted point (tie points included), one row each.

    Coordinates in the block's CRS (metres); ``dX_m ..`` adjusted minus known for ground
    points (None where the role knows no coordinate); ``sX_m ..`` a-posteriori sigmas
    (a-priori marginal times sigma0), ``sX_apriori_m ..`` the a-priori ones, None where
    the marginal was not computed (``--covariance``); ``rays`` the image observations kept.
    """
    r = run.result
    net = r.network
    X = net.XYZ_m
    if run.frame is not None and not run.frame.is_identity and len(X):
        X = run.frame.to_crs(X)
    diff = {}
    for d in (run.check, run.control):
        for i, p in enumerate(d.ids):
            diff[p] = d.dXYZ_m[i]
    sig = {p: s for p, s in zip(r.predicted_ids, np.asarray(r.predicted_sigma_m, float))}
    s0 = float(r.sigma0) if math.isfinite(r.sigma0) else float("nan")
    img = block.image
    # rays kept per point: the image observations less the rejected (photo, point) pairs
    ph_index = {p: i for i, p in enumerate(img.photo_ids)}
    pt_index = {p: i for i, p in enumerate(img.point_ids)}
    n_pt = len(img.point_ids)
    pair = np.asarray(img.photo_idx, np.int64) * n_pt + np.asarray(img.point_idx, np.int64)
    rej = np.array([ph_index[j.photo] * n_pt + pt_index[j.point] for j in r.rejected
                    if j.photo in ph_index and j.point in pt_index], np.int64)
    kept = ~np.isin(pair, rej)
    n_rays = np.bincount(np.asarray(img.point_idx)[kept], minlength=n_pt).tolist()
    nan3 = np.full(3, np.nan)
    n = len(net.point_ids)
    d = np.array([diff.get(p, nan3) for p in net.point_ids], float).reshape(n, 3)
    s = np.array([sig.get(p, nan3) for p in net.point_ids], float).reshape(n, 3)
    X = np.asarray(X, float).reshape(n, 3)
    cols = [_values(a) for a in (*X.T, *d.T, *(s * s0).T, *s.T)]
    role = [block.point_role(p) for p in net.point_ids]
    rays = [n_rays[pt_index[p]] if p in pt_index else 0 for p in net.point_ids]
    keys = ("point", "role", "X_m", "Y_m", "Z_m", "dX_m", "dY_m", "dZ_m", "sX_m", "sY_m",
            "sZ_m", "sX_apriori_m", "sY_apriori_m", "sZ_apriori_m", "rays")
    # NaN already None (JSON-ready), column by column
    return _dict_rows(keys, (net.point_ids, role, *cols, rays))


def adjustment_section(run, block, obs=None) -> dict:
    """The ``adjustment`` entry: sigma0 as a ratio and in um, RMS image residuals, the
    redundancy, rejections, and gtsam's cost (an optimiser figure, not an accuracy)."""
    r = run.result
    s = r.summary()
    obs = observation_rows(run, block) if obs is None else obs
    kept = [o for o in obs if not o["rejected"]]
    sig_um = image_sigma_um(block)
    out = {"method": r.method, "sigma0": s["sigma0"], "sigma0_um": s["sigma0"] * sig_um,
           "image_sigma_apriori_um": sig_um, "redundancy": s["redundancy"],
           "observations": s["observations"], "converged": s["converged"],
           "iterations": s["iterations"], "iterations_total": s["iterations_total"],
           "robust": s["robust"]}
    if r.method == "bundle":
        out["rms_vx_um"] = _rms([o["vx_um"] for o in kept])
        out["rms_vy_um"] = _rms([o["vy_um"] for o in kept])
    n_pts = len(r.network.point_ids)
    out["computed"] = {
        "point_sigmas": f"{len(r.predicted_ids)} of {n_pts} points",
        "photo_sigmas": bool(np.isfinite(np.asarray(r.photo_sigma, float)).any()),
        "redundancy_numbers": bool(np.isfinite(np.asarray(r.redundancy_numbers, float)).any()),
        "w": bool(np.isfinite(np.asarray(r.w, float)).any())}
    out.update(rejected=s["rejected"], rejected_by_photo=s["rejected_by_photo"],
               rejected_by_point=s["rejected_by_point"],
               control_suspects=s["control_suspects"],
               gtsam_cost_initial=s["initial_error"], gtsam_cost_final=s["final_error"],
               warnings=s["warnings"], initial_warnings=as_records(run.initial_warnings),
               elapsed_s=s["elapsed_s"])
    return out


def predicted_section(run) -> dict:
    """Predicted (a-priori and a-posteriori) against empirical check-point accuracy."""
    r = run.result
    chk = set(run.check.ids)
    s = np.asarray(r.predicted_sigma_m, float).reshape(-1, 3)
    sel = np.array([p in chk for p in r.predicted_ids], bool)
    out = {"points_with_marginals": len(r.predicted_ids)}
    # the RMS of the finite sigmas of each axis (NaN, without numpy's empty-slice warning,
    # where the marginals were indeterminate)
    sq = s[sel] ** 2
    n = np.sum(np.isfinite(sq), axis=0)
    rms = np.sqrt(np.where(n > 0, np.nansum(sq, axis=0) / np.maximum(n, 1), np.nan))
    a = accuracy(run.check)
    for k, j in (("X", 0), ("Y", 1), ("Z", 2)):
        out[f"check_s{k}_apriori_m"] = float(rms[j])
        out[f"check_s{k}_m"] = float(rms[j] * r.sigma0)
        out[f"check_m{k.lower()}_m"] = float((a.m_x, a.m_y, a.m_z)[j])
    return out


def calibration_section(result, block=None) -> list | None:
    """The ``calibration`` section: one entry per camera of a self-calibrating bundle
    (:meth:`aerotri.adjust.selfcal.CameraCalibration.as_dict`; docs/camera.md) with every
    parameter also in the conventional units and the strong correlations
    (:func:`aerotri.report.calibration.with_conventional_units`; the principal point from
    ``block``'s camera), None without self-calibration."""
    cal = getattr(result, "calibration", ())
    if not cal:
        return None
    cams = getattr(block, "cameras", {}) or {}
    return [with_conventional_units(
        c.as_dict(), (cams[c.camera].x0_mm, cams[c.camera].y0_mm) if c.camera in cams
        else (0.0, 0.0)) for c in cal]


CONTROL_TEST_COLUMNS = ("point", "role", "dX_m", "dY_m", "dZ_m", "w_X", "w_Y", "w_Z", "r_X",
                        "r_Y", "r_Z", "suspect", "rejected", "kept")
"""The ``control_tests`` rows: adjusted minus known (m), normalised residual w and
redundancy number r of each known coordinate, the verdict (docs/reliability.md)."""


def control_test_rows(result) -> list[dict]:
    """One row per control point of ``result.control_tests`` (:data:`CONTROL_TEST_COLUMNS`;
    None where the role has no such coordinate or the test did not run)."""
    rows = []
    for t in getattr(result, "control_tests", ()) or ():
        row = {"point": t.point, "role": t.role}
        for key, a in (("d{}_m", t.residual_m), ("w_{}", t.w), ("r_{}", t.redundancy)):
            a = np.asarray(a, float).reshape(-1)
            a = a if a.shape == (3,) else np.full(3, np.nan)
            row.update({key.format(k): (float(x) if math.isfinite(x) else None)
                        for k, x in zip("XYZ", a)})
        row.update(suspect=bool(t.suspect), rejected=t.rejected, kept=bool(t.kept))
        rows.append(row)
    return rows


@gc_paused()
def block_report(run, block, *, provenance: dict | None = None) -> dict:
    """The complete JSON-ready report of a block adjustment (schema
    :data:`BLOCK_SCHEMA`, every field in ``docs/outputs.md``).

    Parameters
    ----------
    run : aerotri.pipeline.block.BlockRun
    block : aerotri.block.Block
        The block as read (names, strips, cameras, roles).
    provenance : dict, optional
        :func:`aerotri.report.provenance.provenance` of the run (the options in force are
        its ``options``).
    """
    obs = observation_rows(run, block)
    photo_rms, strip_rms = photo_rms_rows(run, block, obs)
    frame = run.frame
    out = {"schema": BLOCK_SCHEMA, "provenance": provenance, "block": run.block_name,
           "verdict": run.verdict.as_dict(), "method": run.method,
           "crs": frame.crs.to_string() if frame is not None and not frame.is_identity
           else None,
           "units": {"coordinates": "m", "angles": "deg", "angle_sigmas": "deg",
                     "image_residuals": "um"},
           "adjustment": adjustment_section(run, block, obs),
           "check_points": _stats(run.check), "control_points": _stats(run.control),
           "control_tests": control_test_rows(run.result),
           "predicted": predicted_section(run),
           "photos": exterior_rows(run, block, photo_rms),
           "strips": strip_rms,
           "points": adjusted_point_rows(run, block),
           "observations": obs}
    if run.result.gnss is not None:
        out["gnss"] = gnss_section(run.result.gnss)
    cal = calibration_section(run.result, block)
    if cal is not None:
        out["calibration"] = cal          # only a self-calibrating bundle has the section
    big = {k: out.pop(k) for k in ("points", "observations")}
    out = json_ready(out)
    # the long lists are JSON-ready as built (str, bool, int, Python floats, None for NaN)
    out.update(big)
    return out


def _csv_cell(v, digits):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, float):
        return "" if not math.isfinite(v) else f"{v:.{digits}f}"
    return str(v)


def rows_csv_text(rows, columns, digits: dict | None = None) -> str:
    """CSV of dict rows in ``columns`` order; ``digits`` maps a column suffix
    (``_m``, ``_deg``, ``_um``) to decimals (default 4 for metres, 7 for degrees, 2 for um,
    4 otherwise); None and NaN are empty cells."""
    dig = {"_m": 4, "_deg": 7, "_um": 2, **(digits or {})}
    col_digits = [next((d for s, d in dig.items() if c.endswith(s)), 4) for c in columns]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    cells = flat_rows_csv(rows, columns, col_digits)
    if cells is not None:
        w.writerows(cells)
        return spreadsheet_safe(buf.getvalue())
    for r in rows:
        w.writerow([_csv_cell(r.get(c), d) for c, d in zip(columns, col_digits)])
    return spreadsheet_safe(buf.getvalue())


def write_report_files(report: dict, directory) -> dict:
    """exterior.csv, points.csv, observations.csv and report.json of a block report.

    Returns
    -------
    dict
        File name -> path written.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    obs_cols = (IMAGE_OBS_COLUMNS if report["adjustment"]["method"] == "bundle"
                else MODEL_OBS_COLUMNS)
    files = {"exterior.csv": rows_csv_text(report["photos"], EXTERIOR_COLUMNS),
             "points.csv": rows_csv_text(report["points"], POINT_COLUMNS),
             "observations.csv": rows_csv_text(report["observations"], obs_cols,
                                               {"_model": 8})}
    out = {}
    for name, text in files.items():
        atomic_write_text(d / name, text)
        out[name] = d / name
    write_json(report, d / "report.json")
    out["report.json"] = d / "report.json"
    return out


# --------------------------------------------------------------------------------------
# relative orientation (aerotri ro --json)
# --------------------------------------------------------------------------------------

def _unit_keys(values: dict, system: str, angle_unit: str = "rad") -> dict:
    """Element dict with the unit in each key: angles ``_rad`` (or ``_deg``), b_y, b_z
    ``_bx`` (fractions of b_x)."""
    mask = dict(zip(NAMES[system], ANGLE_MASK[system]))
    return {f"{k}_{angle_unit if mask.get(k, True) else 'bx'}": _num(v)
            for k, v in values.items()}


def _num(x):
    """One number, JSON-ready (:func:`json_ready` of its float)."""
    return json_ready(float(x))


def ro_report(models, *, provenance: dict | None = None, photogrammetric: bool = True) -> dict:
    """The JSON-ready report of ``aerotri ro --json`` (schema :data:`RO_SCHEMA`).

    Per model: the elements and sigmas in the method's system (angles ``_rad``; b_y, b_z
    ``_bx``: fractions of b_x), sigma0 and residual y-parallaxes (``_mm``); with
    ``photogrammetric`` also ``opk``: omega, phi, kappa of the right photo relative to the
    left (``Rx Ry Rz``, degrees) and b_y, b_z in the left photo's frame, with sigmas
    (:func:`aerotri.relative.elements.photogrammetric_elements`).
    """
    out = []
    for mr in models:
        r = mr.result
        m = {"strip": mr.strip, "left": mr.left, "right": mr.right,
             "method": r.method, "system": r.system, "ok": r.ok, "reason": r.reason,
             "elements": _unit_keys(r.elements, r.system),
             "sigmas": _unit_keys(r.sigmas, r.system),
             "iterations": r.iterations, "converged": r.converged,
             "sigma0_mm": _num(r.sigma0_mm), "n_points": len(mr.point_ids),
             "redundancy": r.redundancy,
             "residuals_mm": {p: _num(v) for p, v in zip(mr.point_ids, r.residuals_mm)},
             "rejected": list(r.rejected),
             "rejected_residuals_mm": {p: _num(v)
                                       for p, v in r.rejected_residuals_mm.items()},
             "warnings": as_records(r.warnings)}
        if photogrammetric:
            el, sg = photogrammetric_elements(r)
            m["opk"] = {"convention": "right photo relative to the left, R = Rx(omega) "
                                      "Ry(phi) Rz(kappa); base in the left photo's frame",
                        "elements": {k: _num(v) for k, v in el.items()},
                        "sigmas": {k: _num(v) for k, v in sg.items()}}
        out.append(m)
    return {"schema": RO_SCHEMA, "provenance": provenance,
            "units": {"angles": "rad (opk: deg)", "b_y, b_z": "fractions of b_x",
                      "residuals": "mm"}, "models": out}
