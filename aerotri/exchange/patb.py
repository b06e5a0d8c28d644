"""PAT-B's fixed-format files to and from a block.

Files (names fixed on export; on import found by extension in a directory, or given):

* ``image.im``: image coordinates, per photo a record ``photo  c`` (camera constant, mm),
  then one record ``point  x  y`` per measurement, the photo closed by a ``-99`` record;
  one more ``-99`` ends the file.  Coordinates are reduced to the principal point, mm
  (``units="um"`` reads micrometres), x right and y up: aerotri's photo frame.
* ``control.con``: ``point  X  Y  Z`` records, ``-99`` at the end: full control.  Check,
  horizontal and vertical points go to ``check.con``, ``horizontal.con`` and
  ``vertical.con`` (the ignored coordinate written as 0), so that a tool that reads
  ``control.con`` uses full control only; on import a ``.con`` file's role is the one its
  name says (``check``, ``horizontal``, ``vertical`` in the name), else control.
* ``exterior.ori``: three records per photo, ``I16,16x,3F16.5`` (photo, X0, Y0, Z0),
  ``5F16.12`` (a11 a12 a13 a21 a22), ``4F16.12`` (a23 a31 a32 a33).  The matrix ``A`` is
  aerotri's photo-to-ground ``R`` (``X - X0 = lambda A x``) unless
  ``ori_matrix="ground-to-photo"``, its transpose.
* ``points.at``: adjusted terrain points as ``point  X  Y  Z``, ``-99`` at the end.

Fields are right-aligned in 16 columns; numbers carry as many decimals as fit in 15 columns
(a Fortran F16.d read honours an explicit decimal point, whatever d says), so that the
files stay fixed-format and lose nothing above 1e-9 of the unit.  Reading splits records
at whitespace, which reads the fixed columns too: ids must hold no blanks.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path

import numpy as np

from aerotri.block import GroundPoints
from aerotri.errors import BlockFormatError
from aerotri.exchange.common import (
    IDS_FILE,
    Imported,
    Oriented,
    assemble,
    camera,
    check_magnitude,
    check_name,
    is_float,
    no_sidecar,
    read_ids,
    read_text,
    token,
    write_ids,
)
from aerotri.geometry.rotations import nearest_rotation
from aerotri.io.atomic import atomic_write_text
from aerotri.plausibility import COORD_MAX_M, IMAGE_COORD_MAX_MM

log = logging.getLogger(__name__)

ORI_MATRICES = ("photo-to-ground", "ground-to-photo")
ROLE_FILES = {"control": "control.con", "check": "check.con",
              "horizontal": "horizontal.con", "vertical": "vertical.con"}


def _num(v: float, width: int = 16, max_decimals: int = 9) -> str:
    """A number right-aligned in ``width`` columns with as many decimals as fit in
    ``width - 1`` (one blank keeps the fields apart)."""
    ip = len(str(int(abs(v)))) + (v < 0)
    d = max(0, min(max_decimals, width - 2 - ip))
    s = f"{v:.{d}f}"
    if len(s) > width - 1:
        raise BlockFormatError(f"{v!r} does not fit a {width}-column PAT-B field")
    return s.rjust(width)


def _id(name: str, what: str, source) -> str:
    token(name, what, source)
    if len(name) > 15:
        raise BlockFormatError(f"{what} id {name!r} is longer than the 15 characters a "
                               f"16-column PAT-B field holds", str(source), field=what)
    return name.rjust(16)


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------

def _records(path: Path):
    text = read_text(path, "PAT-B file")
    return [(i, ln.split()) for i, ln in enumerate(text.split("\n"), 1) if ln.strip()]


def _floats(tokens, names, path, line):
    try:
        v = np.array(tokens, float)
    except ValueError:
        k = next(i for i, t in enumerate(tokens) if not is_float(t))
        raise BlockFormatError(f"expected a number, got {tokens[k]!r}", str(path), line,
                               names[k]) from None
    if not np.all(np.isfinite(v)):
        k = int(np.flatnonzero(~np.isfinite(v))[0])
        raise BlockFormatError(f"expected a finite number, got {tokens[k]!r}", str(path),
                               line, names[k])
    return v


def read_im(path, units: str = "mm", camera_constant_mm: float | None = None):
    """Read an image coordinate file.

    A photo record without the camera constant takes ``camera_constant_mm``.

    Returns
    -------
    photos : list of str
    c_mm : ndarray, shape (n_photos,)
    photo_idx : ndarray of int, shape (n,)
    points : list of str, shape (n,)
    xy_mm : ndarray, shape (n, 2)
    """
    path = Path(path)
    scale = {"mm": 1.0, "um": 1e-3}[units]
    photos, c, ph, pts, xy, lines = [], [], [], [], [], []
    in_photo = False
    last = 0
    for line, tok in _records(path):
        last = line
        if not in_photo:
            if tok == ["-99"]:
                break
            if len(tok) < 2 and camera_constant_mm is None:
                raise BlockFormatError("expected a photo record: photo number and camera "
                                       "constant c (mm); or give the camera constant "
                                       "(--camera-constant-mm)", str(path), line, "c")
            photos.append(check_name(tok[0], "photo", path, line, "photo"))
            c.append(_floats(tok[1:2], ("c",), path, line)[0] if len(tok) > 1
                     else float(camera_constant_mm))
            in_photo = True
        elif tok[0] == "-99" and len(tok) == 1:
            in_photo = False
        else:
            if len(tok) < 3:
                raise BlockFormatError("expected a point record: point number, x, y",
                                       str(path), line, ("point", "x", "y")[len(tok)])
            ph.append(len(photos) - 1)
            pts.append(check_name(tok[0], "point", path, line, "point"))
            xy.append(tok[1:3])
            lines.append(line)
    if in_photo:
        raise BlockFormatError(f"truncated: photo {photos[-1]} is not closed by a -99 record",
                               str(path), last + 1, "-99")
    if not photos:
        raise BlockFormatError("no photo in the image coordinate file", str(path), 1)
    try:
        xy_mm = np.array(xy, float).reshape(-1, 2) * scale
    except ValueError:
        for line, (a, b) in zip(lines, xy):
            _floats([a, b], ("x", "y"), path, line)
        raise  # pragma: no cover
    if not np.all(np.isfinite(xy_mm)):
        k = int(np.flatnonzero(~np.all(np.isfinite(xy_mm), axis=1))[0])
        _floats(xy[k], ("x", "y"), path, lines[k])
    check_magnitude(xy_mm, IMAGE_COORD_MAX_MM, "mm", path, lambda r, k: (lines[r], "xy"[k]))
    return photos, np.array(c), np.array(ph, np.int64), pts, xy_mm


def read_points_file(path):
    """``point X Y Z`` records up to a ``-99`` record: ids and (n, 3) metres."""
    path = Path(path)
    ids, xyz = [], []
    for line, tok in _records(path):
        if tok == ["-99"]:
            break
        if len(tok) < 4:
            raise BlockFormatError("expected a point record: point number, X, Y, Z", str(path),
                                   line, ("point", "X", "Y", "Z")[len(tok)])
        ids.append(check_name(tok[0], "point", path, line, "point"))
        xyz.append(_floats(tok[1:4], ("X", "Y", "Z"), path, line))
        check_magnitude([xyz[-1]], COORD_MAX_M, "m", path, lambda r, k, ln=line: (ln, "XYZ"[k]))
    return ids, np.array(xyz, float).reshape(-1, 3)


def read_ori(path, ori_matrix: str = "photo-to-ground"):
    """Exterior orientation file: photo ids, R photo-to-ground (n, 3, 3), centres (n, 3)."""
    path = Path(path)
    recs = [r for r in _records(path) if r[1] != ["-99"]]
    if len(recs) % 3:
        raise BlockFormatError("truncated: a photo needs three records (centre, a11..a22, "
                               "a23..a33)", str(path), recs[-1][0] + 1 if recs else 1, "a11")
    ids, C, A = [], [], []
    names = ("a11", "a12", "a13", "a21", "a22", "a23", "a31", "a32", "a33")
    for k in range(0, len(recs), 3):
        (l1, t1), (l2, t2), (l3, t3) = recs[k:k + 3]
        if len(t1) < 4:
            raise BlockFormatError("expected photo number, X0, Y0, Z0", str(path), l1,
                                   ("photo", "X0", "Y0", "Z0")[len(t1)])
        if len(t2) != 5 or len(t3) != 4:
            bad = (l2, "a11") if len(t2) != 5 else (l3, "a23")
            raise BlockFormatError("expected 5 matrix elements (a11 a12 a13 a21 a22), then 4 "
                                   "(a23 a31 a32 a33)", str(path), *bad)
        ids.append(check_name(t1[0], "photo", path, l1, "photo"))
        C.append(_floats(t1[-3:], ("X0", "Y0", "Z0"), path, l1))
        check_magnitude([C[-1]], COORD_MAX_M, "m", path,
                        lambda r, k, ln=l1: (ln, ("X0", "Y0", "Z0")[k]))
        A.append(np.concatenate([_floats(t2, names[:5], path, l2),
                                 _floats(t3, names[5:], path, l3)]).reshape(3, 3))
    A = np.array(A).reshape(-1, 3, 3)
    R = nearest_rotation(A)
    far = np.flatnonzero(np.max(np.abs(R - A), axis=(1, 2)) > 1e-6)
    if len(far) or np.any(np.linalg.det(A) <= 0):
        k = int(far[0]) if len(far) else int(np.flatnonzero(np.linalg.det(A) <= 0)[0])
        raise BlockFormatError(f"photo {ids[k]}: the matrix is not a rotation", str(path),
                               recs[3 * k + 1][0], "a11")
    if ori_matrix == "ground-to-photo":
        R = np.swapaxes(R, 1, 2)
    return ids, R, np.array(C).reshape(-1, 3)


def _find(inputs):
    """The PAT-B files among the given paths (directories searched one level)."""
    files = []
    for p in map(Path, inputs):
        files += sorted(p.iterdir()) if p.is_dir() else [p]
    by_ext = {}
    for f in files:
        by_ext.setdefault(f.suffix.lower(), []).append(f)
    im = by_ext.get(".im", [])
    if len(im) != 1:
        raise BlockFormatError(f"expected one image coordinate file (.im), found {len(im)}"
                               + (f": {', '.join(f.name for f in im)}" if im else ""),
                               str(Path(inputs[0])))
    for ext in (".ori", ".at"):
        if len(by_ext.get(ext, [])) > 1:
            raise BlockFormatError(f"more than one {ext} file", str(by_ext[ext][1]))
    return im[0], by_ext.get(".con", []), (by_ext.get(".ori") or [None])[0], \
        (by_ext.get(".at") or [None])[0]


def _role_of(con: Path) -> str:
    stem = con.stem.lower()
    for role in ("check", "horizontal", "vertical"):
        if role in stem:
            return role
    return "control"


def import_patb(inputs, *, units: str = "mm", ori_matrix: str = "photo-to-ground",
                sigma_mm: float = 0.005, sigma_xy_m: float = 0.05, sigma_z_m: float = 0.05,
                strips=None, name: str = "patb",
                camera_constant_mm: float | None = None) -> Imported:
    """A block from PAT-B files (a directory, or the files).

    ``camera_constant_mm`` is the camera constant of photo records that give none.

    Photos with the same camera constant share a camera (or as the sidecar says);
    control from the .con files with the block's default sigmas; exterior orientation
    from the .ori file; the .at points become the approximate 3-D points.
    """
    inputs = [inputs] if isinstance(inputs, (str, Path)) else list(inputs)
    im, cons, ori, at = _find(inputs)
    ids = read_ids(im.parent / IDS_FILE)
    photos, c, ph, pts, xy = read_im(im, units, camera_constant_mm)
    point_names = list(dict.fromkeys(pts))
    pos = {p: i for i, p in enumerate(point_names)}
    pt = np.array([pos[p] for p in pts], np.int64)
    if np.any(c <= 0):
        raise BlockFormatError(f"photo {photos[int(np.argmax(c <= 0))]}: camera constant must "
                               "be > 0", str(im), field="c")
    if ids is not None and all(p in ids.photo_camera for p in photos):
        cam_of = [ids.photo_camera[p] for p in photos]
    else:
        groups = {v: str(k) for k, v in enumerate(dict.fromkeys(c.tolist()), 1)}
        cam_of = ["camera"] * len(photos) if len(groups) == 1 else [groups[v] for v in c]
    cameras = {}
    for p, cid, cc in zip(photos, cam_of, c.tolist()):
        if cid in cameras and cameras[cid].f_mm != cc:
            raise BlockFormatError(f"photo {p}: camera constant differs from the other photos "
                                   f"of camera {cid}", str(im), field="c")
        sig = ids.camera_sigma_mm.get(cid, sigma_mm) if ids else sigma_mm
        cameras.setdefault(cid, camera(cid, cc, sigma_mm=sig, file=im))

    ground = None
    if cons:
        g_ids, g_roles, g_xyz = [], [], []
        for con in cons:
            gi, gx = read_points_file(con)
            g_ids += gi
            g_roles += [_role_of(con)] * len(gi)
            g_xyz.append(gx)
        if len(set(g_ids)) != len(g_ids):
            dup = sorted({p for p in g_ids if g_ids.count(p) > 1})[:5]
            raise BlockFormatError(f"point(s) {', '.join(dup)} in two control files",
                                   str(cons[0]), field="point")
        sig = np.tile([sigma_xy_m, sigma_xy_m, sigma_z_m], (len(g_ids), 1))
        ground = GroundPoints(ids=tuple(g_ids), roles=tuple(g_roles),
                              XYZ_m=np.concatenate(g_xyz), sigma_m=sig)
    exterior = None
    if ori is not None:
        o_ids, R, C = read_ori(ori, ori_matrix)
        ppos = {p: i for i, p in enumerate(photos)}
        unknown = [p for p in o_ids if p not in ppos]
        if unknown:
            log.warning("%s: %d photo(s) without image coordinates ignored: %s", ori,
                        len(unknown), ", ".join(unknown[:10]))
        keep = [k for k, p in enumerate(o_ids) if p in ppos]
        exterior = (R[keep], C[keep], np.array([ppos[o_ids[k]] for k in keep], np.int64))
    blk = assemble(name=name, description=f"imported from the PAT-B files of {im.parent}",
                   cameras=cameras, photo_camera=dict(zip(photos, cam_of)), photo_names=photos,
                   point_names=point_names, obs=(ph, pt, xy), exterior=exterior, ground=ground,
                   strips=strips if strips is not None else (ids.strips if ids and ids.strips
                                                             else None), file=str(im),
                   sigma_xy_m=sigma_xy_m, sigma_z_m=sigma_z_m)
    warns = () if ids is not None else (no_sidecar(im.parent, IDS_FILE, strips is not None,
                                                   sigma_mm),)
    hint = ("the image coordinates were read as micrometres (--units um): if the .im file "
            "holds mm, leave --units out" if units == "um" else "")
    if at is not None:
        a_ids, a_xyz = read_points_file(at)
        return Imported(blk, tuple(a_ids), a_xyz, warns, str(im), hint)
    return Imported(blk, warnings=warns, source=str(im), hint=hint)


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------

def export_patb(oriented: Oriented, out, ori_matrix: str = "photo-to-ground"):
    """Write the block as PAT-B files in directory ``out`` (see the module docstring).

    Every measured photo goes to image.im (reduced to its principal point); photos with an
    orientation to exterior.ori; 3-D points to points.at.

    Returns
    -------
    Path of ``out``.
    """
    blk = oriented.block
    src = oriented.source
    root = Path(out)
    img = blk.image
    red = blk.image_xy_reduced()
    for p in set(blk.photos) | set(oriented.photo_ids):  # every name checked before writing
        _id(p, "photo", src)
    for p in set(img.point_ids) | set(oriented.point_ids) | set(blk.ground.ids if blk.ground
                                                               else ()):
        _id(p, "point", src)
    buf = io.StringIO()
    for p in dict.fromkeys(blk.photos):
        rows = img.rows_of_photo(p)
        buf.write(_id(p, "photo", src) + _num(blk.camera_of(p).f_mm) + "\n")
        for r in rows.tolist():
            buf.write(_id(img.point_ids[img.point_idx[r]], "point", src)
                      + _num(red[r, 0]) + _num(red[r, 1]) + "\n")
        buf.write("     -99\n")
    buf.write("     -99\n")
    atomic_write_text(root / "image.im", buf.getvalue())

    g = blk.ground
    for role, fname in ROLE_FILES.items():
        target = root / fname
        rows = [] if g is None else g.with_role(role).tolist()
        if not rows:
            if target.exists():
                target.unlink()
            continue
        xyz = np.where(np.isnan(g.XYZ_m), g.approx_m, g.XYZ_m)
        xyz = np.where(np.isnan(xyz), 0.0, xyz)
        atomic_write_text(target, "".join(
            _id(g.ids[i], "point", src) + "".join(_num(v) for v in xyz[i]) + "\n"
            for i in rows) + "     -99\n")

    R = oriented.R_photo_to_ground
    A = R if ori_matrix == "photo-to-ground" else np.swapaxes(R, 1, 2)
    buf = io.StringIO()
    for p, a, c in zip(oriented.photo_ids, A, oriented.C_m):
        e = a.ravel().tolist()
        buf.write(_id(p, "photo", src) + " " * 16 + "".join(_num(v) for v in c) + "\n")
        buf.write("".join(f"{v:16.12f}" for v in e[:5]) + "\n")
        buf.write("".join(f"{v:16.12f}" for v in e[5:]) + "\n")
    atomic_write_text(root / "exterior.ori", buf.getvalue())
    atomic_write_text(root / "points.at", "".join(
        _id(p, "point", src) + "".join(_num(v) for v in x) + "\n"
        for p, x in zip(oriented.point_ids, oriented.XYZ_m.tolist())) + "     -99\n")
    cams = dict.fromkeys(blk.photo_camera[p] for p in blk.photos)
    measured = tuple(dict.fromkeys(blk.photos))
    write_ids(root / IDS_FILE, Oriented(blk, measured, np.zeros((0, 3, 3)), np.zeros((0, 3)),
                                        (), np.zeros((0, 3)), src),
              list(measured), [], {c: c for c in cams})
    return root
