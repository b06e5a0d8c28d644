"""COLMAP's sparse model (text: cameras.txt, images.txt, points3D.txt) to and from a block.

Frames (see ``docs/exchange.md``):

* COLMAP's camera looks along its +z axis, x to the right, y down in the image; images.txt
  stores the world-to-camera rotation as a unit quaternion (QW, QX, QY, QZ) and the
  translation t, so that ``X_cam = R_wc X + t`` and the centre is ``C = -R_wc^T t``.
* aerotri's photo frame has x to the right (along the flight), y up (left of the flight),
  z toward the projection centre: the camera frame is the photo frame turned by pi about
  x, ``P = diag(1, -1, -1)``, so ``R_wc = P R^T`` with ``R`` aerotri's photo-to-ground
  matrix.
* Pixels: origin at the top-left corner of the image, the centre of the first pixel at
  (0.5, 0.5).  aerotri's image origin (the frame centre, where x0, y0 are counted from) is
  the pixel point (W/2, H/2): ``u = W/2 + x / p``, ``v = H/2 - y / p`` with p the pixel size
  in mm; the principal point is ``cx = W/2 + x0 / p``, ``cy = H/2 - y0 / p``.
"""

from __future__ import annotations

import io
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerotri.errors import BlockFormatError
from aerotri.exchange.colmap_bin import (
    ID_MAX,
    MAX_IMAGE_PX,
    UINT32_MAX,
    read_cameras_bin,
    read_images_bin,
    read_points3d_bin,
)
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
    single_camera_ids,
    token,
    undistort_radial,
    write_ids,
)
from aerotri.geometry.collinearity import project_mm
from aerotri.geometry.rotations import P_PHOTO_TO_CAM, matrix_to_quat, quat_to_matrix
from aerotri.io.atomic import atomic_write_text
from aerotri.plausibility import COORD_MAX_M, IMAGE_COORD_MAX_MM

log = logging.getLogger(__name__)


DEFAULT_PIXEL_SIZE_UM = 10.0
"""Default pixel size: any frame size given to 0.01 mm is a whole number of pixels."""

_CAMERA_PARAMS = {"SIMPLE_PINHOLE": ("f", "cx", "cy"), "PINHOLE": ("fx", "fy", "cx", "cy"),
                  "SIMPLE_RADIAL": ("f", "cx", "cy", "k"),
                  "RADIAL": ("f", "cx", "cy", "k1", "k2")}
_INT = re.compile(r"[1-9][0-9]{0,17}")


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False, repr=False)
class ColmapModel:
    """A COLMAP text model as arrays.

    Attributes
    ----------
    cameras : dict of int to (model, width_px, height_px, params ndarray)
    image_ids : ndarray of int, shape (n,)
    names : tuple of str, shape (n,)
    camera_ids : ndarray of int, shape (n,)
    q_wc : ndarray, shape (n, 4)
        World-to-camera quaternions (w, x, y, z).
    t_wc : ndarray, shape (n, 3)
    obs_image : ndarray of int, shape (k,)
        Index into the images of every 2-D point with a 3-D point.
    obs_uv_px : ndarray, shape (k, 2)
    obs_point3d : ndarray of int, shape (k,)
        POINT3D_ID.
    point3d_ids : ndarray of int, shape (m,)
    XYZ : ndarray, shape (m, 3)
    path : str
    """

    cameras: dict
    image_ids: np.ndarray
    names: tuple
    camera_ids: np.ndarray
    q_wc: np.ndarray
    t_wc: np.ndarray
    obs_image: np.ndarray
    obs_uv_px: np.ndarray
    obs_point3d: np.ndarray
    point3d_ids: np.ndarray
    XYZ: np.ndarray
    path: str

    def __repr__(self):
        return (f"ColmapModel({len(self.cameras)} cameras, {len(self.names)} images, "
                f"{len(self.point3d_ids)} points, {len(self.obs_image)} observations)")


def _data_lines(path: Path):
    """(line number, text) of the non-comment lines of a text model file."""
    text = read_text(path, f"file {path.name} of the COLMAP model")
    parts = text.split("\n")
    if parts and parts[-1] == "":  # the end of the last line, not a line of its own
        parts.pop()
    return [(i, ln.rstrip("\r")) for i, ln in enumerate(parts, 1) if not ln.startswith("#")]


_INT_RANGE = {"IMAGE_ID": (0, UINT32_MAX), "CAMERA_ID": (0, UINT32_MAX),
              "POINT3D_ID": (0, ID_MAX), "WIDTH": (1, MAX_IMAGE_PX),
              "HEIGHT": (1, MAX_IMAGE_PX)}
"""The range of every integer field of a text model (COLMAP's own types: uint32 image and
camera ids, POINT3D_IDs below 2^63, -1 meaning none in POINTS2D)."""


def _numbers(tokens, names, file, line, kind=float):
    out = []
    for tok, name in zip(tokens, names):
        try:
            v = kind(tok)
        except ValueError:
            raise BlockFormatError(f"expected {'an integer' if kind is int else 'a number'}, "
                                   f"got {tok!r}", str(file), line, name) from None
        if kind is float and not math.isfinite(v):
            raise BlockFormatError(f"expected a finite number, got {tok!r}", str(file), line,
                                   name)
        lo, hi = _INT_RANGE.get(name, (0, ID_MAX)) if kind is int else (v, v)
        if not lo <= v <= hi:
            raise BlockFormatError(f"{name} {tok} is not in {lo}..{hi}", str(file), line, name,
                                   code="import.out_of_range")
        out.append(v)
    return out


def _fields(ln, n, names, file, line):
    tok = ln.split()
    if len(tok) < n:
        raise BlockFormatError(f"expected {n} fields ({' '.join(names)}), got {len(tok)} "
                               "(truncated line?)", str(file), line, names[len(tok)])
    return tok


def read_colmap_text(sparse_dir) -> ColmapModel:
    """Read cameras.txt, images.txt and points3D.txt of a COLMAP sparse model.

    Raises
    ------
    BlockFormatError
        Naming file, line and field of the first problem.
    """
    root = Path(sparse_dir)
    cams = _read_cameras_txt(root / "cameras.txt")
    ids, names, cam_ids, qt, obs_img, obs_uv, obs_p3 = _read_images_txt(root / "images.txt",
                                                                        cams)
    p_ids, xyz = _read_points3d_txt(root / "points3D.txt")
    return _model(root, cams, ids, names, cam_ids, qt, obs_img, obs_uv, obs_p3, p_ids, xyz)


def _model(root, cams, ids, names, cam_ids, qt, obs_img, obs_uv, obs_p3, p_ids, xyz):
    """The columns of a text or binary model as a :class:`ColmapModel`."""
    qt = np.array(qt, float).reshape(-1, 7)

    def cat(a, shape, dt):
        return np.concatenate(a).astype(dt) if a else np.zeros(shape, dt)

    return ColmapModel(cameras=cams, image_ids=np.array(ids, np.int64), names=tuple(names),
                       camera_ids=np.array(cam_ids, np.int64), q_wc=qt[:, :4], t_wc=qt[:, 4:],
                       obs_image=cat(obs_img, (0,), np.int64),
                       obs_uv_px=cat(obs_uv, (0, 2), float).reshape(-1, 2),
                       obs_point3d=cat(obs_p3, (0,), np.int64),
                       point3d_ids=np.array(p_ids, np.int64),
                       XYZ=np.array(xyz, float).reshape(-1, 3), path=str(root))


def _read_cameras_txt(f: Path) -> dict:
    """cameras.txt: CAMERA_ID -> (MODEL, WIDTH, HEIGHT, params)."""
    cams = {}
    for line, ln in _data_lines(f):
        if not ln.strip():
            continue
        tok = _fields(ln, 4, ("CAMERA_ID", "MODEL", "WIDTH", "HEIGHT"), f, line)
        cid, w, h = _numbers([tok[0], tok[2], tok[3]], ("CAMERA_ID", "WIDTH", "HEIGHT"), f,
                             line, int)
        model = tok[1]
        names = _CAMERA_PARAMS.get(model)
        if names is None:
            raise BlockFormatError(f"camera model {model!r} is not supported (aerotri has no "
                                   f"distortion model beyond radial); supported: "
                                   f"{', '.join(_CAMERA_PARAMS)}", str(f), line, "MODEL")
        _fields(ln, 4 + len(names), ("CAMERA_ID", "MODEL", "WIDTH", "HEIGHT") + names, f,
                line)
        params = np.array(_numbers(tok[4:4 + len(names)], names, f, line))
        if cid in cams:
            raise BlockFormatError(f"camera {cid} listed twice", str(f), line, "CAMERA_ID")
        cams[cid] = (model, w, h, params)
    if not cams:
        raise BlockFormatError("no camera in the model (an empty or cut cameras.txt)", str(f),
                               code="import.empty")
    return cams


def _read_images_txt(f: Path, cams: dict):
    """images.txt: two lines per image (its pose and camera, then its POINTS2D); the
    columns of the images and, per image, its observations of 3-D points."""
    lines = _data_lines(f)
    hdr_names = ("IMAGE_ID", "QW", "QX", "QY", "QZ", "TX", "TY", "TZ", "CAMERA_ID", "NAME")
    ids, names, cam_ids, qt = [], [], [], []
    obs_img, obs_uv, obs_p3 = [], [], []
    seen: dict[int, int] = {}
    seen_names: dict[str, int] = {}
    k = 0
    while k < len(lines):
        line, ln = lines[k]
        if not ln.strip():
            k += 1
            continue
        # the name is the rest of the line: it may hold blanks
        tok = _fields(ln, 10, hdr_names, f, line)[:9] + [ln.split(maxsplit=9)[9].strip()]
        iid, cid = _numbers([tok[0], tok[8]], ("IMAGE_ID", "CAMERA_ID"), f, line, int)
        check_name(tok[9], "photo", f, line, "NAME")
        if tok[9] in seen_names:
            raise BlockFormatError(f"image name {tok[9]!r} used twice (first on line "
                                   f"{seen_names[tok[9]]})", str(f), line, "NAME",
                                   code="import.duplicate")
        seen_names[tok[9]] = line
        if iid in seen:
            raise BlockFormatError(f"IMAGE_ID {iid} used twice (first on line {seen[iid]})",
                                   str(f), line, "IMAGE_ID", code="import.duplicate")
        seen[iid] = line
        qt.append(_numbers(tok[1:8], hdr_names[1:8], f, line))
        if abs(float(np.linalg.norm(qt[-1][:4])) - 1.0) > 1e-6:
            raise BlockFormatError("QW QX QY QZ must be a unit quaternion", str(f), line, "QW")
        if cid not in cams:
            raise BlockFormatError(f"unknown camera {cid} (not in cameras.txt)", str(f), line,
                                   "CAMERA_ID")
        if k + 1 >= len(lines):
            raise BlockFormatError(f"truncated: image {iid} has no POINTS2D line", str(f),
                                   line + 1, "POINTS2D")
        arr, p3 = _points2d(*lines[k + 1], f)
        has3d = p3 >= 0
        obs_img.append(np.full(int(has3d.sum()), len(ids), np.int64))
        obs_uv.append(arr[has3d, :2])
        obs_p3.append(p3[has3d])
        ids.append(iid)
        names.append(tok[9])
        cam_ids.append(cid)
        k += 2
    if not ids:
        raise BlockFormatError("no image in the model (an empty or cut images.txt)", str(f),
                               code="import.empty")
    return ids, names, cam_ids, qt, obs_img, obs_uv, obs_p3


def _int_or(s: str, default: int) -> int:
    """``int(s)`` when it is an integer in -1..ID_MAX, else ``default``."""
    try:
        v = int(s)
    except ValueError:
        return default
    return v if -1 <= v <= ID_MAX else default


def _points2d(pline: int, pts: str, f: Path):
    """One POINTS2D line as rows (X, Y, POINT3D_ID), shape (n, 3), and the POINT3D_IDs as
    exact integers, shape (n,); -1: no 3-D point."""
    ptok = pts.split()
    if len(ptok) % 3:
        raise BlockFormatError(f"POINTS2D needs triples (X, Y, POINT3D_ID), got "
                               f"{len(ptok)} values", str(f), pline, "POINTS2D")
    triples = np.array(ptok, dtype=str).reshape(-1, 3)
    try:
        xy = triples[:, :2].astype(float)
    except ValueError:
        bad = next(i for i, t in enumerate(triples[:, :2].ravel()) if not is_float(t))
        raise BlockFormatError(f"expected a number, got {triples[:, :2].ravel()[bad]!r}",
                               str(f), pline, f"POINTS2D[{bad // 2}].{'XY'[bad % 2]}") from None
    if not np.all(np.isfinite(xy)):
        k = int(np.flatnonzero(~np.all(np.isfinite(xy), axis=1))[0])
        raise BlockFormatError("POINTS2D must be finite", str(f), pline, f"POINTS2D[{k}]")
    # the ids as integers, exactly: a float would round ids beyond 2^53 and wrap 1e20
    try:
        ids = triples[:, 2].astype(np.int64)
    except (ValueError, OverflowError):
        ids = np.array([_int_or(s, -2) for s in triples[:, 2].tolist()], np.int64)
    bad = np.flatnonzero(ids < -1)
    if len(bad):
        k = int(bad[0])
        raise BlockFormatError(f"POINT3D_ID {str(triples[k, 2])!r} is not an integer in "
                               f"-1..{ID_MAX} (-1: no 3-D point)", str(f), pline,
                               f"POINTS2D[{k}].POINT3D_ID", code="import.out_of_range")
    return np.column_stack([xy, ids.astype(float)]), ids


def _read_points3d_txt(f: Path):
    """points3D.txt: POINT3D_IDs (each once) and their X, Y, Z."""
    p_ids, xyz, seen = [], [], {}
    for line, ln in _data_lines(f):
        if not ln.strip():
            continue
        tok = _fields(ln, 8, ("POINT3D_ID", "X", "Y", "Z", "R", "G", "B", "ERROR"), f, line)
        p_ids.append(_numbers(tok[:1], ("POINT3D_ID",), f, line, int)[0])
        if p_ids[-1] in seen:
            raise BlockFormatError(f"point {p_ids[-1]} listed twice (first on line "
                                   f"{seen[p_ids[-1]]})", str(f), line, "POINT3D_ID")
        seen[p_ids[-1]] = line
        xyz.append(_numbers(tok[1:4], ("X", "Y", "Z"), f, line))
    lines = list(seen.values())
    check_magnitude(np.array(xyz).reshape(-1, 3), COORD_MAX_M, "m", f,
                    lambda r, c: (lines[r], "XYZ"[c]))
    return p_ids, xyz


def read_colmap_binary(sparse_dir) -> ColmapModel:
    """Read cameras.bin, images.bin and points3D.bin (:mod:`aerotri.exchange.colmap_bin`:
    counts checked against the file sizes before allocating, truncation and trailing bytes
    refused naming file and record)."""
    root = Path(sparse_dir)
    cams = read_cameras_bin(root / "cameras.bin")
    ids, names, cam_ids, qt, obs_img, obs_uv, obs_p3 = read_images_bin(root / "images.bin",
                                                                       cams)
    p_ids, xyz = read_points3d_bin(root / "points3D.bin")
    return _model(root, cams, ids, names, cam_ids, qt, obs_img, obs_uv, obs_p3, p_ids, xyz)


def read_colmap(sparse_dir) -> ColmapModel:
    """Read a COLMAP sparse model: the text files, else the binary ones."""
    root = Path(sparse_dir)
    if (root / "cameras.txt").is_file() or not (root / "cameras.bin").is_file():
        return read_colmap_text(root)
    return read_colmap_binary(root)


def import_colmap(sparse_dir, *, pixel_size_um: float = DEFAULT_PIXEL_SIZE_UM,
                  sigma_mm: float = 0.005, strips=None, name: str = "colmap") -> Imported:
    """A block from a COLMAP sparse model.

    Parameters
    ----------
    sparse_dir : path
        Holds cameras.txt, images.txt, points3D.txt (or the .bin files, with pycolmap).
    pixel_size_um : float
        Pixel size, micrometres: the scale from pixels to aerotri's mm.
    sigma_mm : float
        Precision of an image coordinate for cameras the sidecar does not give.
    strips : tuple of Strip, optional
        Overrides the sidecar's strips; default one strip of all photos in name order.
    name : str
        Block name.

    Returns
    -------
    Imported
        The block (exterior orientation from the model, no control) and the model's
        3-D points.  Radial distortion (SIMPLE_RADIAL, RADIAL) is removed from the image
        coordinates.
    """
    model = read_colmap(sparse_dir)
    f_img = Path(model.path) / "images.txt"
    ids = read_ids(Path(model.path) / IDS_FILE)
    pix = pixel_size_um / 1000.0
    cam_name = single_camera_ids({str(c): 0 for c in model.cameras})
    if ids is not None and ids.cameras:
        cam_name = {str(c): ids.cameras.get(str(c), str(c)) for c in model.cameras}
    cameras, geometry = {}, {}
    for cid, (cmodel, w, h, prm) in model.cameras.items():
        if cmodel == "PINHOLE":
            if abs(prm[0] - prm[1]) > 1e-9 * abs(prm[0]):
                raise BlockFormatError(f"camera {cid}: fx != fy (non-square pixels) is not "
                                       "supported", str(Path(model.path) / "cameras.txt"),
                                       field="PARAMS")
            f_px, cx, cy, k1, k2 = prm[0], prm[2], prm[3], 0.0, 0.0
        else:
            f_px, cx, cy = prm[:3]
            k1 = prm[3] if len(prm) > 3 else 0.0
            k2 = prm[4] if len(prm) > 4 else 0.0
        c = cam_name[str(cid)]
        sig = ids.camera_sigma_mm.get(c, sigma_mm) if ids is not None else sigma_mm
        cameras[c] = camera(c, f_px * pix, (cx - w / 2) * pix + 0.0, 0.0 - (cy - h / 2) * pix,
                            (w * pix, h * pix), sig, Path(model.path) / "cameras.txt")
        geometry[cid] = (w, h, f_px, cx, cy, k1, k2)

    cam_of_obs = model.camera_ids[model.obs_image]
    uv = model.obs_uv_px.copy()
    for cid, (_, _, f_px, cx, cy, k1, k2) in geometry.items():
        m = cam_of_obs == cid
        if k1 or k2:
            pd = (uv[m] - [cx, cy]) / f_px
            uv[m] = undistort_radial(pd, k1, k2, f_img) * f_px + [cx, cy]
    wh = np.array([geometry[c][:2] for c in model.camera_ids.tolist()], float).reshape(-1, 2)
    half = wh[model.obs_image] / 2.0
    xy = np.column_stack([(uv[:, 0] - half[:, 0]) * pix, -(uv[:, 1] - half[:, 1]) * pix])

    p3, pt_idx = np.unique(np.concatenate([model.point3d_ids, model.obs_point3d]),
                           return_inverse=True)
    pt_obs = pt_idx[len(model.point3d_ids):]
    p_names = [ids.points.get(str(p), str(p)) if ids else str(p) for p in p3.tolist()]
    R_wc = quat_to_matrix(model.q_wc)
    R = np.swapaxes(R_wc, 1, 2) @ P_PHOTO_TO_CAM
    C = -np.einsum("nji,nj->ni", R_wc, model.t_wc)
    check_magnitude(C, COORD_MAX_M, "m", f_img,
                    lambda r, c: (None, f"image {model.names[r]}: TX TY TZ (centre "
                                        f"{'XYZ'[c]})"))
    check_magnitude(xy, IMAGE_COORD_MAX_MM, "mm", f_img,
                    lambda r, c: (None, f"image {model.names[model.obs_image[r]]}: "
                                        f"POINTS2D ({'XY'[c]})"))
    photo_camera = {n: cam_name[str(c)] for n, c in zip(model.names, model.camera_ids.tolist())}
    blk = assemble(name=name, description=f"imported from the COLMAP model {model.path}",
                   cameras=cameras, photo_camera=photo_camera, photo_names=model.names,
                   point_names=p_names, obs=(model.obs_image, pt_obs, xy),
                   exterior=(R, C, np.arange(len(model.names))),
                   strips=strips if strips is not None else (ids.strips if ids and ids.strips
                                                             else None), file=str(f_img))
    known = pt_idx[:len(model.point3d_ids)]
    check_magnitude(model.XYZ, COORD_MAX_M, "m", Path(model.path) / "points3D.txt",
                    lambda r, c: (None, f"point {model.point3d_ids[r]}: {'XYZ'[c]}"))
    warns = () if ids is not None else (no_sidecar(model.path, IDS_FILE, strips is not None,
                                                   sigma_mm),)
    return Imported(blk, tuple(p_names[i] for i in known), model.XYZ, warns,
                    str(Path(model.path)))


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------

def _frame_px(cam, xy_mm, pix):
    """Width and height in whole pixels: the frame format, or (without one) an even size
    that holds every measurement with a pixel to spare."""
    if cam.format_mm is not None:
        wh = np.array(cam.format_mm) / pix
        whole = np.round(wh)
        if np.any(np.abs(wh - whole) > 1e-6):
            log.warning("camera %s: format %s mm is not a whole number of %g um pixels; "
                        "rounded to %d x %d", cam.id, cam.format_mm, pix * 1000, *whole)
        return int(whole[0]), int(whole[1])
    ext = np.max(np.abs(xy_mm), axis=0) / pix if len(xy_mm) else np.ones(2)
    return tuple(int(2 * (math.ceil(v) + 1)) for v in ext)


def export_colmap(oriented: Oriented, out, pixel_size_um: float = DEFAULT_PIXEL_SIZE_UM):
    """Write the oriented block as a COLMAP text model in directory ``out``.

    Cameras are SIMPLE_PINHOLE (f, cx, cy) with the principal point at the frame centre
    plus x0, y0; images are named by their photo id; 3-D points keep a positive-integer
    point id as POINT3D_ID, otherwise they are numbered and the names go to
    :data:`IDS_FILE`, with the strips and the precisions.

    Returns
    -------
    Path of ``out``.
    """
    blk = oriented.block
    pix = pixel_size_um / 1000.0
    root = Path(out)
    src = oriented.source
    rows, ph, pt = oriented.observations()
    order = np.lexsort((rows, ph))
    rows, ph, pt = rows[order], ph[order], pt[order]
    xy = blk.image.xy_mm[rows]

    # every name checked before the first file is written
    names = [token(p, "photo", src) for p in oriented.photo_ids]
    pids = [token(p, "point", src) for p in oriented.point_ids]
    cam_ids = list(dict.fromkeys(blk.photo_camera[p] for p in oriented.photo_ids))
    cam_key = {c: str(k) for k, c in enumerate(cam_ids, 1)}
    photo_cam = np.array([cam_ids.index(blk.photo_camera[p]) for p in oriented.photo_ids],
                         np.int64)
    wh = []
    buf = io.StringIO()
    buf.write("# Camera list with one line of data per camera:\n"
              "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
              f"# Number of cameras: {len(cam_ids)}\n")
    for k, c in enumerate(cam_ids):
        cam = blk.cameras[c]
        w, h = _frame_px(cam, xy[photo_cam[ph] == k], pix)
        wh.append((w, h))
        buf.write(f"{k + 1} SIMPLE_PINHOLE {w} {h} {cam.f_mm / pix!r} "
                  f"{w / 2 + cam.x0_mm / pix!r} {h / 2 - cam.y0_mm / pix!r}\n")
    atomic_write_text(root / "cameras.txt", buf.getvalue())

    as_int = all(_INT.fullmatch(p) for p in pids) and len({int(p) for p in pids}) == len(pids)
    p3d = np.array([int(p) for p in pids] if as_int else range(1, len(pids) + 1), np.int64)

    half = np.array(wh, float)[photo_cam[ph]] / 2.0
    u = half[:, 0] + xy[:, 0] / pix
    v = half[:, 1] - xy[:, 1] / pix
    starts = np.searchsorted(ph, np.arange(len(names) + 1))
    idx2d = np.arange(len(rows)) - starts[ph]
    # the image coordinates go out as measured (the camera's frame), so the camera's
    # mounting rotation joins the photo's: R_camera_to_ground = R_photo_to_ground M
    turn = np.tile(np.eye(3), (len(cam_ids), 1, 1))
    for k, c in enumerate(cam_ids):
        m = blk.cameras[c].mounting_matrix
        if m is not None:
            turn[k, :2, :2] = m
    R_cg = np.einsum("nij,njk->nik", oriented.R_photo_to_ground, turn[photo_cam])
    R_wc = P_PHOTO_TO_CAM @ np.swapaxes(R_cg, 1, 2)
    q = matrix_to_quat(R_wc)
    t = -np.einsum("nij,nj->ni", R_wc, oriented.C_m)
    buf = io.StringIO()
    buf.write("# Image list with two lines of data per image:\n"
              "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
              "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
              f"# Number of images: {len(names)}\n")
    uu, vv, ii = u.tolist(), v.tolist(), p3d[pt].tolist()
    for i, n in enumerate(names):
        buf.write(f"{i + 1} " + " ".join(repr(x) for x in q[i].tolist() + t[i].tolist())
                  + f" {photo_cam[i] + 1} {n}\n")
        buf.write(" ".join(f"{uu[j]!r} {vv[j]!r} {ii[j]}"
                           for j in range(starts[i], starts[i + 1])) + "\n")
    atomic_write_text(root / "images.txt", buf.getvalue())

    # mean reprojection error of every point, pixels (COLMAP's ERROR column)
    f = np.array([blk.cameras[c].f_mm for c in cam_ids])[photo_cam[ph]]
    red = blk.image_xy_reduced(rows)
    xy = project_mm(oriented.R_photo_to_ground[ph], oriented.C_m[ph], oriented.XYZ_m[pt], f)
    err = np.hypot(*(xy - red).T) / pix
    n_obs = np.bincount(pt, minlength=len(pids))
    mean_err = np.bincount(pt, err, minlength=len(pids)) / np.maximum(n_obs, 1)
    by_pt = np.lexsort((ph, pt))
    pstarts = np.searchsorted(pt[by_pt], np.arange(len(pids) + 1))
    img_of, i2d = (ph[by_pt] + 1).tolist(), idx2d[by_pt].tolist()
    buf = io.StringIO()
    buf.write("# 3D point list with one line of data per point:\n"
              "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
              f"# Number of points: {len(pids)}\n")
    for j, (X, Y, Z) in enumerate(oriented.XYZ_m.tolist()):
        if n_obs[j] == 0:
            continue
        track = " ".join(f"{img_of[k]} {i2d[k]}" for k in range(pstarts[j], pstarts[j + 1]))
        buf.write(f"{p3d[j]} {X!r} {Y!r} {Z!r} 128 128 128 {float(mean_err[j])!r} {track}\n")
    atomic_write_text(root / "points3D.txt", buf.getvalue())
    write_ids(root / IDS_FILE, oriented, names, [str(i) for i in p3d.tolist()],
              {c: cam_key[c] for c in cam_ids})
    return root
