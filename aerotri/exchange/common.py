"""What the exchange formats share: the oriented block to export, the imported block to
write, names and strips kept beside a foreign file (rotations as quaternions and rotation
vectors: :mod:`aerotri.geometry.rotations`).

Foreign names (photo, camera, point) are data only: they are stored in the block's CSV
and TOML files (quoted and escaped by :mod:`aerotri.io.writer`) and never take part in
a path; every file this package writes has a fixed name inside the output directory.

Units: image coordinates mm, ground coordinates m, angles rad; pixels only inside the
format modules.
"""

from __future__ import annotations

import dataclasses
import io
import logging
import os
import re
import shutil
import stat
import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerotri.block import Block, Camera, Exterior, ImageObservations, Strip
from aerotri.diagnostics import Diagnostic, warning
from aerotri.errors import BlockFormatError, OutputPathError
from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix
from aerotri.io.atomic import atomic_dir, atomic_write_text, remove_leftovers, replace_files
from aerotri.io.reader import read_block
from aerotri.io.text import Problems, bad_ids, float_column, id_column, id_problem, read_csv
from aerotri.io.text import csv_field as _csv
from aerotri.io.writer import BLOCK_FILE_NAMES, write_block
from aerotri.model import intersect_rays
from aerotri.plausibility import COORD_MAX_M

log = logging.getLogger(__name__)

IDS_FILE = "aerotri_ids.csv"
"""The sidecar an export writes beside the foreign files: the aerotri names of photos,
points and cameras the foreign format cannot hold, and the strips."""

IDS_COLUMNS = ("kind", "key", "id", "strip", "camera", "sigma_mm")

POINTS_FILE = "points.csv"
"""3-D points (``point,X,Y,Z``, metres) beside exterior.csv: read by an export, written by
an import (approximations only: no adjustment reads them)."""


# --------------------------------------------------------------------------------------
# names
# --------------------------------------------------------------------------------------

def natural_key(name: str):
    """Sort key that orders ``p2`` before ``p10`` (digit runs compare as numbers)."""
    return [(0, int(t), t) if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", name)]


def check_name(name: str, what: str, file, line=None, field=None) -> str:
    """``name`` as the id of a photo, point, camera or strip of the imported block, or a
    :class:`BlockFormatError` naming file, line and field: a name with a control character
    or a first character a spreadsheet runs as a formula
    (:func:`aerotri.io.text.id_problem`) would give a block that does not read."""
    why = id_problem(name) if name else "is empty"
    if why:
        raise BlockFormatError(f"{what} name {name!r} {why}", None if file is None else
                               str(file), line, field or what, code="import.bad_name")
    return name


def read_text(path, what: str = "file", encoding: str = "utf-8") -> str:
    """The UTF-8 text of a foreign file; a missing file, a device or FIFO (``/dev/zero``
    would never end), bytes that are not UTF-8 or a control character other than tab, LF
    and CR (named by line) are a BlockFormatError."""
    path = Path(path)
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise BlockFormatError(f"not a regular file (a device or a pipe?); give the {what}",
                                   str(path))
        data = path.read_bytes()
    except FileNotFoundError:
        raise BlockFormatError(f"missing {what}", str(path)) from None
    except OSError as e:
        raise BlockFormatError(f"cannot read: {e}", str(path)) from None
    if encoding != "utf-8":  # a single-byte code page: every byte decodes; no control check
        return data.decode(encoding)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise BlockFormatError(f"not UTF-8 text (byte {data[e.start:e.start + 1]!r} at byte "
                               f"{e.start}); a binary file, or text in another encoding "
                               "(convert it to UTF-8)", str(path), line) from None
    m = _TEXT_CONTROL.search(text)
    if m:
        line = text.count("\n", 0, m.start()) + 1
        col = m.start() - (text.rfind("\n", 0, m.start()) + 1) + 1
        raise BlockFormatError(f"the control character U+{ord(m.group()):04X} in column {col} "
                               "(a binary or corrupt file?); whitespace-separated records "
                               "would split or join fields there", str(path), line,
                               code="import.bad_name")
    return text


_TEXT_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f\u2028\u2029]")
"""Characters no foreign text file may hold: the control characters other than tab, LF and
CR (``str.split`` takes several of them, and NEL, for blanks)."""


def no_sidecar(source, ids_file, strips_given: bool, sigma_mm: float) -> Diagnostic:
    """The warning ``import.no_sidecar``: no sidecar of names and strips beside the foreign
    file; what the import assumed instead."""
    assumed = [] if strips_given else ["one strip '1' of every measured photo in name order "
                                       "(give the strips with --strip-file photo,strip)"]
    assumed += [f"an image precision of {sigma_mm * 1000:g} um (--sigma-um)",
                "one camera per distinct focal length", "the foreign names as the ids"]
    return warning("import.no_sidecar", f"{source}: no {Path(ids_file).name} beside it "
                   f"(written by aerotri export); assumed: {'; '.join(assumed)}",
                   figures={"sigma_mm": sigma_mm})


def check_magnitude(values, limit: float, unit: str, file, where) -> None:
    """Refuse values beyond ``limit`` (finite but absurd: a corrupt file or a wrong unit).

    Parameters
    ----------
    values : ndarray, shape (n, k)
    limit : float
        Largest plausible magnitude (:data:`aerotri.plausibility.COORD_MAX_M` for ground
        coordinates, :data:`aerotri.plausibility.IMAGE_COORD_MAX_MM` for image ones).
    where : callable (row, column) -> (line or None, field)
        Names the place of a bad value.
    """
    v = np.asarray(values, float)
    v = v.reshape(len(v), -1) if v.size else v.reshape(0, 1)
    bad = ~(np.abs(v) <= limit)
    if bad.any():
        r, c = (int(x[0]) for x in np.nonzero(bad))
        line, field = where(r, c)
        raise BlockFormatError(f"{v[r, c]:g} {unit} is beyond any plausible value (|value| > "
                               f"{limit:g} {unit}): a corrupt file or a wrong unit",
                               None if file is None else str(file), line, field,
                               code="import.out_of_range")


def token(name: str, what: str, source) -> str:
    """``name`` checked for a whitespace-separated foreign format.

    Raises
    ------
    BlockFormatError
        If the name is empty or holds whitespace (it would split into two fields).
    """
    if not name or any(c.isspace() for c in name):
        raise BlockFormatError(f"{what} id {name!r} cannot be written to this format "
                               f"(empty or holds whitespace); rename it", str(source),
                               field=what)
    return name


def undistort_radial(p_d, k1, k2, file, what="camera"):
    """Undistorted normalised coordinates of the radial model ``p_d = p (1 + k1 r^2 + k2 r^4)``
    (r = |p|), as COLMAP's RADIAL and BAL's camera use it.

    Parameters
    ----------
    p_d : ndarray, shape (n, 2)
        Distorted coordinates divided by the focal length (unitless).
    k1, k2 : ndarray, shape (n,)

    Raises
    ------
    BlockFormatError
        If the fixed-point iteration does not converge (distortion too strong to invert).
    """
    p = p_d.copy()
    if not (np.any(k1) or np.any(k2)):
        return p
    for _ in range(100):
        r2 = np.einsum("ij,ij->i", p, p)
        p_new = p_d / (1.0 + k1 * r2 + k2 * r2 * r2)[:, None]
        step = np.max(np.abs(p_new - p)) if len(p) else 0.0
        p = p_new
        if step < 1e-15:
            return p
    raise BlockFormatError(f"radial distortion of a {what} cannot be inverted (the "
                           "iteration does not converge); aerotri has no distortion model",
                           str(file))


# --------------------------------------------------------------------------------------
# the oriented block an export writes
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False, repr=False)
class Oriented:
    """A block with the orientation of its photos and 3-D points, as an export needs it.

    Attributes
    ----------
    block : Block
        Cameras, strips, measurements, control.
    photo_ids : tuple of str, shape (n,)
        Photos with an exterior orientation, in strip and flight order.
    R_photo_to_ground : ndarray, shape (n, 3, 3)
    C_m : ndarray, shape (n, 3)
        Projection centres, metres.
    point_ids : tuple of str, shape (m,)
        Points with 3-D coordinates.
    XYZ_m : ndarray, shape (m, 3)
    source : str
        Directory the orientation was read from.
    """

    block: Block
    photo_ids: tuple[str, ...]
    R_photo_to_ground: np.ndarray
    C_m: np.ndarray
    point_ids: tuple[str, ...]
    XYZ_m: np.ndarray
    source: str

    def __repr__(self):
        return (f"Oriented({self.block.name!r}: {len(self.photo_ids)} photos, "
                f"{len(self.point_ids)} points)")

    def observations(self):
        """Observations usable by a 3-D format: photo oriented, point with coordinates.

        Returns
        -------
        rows : ndarray of int, shape (k,)
            Rows of ``block.image``.
        photo : ndarray of int, shape (k,)
            Index into ``photo_ids``.
        point : ndarray of int, shape (k,)
            Index into ``point_ids``.
        """
        img = self.block.image
        ph_pos = {p: i for i, p in enumerate(self.photo_ids)}
        pt_pos = {p: i for i, p in enumerate(self.point_ids)}
        ph_map = np.array([ph_pos.get(p, -1) for p in img.photo_ids], np.int64)
        pt_map = np.array([pt_pos.get(p, -1) for p in img.point_ids], np.int64)
        photo, point = ph_map[img.photo_idx], pt_map[img.point_idx]
        rows = np.flatnonzero((photo >= 0) & (point >= 0))
        if len(rows) < len(img):
            log.warning("%d of %d image observations are not exported (photo without "
                        "orientation or point without 3-D coordinates)", len(img) - len(rows),
                        len(img))
        return rows, photo[rows], point[rows]


def _header(path: Path) -> list[str]:
    try:
        with open(path, encoding="utf-8-sig") as fh:
            return [h.strip() for h in fh.readline().split(",")]
    except (OSError, UnicodeDecodeError):
        return []  # read_csv reports it


def _read_columns(path: Path, ids_col: str, columns):
    """Id column and float columns of a CSV whose columns may carry a unit suffix.

    A column ``c`` is read from ``c``, ``c_m`` or ``c_deg``; ``c_rad`` is converted to
    degrees (the FORMAT unit of angles), so that the exterior.csv and points.csv of a
    report with unit-named columns read like the FORMAT files.

    Returns
    -------
    ids : tuple of str, shape (n,)
    values : ndarray, shape (n, len(columns))
    lines : ndarray of int, shape (n,)
    """
    header = _header(path)
    chosen, to_deg = [], []
    for c in columns:
        name = next((h for h in (c, f"{c}_m", f"{c}_deg", f"{c}_rad") if h in header), c)
        chosen.append(name)
        to_deg.append(name.endswith("_rad"))
    problems = Problems()
    cols, lines = read_csv(path, (ids_col, *chosen), problems)
    if cols is None:
        problems.raise_if_any()
    ids = id_column(cols[ids_col], lines, problems, str(path), ids_col)
    vals = np.column_stack([float_column(cols[c], lines, problems, str(path), c)[0]
                            for c in chosen]).reshape(-1, len(columns))
    problems.raise_if_any()
    vals[:, to_deg] = np.degrees(vals[:, to_deg])
    return tuple(ids.tolist()), vals, lines


def _read_points_csv(path: Path):
    """``point,X,Y,Z`` rows of a points.csv (metres; extra columns ignored)."""
    ids, xyz, _ = _read_columns(Path(path), "point", ("X", "Y", "Z"))
    return ids, xyz


def _read_report_exterior(path: Path) -> Exterior:
    """exterior.csv of a report: the FORMAT columns, possibly with unit suffixes."""
    ids, v, lines = _read_columns(path, "photo", ("X", "Y", "Z", "omega", "phi", "kappa"))
    seen = {}
    for p, ln in zip(ids, lines.tolist()):
        if p in seen:
            raise BlockFormatError(f"photo {p} listed twice (first on line {seen[p]})",
                                   str(path), ln, "photo")
        seen[p] = ln
    return Exterior(photo_ids=ids, XYZ_m=v[:, :3], opk_rad=np.radians(v[:, 3:]), line=lines)


def load_oriented(source, block_dir=None) -> Oriented:
    """The orientation and 3-D points to export.

    Parameters
    ----------
    source : path
        A block directory (FORMAT v1) with exterior.csv, or a report directory with
        exterior.csv (extra sigma columns ignored; ``X_m`` or ``omega_deg`` / ``omega_rad``
        read as ``X``, ``omega``) and points.csv; then ``block_dir`` gives the block
        (cameras, strips, measurements).
    block_dir : path, optional
        The block when ``source`` holds no block.toml.

    Notes
    -----
    3-D points, per point, from the first source that has it: ``source/points.csv``,
    the full coordinates of a control or check point in ground_points.csv, the
    intersection of the point's rays from the oriented photos (two rays at least).
    """
    src = Path(source)
    if (src / "block.toml").is_file():
        block = read_block(src)
    elif block_dir is not None:
        block = read_block(block_dir)
    else:
        raise BlockFormatError("neither a block directory (no block.toml) nor a report with "
                               "--block BLOCK given", str(src / "block.toml"))
    ext_path = src / "exterior.csv"
    if not ext_path.is_file():
        raise BlockFormatError("missing exterior.csv: an export needs the orientation of the "
                               "photos (an adjusted result or known values)", str(ext_path))
    ext = block.exterior if (src / "block.toml").is_file() else _read_report_exterior(ext_path)
    strip_photos = set(block.photos)
    order = [p for p in dict.fromkeys(block.photos) if ext.get(p) is not None]
    missing = [p for p in ext.photo_ids if p not in strip_photos]
    if missing:
        log.warning("exterior.csv: %d photo(s) not in the block ignored: %s", len(missing),
                    ", ".join(missing[:10]))
    idx = np.array([ext.get(p) for p in order], np.int64)
    R = opk_to_matrix(*ext.opk_rad[idx].T) if len(idx) else np.zeros((0, 3, 3))
    C = ext.XYZ_m[idx].reshape(-1, 3)

    img = block.image
    n_pts = len(img.point_ids)
    X = np.full((n_pts, 3), np.nan)
    known = np.zeros(n_pts, bool)
    pts_path = src / POINTS_FILE
    if pts_path.is_file():
        ids, xyz = _read_points_csv(pts_path)
        pos = {p: i for i, p in enumerate(ids)}
        for q, p in enumerate(img.point_ids):
            i = pos.get(p)
            if i is not None:
                X[q], known[q] = xyz[i], True
    if block.ground is not None:
        g = block.ground
        full = np.all(np.isfinite(g.XYZ_m), axis=1)
        for q, p in enumerate(img.point_ids):
            i = g.get(p)
            if not known[q] and i is not None and full[i]:
                X[q], known[q] = g.XYZ_m[i], True
    if not known.all():
        ph_pos = {p: i for i, p in enumerate(order)}
        ph = np.array([ph_pos.get(p, -1) for p in img.photo_ids], np.int64)[img.photo_idx]
        rows = np.flatnonzero((ph >= 0) & ~known[img.point_idx])
        if len(rows):
            f = np.array([block.camera_of(p).f_mm for p in img.photo_ids])[img.photo_idx[rows]]
            Xi = intersect_rays(R[ph[rows]], C[ph[rows]], block.image_xy_reduced(rows), f,
                                img.point_idx[rows], n_pts)
            new = ~known & np.all(np.isfinite(Xi), axis=1)
            X[new], known[new] = Xi[new], True
    keep = np.flatnonzero(known)
    return Oriented(block=block, photo_ids=tuple(order), R_photo_to_ground=R, C_m=C,
                    point_ids=tuple(img.point_ids[q] for q in keep), XYZ_m=X[keep],
                    source=str(src))


# --------------------------------------------------------------------------------------
# the sidecar of names and strips
# --------------------------------------------------------------------------------------

def write_ids(path, oriented: Oriented, photo_keys, point_keys, camera_keys) -> None:
    """Write the sidecar :data:`IDS_FILE`.

    Parameters
    ----------
    path : path of the file
    photo_keys : sequence of str, shape (n,)
        The foreign key of every photo of ``oriented.photo_ids``.
    point_keys : sequence of str, shape (m,)
        The foreign key of every point of ``oriented.point_ids``.
    camera_keys : mapping of camera id to foreign key
    """
    blk = oriented.block
    strip_of = {}
    for s in blk.strips:
        for p in s.photos:
            strip_of.setdefault(p, s.id)
    buf = io.StringIO()
    buf.write(",".join(IDS_COLUMNS) + "\n")
    for cid, key in camera_keys.items():
        buf.write(f"camera,{_csv(key)},{_csv(cid)},,,{blk.cameras[cid].sigma_mm!r}\n")
    for p, key in zip(oriented.photo_ids, photo_keys):
        buf.write(f"photo,{_csv(key)},{_csv(p)},{_csv(strip_of[p])},"
                  f"{_csv(blk.photo_camera[p])},\n")
    for p, key in zip(oriented.point_ids, point_keys):
        buf.write(f"point,{_csv(key)},{_csv(p)},,,\n")
    atomic_write_text(path, buf.getvalue())


@dataclass(frozen=True)
class Ids:
    """The content of a sidecar: foreign key -> aerotri name, per kind; strips."""

    photos: dict
    points: dict
    cameras: dict
    photo_camera: dict
    camera_sigma_mm: dict
    strips: tuple


def read_ids(path) -> Ids | None:
    """Read a sidecar, or None if there is none at ``path``."""
    path = Path(path)
    if not path.is_file():
        return None
    problems = Problems()
    cols, lines = read_csv(path, IDS_COLUMNS[:3], problems, optional=IDS_COLUMNS[3:])
    problems.raise_if_any()
    n = len(lines)
    get = {c: cols.get(c, [""] * n) for c in IDS_COLUMNS}
    photos, points, cameras, photo_camera, sigma = {}, {}, {}, {}, {}
    strips: dict[str, list[str]] = {}
    first: dict[tuple, int] = {}
    for i in range(n):
        kind, key, name = get["kind"][i], get["key"][i], get["id"][i]
        ln = int(lines[i])
        if not name or not key:
            raise BlockFormatError("empty key or id", str(path), ln,
                                   "key" if not key else "id")
        for col in ("id", "strip", "camera"):
            if get[col][i]:
                check_name(get[col][i], kind if col == "id" else col, path, ln, col)
        for col, value in (("key", key), ("id", name)):
            if (kind, col, value) in first:
                raise BlockFormatError(f"{kind} {col} {value!r} listed twice (first on line "
                                       f"{first[kind, col, value]})", str(path), ln, col,
                                       code="import.duplicate")
            first[kind, col, value] = ln
        if kind == "photo":
            photos[key] = name
            if get["strip"][i]:
                strips.setdefault(get["strip"][i], []).append(name)
            if get["camera"][i]:
                photo_camera[name] = get["camera"][i]
        elif kind == "point":
            points[key] = name
        elif kind == "camera":
            cameras[key] = name
            if get["sigma_mm"][i]:
                v, _ = float_column([get["sigma_mm"][i]], lines[i:i + 1], problems,
                                    str(path), "sigma_mm")
                problems.raise_if_any()
                if not v[0] > 0:
                    raise BlockFormatError("sigma must be > 0", str(path), int(lines[i]),
                                           "sigma_mm")
                sigma[name] = float(v[0])
        else:
            raise BlockFormatError(f"unknown kind {kind!r}; valid: camera, photo, point",
                                   str(path), int(lines[i]), "kind")
    return Ids(photos, points, cameras, photo_camera, sigma,
               tuple(Strip(s, tuple(p)) for s, p in strips.items()))


def read_strip_file(path):
    """Strips from a ``--strip-file``: CSV ``photo,strip``, rows in flight order."""
    path = Path(path)
    problems = Problems()
    cols, lines = read_csv(path, ("photo", "strip"), problems)
    problems.raise_if_any()
    strips: dict[str, list[str]] = {}
    seen = {}
    for i, (p, s) in enumerate(zip(cols["photo"], cols["strip"])):
        if not p or not s:
            raise BlockFormatError("missing value", str(path), int(lines[i]),
                                   "photo" if not p else "strip")
        if p in seen:
            raise BlockFormatError(f"photo {p} listed twice (first on line {seen[p]})",
                                   str(path), int(lines[i]), "photo")
        seen[p] = int(lines[i])
        strips.setdefault(s, []).append(p)
    return tuple(Strip(s, tuple(p)) for s, p in strips.items())


# --------------------------------------------------------------------------------------
# the imported block
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False, repr=False)
class Imported:
    """A block read from a foreign format, with the 3-D points the format holds.

    Attributes
    ----------
    block : Block
    point_ids : tuple of str, shape (m,)
    XYZ_m : ndarray, shape (m, 3)
        Approximate 3-D points (the foreign reconstruction), written to points.csv.
    warnings : tuple of Diagnostic
        What the import assumed (``import.no_sidecar``: no names or strips beside the file);
        :func:`write_imported` adds the warnings of reading the written block back.
    source : str
        The foreign file, named in the errors of writing the block.
    hint : str
        What to try when the written block does not read (an option that may be wrong).
    """

    block: Block
    point_ids: tuple[str, ...] = ()
    XYZ_m: np.ndarray | None = None
    warnings: tuple[Diagnostic, ...] = ()
    source: str = ""
    hint: str = ""

    def __repr__(self):
        return f"Imported({self.block!r}, {len(self.point_ids)} 3-D points)"


def _check_names(ph, photo_names, point_names, cameras, strips, file) -> None:
    """Observations there, every name one a block can hold, photo and point names unique."""
    if len(ph) == 0:
        raise BlockFormatError("no image observations (an empty model?): nothing to import",
                               file, code="import.empty")
    names_of = (("photo", photo_names), ("point", point_names), ("camera", list(cameras)),
                ("strip", [s.id for s in strips or ()]))
    for what, names in names_of:
        for i in bad_ids(names)[:1]:
            check_name(names[i], what, file)
    for what, names in (("photo", photo_names), ("point", point_names)):
        if len(set(names)) != len(names):
            dup = sorted(n for n, k in Counter(names).items() if k > 1)[:5]
            raise BlockFormatError(f"two {what}s share the name {', '.join(dup)}", file,
                                   field=what, code="import.duplicate")


def assemble(*, name, description, cameras, photo_camera, photo_names, point_names,
             obs, exterior=None, ground=None, strips=None, file=None, sigma_xy_m=0.05,
             sigma_z_m=0.05):
    """Build a valid :class:`Block` from foreign data.

    Parameters
    ----------
    name, description : str
    cameras : dict of str to Camera
    photo_camera : dict of photo name to camera id
    photo_names, point_names : sequence of str
        Names of the foreign photos and points (index = foreign index).
    obs : tuple (photo_index, point_index, xy_mm)
        ndarrays of shape (n,), (n,), (n, 2).
    exterior : tuple (R_photo_to_ground (k, 3, 3), C_m (k, 3), photo index (k,)), optional
    ground : GroundPoints, optional
    strips : tuple of Strip, optional
        Default: one strip ``1`` with every measured photo in natural name order.
        Photos without measurements are left out (a strip photo must be measured).
    file : str, optional
        The foreign file, named in errors.
    sigma_xy_m, sigma_z_m : float
        Default precisions of control, metres.
    """
    ph, pt, xy = obs
    photo_names = [str(p) for p in photo_names]
    point_names = [str(p) for p in point_names]
    _check_names(ph, photo_names, point_names, cameras, strips, file)
    key = np.asarray(ph, np.int64) * (len(point_names) + 1) + np.asarray(pt, np.int64)
    uniq, counts = np.unique(key, return_counts=True)
    if np.any(counts > 1):
        k = uniq[np.argmax(counts > 1)]
        raise BlockFormatError(f"point {point_names[k % (len(point_names) + 1)]} is measured "
                               f"twice on photo {photo_names[k // (len(point_names) + 1)]}",
                               file, field="point")
    used_ph = np.unique(ph)
    measured = [photo_names[i] for i in used_ph]
    unmeasured = sorted(set(photo_names) - set(measured), key=natural_key)
    if unmeasured:
        log.warning("%d photo(s) without measurements left out: %s", len(unmeasured),
                    ", ".join(unmeasured[:10]))
    if strips is None:
        strips = (Strip("1", tuple(sorted(measured, key=natural_key))),)
    else:
        mset = set(measured)
        unknown = [p for s in strips for p in s.photos if p not in mset]
        if unknown:
            log.warning("%d photo(s) of the strips are not measured in %s and left out: %s",
                        len(unknown), file, ", ".join(unknown[:10]))
        strips = tuple(Strip(s.id, tuple(p for p in s.photos if p in mset)) for s in strips)
        strips = tuple(s for s in strips if s.photos)
        in_strip = {p for s in strips for p in s.photos}
        lost = [p for p in measured if p not in in_strip]
        if lost:
            raise BlockFormatError(f"photo(s) {', '.join(sorted(lost, key=natural_key)[:10])} "
                                   "in no strip of the strip file; list every photo",
                                   file, field="photo")
    # a photo keeps its foreign index order among the measured ones
    remap = np.full(len(photo_names), -1, np.int64)
    remap[used_ph] = np.arange(len(used_ph))
    used_pt = np.unique(pt)
    premap = np.full(len(point_names), -1, np.int64)
    premap[used_pt] = np.arange(len(used_pt))
    pc = {p: photo_camera[p] for s in strips for p in s.photos}
    used_cams = set(pc.values())
    try:
        image = ImageObservations(photo_ids=tuple(measured),
                                  point_ids=tuple(point_names[i] for i in used_pt),
                                  photo_idx=remap[ph], point_idx=premap[pt], xy_mm=xy)
        ext = None
        if exterior is not None:
            R, C, idx = exterior
            keep = remap[idx] >= 0
            ext = Exterior(photo_ids=tuple(photo_names[i] for i in np.asarray(idx)[keep]),
                           XYZ_m=np.asarray(C)[keep],
                           opk_rad=matrix_to_opk(np.asarray(R)[keep]).reshape(-1, 3))
        return Block(name=name, description=description,
                     cameras={c: cam for c, cam in cameras.items() if c in used_cams},
                     photo_camera=pc, strips=strips, image=image, ground=ground, exterior=ext,
                     sigma_xy_m=sigma_xy_m, sigma_z_m=sigma_z_m)
    except ValueError as e:  # the data model's own checks, said about the foreign file
        raise BlockFormatError(str(e), file) from e


def _write_files(imp: Imported, out) -> Path:
    """The block files (FORMAT v1) and points.csv of an imported block in ``out``."""
    root = write_block(imp.block, out)
    target = root / POINTS_FILE
    if imp.XYZ_m is not None and len(imp.point_ids):
        buf = io.StringIO()
        buf.write("point,X,Y,Z\n")
        for p, (x, y, z) in zip(imp.point_ids, imp.XYZ_m.tolist()):
            buf.write(f"{_csv(p)},{x!r},{y!r},{z!r}\n")
        atomic_write_text(target, buf.getvalue())
    elif target.exists():
        target.unlink()
    return root


def _read_back(imp: Imported, tmp: Path, out: Path) -> tuple[Diagnostic, ...]:
    """Read the block written in ``tmp`` as every command will read it: a refusal is an
    import error (code ``import.unreadable``) naming the foreign file and what the reader
    found; its warnings are returned (paths of ``tmp`` shown as ``out``)."""
    try:
        blk = read_block(tmp)
    except BlockFormatError as e:
        found = str(e).replace(f"{tmp}{os.sep}", "").replace(str(tmp), str(out))
        hint = f"; {imp.hint}" if imp.hint else ""
        raise BlockFormatError(f"the imported block would not read, nothing is written: "
                               f"{found}{hint}", imp.source or None, code="import.unreadable"
                               ) from None
    return tuple(dataclasses.replace(w, message=w.message.replace(str(tmp), str(out)))
                 if isinstance(w, Diagnostic) else w for w in blk.warnings)


def write_imported_checked(imp: Imported, out) -> tuple[Path, tuple[Diagnostic, ...]]:
    """Write an imported block (FORMAT v1) and its 3-D points (points.csv) to ``out``, only
    after the written block reads back (:func:`aerotri.io.read_block`) in a temporary
    directory beside ``out``.

    A new (or empty) ``out`` is that directory renamed into place
    (:func:`aerotri.io.atomic.atomic_dir`); in an existing block directory the block files
    and points.csv, written and read back beside it, replace the old ones together
    (:func:`aerotri.io.atomic.replace_files`: an interrupted import leaves the old block
    or the new one); other files (e.g. ``truth/``) are kept.

    Returns
    -------
    path : Path of ``out``
    warnings : tuple of Diagnostic
        ``imp.warnings`` and those of reading the block back.

    Raises
    ------
    BlockFormatError
        3-D points beyond any plausible coordinate, or a block that does not read: nothing
        is written.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputPathError(f"{out}: exists and is not a directory; give a block directory")
    if imp.XYZ_m is not None and len(imp.point_ids):
        check_magnitude(imp.XYZ_m, COORD_MAX_M, "m", imp.source or None,
                        lambda r, c: (None, f"point {imp.point_ids[r]}: {'XYZ'[c]}"))
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        with atomic_dir(out) as tmp:
            _write_files(imp, tmp)
            warns = _read_back(imp, tmp, out)
        return out, imp.warnings + warns
    parent = out.resolve().parent
    remove_leftovers(parent)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.{os.getpid()}.", suffix=".tmp",
                                dir=parent))
    try:
        _write_files(imp, tmp)
        warns = _read_back(imp, tmp, out)
        replace_files(tmp, out, BLOCK_FILE_NAMES + (POINTS_FILE,))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out, imp.warnings + warns


def write_imported(imp: Imported, out) -> Path:
    """:func:`write_imported_checked` without the warnings: the path of ``out``."""
    return write_imported_checked(imp, out)[0]


def single_camera_ids(cameras: dict) -> dict:
    """Rename a lone camera to ``camera`` (block.toml then gets a plain [camera] table)."""
    if len(cameras) == 1:
        return {next(iter(cameras)): "camera"}
    return {c: c for c in cameras}


def camera(cid, f_mm, x0_mm=0.0, y0_mm=0.0, format_mm=None, sigma_mm=0.005, file=None):
    """A :class:`Camera` from foreign numbers, its ValueError as a BlockFormatError."""
    try:
        return Camera(id=cid, f_mm=float(f_mm), x0_mm=float(x0_mm), y0_mm=float(y0_mm),
                      format_mm=format_mm, sigma_mm=float(sigma_mm))
    except ValueError as e:
        raise BlockFormatError(str(e), None if file is None else str(file)) from e


__all__ = ["IDS_FILE", "Ids", "Imported", "Oriented", "POINTS_FILE",
           "assemble", "camera", "check_magnitude", "check_name", "intersect_rays",
           "load_oriented", "natural_key", "no_sidecar", "read_ids", "read_strip_file", "read_text",
           "single_camera_ids", "token", "undistort_radial",
           "write_ids", "write_imported", "write_imported_checked"]


def is_float(text: str) -> bool:
    """Whether a token of a foreign file parses as a number (to name the bad field)."""
    try:
        float(text)
        return True
    except ValueError:
        return False
