"""PhotoModeler's text export ("Bundle Soln" file, as DBAT reads it) to an aerotri block.

Layout (DBAT ``code/file/loadpm.m``; ``../shared/realdata/dbat_camcal/PROVENANCE.md``):
line 2 the tolerance, the iterations and the image width and height in pixels; line 4 the
camera ``c xp yp Fw Fh K1 K2 K3 P1 P2`` (mm); then per photo a name line, ``N X Y Z kappa
phi omega`` (degrees, kappa first), their sigmas, a covariance line (blank), the photo's
camera and its sigmas; after a blank line, blank-line-ended blocks of control points, object
points ``id X Y Z sX sY sZ`` and marks ``photo(0-based) id u v su sv`` (pixels).

Conversions (docs/camera.md, "PhotoModeler and DBAT"):

* pixels to photo mm with DBAT's square pixel ``ps = Fh / height_px`` and no half-pixel
  shift: ``x = u ps``, ``y = -v ps`` (y up), so that with the camera's principal point
  ``x0 = xp``, ``y0 = -yp`` the reduced coordinates are DBAT's ``u ps - xp``, ``yp - v ps``;
* the angles: PhotoModeler's ``M = R3(kappa) R2(phi) R1(omega)`` maps object to camera and
  its camera looks along -z with x right, y up, so ``M^T = Rx(omega) Ry(phi) Rz(kappa)`` is
  aerotri's photo-to-ground rotation with the same three angles;
* the camera's principal distance and principal point are the a-priori camera; its
  distortion is *not* applied (PhotoModeler's K, P correct the measured point; the
  self-calibration ``--calibrate brown`` estimates them: ``K1 = -k1 / r0^2``, ... in
  docs/camera.md);
* the image sigma is the marks' (0.1 px), in mm; the control points of a DBAT control file
  (``id,label,X,Y,Z[,sigma]``) are fixed (sigma ``FIXED_SIGMA``) unless it gives a sigma.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from aerotri.block import GroundPoints
from aerotri.errors import BlockFormatError
from aerotri.exchange.common import Imported, assemble, camera, read_text
from aerotri.geometry.rotations import opk_to_matrix

FIXED_SIGMA = 1e-6
"""Sigma of a control coordinate the control file gives without one (object units): fixed
(a millionth of the unit square of DBAT's calibration sheet)."""

_INT = re.compile(r"-?\d+")


def _floats(line: str, file, lineno: int, what: str, n: int | None = None) -> list[float]:
    try:
        vals = [float(v) for v in line.split()]
    except ValueError:
        raise BlockFormatError(f"line {lineno}: {what} must be numbers, got {line.strip()!r}",
                               str(file)) from None
    if n is not None and len(vals) < n:
        raise BlockFormatError(f"line {lineno}: {what} needs {n} numbers, got {len(vals)}",
                               str(file))
    return vals


def _block(lines, i, file, width, what):
    rows = []
    while i < len(lines) and lines[i].strip():
        rows.append(_floats(lines[i], file, i + 1, what, width)[:width])
        i += 1
    return np.array(rows, float).reshape(-1, width), i + 1


def read_pmexport(path) -> dict:
    """The numbers of a PhotoModeler text export.

    Returns
    -------
    dict
        ``size_px`` (width, height); ``camera`` (10,) c xp yp Fw Fh K1 K2 K3 P1 P2;
        ``photos`` names; ``eo`` (n, 6) X Y Z omega phi kappa (degrees); ``points`` (m, 7)
        id X Y Z sX sY sZ; ``marks`` (k, 6) photo id u v su sv; ``control`` (c, 7).
    """
    path = Path(path)
    lines = [ln.rstrip() for ln in read_text(path, "PhotoModeler export",
                                             "latin-1").splitlines()]
    if len(lines) < 6:
        raise BlockFormatError("too short for a PhotoModeler export (header, camera and "
                               "photo blocks expected)", str(path))
    hdr = _floats(lines[1], path, 2, "the header (tolerance, iterations, width, height)", 4)
    cam = _floats(lines[3], path, 4, "the camera (c xp yp Fw Fh K1 K2 K3 P1 P2)", 10)
    names, eo = [], []
    i = 5
    while i < len(lines):
        tok = lines[i].split(None, 1)
        if not tok or not _INT.fullmatch(tok[0]):
            i += 1                                  # the blank line after the photos
            break
        if i + 5 >= len(lines):
            raise BlockFormatError(f"line {i + 1}: photo block cut short", str(path))
        name = tok[1].strip() if len(tok) > 1 else tok[0]
        names.append(re.sub(r"\.[A-Za-z]+$", "", name.replace("\\", "/").split("/")[-1]))
        v = _floats(lines[i + 1], path, i + 2, "a photo's X Y Z kappa phi omega", 7)[1:]
        eo.append([v[0], v[1], v[2], v[5], v[4], v[3]])
        i += 6
    if not names:
        raise BlockFormatError("no photo block after the camera lines", str(path))
    ctrl, i = _block(lines, i, path, 7, "a control point (id X Y Z sX sY sZ)")
    pts, i = _block(lines, i, path, 7, "an object point (id X Y Z sX sY sZ)")
    marks, i = _block(lines, i, path, 6, "a mark (photo id u v su sv)")
    if not len(marks):
        raise BlockFormatError("no marked points (photo id u v su sv) after the object points",
                               str(path))
    return {"size_px": (int(hdr[2]), int(hdr[3])), "camera": np.array(cam[:10]),
            "photos": tuple(names), "eo": np.array(eo, float), "points": pts,
            "marks": marks, "control": ctrl}


def read_control(path) -> dict:
    """A DBAT control file ``id,label,X,Y,Z[,sigma]`` -> {id: (XYZ (3,), sigma or None)}."""
    out = {}
    path = Path(path)
    for n, line in enumerate(read_text(path, "control file", "latin-1").splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        f = [v.strip() for v in line.split(",")]
        try:
            xyz = np.array([float(v) for v in f[2:5]])
            sigma = float(f[5]) if len(f) > 5 and f[5] else None
        except (ValueError, IndexError):
            raise BlockFormatError(f"line {n}: expected id,label,X,Y,Z[,sigma], got "
                                   f"{line.strip()!r}", str(path)) from None
        if len(xyz) != 3:
            raise BlockFormatError(f"line {n}: expected id,label,X,Y,Z[,sigma]", str(path))
        out[str(int(float(f[0]))) if _INT.fullmatch(f[0]) else f[0]] = (xyz, sigma)
    return out


def import_photomodeler(export, control=None, *, name: str = "photomodeler") -> Imported:
    """A block from a PhotoModeler text export and (optionally) a DBAT control file.

    Parameters
    ----------
    export : path
        The text export.
    control : path, optional
        Control points ``id,label,X,Y,Z[,sigma]`` (fixed without a sigma).
    name : str

    Returns
    -------
    Imported
        One camera ``camera`` (a-priori f, principal point from the export's camera line;
        format and sigma from the pixels), one strip of every photo, exterior.csv from the
        export's orientations, the control as ``control`` ground points, the export's
        object points as points.csv.
    """
    pm = read_pmexport(export)
    W, H = pm["size_px"]
    c, xp, yp, Fw, Fh = pm["camera"][:5]
    ps = Fh / H                                       # DBAT's square pixel, mm
    marks = pm["marks"]
    point_names = sorted({str(int(p)) for p in marks[:, 1]} | {str(int(p)) for p in
                                                               pm["points"][:, 0]},
                         key=lambda s: (len(s), s))
    pidx = {p: k for k, p in enumerate(point_names)}
    known = {str(int(p)) for p in pm["points"][:, 0]} | {str(int(p)) for p in
                                                         pm["control"][:, 0]}
    keep = np.array([str(int(p)) in known for p in marks[:, 1]])
    if control is not None:
        known |= set(read_control(control))
        keep = np.array([str(int(p)) in known for p in marks[:, 1]])
    marks = marks[keep]                  # only marks of listed points (as DBAT)
    ph = marks[:, 0].astype(int)
    if ph.min() < 0 or ph.max() >= len(pm["photos"]):
        raise BlockFormatError(f"a mark names photo {ph.max()}; the export has "
                               f"{len(pm['photos'])} (0-based)", str(export))
    pt = np.array([pidx[str(int(p))] for p in marks[:, 1]])
    xy = np.column_stack([marks[:, 2] * ps, -marks[:, 3] * ps])
    sigma_px = float(np.median(marks[:, 4:6]))
    cam = camera("camera", c, xp, -yp, (W * ps, H * ps), sigma_px * ps, file=export)
    eo = pm["eo"]
    R = opk_to_matrix(*np.radians(eo[:, 3:6]).T)
    ground = None
    if control is not None:
        ctrl = read_control(control)
        ids = tuple(ctrl)
        sig = np.array([[s if s is not None else FIXED_SIGMA] * 3 for _, s in ctrl.values()])
        ground = GroundPoints(ids=ids, roles=("control",) * len(ids),
                              XYZ_m=np.array([x for x, _ in ctrl.values()]), sigma_m=sig)
    block = assemble(name=name, description=f"PhotoModeler export {Path(export).name}",
                     cameras={"camera": cam}, photo_camera={p: "camera" for p in pm["photos"]},
                     photo_names=pm["photos"], point_names=point_names, obs=(ph, pt, xy),
                     exterior=(R, eo[:, :3], np.arange(len(eo))), ground=ground,
                     file=str(export), sigma_xy_m=FIXED_SIGMA, sigma_z_m=FIXED_SIGMA)
    ids = tuple(str(int(p)) for p in pm["points"][:, 0])
    return Imported(block, ids, pm["points"][:, 1:4].copy(), source=str(export))


def photomodeler_camera(cal, camera) -> dict:
    """A Brown self-calibration in PhotoModeler's (and DBAT's report's) terms.

    ``c = f + dc``, ``xp = x0 + dx0``, ``yp = -(y0 + dy0)`` (mm from the left and top
    edges, the camera of :func:`import_photomodeler`), and, PhotoModeler's K and P being
    corrections of the measured point in unnormalised mm, ``K1 = -k1 / r0^2``,
    ``K2 = -k2 / r0^4``, ``K3 = -k3 / r0^6``, ``P1 = -p1 / r0``, ``P2 = -p2 / r0``
    (docs/camera.md).

    Parameters
    ----------
    cal : aerotri.adjust.selfcal.CameraCalibration
    camera : aerotri.block.Camera

    Returns
    -------
    dict
        name -> (value, sigma) for c, xp, yp (mm), K1 (mm^-2), K2 (mm^-4), K3 (mm^-6), P1,
        P2 (mm^-1); sigma NaN for a parameter not estimated.
    """
    r0 = cal.model.r0_mm
    out = {}
    for name, base, sign, key in (("c", camera.f_mm, 1, "dc"), ("xp", camera.x0_mm, 1, "dx0"),
                                  ("yp", -camera.y0_mm, -1, "dy0")):
        v, s = cal.get(key)
        out[name] = (base + sign * v, s)
    for name, key, power in (("K1", "k1", 2), ("K2", "k2", 4), ("K3", "k3", 6),
                             ("P1", "p1", 1), ("P2", "p2", 1)):
        v, s = cal.get(key)
        out[name] = (-v / r0 ** power, s / r0 ** power)
    return out
