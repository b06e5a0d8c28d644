"""Bundle Adjustment in the Large (BAL, Agarwal, Snavely et al. 2010) to and from a block.

The file: ``n_cameras n_points n_observations``; one line ``camera point x y`` per
observation; 9 numbers per camera (Rodrigues rotation r, translation t, f, k1, k2); 3 per
point.  Snavely's convention: ``P = R(r) X + t``, ``p = -P / P_z``,
``(x, y) = f (1 + k1 |p|^2 + k2 |p|^4) p``, pixels with the origin at the image centre,
x right, y up.  The camera looks along its -z axis with x right and y up, which is
aerotri's photo frame exactly: ``R(r)`` is the transpose of aerotri's photo-to-ground
``R`` and ``t = -R^T C``.  Observations are in pixels; ``pixel_size_um`` scales them to mm.

Parsing splits the whole text once and converts it with one numpy call, so that a file of a
million observations reads in about a second; only a bad file is scanned line by line, to
name the line and field of the problem.
"""

from __future__ import annotations

import io
import logging
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerotri.errors import BlockFormatError
from aerotri.exchange.common import (
    IDS_FILE,
    Imported,
    Oriented,
    assemble,
    camera,
    check_magnitude,
    no_sidecar,
    read_ids,
    read_text,
    undistort_radial,
    write_ids,
)
from aerotri.geometry.collinearity import project_mm
from aerotri.geometry.rotations import matrix_to_rotvec, rotvec_to_matrix
from aerotri.io.atomic import atomic_write_text
from aerotri.plausibility import COORD_MAX_M, IMAGE_COORD_MAX_MM

log = logging.getLogger(__name__)

DEFAULT_PIXEL_SIZE_UM = 10.0
CAMERA_FIELDS = ("r1", "r2", "r3", "t1", "t2", "t3", "f", "k1", "k2")
OBS_FIELDS = ("camera_index", "point_index", "x", "y")


@dataclass(frozen=True, eq=False, repr=False)
class BALProblem:
    """A BAL problem as arrays.

    Attributes
    ----------
    camera_idx, point_idx : ndarray of int, shape (n,)
    xy_px : ndarray, shape (n, 2)
        Observations, pixels, origin at the image centre, y up.
    cameras : ndarray, shape (n_cameras, 9)
        r (3, rad), t (3), f (px), k1, k2.
    points : ndarray, shape (n_points, 3)
    path : str
    """

    camera_idx: np.ndarray
    point_idx: np.ndarray
    xy_px: np.ndarray
    cameras: np.ndarray
    points: np.ndarray
    path: str = ""

    def __repr__(self):
        return (f"BALProblem({len(self.cameras)} cameras, {len(self.points)} points, "
                f"{len(self.camera_idx)} observations)")


def residuals_px(problem: BALProblem) -> np.ndarray:
    """Projected minus observed, pixels, shape (n, 2), from the file's own parameters."""
    cam = problem.cameras[problem.camera_idx]
    # BAL's camera P = R X + t looks along -z: the collinearity of the photo-to-world
    # rotation R^T and the centre -R^T t, with f = 1 (normalised coordinates)
    R = rotvec_to_matrix(cam[:, :3])
    C = -np.einsum("nji,nj->ni", R, cam[:, 3:6])
    p = project_mm(np.swapaxes(R, 1, 2), C, problem.points[problem.point_idx], 1.0)
    r2 = np.einsum("ij,ij->i", p, p)
    scale = cam[:, 6] * (1 + cam[:, 7] * r2 + cam[:, 8] * r2 * r2)
    return scale[:, None] * p - problem.xy_px


def _locate(text: str, k: int) -> tuple[int, str]:
    """Line number and text of the k-th whitespace-separated token (0-based)."""
    counts = np.cumsum([len(ln.split()) for ln in text.split("\n")])
    line = int(np.searchsorted(counts, k, side="right"))
    return line + 1, text.split("\n")[line] if line < len(counts) else ""


def _field(k: int, n_obs: int, n_cam: int) -> str:
    """Name of the k-th number after the header."""
    if k < 4 * n_obs:
        return f"observation {k // 4}: {OBS_FIELDS[k % 4]}"
    k -= 4 * n_obs
    if k < 9 * n_cam:
        return f"camera {k // 9}: {CAMERA_FIELDS[k % 9]}"
    k -= 9 * n_cam
    return f"point {k // 3}: {'XYZ'[k % 3]}"


MAX_BYTES_PER_NUMBER = 64
"""A BAL file longer than this many bytes per number its header announces (plus 4 KB) is
refused before it is read: a corrupt header or another kind of file."""


def _check_size(path: Path) -> None:
    """The header's counts against the file's size, from the first 4 KB only: a file that
    cannot hold them (at least two bytes a number) or holds far more is refused before the
    whole file is read or anything is allocated."""
    file = str(path)
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise BlockFormatError("not a regular file (a device or a pipe?); give the BAL "
                                   "file", file)
        with open(path, "rb") as fh:
            head = fh.read(4096).split(maxsplit=3)
    except FileNotFoundError:
        raise BlockFormatError("missing BAL file", file) from None
    except OSError as e:
        raise BlockFormatError(f"cannot read: {e}", file) from None
    try:
        n_cam, n_pts, n_obs = (int(v) for v in head[:3])
    except ValueError:
        return  # read_bal names the bad header
    if min(n_cam, n_pts, n_obs) <= 0:
        return  # and the empty or negative counts
    need = 4 * n_obs + 9 * n_cam + 3 * n_pts + 3
    if 2 * need - 1 > st.st_size:
        raise BlockFormatError(f"the header announces {need - 3} numbers after it; a file of "
                               f"{st.st_size} bytes cannot hold them (truncated, or a corrupt "
                               "header)", file, 1, "header", code="import.truncated")
    if st.st_size > MAX_BYTES_PER_NUMBER * need + 4096:
        raise BlockFormatError(f"the file has {st.st_size} bytes, far more than the "
                               f"{need - 3} numbers its header announces need (a corrupt "
                               "header, or not a BAL file)", file, 1, "header",
                               code="import.truncated")


def read_bal(path) -> BALProblem:
    """Read a BAL file.

    Raises
    ------
    BlockFormatError
        Truncated file, a non-number, an index out of range: naming file, line and field.
    """
    path = Path(path)
    file = str(path)
    _check_size(path)
    text = read_text(path, "BAL file")
    tok = text.split()
    if len(tok) < 3:
        raise BlockFormatError("expected the header n_cameras n_points n_observations", file,
                               1, "header")
    try:
        n_cam, n_pts, n_obs = (int(t) for t in tok[:3])
    except ValueError:
        raise BlockFormatError(f"expected three integers, got {' '.join(tok[:3])!r}", file,
                               1, "header") from None
    if min(n_cam, n_pts, n_obs) < 0:
        raise BlockFormatError("negative count in the header", file, 1, "header")
    if min(n_cam, n_pts, n_obs) == 0:
        raise BlockFormatError(f"the header announces {n_cam} cameras, {n_pts} points and "
                               f"{n_obs} observations: nothing to import", file, 1, "header",
                               code="import.empty")
    need = 4 * n_obs + 9 * n_cam + 3 * n_pts
    body = tok[3:]
    if len(body) < need:
        line, _ = _locate(text, len(tok) - 1)
        raise BlockFormatError(f"truncated: the header announces {need} numbers after it, the "
                               f"file has {len(body)}; next expected: "
                               f"{_field(len(body), n_obs, n_cam)}", file, line + 1,
                               _field(len(body), n_obs, n_cam))
    if len(body) > need:
        line, _ = _locate(text, 3 + need)
        raise BlockFormatError(f"{len(body) - need} numbers more than the header announces",
                               file, line, "header")
    try:
        vals = np.array(body, dtype=float)
    except ValueError:
        for k, t in enumerate(body):
            try:
                float(t)
            except ValueError:
                line, _ = _locate(text, 3 + k)
                raise BlockFormatError(f"expected a number, got {t!r}", file, line,
                                       _field(k, n_obs, n_cam)) from None
        raise  # pragma: no cover - a float() that fails in numpy only
    bad = np.flatnonzero(~np.isfinite(vals))
    if len(bad):
        k = int(bad[0])
        raise BlockFormatError(f"expected a finite number, got {body[k]!r}", file,
                               _locate(text, 3 + k)[0], _field(k, n_obs, n_cam))
    obs = vals[:4 * n_obs].reshape(-1, 4)
    for col, n, what in ((0, n_cam, "camera"), (1, n_pts, "point")):
        idx = obs[:, col]
        wrong = np.flatnonzero((idx != np.round(idx)) | (idx < 0) | (idx >= n))
        if len(wrong):
            k = int(wrong[0])
            raise BlockFormatError(f"{what} index {body[4 * k + col]} is not an integer in "
                                   f"0..{n - 1}", file, _locate(text, 3 + 4 * k + col)[0],
                                   _field(4 * k + col, n_obs, n_cam))
    points = vals[4 * n_obs + 9 * n_cam:].reshape(-1, 3)
    check_magnitude(points, COORD_MAX_M, "m", file,
                    lambda r, c: (_locate(text, 3 + 4 * n_obs + 9 * n_cam + 3 * r + c)[0],
                                  f"point {r}: {'XYZ'[c]}"))
    return BALProblem(camera_idx=obs[:, 0].astype(np.int64), point_idx=obs[:, 1].astype(np.int64),
                      xy_px=obs[:, 2:].copy(),
                      cameras=vals[4 * n_obs:4 * n_obs + 9 * n_cam].reshape(-1, 9),
                      points=points, path=file)


def ids_path(bal_file) -> Path:
    """The sidecar of names and strips beside a BAL file: ``<file>.aerotri_ids.csv``."""
    p = Path(bal_file)
    return p.with_name(p.name + "." + IDS_FILE)


def import_bal(path, *, pixel_size_um: float = DEFAULT_PIXEL_SIZE_UM,
               sigma_mm: float = 0.005, strips=None, name: str = "bal") -> Imported:
    """A block from a BAL file.

    Photos are named by the camera index and points by the point index, unless the
    sidecar :func:`ids_path` gives names.  Photos with the same f, k1 and k2 share a camera
    (or as the sidecar says): equal f with other radial terms is another lens.  Radial
    distortion (k1, k2) is removed from the image coordinates.

    Returns
    -------
    Imported
        The block (exterior orientation, no control) and the file's 3-D points.
    """
    prob = read_bal(path)
    ids = read_ids(ids_path(path))
    pix = pixel_size_um / 1000.0
    n_cam = len(prob.cameras)
    photo_names = [ids.photos.get(str(i), str(i)) if ids else str(i) for i in range(n_cam)]
    point_names = [ids.points.get(str(j), str(j)) if ids else str(j)
                   for j in range(len(prob.points))]
    f_px = prob.cameras[:, 6]
    if np.any(f_px <= 0):
        i = int(np.flatnonzero(f_px <= 0)[0])
        raise BlockFormatError(f"camera {i}: f must be > 0, got {f_px[i]!r}", prob.path,
                               field=f"camera {i}: f")
    if ids is not None and all(p in ids.photo_camera for p in photo_names):
        cam_of = [ids.photo_camera[p] for p in photo_names]
    else:
        intr = [tuple(c) for c in prob.cameras[:, 6:9].tolist()]     # f, k1, k2
        groups = {v: k for k, v in enumerate(dict.fromkeys(intr), 1)}
        cam_of = [str(groups[v]) for v in intr]
        if len(groups) == 1:
            cam_of = ["camera"] * n_cam
    cameras = {}
    for i, c in enumerate(cam_of):
        if c in cameras:
            if abs(cameras[c].f_mm - f_px[i] * pix) > 1e-9 * cameras[c].f_mm:
                raise BlockFormatError(f"photo {photo_names[i]}: f differs from the other "
                                       f"photos of camera {c} in the sidecar", prob.path,
                                       field=f"camera {i}: f")
            continue
        sig = ids.camera_sigma_mm.get(c, sigma_mm) if ids else sigma_mm
        cameras[c] = camera(c, f_px[i] * pix, sigma_mm=sig, file=prob.path)

    cam = prob.cameras[prob.camera_idx]
    p_u = undistort_radial(prob.xy_px / cam[:, 6:7], cam[:, 7], cam[:, 8], prob.path)
    xy = p_u * (cam[:, 6:7] * pix)
    R_bal = rotvec_to_matrix(prob.cameras[:, :3])
    R = np.swapaxes(R_bal, 1, 2)
    C = -np.einsum("nji,nj->ni", R_bal, prob.cameras[:, 3:6])
    check_magnitude(C, COORD_MAX_M, "m", prob.path,
                    lambda r, c: (None, f"camera {r}: t1 t2 t3 (centre {'XYZ'[c]})"))
    check_magnitude(xy, IMAGE_COORD_MAX_MM, "mm", prob.path,
                    lambda r, c: (None, f"observation {r}: {'xy'[c]}"))
    blk = assemble(name=name, description=f"imported from the BAL file {prob.path}",
                   cameras=cameras, photo_camera=dict(zip(photo_names, cam_of)),
                   photo_names=photo_names, point_names=point_names,
                   obs=(prob.camera_idx, prob.point_idx, xy), exterior=(R, C, np.arange(n_cam)),
                   strips=strips if strips is not None else (ids.strips if ids and ids.strips
                                                             else None), file=prob.path)
    warns = () if ids is not None else (no_sidecar(prob.path, ids_path(path),
                                                   strips is not None, sigma_mm),)
    return Imported(blk, tuple(point_names), prob.points, warns, prob.path)


def export_bal(oriented: Oriented, out, pixel_size_um: float = DEFAULT_PIXEL_SIZE_UM):
    """Write the oriented block as a BAL file ``out`` (and the sidecar :func:`ids_path`).

    Observations are reduced to the principal point (BAL has none) and scaled to pixels;
    k1 = k2 = 0.  Floats are written with ``repr`` (exact).

    Returns
    -------
    Path of ``out``.
    """
    blk = oriented.block
    pix = pixel_size_um / 1000.0
    rows, ph, pt = oriented.observations()
    order = np.lexsort((ph, pt))  # BAL files list the observations point by point
    rows, ph, pt = rows[order], ph[order], pt[order]
    used_pt = np.unique(pt)
    remap = np.full(len(oriented.point_ids), -1, np.int64)
    remap[used_pt] = np.arange(len(used_pt))
    xy = blk.image_xy_reduced(rows) / pix
    R_bal = np.swapaxes(oriented.R_photo_to_ground, 1, 2)
    t = -np.einsum("nij,nj->ni", R_bal, oriented.C_m)
    r = matrix_to_rotvec(R_bal)
    f = np.array([blk.camera_of(p).f_mm for p in oriented.photo_ids]) / pix
    buf = io.StringIO()
    buf.write(f"{len(oriented.photo_ids)} {len(used_pt)} {len(rows)}\n")
    buf.writelines(f"{a} {b} {x!r} {y!r}\n" for a, b, x, y in
                   zip(ph.tolist(), remap[pt].tolist(), xy[:, 0].tolist(), xy[:, 1].tolist()))
    cams = np.column_stack([r, t, f, np.zeros((len(f), 2))])
    buf.writelines(f"{v!r}\n" for v in cams.ravel().tolist())
    buf.writelines(f"{v!r}\n" for v in oriented.XYZ_m[used_pt].ravel().tolist())
    out = Path(out)
    atomic_write_text(out, buf.getvalue())
    cams_used = dict.fromkeys(blk.photo_camera[p] for p in oriented.photo_ids)
    write_ids(ids_path(out), Oriented(blk, oriented.photo_ids, oriented.R_photo_to_ground,
                                      oriented.C_m, tuple(oriented.point_ids[j] for j in used_pt),
                                      oriented.XYZ_m[used_pt], oriented.source),
              [str(i) for i in range(len(oriented.photo_ids))],
              [str(j) for j in range(len(used_pt))], {c: c for c in cams_used})
    return out
