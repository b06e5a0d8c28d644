"""block.gpkg of ``aerotri block --report DIR``: the block as GIS layers (GeoPackage).

Layers (geometry; attributes carry their units, ``_m``, ``_deg``, ``_mm``, ``_um``):

* ``photo_centres`` (Point Z): photo, strip, camera, X_m, Y_m, Z_m, omega_deg, phi_deg,
  kappa_deg, sigma_X_m .. sigma_kappa_deg (a posteriori), n_obs, n_rejected, rms_vx_um,
  rms_vy_um;
* ``footprints`` (Polygon): photo, strip, terrain_Z_m -- the frame projected from the
  adjusted photo onto the plane at the median height of the adjusted points;
* ``control_points`` (Point Z, known position; vertical control at its adjusted X, Y):
  point, role, X_m .. Z_m (adjusted), dX_m .. dZ_m (adjusted - known), sigma_X_m ..,
  w_X .. w_Z, r_X .. r_Z (the w-test of the known coordinates), suspect, rejected, rays;
* ``check_points`` (Point Z, known position): point, X_m .. Z_m (adjusted), dX_m ..
  dZ_m, sigma_X_m .., rays;
* ``tie_points`` (Point Z, adjusted): point, X_m .. Z_m, sigma_X_m .. (None where not
  computed), rays, rms_v_um (RMS of its image residual vectors), max_w;
* ``rejected_observations`` (Point Z, the observation's ground point: adjusted, or known
  when it left the adjustment): photo, point, w, round, x_mm, y_mm (where it was measured,
  reduced to the principal point), v_x_mm, v_y_mm (measured - computed, recomputed from
  the adjusted photo and point; None where either left the adjustment); independent
  models: ``model`` (``strip:index``) instead of ``photo``, no image coordinates.

In the block's CRS (the report's ``crs``); a block without one (local Cartesian
coordinates) gets layers without an SRS and the note ``report.gpkg_no_crs``.  Written
through pyogrio (the optional extra ``aerotri[gis]``); without it the file is left out
with the note ``report.gpkg_unavailable``.  Geometries are ISO WKB built here with numpy
(no shapely needed).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from aerotri.diagnostics import Diagnostic, note

LAYERS = ("photo_centres", "footprints", "control_points", "check_points", "tie_points",
          "rejected_observations")
"""The layers of block.gpkg, in the order written."""


def gis_available() -> bool:
    """Whether pyogrio imports (the ``gis`` extra is installed)."""
    try:
        import pyogrio  # noqa: F401
    except ImportError:
        return False
    return True


def points_wkb(xyz) -> np.ndarray:
    """ISO WKB of 3-D points (type 1001, little endian), an object array of bytes."""
    a = np.ascontiguousarray(np.asarray(xyz, float).reshape(-1, 3), "<f8")
    head = np.frombuffer(b"\x01" + (1001).to_bytes(4, "little"), np.uint8)
    raw = np.hstack([np.tile(head, (len(a), 1)), a.view(np.uint8).reshape(len(a), 24)])
    return np.array([r.tobytes() for r in raw] if len(a) else [], dtype=object)


def polygons_wkb(rings_xy) -> np.ndarray:
    """ISO WKB of 2-D polygons of one ring each, ``rings_xy`` (n, k, 2) (closed here)."""
    r = np.asarray(rings_xy, float).reshape(len(rings_xy), -1, 2) if len(rings_xy) else \
        np.zeros((0, 4, 2))
    closed = np.ascontiguousarray(np.concatenate([r, r[:, :1]], axis=1), "<f8")
    k = closed.shape[1]
    head = (b"\x01" + (3).to_bytes(4, "little") + (1).to_bytes(4, "little")
            + k.to_bytes(4, "little"))
    return np.array([head + c.tobytes() for c in closed], dtype=object)


def _col(rows, key, kind=float):
    """One attribute column: floats (None -> NaN, written as null), str, bool or int."""
    vals = [r.get(key) for r in rows]
    if kind is float:
        return np.array([np.nan if v is None else float(v) for v in vals], float)
    if kind is bool:
        return np.array([bool(v) for v in vals], bool)
    if kind is int:
        return np.array([-1 if v is None else int(v) for v in vals], np.int64)
    return np.array(["" if v is None else str(v) for v in vals], dtype=object)


def _layer(rows, spec):
    """(names, columns) of ``rows`` for ``spec``: (attribute, row key, kind) triples."""
    return [n for n, _, _ in spec], [_col(rows, k, t) for _, k, t in spec]


_SIGMAS = [(f"sigma_{a}_m", f"s{a}_m", float) for a in "XYZ"]
_XYZ = [(f"{a}_m", f"{a}_m", float) for a in "XYZ"]
_DXYZ = [(f"d{a}_m", f"d{a}_m", float) for a in "XYZ"]


def layer_tables(report: dict, *, footprints=None, image_residuals=None,
                 known_xyz=None) -> dict:
    """The layers as ``name -> (geometry type, wkb, attribute names, columns)``.

    Parameters
    ----------
    report : dict
        :func:`aerotri.report.build.block_report`.
    footprints : (photo ids, corners (n, 4, 2), terrain Z), optional
        :func:`aerotri.network.footprints` in the CRS.
    image_residuals : aerotri.report.imagespace.ImageResiduals, optional
        For the tie points' RMS and the rejected observations' image residuals.
    known_xyz : dict, optional
        Point id -> known X, Y, Z (m): where a rejected observation's point has no
        adjusted position.
    """
    out = {}
    photos = report["photos"]
    spec = ([("photo", "photo", str), ("strip", "strip", str), ("camera", "camera", str)]
            + _XYZ + [(f"{a}_deg", f"{a}_deg", float) for a in ("omega", "phi", "kappa")]
            + _SIGMAS + [(f"sigma_{a}_deg", f"s{a}_deg", float)
                         for a in ("omega", "phi", "kappa")]
            + [("n_obs", "n_obs", int), ("n_rejected", "n_rejected", int),
               ("rms_vx_um", "rms_vx_um", float), ("rms_vy_um", "rms_vy_um", float)])
    xyz = np.array([[p["X_m"], p["Y_m"], p["Z_m"]] for p in photos], float).reshape(-1, 3)
    out["photo_centres"] = ("Point Z", points_wkb(xyz), *_layer(photos, spec))
    if footprints is not None:
        ids, corners, z = footprints
        strip = {p["photo"]: p["strip"] for p in photos}
        rows = [{"photo": p, "strip": strip.get(p), "terrain_Z_m": float(z)} for p in ids]
        out["footprints"] = ("Polygon", polygons_wkb(corners),
                             *_layer(rows, [("photo", "photo", str), ("strip", "strip", str),
                                            ("terrain_Z_m", "terrain_Z_m", float)]))
    out.update(_point_layers(report, image_residuals))
    out["rejected_observations"] = _rejected_layer(report, image_residuals, known_xyz or {})
    return out


def _point_layers(report, res) -> dict:
    """control_points, check_points and tie_points."""
    pts = report["points"]
    tests = {t["point"]: t for t in report.get("control_tests") or []}
    ctrl = [dict(p, **{k: v for k, v in tests.get(p["point"], {}).items()
                       if k.startswith(("w_", "r_")) or k in ("suspect", "rejected")})
            for p in pts if p["role"] in ("control", "horizontal", "vertical")]
    chk = [p for p in pts if p["role"] == "check"]
    tie = [dict(p) for p in pts if p["role"] not in ("control", "horizontal", "vertical",
                                                       "check")]
    if res is not None and tie:
        rms, max_w = _per_point(res)
        for p in tie:
            p["rms_v_um"], p["max_w"] = rms.get(p["point"]), max_w.get(p["point"])

    def known(rows):
        # the known position: adjusted minus the difference (vertical control: adjusted X, Y)
        a = np.array([[r[f"{k}_m"] if r[f"{k}_m"] is not None else np.nan for k in "XYZ"]
                      for r in rows], float).reshape(-1, 3)
        d = np.array([[r[f"d{k}_m"] if r[f"d{k}_m"] is not None else 0.0 for k in "XYZ"]
                      for r in rows], float).reshape(-1, 3)
        return a - d

    rays = [("rays", "rays", int)]
    out = {"control_points": ("Point Z", points_wkb(known(ctrl)), *_layer(
        ctrl, [("point", "point", str), ("role", "role", str)] + _XYZ + _DXYZ + _SIGMAS
        + [(f"w_{a}", f"w_{a}", float) for a in "XYZ"]
        + [(f"r_{a}", f"r_{a}", float) for a in "XYZ"]
        + [("suspect", "suspect", bool), ("rejected", "rejected", str)] + rays)),
        "check_points": ("Point Z", points_wkb(known(chk)), *_layer(
            chk, [("point", "point", str)] + _XYZ + _DXYZ + _SIGMAS + rays))}
    txyz = np.array([[p["X_m"], p["Y_m"], p["Z_m"]] for p in tie], float).reshape(-1, 3)
    out["tie_points"] = ("Point Z", points_wkb(txyz), *_layer(
        tie, [("point", "point", str)] + _XYZ + _SIGMAS + rays
        + [("rms_v_um", "rms_v_um", float), ("max_w", "max_w", float)]))
    return out


def _per_point(res) -> tuple[dict, dict]:
    """RMS residual vector (um) and largest |w| of the kept observations of each point."""
    ok = ~res.rejected & np.all(np.isfinite(res.v_mm), axis=1)
    ids, inv = np.unique(np.array(res.point, object)[ok].astype(str), return_inverse=True)
    n = np.bincount(inv, minlength=len(ids))
    s = np.bincount(inv, np.sum(res.v_mm[ok] ** 2, axis=1), minlength=len(ids))
    w = np.abs(res.w[ok])
    mw = np.full(len(ids), -np.inf)
    np.maximum.at(mw, inv[np.isfinite(w)], w[np.isfinite(w)])
    rms = dict(zip(ids.tolist(), (1000.0 * np.sqrt(s / np.maximum(n, 1))).tolist()))
    return rms, {k: v for k, v in zip(ids.tolist(), mw.tolist()) if np.isfinite(v)}


def _rejected_layer(report, res, known_xyz):
    """The rejected observations at their ground points."""
    pos = {p["point"]: (p["X_m"], p["Y_m"], p["Z_m"]) for p in report["points"]}
    img = {}
    if res is not None:
        for i in np.flatnonzero(res.rejected):
            img[(res.photo_ids[res.photo[i]], res.point[i])] = (res.xy_mm[i], res.v_mm[i])
    rows, xyz = [], []
    for r in report["adjustment"]["rejected"]:
        at = pos.get(r["point"]) or known_xyz.get(r["point"])
        if at is None:
            continue
        xy, v = img.get((r["photo"], r["point"]), (np.full(2, np.nan), np.full(2, np.nan)))
        rows.append({"photo": r["photo"], "point": r["point"], "w": r["w"],
                     "round": r["round"], "x_mm": xy[0], "y_mm": xy[1], "v_x_mm": v[0],
                     "v_y_mm": v[1]})
        xyz.append([np.nan if c is None else c for c in at])
    # independent models reject model points: the id is a model's (strip:index), not a photo
    who = "photo" if report["adjustment"].get("method", "bundle") == "bundle" else "model"
    spec = [(who, "photo", str), ("point", "point", str), ("w", "w", float),
            ("round", "round", int), ("x_mm", "x_mm", float), ("y_mm", "y_mm", float),
            ("v_x_mm", "v_x_mm", float), ("v_y_mm", "v_y_mm", float)]
    return ("Point Z", points_wkb(np.array(xyz, float).reshape(-1, 3)), *_layer(rows, spec))


def write_geopackage(path, report: dict, *, crs: str | None = None, footprints=None,
                     image_residuals=None, known_xyz=None) -> tuple[Diagnostic, ...]:
    """Write block.gpkg (the layers of :func:`layer_tables`) to ``path``; returns the
    notes (no CRS; pyogrio missing: nothing written)."""
    if not gis_available():
        return (note("report.gpkg_unavailable",
                     "block.gpkg not written: the GIS layers need pyogrio (pip install "
                     "'aerotri[gis]')"),)
    from pyogrio import raw

    notes = ()
    if crs is None:
        notes = (note("report.gpkg_no_crs",
                      "block.gpkg: the block has no CRS (local Cartesian coordinates): its "
                      "layers are written without a spatial reference system"),)
    path = Path(path)
    if path.exists():
        path.unlink()
    tables = layer_tables(report, footprints=footprints, image_residuals=image_residuals,
                          known_xyz=known_xyz)
    for i, name in enumerate(n for n in LAYERS if n in tables):
        gtype, wkb, names, cols = tables[name]
        with warnings.catch_warnings():
            # pyogrio warns that a layer without crs has no projection: the note says so
            warnings.simplefilter("ignore", UserWarning)
            raw.write(str(path), wkb, cols, names, layer=name, driver="GPKG",
                      geometry_type=gtype, crs=crs, append=i > 0)
    return notes
