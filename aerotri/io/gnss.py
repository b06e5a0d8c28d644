"""``gnss.csv``, ``imu.csv`` and the ``[gnss]`` table of block.toml: reader and writer.

FORMAT (``docs/formats.md``):

* ``gnss.csv``: header ``photo,X,Y,Z`` (antenna phase centre, ground CRS, metres) with
  optional ``sigma_X,sigma_Y,sigma_Z`` (metres) and ``time`` (seconds, any origin);
* ``imu.csv``: header ``photo,omega,phi,kappa`` (degrees, the block's omega-phi-kappa) or
  ``photo,roll,pitch,heading`` (degrees, :func:`aerotri.geometry.rotations.rph_to_matrix`: heading
  clockwise from grid north), converted to omega-phi-kappa on reading; an optional
  ``convention`` column (``opk`` or ``rph``) must agree with the header;
* ``[gnss]``: ``sigma_xy``, ``sigma_z`` (m), ``lever_arm = [x, y, z]`` (m, photo frame),
  ``imu_sigma_deg`` (one value or three), ``boresight_deg = [omega, phi, kappa]``,
  ``boresight_sigma_deg``, ``imu_convention``.

Problems are collected with file, line and field like every other input
(:mod:`aerotri.io.reader`; the CSV helpers of :mod:`aerotri.io.text`).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from aerotri.diagnostics import Diagnostic, as_records, listed, warning
from aerotri.geometry.rotations import matrix_to_opk, matrix_to_rph, opk_to_matrix, rph_to_matrix
from aerotri.io.text import (
    csv_field,
    csv_header,
    duplicate_ids,
    float_column,
    float_text,
    id_column,
    read_csv,
)
from aerotri.io.toml_schema import num
from aerotri.navigation import (
    IMU_CONVENTIONS,
    GnssPositions,
    GnssSettings,
    ImuAttitudes,
    Navigation,
)

GNSS_FILE = "gnss.csv"
IMU_FILE = "imu.csv"
SIGMA_COLUMNS = ("sigma_X", "sigma_Y", "sigma_Z")


def _vector3(value, problems, file, field, line):
    if (isinstance(value, (int, float)) and not isinstance(value, bool)):
        value = [value] * 3
    if (not isinstance(value, list) or len(value) != 3
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)
            or not all(np.isfinite(value))):
        problems.add(f"expected three numbers [x, y, z], got {value!r}", file, line, field)
        return None
    return tuple(float(v) for v in value)


def read_settings(table, problems, file: str, key_lines: dict) -> GnssSettings:
    """The ``[gnss]`` table (an empty table or None: the defaults)."""
    d = GnssSettings()
    if table is None:
        return d
    if not isinstance(table, dict):
        problems.add("[gnss] must be a table", file, key_lines.get(("gnss",)), "gnss")
        return d

    def line(k):
        return key_lines.get(("gnss", k))

    kw = {}
    for key, name in (("sigma_xy", "sigma_xy_m"), ("sigma_z", "sigma_z_m")):
        if key in table:
            v = num(table[key], problems, file, f"gnss.{key}", positive=True)
            if v is not None:
                kw[name] = v
    for key, name, scale in (("lever_arm", "lever_arm_m", 1.0),
                             ("boresight_deg", "boresight_rad", np.pi / 180)):
        if key in table:
            v = _vector3(table[key], problems, file, f"gnss.{key}", line(key))
            if v is not None:
                kw[name] = tuple(scale * x for x in v)
    if "imu_sigma_deg" in table:
        v = _vector3(table["imu_sigma_deg"], problems, file, "gnss.imu_sigma_deg",
                     line("imu_sigma_deg"))
        if v is not None and min(v) <= 0:
            problems.add(f"IMU sigmas must be > 0 degrees, got {list(v)}", file,
                         line("imu_sigma_deg"), "gnss.imu_sigma_deg")
        elif v is not None:
            kw["imu_sigma_rad"] = tuple(np.radians(v))
    if "boresight_sigma_deg" in table:
        v = num(table["boresight_sigma_deg"], problems, file, "gnss.boresight_sigma_deg",
                positive=True)
        if v is not None:
            kw["boresight_sigma_rad"] = float(np.radians(v))
    if "imu_convention" in table:
        c = table["imu_convention"]
        if c not in IMU_CONVENTIONS:
            problems.add(f"unknown IMU convention {c!r}; valid: {', '.join(IMU_CONVENTIONS)} "
                         "(omega-phi-kappa or roll-pitch-heading, docs/gnss.md)", file,
                         line("imu_convention"), "gnss.imu_convention")
        else:
            kw["imu_convention"] = c
    return GnssSettings(**{**d.__dict__, **kw})


def _read_gnss(path: Path, problems) -> GnssPositions | None:
    file = str(path)
    cols, lines = read_csv(path, ("photo", "X", "Y", "Z"), problems,
                           optional=SIGMA_COLUMNS + ("time",))
    if cols is None:
        return None
    n0 = len(problems.items)
    ids = id_column(cols["photo"], lines, problems, file, "photo")
    xyz = np.column_stack([float_column(cols[c], lines, problems, file, c)[0]
                           for c in "XYZ"]).reshape(-1, 3)
    sig = np.full((len(ids), 3), np.nan)
    for k, c in enumerate(SIGMA_COLUMNS):
        if c in cols:
            vals, empty = float_column(cols[c], lines, problems, file, c, allow_empty=True)
            for i in np.flatnonzero(~empty & np.isfinite(vals) & (vals <= 0))[:20]:
                problems.add(f"sigma must be > 0 m, got {cols[c][i]!r}", file, int(lines[i]), c)
            sig[:, k] = np.where(vals > 0, vals, np.nan)
    t = np.full(len(ids), np.nan)
    if "time" in cols:
        t, empty = float_column(cols["time"], lines, problems, file, "time",
                                allow_empty=True)
        if np.any(empty) and not np.all(empty):
            i = int(np.flatnonzero(empty)[0])
            problems.add("time given on some rows only: give every exposure time or none "
                         "(the drift then runs with the photo sequence)", file,
                         int(lines[i]), "time")
    duplicate_ids(ids, lines, problems, file, "photo")
    if len(problems.items) > n0:
        return None
    return GnssPositions(tuple(ids.tolist()), xyz, sig, t, lines)


_ANGLES = {"opk": ("omega", "phi", "kappa"), "rph": ("roll", "pitch", "heading")}


def _read_imu(path: Path, problems, settings: GnssSettings, stated: bool):
    """imu.csv as (ImuAttitudes or None, its convention): the header's angle names decide;
    ``[gnss] imu_convention``, when ``stated``, must agree."""
    file = str(path)
    header = csv_header(path)
    conv = ("opk" if "omega" in header else "rph" if "roll" in header
            else settings.imu_convention)
    if stated and conv != settings.imu_convention:
        problems.add(f"the columns are {conv} ({', '.join(_ANGLES[conv])}) but [gnss] "
                     f"imu_convention is {settings.imu_convention!r}", file, 1,
                     _ANGLES[conv][0])
    cols, lines = read_csv(path, ("photo",) + _ANGLES[conv], problems,
                           optional=("convention",))
    if cols is None:
        return None, conv
    n0 = len(problems.items)
    ids = id_column(cols["photo"], lines, problems, file, "photo")
    ang = np.column_stack([float_column(cols[c], lines, problems, file, c)[0]
                           for c in _ANGLES[conv]]).reshape(-1, 3)
    for i, c in enumerate(cols.get("convention", [])):
        if c and c != conv:
            known = c in IMU_CONVENTIONS
            problems.add((f"convention {c!r} disagrees with the columns "
                          f"({', '.join(_ANGLES[conv])} are {conv})" if known else
                          f"unknown attitude convention {c!r}; valid: "
                          f"{', '.join(IMU_CONVENTIONS)} (omega-phi-kappa or "
                          "roll-pitch-heading in degrees, docs/gnss.md)"), file,
                         int(lines[i]), "convention")
            break
    duplicate_ids(ids, lines, problems, file, "photo")
    if len(problems.items) > n0:
        return None, conv
    rad = np.radians(ang)
    opk = rad if conv == "opk" else matrix_to_opk(rph_to_matrix(*rad.T))
    return ImuAttitudes(tuple(ids.tolist()), opk, lines), conv


def read_navigation(root: Path, table, problems, key_lines: dict,
                    strip_photos) -> tuple[Navigation | None, list[Diagnostic]]:
    """gnss.csv, imu.csv and ``[gnss]`` of a block directory.

    Returns (Navigation or None without gnss.csv, warnings).  Problems (file, line, field)
    are added to ``problems``; the caller raises them.
    """
    toml_file = str(root / "block.toml")
    warnings = []
    settings = read_settings(table, problems, toml_file, key_lines)
    gfile, ifile = root / GNSS_FILE, root / IMU_FILE
    if not gfile.exists():
        if ifile.exists():
            problems.add("imu.csv needs gnss.csv (the antenna positions): the attitudes are "
                         "only used with them", str(ifile), 1)
        elif table is not None:
            warnings.append(warning("read.gnss_table_without_file",
                                    f"{toml_file}: [gnss] given but no gnss.csv; ignored"))
        return None, warnings
    gnss = _read_gnss(gfile, problems)
    imu = None
    if ifile.exists():
        stated = isinstance(table, dict) and "imu_convention" in table
        imu, conv = _read_imu(ifile, problems, settings, stated)
        settings = GnssSettings(**{**settings.__dict__, "imu_convention": conv})
    for obs, f in ((gnss, gfile), (imu, ifile)):
        if obs is None:
            continue
        for i, p in enumerate(obs.photo_ids):
            if p not in strip_photos:
                problems.add(f"photo {p} is in no strip of block.toml", str(f),
                             int(obs.line[i]), "photo")
                break
    if gnss is None or (ifile.exists() and imu is None):
        return None, warnings
    missing = [p for p in strip_photos if gnss.get(p) is None]
    if missing:
        warnings.append(warning("read.photos_without_gnss",
                                f"{gfile}: {len(missing)} photo(s) without a GNSS position: "
                                + listed(sorted(missing), 10),
                                photos=sorted(missing)))
    return Navigation(gnss, imu, settings), warnings


# -- writer ------------------------------------------------------------------------------

def gnss_csv(nav: Navigation) -> str:
    """gnss.csv text (sigma and time columns only when some row has them)."""
    g = nav.gnss
    with_sig = bool(np.any(np.isfinite(g.sigma_m)))
    with_t = bool(np.any(np.isfinite(g.time_s)))
    buf = io.StringIO()
    buf.write("photo,X,Y,Z" + (",sigma_X,sigma_Y,sigma_Z" if with_sig else "")
              + (",time" if with_t else "") + "\n")
    for i, p in enumerate(g.photo_ids):
        row = [csv_field(p), *map(float_text, g.XYZ_m[i])]
        row += list(map(float_text, g.sigma_m[i])) if with_sig else []
        row += [float_text(g.time_s[i])] if with_t else []
        buf.write(",".join(row) + "\n")
    return buf.getvalue()


def imu_csv(nav: Navigation) -> str:
    """imu.csv text (degrees) in the settings' convention."""
    conv = nav.settings.imu_convention
    o = nav.imu.opk_rad
    rad = o if conv == "opk" else matrix_to_rph(opk_to_matrix(o[:, 0], o[:, 1], o[:, 2]))
    deg = np.degrees(rad).reshape(-1, 3)
    lines = ["photo," + ",".join(_ANGLES[conv])]
    lines += [",".join([csv_field(p), *map(float_text, deg[i])])
              for i, p in enumerate(nav.imu.photo_ids)]
    return "\n".join(lines) + "\n"


def settings_toml(s: GnssSettings) -> list[str]:
    """The ``[gnss]`` table's lines (every key, so the file states what was assumed)."""
    def vec(v):
        return "[" + ", ".join(float_text(x) for x in v) + "]"

    return ["[gnss]", f"sigma_xy = {float_text(s.sigma_xy_m)}",
            f"sigma_z = {float_text(s.sigma_z_m)}",
            f"lever_arm = {vec(s.lever_arm_m)}",
            f"imu_sigma_deg = {vec(np.degrees(s.imu_sigma_rad))}",
            f"boresight_deg = {vec(np.degrees(s.boresight_rad))}",
            f"boresight_sigma_deg = {float_text(np.degrees(s.boresight_sigma_rad))}",
            f'imu_convention = "{s.imu_convention}"', ""]


# -- report ------------------------------------------------------------------------------

def _num(v):
    v = float(v)
    return v if np.isfinite(v) else None


def gnss_section(corr) -> dict:
    """The ``gnss`` section of the JSON report from an
    :class:`aerotri.adjust.gnss.GnssCorrections` (units in the keys; drift per second or
    per photo as ``time_unit`` says; boresight in degrees)."""
    per = "s" if corr.time_unit == "s" else "photo"
    strips = []
    for k, sid in enumerate(corr.strip_ids):
        row = {"strip": sid}
        for a, ax in enumerate("XYZ"):
            row[f"shift_{ax}_m"] = _num(corr.shift_m[k, a])
            row[f"shift_{ax}_sigma_m"] = _num(corr.shift_sigma_m[k, a])
        for a, ax in enumerate("XYZ"):
            row[f"drift_{ax}_m_per_{per}"] = _num(corr.drift_m[k, a])
            row[f"drift_{ax}_sigma_m_per_{per}"] = _num(corr.drift_sigma_m[k, a])
        strips.append(row)
    rms = corr.gnss_rms_m
    out = {"mode": corr.mode, "time_unit": corr.time_unit, "strips": strips,
           "frame": "the adjustment's ground frame (local east-north-up with a CRS)",
           "sigma_factor": float(corr.sigma_factor),
           "gnss_rms_X_m": _num(rms[0]), "gnss_rms_Y_m": _num(rms[1]),
           "gnss_rms_Z_m": _num(rms[2]), "gnss_photos": len(corr.photo_ids),
           "parameters": list(corr.parameter_names),
           "correlation": [[_num(v) for v in row] for row in np.asarray(corr.correlation)],
           "photos": [{"photo": p, **{f"v{ax}_m": _num(corr.gnss_residual_m[i, a])
                                      for a, ax in enumerate("XYZ")}}
                      for i, p in enumerate(corr.photo_ids)],
           "warnings": as_records(corr.warnings)}
    if len(corr.imu_photo_ids):
        irms = np.degrees(corr.imu_rms_rad)
        out.update({f"boresight_{n}_deg": _num(np.degrees(corr.boresight_rad[a]))
                    for a, n in enumerate(("omega", "phi", "kappa"))})
        out.update({f"boresight_{n}_sigma_deg": _num(np.degrees(corr.boresight_sigma_rad[a]))
                    for a, n in enumerate(("omega", "phi", "kappa"))})
        out.update({f"imu_rms_{n}_deg": _num(irms[a])
                    for a, n in enumerate(("omega", "phi", "kappa"))})
        out["imu_photos"] = len(corr.imu_photo_ids)
    return out


def gnss_corrections_csv(section: dict) -> str:
    """``gnss_corrections.csv`` of a report directory: one row per strip, the columns of
    the ``gnss`` section's ``strips`` rows (metres, m/s or m/photo; empty where not
    estimated)."""
    rows = section["strips"]
    cols = list(rows[0]) if rows else ["strip"]
    lines = [",".join(cols)]
    for r in rows:
        lines.append(",".join(csv_field(r[c]) if c == "strip" else
                              ("" if r[c] is None else repr(float(r[c]))) for c in cols))
    return "\n".join(lines) + "\n"
