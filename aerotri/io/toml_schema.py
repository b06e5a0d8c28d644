"""block.toml beyond its plain values: the valid keys of every table (unknown keys become
warnings naming their line and the nearest valid key), the line of every key for messages,
the camera tables of FORMAT v2 (interior model: pixel size and axes, fiducials, distortion
as coefficients or a certificate table, the fiducial transformation), and the warnings of
flagged fiducials.

Problems are added to the reader's collector (``problems.add(message, file, line, field)``)
so that every problem of a file is reported at once.
"""

from __future__ import annotations

import difflib
import math
import re

import numpy as np

from aerotri.block import Camera
from aerotri.camera import CameraModel, FitDirection, LensDistortion, PixelAxes, Transformation
from aerotri.diagnostics import Diagnostic, warning
from aerotri.io.text import id_problem


def num(value, problems, file, field, *, positive=False, default=None):
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        problems.add(f"expected a number, got {value!r}", file, field=field)
        return default
    v = float(value)
    if not math.isfinite(v):
        problems.add(f"expected a finite number, got {value!r}", file, field=field)
        return default
    if positive and v <= 0:
        problems.add(f"must be > 0, got {value!r}", file, field=field)
        return default
    return v


def _choice(value, enum_type, problems, file, field, default):
    if value is None:
        return default
    try:
        return enum_type(value)
    except ValueError:
        valid = ", ".join(e.value for e in enum_type)
        problems.add(f"unknown value {value!r}; valid: {valid}", file, field=field)
        return default


def _numbers(value, n, problems, file, field, what, positive=False, integer=False):
    """A list of ``n`` numbers (or None when absent); a problem when malformed."""
    if value is None:
        return None
    ok = (isinstance(value, list) and len(value) == n
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                  and (not positive or v > 0) and (not integer or float(v).is_integer())
                  for v in value))
    if not ok:
        problems.add(f"expected {what}, got {value!r}", file, field=field)
        return None
    return tuple(int(v) if integer else float(v) for v in value)


def _distortion(table, problems, file, key):
    """[cameras.<id>.distortion]: coefficients (r0, k0..k3, p1, p2) or a certificate
    table (r0, radius_mm, distortion_um, terms, balanced) plus p1, p2."""
    if not isinstance(table, dict):
        problems.add("expected a table with r0 and coefficients or a table", file, field=key)
        return None
    n0 = len(problems.items)
    r0 = num(table.get("r0"), problems, file, f"{key}.r0", positive=True)
    if r0 is None and "r0" not in table:
        problems.add("missing normalisation radius r0 (mm)", file, field=f"{key}.r0")
    coef = {k: num(table.get(k, 0.0), problems, file, f"{key}.{k}", default=0.0)
            for k in ("k0", "k1", "k2", "k3", "p1", "p2")}
    radius, dist = table.get("radius_mm"), table.get("distortion_um")
    if (radius is None) != (dist is None):
        problems.add("a distortion table needs both radius_mm and distortion_um", file,
                     field=f"{key}.{'distortion_um' if dist is None else 'radius_mm'}")
    if len(problems.items) > n0:
        return None
    try:
        if radius is None:
            return LensDistortion(r0, **coef)
        if any(coef[k] for k in ("k0", "k1", "k2", "k3")):
            problems.add("give the radial distortion as k0..k3 or as a table, not both", file,
                         field=f"{key}.radius_mm")
            return None
        terms = table.get("terms", 3)
        balanced = table.get("balanced", True)
        if not isinstance(balanced, bool):
            problems.add(f"expected true or false, got {balanced!r}", file,
                         field=f"{key}.balanced")
            return None
        if isinstance(terms, bool) or not isinstance(terms, int):
            problems.add(f"expected an integer, got {terms!r}", file, field=f"{key}.terms")
            return None
        return LensDistortion.from_table(radius, dist, r0, terms, balanced, coef["p1"],
                                         coef["p2"])
    except (ValueError, TypeError) as e:
        problems.add(str(e), file, field=key)
        return None


def camera_v2(cid, table, problems, file, key, base):
    """The interior model of a FORMAT v2 camera (the keys of ``_SCHEMA_V2``)."""
    n0 = len(problems.items)
    sym = _numbers(table.get("symmetry_point"), 2, problems, file, f"{key}.symmetry_point",
                   "[x, y] in mm")
    px = num(table.get("pixel_size_mm"), problems, file, f"{key}.pixel_size_mm",
              positive=True)
    size = _numbers(table.get("image_size"), 2, problems, file, f"{key}.image_size",
                    "[columns, rows], two positive integers", positive=True, integer=True)
    axes = _choice(table.get("pixel_axes"), PixelAxes, problems, file, f"{key}.pixel_axes",
                   PixelAxes.ROW_DOWN)
    kind = _choice(table.get("transformation"), Transformation, problems, file,
                   f"{key}.transformation", Transformation.AFFINE)
    fit = _choice(table.get("fit"), FitDirection, problems, file, f"{key}.fit",
                  FitDirection.PIXEL_TO_PHOTO)
    tol = num(table.get("tolerance_um"), problems, file, f"{key}.tolerance_um", positive=True)
    calibrated = table.get("calibrated", True)
    if not isinstance(calibrated, bool):
        problems.add(f"expected true or false, got {calibrated!r}", file,
                     field=f"{key}.calibrated")
    fids = {}
    raw = table.get("fiducials", {})
    if not isinstance(raw, dict):
        problems.add("expected a table of fiducial id = [x, y] (mm)", file,
                     field=f"{key}.fiducials")
        raw = {}
    for fid, xy in raw.items():
        why = id_problem(str(fid))
        if why:
            problems.add(f"id {str(fid)!r} {why}", file, field=f"{key}.fiducials")
            continue
        v = _numbers(xy, 2, problems, file, f"{key}.fiducials.{fid}", "[x, y] in mm")
        if v is not None:
            fids[str(fid)] = v
    dist = None
    if "distortion" in table:
        dist = _distortion(table["distortion"], problems, file, f"{key}.distortion")
    if len(problems.items) > n0:
        return None
    try:
        model = CameraModel(cid, base["f_mm"], (base["x0_mm"], base["y0_mm"]), sym,
                            base["format_mm"], px, size, axes, fids, dist)
    except ValueError as e:
        problems.add(str(e), file, field=key)
        return None
    return Camera(**base, model=model, transformation=kind, fit_direction=fit,
                  tolerance_um=tol, calibrated=calibrated)


# valid keys of every table of block.toml; "*" stands for any camera or photo id
_SCHEMA = {
    (): ("name", "description", "camera", "cameras", "photos", "ground", "strips",
         "format_version", "gnss"),
    ("camera",): ("f", "x0", "y0", "format", "sigma", "mounting_kappa_deg"),
    ("cameras", "*"): ("f", "x0", "y0", "format", "sigma", "mounting_kappa_deg"),
    ("photos", "*"): ("camera",),
    ("ground",): ("crs", "sigma_xy", "sigma_z"),
    ("gnss",): ("sigma_xy", "sigma_z", "lever_arm", "imu_sigma_deg", "boresight_deg",
                "boresight_sigma_deg", "imu_convention"),
    ("strips",): ("id", "photos"),
}
_CAMERA_V2 = ("f", "x0", "y0", "format", "sigma", "mounting_kappa_deg", "symmetry_point",
              "pixel_size_mm", "image_size", "pixel_axes", "transformation", "fit",
              "tolerance_um", "fiducials", "distortion", "calibrated")
_DISTORTION = ("r0", "k0", "k1", "k2", "k3", "p1", "p2", "radius_mm", "distortion_um",
               "terms", "balanced")
_SCHEMA_V2 = {**_SCHEMA, ("camera",): _CAMERA_V2, ("cameras", "*"): _CAMERA_V2,
              ("distortion",): _DISTORTION}
_TABLE_NAME = {(): "the top level", ("camera",): "[camera]", ("cameras", "*"): "[cameras.<id>]",
               ("photos", "*"): "[photos.<photo>]", ("ground",): "[ground]", ("gnss",): "[gnss]",
               ("strips",): "[[strips]]", ("distortion",): "[cameras.<id>.distortion]"}
_HEADER = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?")
_KEY_PART = r"""(?:[A-Za-z0-9_-]+|"[^"]*"|'[^']*')"""
_KEY = re.compile(rf"^\s*({_KEY_PART}(?:\s*\.\s*{_KEY_PART})*)\s*=")


def _split_key(key: str) -> tuple[str, ...]:
    parts = re.findall(_KEY_PART, key)
    return tuple(p[1:-1] if p[:1] in "\"'" else p for p in parts)


def key_lines(text: str) -> dict:
    """Line of every table header and key of a TOML text, by full dotted path (an array
    table's entries carry their 0-based index), for messages only."""
    lines: dict[tuple, int] = {}
    table: tuple = ()
    n_array: dict[tuple, int] = {}
    for i, ln in enumerate(text.splitlines(), 1):
        m = _HEADER.match(ln)
        if m:
            table = _split_key(m.group(1))
            if ln.lstrip().startswith("[["):  # array of tables: path gets the 0-based index
                n_array[table] = n_array.get(table, -1) + 1
                table = table + (n_array[table],)
            lines.setdefault(table, i)
            continue
        m = _KEY.match(ln)
        if m:
            lines.setdefault(table + _split_key(m.group(1)), i)
    return lines


def unknown_keys(doc: dict, lines: dict, file: str, version: int = 1) -> list[Diagnostic]:
    """A warning for every key of block.toml that the format does not know (ignored), with
    its line (from :func:`key_lines`) and the nearest valid key: a typo such as ``sigmma``
    is otherwise silent.  Version 1 does not know the camera keys of version 2."""
    out = []
    schemas = _SCHEMA_V2 if version >= 2 else _SCHEMA

    def visit(table: dict, schema: tuple, path: tuple, label: str):
        valid = schemas[schema]
        for key, value in table.items():
            if key in valid:
                continue
            line = lines.get(path + (key,))
            shown = f"{label}.{key}" if label else key
            what = "key"
            if isinstance(value, dict):
                what, shown = "table", f"[{shown}]"
            msg = f"unknown {what} {shown!r} in {_TABLE_NAME[schema]}, ignored"
            near = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
            home = [s for s, keys in schemas.items() if key in keys and s != schema]
            if near:
                msg += f"; did you mean {near[0]!r}?"
            elif home:
                msg += f"; {key!r} belongs in {_TABLE_NAME[home[0]]}"
            else:
                msg += f"; valid: {', '.join(valid)}"
            where = f"{file}:{line}" if line is not None else file
            out.append((line or 0, warning("read.unknown_key", f"{where}: {msg}",
                                           figures={"line": line} if line else {})))

    visit(doc, (), (), "")
    cams = []
    for name in ("camera", "ground", "gnss"):
        if isinstance(doc.get(name), dict):
            visit(doc[name], (name,), (name,), name)
    if isinstance(doc.get("camera"), dict):
        cams.append((doc["camera"], ("camera",), "camera"))
    for name in ("cameras", "photos"):
        if isinstance(doc.get(name), dict):
            for cid, table in doc[name].items():
                if isinstance(table, dict):
                    visit(table, (name, "*"), (name, cid), f"{name}.{cid}")
                    if name == "cameras":
                        cams.append((table, (name, cid), f"{name}.{cid}"))
    if version >= 2:
        for table, path, label in cams:
            if isinstance(table.get("distortion"), dict):
                visit(table["distortion"], ("distortion",), path + ("distortion",),
                      f"{label}.distortion")
    if isinstance(doc.get("strips"), list):
        for k, st in enumerate(doc["strips"]):
            if isinstance(st, dict):
                visit(st, ("strips",), ("strips", k), f"strips[{k}]")
    return [msg for _, msg in sorted(out, key=lambda t: t[0])]


def flag_warnings(interior, file: str, measured) -> list[Diagnostic]:
    """One warning per fiducial beyond its tolerance, naming photo, mark and line; one per
    photo whose marks only just determine the transformation (nothing checks them)."""
    out = []
    line_of = {}
    if measured is not None:
        line_of = {(p, f): int(ln) for p, f, ln in zip(measured.fiducial_photos,
                                                        measured.fiducial_ids,
                                                        measured.fiducial_line)}
    unchecked = [p for p, ori in interior.items() if ori.redundancy <= 0]
    if unchecked:
        ori = interior[unchecked[0]]
        out.append(warning(
            "read.fiducials_unchecked", f"{file}: photo(s) {', '.join(unchecked[:10])}"
            + (f" and {len(unchecked) - 10} more" if len(unchecked) > 10 else "")
            + f": {len(ori.fiducial_ids)} fiducials determine the {ori.kind.value} "
            "transformation exactly; no redundancy, a wrong mark goes unnoticed",
            photos=unchecked))
    for photo, ori in interior.items():
        res = dict(zip(ori.fiducial_ids, np.hypot(*ori.residuals_um.T).tolist()))
        for f in ori.flagged:
            ln = line_of.get((photo, f))
            where = f"{file}:{ln}" if ln else file
            out.append(warning(
                "read.fiducial_flagged", f"{where}: photo {photo}, fiducial {f}: residual "
                f"{res[f]:.1f} um exceeds the tolerance {ori.tolerance_um:.1f} um "
                f"({ori.kind.value} interior orientation, RMS {ori.rms_um:.1f} um)",
                photos=[photo], figures={"residual_um": res[f],
                                         "tolerance_um": ori.tolerance_um}))
    return out
