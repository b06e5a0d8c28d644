"""Strict reader of the FORMAT v1 and v2 block directories.

Version 2 (``format_version = 2`` in block.toml) adds the camera's interior model (pixel
size and axes, calibrated fiducials, distortion, the fiducial transformation), pixel
measurements (image_points.csv with ``col,row``) and fiducials.csv; the reader runs the
interior orientation (:func:`read_block`).  Version 1 blocks read as they always did.

Every problem is reported with the file, the line (1-based; the CSV header is line 1)
and the field, and reading goes on far enough to report all problems of a file at once:
:class:`BlockFormatError` carries them in ``problems``.  Problems that do not stop
processing (a point measured on one photo only, a model with fewer than 6 common points,
an unknown block.toml key) become :attr:`Block.warnings` (returned, not logged).  After the format,
the plausibility checks of :mod:`aerotri.plausibility` run on the block (units, swapped or
mirrored axes, absurd values); their errors are reported like format problems.

Extra columns are ignored; unknown block.toml keys are ignored with a warning naming the
nearest valid key; missing required ones are errors.  A UTF-8 byte-order mark is accepted.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np

from aerotri.block import (
    Block,
    Camera,
    Exterior,
    GroundPoints,
    ImageObservations,
    MeasuredImage,
    Strip,
)
from aerotri.camera import block_photo_coordinates
from aerotri.crs import CRSError, resolve_crs
from aerotri.diagnostics import listed, warning
from aerotri.errors import AerotriError
from aerotri.gc_pause import gc_paused
from aerotri.io.gnss import read_navigation
from aerotri.io.text import (
    Problems,
    csv_header,
    duplicate_ids,
    float_column,
    id_column,
    id_problem,
    read_csv,
)
from aerotri.io.toml_schema import camera_v2, flag_warnings, key_lines, num, unknown_keys
from aerotri.plausibility import Severity, check_block

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


FILE_ROLES = ("control", "horizontal", "vertical", "check")
MIN_MODEL_POINTS = 6


# --------------------------------------------------------------------------------------
# block.toml
# --------------------------------------------------------------------------------------

def _camera(cid, table, problems, file, key, version=1):
    if not isinstance(table, dict):
        problems.add("expected a table with f, x0, y0, format, sigma", file, field=key)
        return None
    if "f" not in table:
        problems.add("missing camera constant f (mm)", file, field=f"{key}.f")
        return None
    f = num(table.get("f"), problems, file, f"{key}.f", positive=True)
    x0 = num(table.get("x0", 0.0), problems, file, f"{key}.x0", default=0.0)
    y0 = num(table.get("y0", 0.0), problems, file, f"{key}.y0", default=0.0)
    sigma = num(table.get("sigma", 0.005), problems, file, f"{key}.sigma", positive=True,
                 default=0.005)
    fmt = table.get("format")
    if fmt is not None:
        if (not isinstance(fmt, list) or len(fmt) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                           and math.isfinite(v) and v > 0 for v in fmt)):
            problems.add(f"expected [width, height] in mm, both > 0, got {fmt!r}", file,
                         field=f"{key}.format")
            fmt = None
        else:
            fmt = (float(fmt[0]), float(fmt[1]))
    # the camera turned in its mount: degrees in the file, radians inside
    kappa = num(table.get("mounting_kappa_deg", 0.0), problems, file,
                f"{key}.mounting_kappa_deg", default=0.0)
    if f is None:
        return None
    base = dict(id=cid, f_mm=f, x0_mm=x0, y0_mm=y0, format_mm=fmt, sigma_mm=sigma,
                mounting_kappa_rad=math.radians(kappa))
    if version < 2:
        return Camera(**base)
    return camera_v2(cid, table, problems, file, key, base)


def _line_of(text: str, key: str):
    """First line that assigns ``key`` in a TOML text (for messages), or None."""
    for i, ln in enumerate(text.splitlines(), 1):
        if ln.strip().startswith(key) and ln.strip()[len(key):].lstrip().startswith("="):
            return i
    return None


def _load_toml(path: Path, problems: Problems):
    """The text of block.toml and its parsed document; a missing, unreadable or invalid
    file is raised at once (nothing else can be checked without it)."""
    file = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a UTF-8 BOM (Windows editors) is accepted
    except FileNotFoundError:
        problems.add("missing required file block.toml", file)
        problems.raise_if_any()
    except (OSError, UnicodeDecodeError) as e:
        problems.add(f"cannot read: {e}", file)
        problems.raise_if_any()
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        line = getattr(e, "lineno", None)
        msg = str(e)
        if line is None:
            m = re.search(r"line (\d+)", msg)
            line = int(m.group(1)) if m else None
        problems.add(f"not valid TOML: {msg}", file, line)
        problems.raise_if_any()
    return text, doc


def _toml_cameras(doc, problems, file, version) -> dict[str, Camera]:
    """``[cameras.<id>]`` tables and a single ``[camera]``, by camera id."""
    cameras: dict[str, Camera] = {}
    if "cameras" in doc:
        if not isinstance(doc["cameras"], dict) or not doc["cameras"]:
            problems.add("[cameras] must hold one table per camera id", file, field="cameras")
        else:
            for cid, table in doc["cameras"].items():
                if not _toml_ids([str(cid)], problems, file, f"cameras.{cid}"):
                    continue
                cam = _camera(str(cid), table, problems, file, f"cameras.{cid}", version)
                if cam is not None:
                    cameras[cam.id] = cam
    if "camera" in doc:
        cam = _camera("camera", doc["camera"], problems, file, "camera", version)
        if cam is not None:
            cameras.setdefault(cam.id, cam)
    if "camera" not in doc and "cameras" not in doc:
        problems.add("missing [camera] table (f, x0, y0, format, sigma)", file, field="camera")
    return cameras


def _toml_ids(names, problems, file, field, line=None) -> bool:
    """A problem for every name of block.toml that cannot be an id
    (:func:`aerotri.io.text.id_problem`); True when all can."""
    ok = True
    for n in names:
        why = id_problem(n)
        if why:
            problems.add(f"id {n!r} {why}", file, line, field)
            ok = False
    return ok


def _toml_strips(doc, problems, file, lines=None) -> list[Strip]:
    """The ``[[strips]]`` array: an id and a non-empty list of distinct photos each, a photo
    in one strip only."""
    lines = lines or {}
    strip_of: dict[str, str] = {}
    strips: list[Strip] = []
    raw_strips = doc.get("strips")
    if raw_strips is None:
        problems.add("missing [[strips]] (id and photos of each flight line)", file,
                     field="strips")
        raw_strips = []
    elif not isinstance(raw_strips, list):
        problems.add("expected an array of tables [[strips]]", file, field="strips")
        raw_strips = []
    seen_ids = set()
    for k, st in enumerate(raw_strips):
        key = f"strips[{k}]"
        if not isinstance(st, dict):
            problems.add("expected a table with id and photos", file, field=key)
            continue
        if "id" not in st:
            problems.add("missing strip id", file, field=f"{key}.id")
            continue
        sid = str(st["id"])
        if sid in seen_ids:
            problems.add(f"strip id {sid!r} is used twice", file, field=f"{key}.id")
        seen_ids.add(sid)
        photos = st.get("photos")
        if (not isinstance(photos, list) or not photos
                or not all(isinstance(p, (str, int)) and not isinstance(p, bool) for p in photos)):
            problems.add(f"strip {sid}: photos must be a non-empty list of photo ids", file,
                         field=f"{key}.photos")
            continue
        photos = [str(p) for p in photos]
        line = lines.get(("strips", k, "photos"))
        if not (_toml_ids([sid], problems, file, f"{key}.id", lines.get(("strips", k, "id")))
                and _toml_ids(photos, problems, file, f"{key}.photos", line)):
            continue
        if len(set(photos)) != len(photos):
            dup = sorted({p for p in photos if photos.count(p) > 1})
            problems.add(f"strip {sid}: photo {', '.join(dup)} listed twice", file, line,
                         f"{key}.photos")
            continue
        twice = [p for p in photos if p in strip_of]
        if twice:
            problems.add(f"strip {sid}: photo(s) {', '.join(twice[:10])} already in strip "
                         f"{strip_of[twice[0]]}; a photo belongs to one strip (rename the "
                         "repeated exposure or remove it)", file, line, f"{key}.photos")
            continue
        strip_of.update(dict.fromkeys(photos, sid))
        strips.append(Strip(sid, tuple(photos)))
    return strips


def _toml_photo_cameras(doc, cameras, strips, problems, file) -> dict[str, str]:
    """photo -> camera id: ``[photos]``, else the only camera."""
    photo_camera: dict[str, str] = {}
    mapping = doc.get("photos", {})
    if not isinstance(mapping, dict):
        problems.add("[photos] must map photo ids to camera ids", file, field="photos")
        mapping = {}
    for pid, v in mapping.items():
        if not _toml_ids([str(pid)], problems, file, f"photos.{pid}"):
            continue
        cid = v.get("camera") if isinstance(v, dict) else v
        if not isinstance(cid, str):
            problems.add("expected a camera id (string)", file, field=f"photos.{pid}")
            continue
        if cameras and cid not in cameras:
            problems.add(f"unknown camera {cid!r}; cameras: {', '.join(sorted(cameras))}",
                         file, field=f"photos.{pid}")
            continue
        photo_camera[str(pid)] = cid
    for s in strips:
        for p in s.photos:
            if p in photo_camera:
                continue
            if len(cameras) == 1:
                photo_camera[p] = next(iter(cameras))
            elif cameras:
                problems.add(f"photo {p} has no camera; give it in [photos] "
                             f"(cameras: {', '.join(sorted(cameras))})", file, field="photos")
    return photo_camera


def _toml_ground(doc, text, problems, file):
    """``[ground]``: the CRS (checked by pyproj) and the default sigmas, metres."""
    ground = doc.get("ground", {})
    if not isinstance(ground, dict):
        problems.add("[ground] must be a table", file, field="ground")
        ground = {}
    crs = ground.get("crs")
    if crs is not None and not isinstance(crs, str):
        problems.add(f"expected a CRS string, got {crs!r}", file, field="ground.crs")
        crs = None
    elif crs is not None:
        try:
            resolve_crs(crs)
        except CRSError as e:
            problems.add(str(e), file, _line_of(text, "crs"), "ground.crs")
            crs = None
    sxy = num(ground.get("sigma_xy", 0.05), problems, file, "ground.sigma_xy",
               positive=True, default=0.05)
    sz = num(ground.get("sigma_z", 0.05), problems, file, "ground.sigma_z",
              positive=True, default=0.05)
    return crs, sxy, sz


def _read_toml(path: Path, problems: Problems):
    """block.toml -> the fields :func:`read_block` needs (a dict), every problem added to
    ``problems``."""
    file = str(path)
    text, doc = _load_toml(path, problems)
    version = doc.get("format_version", 1)
    if isinstance(version, bool) or version not in (1, 2):
        problems.add(f"format_version must be 1 or 2, got {version!r}", file,
                     _line_of(text, "format_version"), "format_version")
        version = 1
    cameras = _toml_cameras(doc, problems, file, version)
    lines_of_keys = key_lines(text)
    strips = _toml_strips(doc, problems, file, lines_of_keys)
    photo_camera = _toml_photo_cameras(doc, cameras, strips, problems, file)
    crs, sxy, sz = _toml_ground(doc, text, problems, file)
    name = doc.get("name", path.parent.name)
    desc = doc.get("description", "")
    return {"name": str(name), "description": str(desc), "cameras": cameras,
            "strips": tuple(strips), "photo_camera": photo_camera, "crs": crs,
            "sigma_xy_m": sxy, "sigma_z_m": sz,
            "warnings": unknown_keys(doc, lines_of_keys, file, version), "key_lines": lines_of_keys,
            "version": version, "gnss": doc.get("gnss")}


# --------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------

def _read_image(path: Path, problems: Problems, version: int = 1):
    """image_points.csv: ``photo,point,x,y`` in mm, or (FORMAT v2) ``photo,point,col,row``
    as measured (pixels or comparator units); ``units`` in the result says which."""
    file = str(path)
    header = csv_header(path)
    pixels = version >= 2 and "col" in header and "row" in header
    if pixels and ("x" in header or "y" in header):
        problems.add("give either x,y (photo mm) or col,row (as measured), not both", file, 1,
                     "x" if "x" in header else "y")
        return None
    cx, cy = ("col", "row") if pixels else ("x", "y")
    cols, lines = read_csv(path, ("photo", "point", cx, cy), problems)
    if cols is None:
        return None
    photo = id_column(cols["photo"], lines, problems, file, "photo")
    point = id_column(cols["point"], lines, problems, file, "point")
    x, _ = float_column(cols[cx], lines, problems, file, cx)
    y, _ = float_column(cols[cy], lines, problems, file, cy)
    if len(photo) == 0:
        problems.add("no measurements (only a header)", file, 1)
        return None
    photo_ids, photo_idx = _first_seen_codes(photo)
    point_ids, point_idx = _first_seen_codes(point)
    key = photo_idx.astype(np.int64) * (len(point_ids) + 1) + point_idx
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(key[order][1:] == key[order][:-1])
    for d in dup[:20]:
        i, j = order[d], order[d + 1]
        problems.add(f"duplicate measurement of point {point[j]} on photo {photo[j]} "
                     f"(first on line {lines[i]})", file, int(lines[j]), "point")
    return {"photo": photo, "point": point, "photo_ids": photo_ids, "point_ids": point_ids,
            "photo_idx": photo_idx, "point_idx": point_idx, "xy": np.column_stack([x, y]),
            "lines": lines, "pixels": pixels}


def _read_fiducials(path: Path, problems: Problems, cameras, photo_camera):
    """fiducials.csv (``photo,fiducial,col,row``, as measured) -> MeasuredImage fields, with
    every mark checked against its camera's calibrated fiducials."""
    file = str(path)
    cols, lines = read_csv(path, ("photo", "fiducial", "col", "row"), problems)
    if cols is None:
        return None
    n0 = len(problems.items)
    photo = id_column(cols["photo"], lines, problems, file, "photo")
    fid = id_column(cols["fiducial"], lines, problems, file, "fiducial")
    c, _ = float_column(cols["col"], lines, problems, file, "col")
    r, _ = float_column(cols["row"], lines, problems, file, "row")
    seen: dict[tuple[str, str], int] = {}
    for i, (p, f) in enumerate(zip(photo.tolist(), fid.tolist())):
        ln = int(lines[i])
        if (p, f) in seen:
            problems.add(f"fiducial {f} of photo {p} listed twice (first on line "
                         f"{seen[p, f]})", file, ln, "fiducial")
            continue
        seen[p, f] = ln
        cam = cameras.get(photo_camera.get(p, ""))
        if cam is None:
            problems.add(f"photo {p} is in no strip (or has no camera)", file, ln, "photo")
        elif cam.model is None or not cam.model.fiducials_mm:
            problems.add(f"camera {cam.id} of photo {p} has no calibrated fiducials "
                         f"([cameras.{cam.id}.fiducials] in block.toml)", file, ln, "photo")
        elif f not in cam.model.fiducial_ids:
            problems.add(f"fiducial {f} is not calibrated for camera {cam.id}; calibrated: "
                         f"{', '.join(cam.model.fiducial_ids)}", file, ln, "fiducial")
    if len(problems.items) > n0:
        return None
    return {"photos": tuple(photo.tolist()), "ids": tuple(fid.tolist()),
            "xy": np.column_stack([c, r]), "lines": lines}


def _first_seen_codes(values):
    """Unique values in first-seen order and the code of every element."""
    uniq, first, inv = np.unique(values.astype(str), return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return tuple(uniq[order].tolist()), rank[inv.ravel()]


def _read_ground(path: Path, problems: Problems, sxy, sz):
    file = str(path)
    cols, lines = read_csv(path, ("point", "role", "X", "Y", "Z"), problems,
                            optional=("sigma_x", "sigma_y", "sigma_z"))
    if cols is None:
        return None
    n0 = len(problems.items)
    ids = id_column(cols["point"], lines, problems, file, "point")
    roles = np.array(cols["role"], dtype=object)
    bad_role = ~np.isin(roles, FILE_ROLES)
    for i in np.flatnonzero(bad_role)[:20]:
        problems.add(f"unknown role {roles[i]!r}; valid roles: {', '.join(FILE_ROLES)}", file,
                     int(lines[i]), "role")
    xyz = np.full((len(ids), 3), np.nan)
    for k, c in enumerate("XYZ"):
        vals, empty = float_column(cols[c], lines, problems, file, c, allow_empty=True)
        xyz[:, k] = vals
        need = (np.isin(roles, ("control", "check"))
                | ((roles == "horizontal") & (k < 2)) | ((roles == "vertical") & (k == 2)))
        for i in np.flatnonzero(need & empty)[:20]:
            problems.add(f"missing {c} for a {roles[i]} point", file, int(lines[i]), c)
    sig = np.empty((len(ids), 3))
    sig[:, :2] = sxy
    sig[:, 2] = sz
    for k, c in enumerate(("sigma_x", "sigma_y", "sigma_z")):
        if c in cols:
            vals, empty = float_column(cols[c], lines, problems, file, c, allow_empty=True)
            for i in np.flatnonzero(~empty & np.isfinite(vals) & (vals <= 0))[:20]:
                problems.add(f"sigma must be > 0, got {cols[c][i]!r}", file, int(lines[i]), c)
            sig[~empty, k] = vals[~empty]
    # coordinates a role ignores are NaN in XYZ_m; a value the file gives for them is kept
    # as an approximation only (GroundPoints.approx_m)
    approx = np.full_like(xyz, np.nan)
    approx[roles == "horizontal", 2] = xyz[roles == "horizontal", 2]
    approx[roles == "vertical", :2] = xyz[roles == "vertical", :2]
    xyz[roles == "horizontal", 2] = np.nan
    xyz[roles == "vertical", :2] = np.nan
    duplicate_ids(ids, lines, problems, file, "point")
    if len(problems.items) > n0:
        return None
    return GroundPoints(ids=tuple(ids.tolist()), roles=tuple(roles.tolist()), XYZ_m=xyz,
                        sigma_m=sig, line=lines, approx_m=approx)


def _read_exterior(path: Path, problems: Problems):
    file = str(path)
    cols, lines = read_csv(path, ("photo", "X", "Y", "Z", "omega", "phi", "kappa"), problems)
    if cols is None:
        return None
    n0 = len(problems.items)
    ids = id_column(cols["photo"], lines, problems, file, "photo")
    vals = [float_column(cols[c], lines, problems, file, c)[0]
            for c in ("X", "Y", "Z", "omega", "phi", "kappa")]
    duplicate_ids(ids, lines, problems, file, "photo")
    if len(problems.items) > n0:
        return None
    return Exterior(photo_ids=tuple(ids.tolist()), XYZ_m=np.column_stack(vals[:3]),
                    opk_rad=np.radians(np.column_stack(vals[3:])), line=lines)


# --------------------------------------------------------------------------------------

def _common_counts(obs, models):
    """Number of points common to the two photos of every model, as
    ``len(obs.common_points(left, right)[0])`` but from one sort of the observations
    (``common_points`` scans every observation per call: quadratic in the photos)."""
    order = np.lexsort((obs.point_idx, obs.photo_idx))
    starts = np.searchsorted(obs.photo_idx[order], np.arange(len(obs.photo_ids) + 1))
    pts = obs.point_idx[order]
    pos = {p: i for i, p in enumerate(obs.photo_ids)}

    def points_of(photo):
        i = pos.get(photo)
        return pts[starts[i]:starts[i + 1]] if i is not None else pts[:0]

    return [len(np.intersect1d(points_of(m.left), points_of(m.right), assume_unique=True))
            for m in models]


@gc_paused()
def read_block(path, *, plausibility: bool = True) -> Block:
    """Read and validate a FORMAT v1 or v2 block directory.

    A v2 block measured in pixels (image_points.csv with ``col,row``, fiducials.csv) gets its
    interior orientation here (:func:`aerotri.camera.block_photo_coordinates`): the photo
    coordinates in ``block.image.xy_mm`` are in the fiducial (sensor) system, mm, corrected
    for lens distortion once, not yet reduced to the principal point (as in v1);
    ``block.measured`` keeps the measurements as given and ``block.interior`` the per-photo
    transformations, residuals and flagged fiducials (which also become warnings).

    Parameters
    ----------
    path : str or Path
        The block directory (holding block.toml and image_points.csv).
    plausibility : bool
        Run the plausibility checks (:func:`aerotri.plausibility.check_block`: units,
        swapped or mirrored axes, absurd sigmas and coordinates): their errors are raised
        with the format problems, their warnings join ``Block.warnings``.

    Returns
    -------
    Block

    Raises
    ------
    BlockFormatError
        With file, line and field of the first problem; ``err.problems`` lists all.
    """
    root = Path(path)
    problems = Problems()
    if not root.is_dir():
        problems.add("not a block directory (expected block.toml and image_points.csv in it)",
                     str(root))
        problems.raise_if_any()
    meta, image, ground, exterior = _read_files(root, problems)
    strip_photos = _check_strip_photos(root, meta, image, exterior, problems)
    navigation, nav_warnings = read_navigation(root, meta["gnss"], problems, meta["key_lines"],
                                               strip_photos)
    problems.raise_if_any()

    fid_file = root / "fiducials.csv"
    fiducials = _read_fiducials_file(root, meta, image, problems)
    measured, interior, xy_mm = _interior_orientation(root, meta, image, fiducials, problems)

    obs = ImageObservations(photo_ids=image["photo_ids"], point_ids=image["point_ids"],
                            photo_idx=image["photo_idx"], point_idx=image["point_idx"],
                            xy_mm=xy_mm, line=image["lines"])
    warns = list(meta["warnings"]) + nav_warnings
    warns += flag_warnings(interior, str(fid_file), measured)
    blk = Block(name=meta["name"], description=meta["description"], cameras=meta["cameras"],
                photo_camera=meta["photo_camera"], strips=meta["strips"], image=obs,
                ground=ground, exterior=exterior, crs=meta["crs"],
                sigma_xy_m=meta["sigma_xy_m"], sigma_z_m=meta["sigma_z_m"], path=str(root),
                measured=measured, interior=interior, navigation=navigation)
    warns += _connection_warnings(root, blk)
    if plausibility:
        warns += _plausibility(root, meta, blk, problems)
    # returned, not logged: the caller shows them once (the CLI echoes them to stderr)
    object.__setattr__(blk, "warnings", tuple(warns))
    return blk


def _read_files(root: Path, problems: Problems):
    """block.toml, image_points.csv and, where present, ground_points.csv and exterior.csv;
    the problems of all four raised together."""
    meta = _read_toml(root / "block.toml", problems)
    image = _read_image(root / "image_points.csv", problems, meta["version"])
    ground = None
    if (root / "ground_points.csv").exists():
        ground = _read_ground(root / "ground_points.csv", problems, meta["sigma_xy_m"],
                              meta["sigma_z_m"])
    exterior = None
    if (root / "exterior.csv").exists():
        exterior = _read_exterior(root / "exterior.csv", problems)
    problems.raise_if_any()
    return meta, image, ground, exterior


def _check_strip_photos(root: Path, meta, image, exterior, problems: Problems) -> set:
    """Every measured photo (and every photo of exterior.csv) in a strip, every photo of a
    strip measured; returns the photos of the strips."""
    img_file = str(root / "image_points.csv")
    toml_file = str(root / "block.toml")
    strip_photos = {p for s in meta["strips"] for p in s.photos}
    measured = set(image["photo_ids"])
    for pid in image["photo_ids"]:
        if pid not in strip_photos:
            first = int(image["lines"][np.flatnonzero(image["photo"] == pid)[0]])
            problems.add(f"photo {pid} is measured but in no strip; add it to a [[strips]] "
                         f"photos list in block.toml", img_file, first, "photo")
    for k, s in enumerate(meta["strips"]):
        for p in s.photos:
            if p not in measured:
                problems.add(f"photo {p} of strip {s.id} has no measurements in "
                             f"image_points.csv", toml_file, None, f"strips[{k}].photos")
    if exterior is not None:
        ext_file = str(root / "exterior.csv")
        for i, p in enumerate(exterior.photo_ids):
            if p not in strip_photos:
                problems.add(f"photo {p} is in no strip", ext_file, int(exterior.line[i]),
                             "photo")
    return strip_photos


def _read_fiducials_file(root: Path, meta, image, problems: Problems):
    """fiducials.csv where present (FORMAT v2 only), and the cameras that measured
    coordinates (col,row) need; the problems raised."""
    toml_file = str(root / "block.toml")
    fid_file = root / "fiducials.csv"
    fiducials = None
    if fid_file.exists():
        if meta["version"] < 2:
            problems.add("fiducials.csv needs format_version = 2 in block.toml (and the "
                         "cameras' calibrated fiducials)", str(fid_file), 1)
        else:
            fiducials = _read_fiducials(fid_file, problems, meta["cameras"],
                                        meta["photo_camera"])
    if image["pixels"]:
        n_bad = len(problems.items)
        for cid in sorted({meta["photo_camera"][p] for p in image["photo_ids"]}):
            cam = meta["cameras"][cid]
            if not cam.measures_pixels:
                problems.add(f"image_points.csv gives col,row (as measured) but camera {cid} "
                             "has neither calibrated fiducials nor pixel_size_mm and "
                             "image_size", toml_file, meta["key_lines"].get(("cameras", cid)),
                             f"cameras.{cid}")
        if len(problems.items) == n_bad and fiducials is None and any(
                meta["cameras"][meta["photo_camera"][p]].model.fiducials_mm
                for p in image["photo_ids"]):
            problems.add("missing file fiducials.csv (photo,fiducial,col,row): the cameras "
                         "have calibrated fiducials", str(fid_file))
    problems.raise_if_any()
    return fiducials


def _interior_orientation(root: Path, meta, image, fiducials, problems: Problems):
    """Measured coordinates (col,row) -> photo coordinates, mm: the measurements kept as
    given (MeasuredImage or None), the per-photo interior orientation and the mm."""
    img_file = str(root / "image_points.csv")
    fid_file = root / "fiducials.csv"
    measured, interior = None, {}
    xy_mm = image["xy"]
    if image["pixels"]:
        fid = fiducials or {"photos": (), "ids": (), "xy": np.zeros((0, 2)),
                            "lines": np.zeros(0, np.int64)}
        measured = MeasuredImage(xy=image["xy"], fiducial_photos=fid["photos"],
                                 fiducial_ids=fid["ids"], fiducial_xy=fid["xy"],
                                 fiducial_line=fid["lines"])
        try:
            xy_mm, interior = block_photo_coordinates(
                meta["cameras"], meta["photo_camera"], image["photo_ids"],
                image["photo_idx"], image["xy"], measured.fiducials_by_photo())
        except AerotriError as e:  # degenerate fiducials, distortion not invertible
            problems.add(str(e), str(fid_file if fiducials is not None else img_file))
            problems.raise_if_any()
    elif fiducials is not None:
        problems.add("fiducials.csv is only used with measured coordinates (col,row) in "
                     "image_points.csv", str(fid_file), 1)
        problems.raise_if_any()
    return measured, interior, xy_mm


def _connection_warnings(root: Path, blk: Block) -> list[str]:
    """Points measured on one photo only, models with too few common points, ground points
    measured on no photo."""
    img_file = str(root / "image_points.csv")
    toml_file = str(root / "block.toml")
    obs, ground = blk.image, blk.ground
    warns = []
    rays = obs.rays_per_point()
    once = np.flatnonzero(rays == 1)
    if len(once):
        names = [obs.point_ids[i] for i in once[:10]]
        more = f" and {len(once) - 10} more" if len(once) > 10 else ""
        warns.append(warning("read.single_ray_points", f"{img_file}: {len(once)} point(s) "
                             f"measured on one photo only, unusable: {', '.join(names)}{more}",
                             points=[obs.point_ids[i] for i in once]))
    # with exterior.csv for every photo no relative orientation runs: the models of
    # consecutive photos are no concern (an imported model, a close-range project)
    given = blk.exterior is not None and set(blk.photos) <= set(blk.exterior.photo_ids)
    for m, k in zip(() if given else blk.models, _common_counts(obs, blk.models)):
        if k < MIN_MODEL_POINTS:
            warns.append(warning("read.model_few_points", f"{toml_file}: model {m.left}-"
                                 f"{m.right} of strip {m.strip} has only {k} common point(s); "
                                 "relative orientation needs at least 6", strips=[m.strip],
                                 photos=[m.left, m.right], models=[f"{m.strip}:{m.index}"],
                                 figures={"common_points": int(k)}))
    if ground is not None:
        gfile = str(root / "ground_points.csv")
        unmeasured = [p for p in ground.ids if p not in obs._point_pos]
        if unmeasured:
            warns.append(warning("read.unmeasured_ground_points", f"{gfile}: {len(unmeasured)} "
                                 f"ground point(s) measured on no photo: "
                                 + listed(unmeasured, 10), points=unmeasured))
    return warns


def _plausibility(root: Path, meta, blk: Block, problems: Problems) -> list[str]:
    """The plausibility checks of a block as read: errors raised with the format problems,
    warnings returned (file, line, field in front)."""
    warns = []
    for f in check_block(blk):
        file = str(root / f.file)
        line = f.line
        if line is None and f.file == "block.toml" and f.field:
            line = meta["key_lines"].get(tuple(f.field.split(".")))
        if f.severity is Severity.ERROR:
            problems.add(str(f), file, line, f.field)
        else:
            where = file if line is None else f"{file}:{line}"
            where += f", field '{f.field}'" if f.field else ""
            warns.append(warning(f.check.code, f"{where}: {f}", photos=f.photos,
                                 points=f.points))
    problems.raise_if_any()
    return warns
