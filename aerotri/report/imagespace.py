"""Image residuals where they were measured: every image observation of a bundle with its
photo coordinates, its residual and whether it was rejected (what the image-space plots of
report.html and the GeoPackage's rejected observations are drawn from).

A kept observation's residual is the adjustment's (``AdjustmentResult.residuals``,
measured minus computed, mm).  A rejected one has none there (NaN): it is computed here by
the same collinearity, the adjusted point projected into the adjusted photo (with the
camera's self-calibration as the bundle applies it, when it estimated one), so the report can
show how far off it lies.  :func:`reprojection_mm` is that projection for any rows; on the
kept observations it reproduces the adjustment's residuals (tests/report).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from itertools import repeat

import numpy as np

from aerotri.adjust.calibration import corrections
from aerotri.geometry.collinearity import project_mm


@dataclass(frozen=True, eq=False)
class ImageResiduals:
    """The image observations of a bundle adjustment, one row each.

    Attributes
    ----------
    photo_ids : tuple of str
        Photos of the adjusted network; ``photo`` indexes it.
    photo : ndarray of int, shape (n,)
    point : tuple of str, shape (n,)
    camera : tuple of str, shape (n,)
        Camera id of each row's photo.
    xy_mm : ndarray, shape (n, 2)
        Measured photo coordinates reduced to the principal point, mm.
    v_mm : ndarray, shape (n, 2)
        Residuals measured - computed, mm (rejected rows: recomputed, NaN where the point
        or the photo left the adjustment).
    rejected : ndarray of bool, shape (n,)
    w : ndarray, shape (n,)
        Normalised residual of the kept rows (NaN where not computed); for rejected rows
        the w at rejection.
    format_mm : dict
        Camera id -> (width, height) of the frame, mm (180 x 180 where the camera has none).
    """

    photo_ids: tuple
    photo: np.ndarray
    point: tuple
    camera: tuple
    xy_mm: np.ndarray
    v_mm: np.ndarray
    rejected: np.ndarray
    w: np.ndarray
    format_mm: dict

    def __len__(self):
        return len(self.photo)

    def photo_rms_um(self) -> np.ndarray:
        """RMS of the kept residual vectors per photo (um, NaN without any), shape
        (len(photo_ids),): sqrt(mean(vx^2 + vy^2))."""
        ok = ~self.rejected & np.all(np.isfinite(self.v_mm), axis=1)
        n = np.bincount(self.photo[ok], minlength=len(self.photo_ids))
        s = np.bincount(self.photo[ok], np.sum(self.v_mm[ok] ** 2, axis=1),
                        minlength=len(self.photo_ids))
        with np.errstate(invalid="ignore", divide="ignore"):
            return 1000.0 * np.sqrt(np.where(n > 0, s / np.maximum(n, 1), np.nan))


def _rows_of_pairs(block, photos, points) -> np.ndarray:
    """Row of block.image of each (photo, point) pair, -1 where the block has none."""
    img = block.image
    ph = {p: i for i, p in enumerate(img.photo_ids)}
    pt = {p: i for i, p in enumerate(img.point_ids)}
    n_pt = max(len(img.point_ids), 1)
    key_img = np.asarray(img.photo_idx, np.int64) * n_pt + np.asarray(img.point_idx, np.int64)
    a = np.fromiter(map(ph.get, photos, repeat(-1)), np.int64, len(photos))
    b = np.fromiter(map(pt.get, points, repeat(-1)), np.int64, len(points))
    key = a * n_pt + b
    order = np.argsort(key_img, kind="stable")
    pos = np.searchsorted(key_img[order], key)
    pos = np.minimum(pos, max(len(order) - 1, 0))
    found = (a >= 0) & (b >= 0) & (len(order) > 0)
    if len(order):
        found &= key_img[order][pos] == key
    return np.where(found, order[pos] if len(order) else -1, -1)


def reprojection_mm(result, block, photos, points, xy_mm) -> np.ndarray:
    """Measured minus computed of image observations (photo ids, point ids, reduced
    measured coordinates (n, 2) mm), the computed ones by projecting the adjusted point
    into the adjusted photo (collinearity, ``aerotri.geometry.collinearity.project_mm``);
    with self-calibration, the measurement corrected as the bundle does (principal
    distance f + dc, principal point shifted by dx0, dy0, the displacement of the other
    parameters at the measured point taken off); NaN where the photo or the point is not
    in ``result.network``."""
    net = result.network
    xy = np.asarray(xy_mm, float).reshape(-1, 2)
    out = np.full_like(xy, np.nan)
    pi = {p: i for i, p in enumerate(net.photo_ids)}
    qi = {p: i for i, p in enumerate(net.point_ids)}
    a = np.fromiter(map(pi.get, photos, repeat(-1)), np.int64, len(xy))
    b = np.fromiter(map(qi.get, points, repeat(-1)), np.int64, len(xy))
    ok = (a >= 0) & (b >= 0)
    if not ok.any():
        return out
    f = np.array([block.camera_of(p).f_mm for p in net.photo_ids])[a[ok]]
    measured = xy[ok].copy()
    cam_of_photo = [block.photo_camera.get(p) for p in net.photo_ids]
    cal_rows = []
    for cal in getattr(result, "calibration", ()) or ():
        rows = np.flatnonzero(np.array([c == cal.camera for c in cam_of_photo], bool)[a[ok]])
        if rows.size and len(cal.model):
            # the bundle's correction form (aerotri.adjust.apfactor): principal distance
            # f + dc, the measurement reduced by (dx0, dy0) and corrected by the
            # displacement at it
            get = dict(zip(cal.model.names, np.asarray(cal.value, float)))
            f[rows] += get.get("dc", 0.0)
            measured[rows] -= [get.get("dx0", 0.0), get.get("dy0", 0.0)]
            cal_rows.append((rows, cal.model, get))
    for rows, model, get in cal_rows:
        rest = replace(model, names=tuple(n for n in model.names if n not in _EXACT))
        if len(rest):
            measured[rows] -= corrections([get[n] for n in rest.names], measured[rows], rest)
    computed = project_mm(net.R_photo_to_frame[a[ok]], net.C_m[a[ok]], net.XYZ_m[b[ok]], f)
    out[ok] = measured - computed
    return out


_EXACT = ("dc", "dx0", "dy0")
"""Brown's parameters that enter exactly (principal distance and point), not as a
displacement."""


def image_residuals(run, block) -> ImageResiduals | None:
    """The :class:`ImageResiduals` of a bundle run (None for independent models or a run
    without image residuals)."""
    r = run.result
    v = np.asarray(r.residuals, float)
    if r.method != "bundle" or v.ndim != 2 or v.shape[1] != 2 or not len(v):
        return None
    photos, points = tuple(r.residual_photo), tuple(r.residual_point)
    rows = _rows_of_pairs(block, photos, points)
    have = rows >= 0
    xy = np.full((len(v), 2), np.nan)
    xy[have] = block.image_xy_reduced(rows[have])
    rej_w = {(j.photo, j.point): float(j.w) for j in r.rejected}
    rejected = np.fromiter(map(rej_w.__contains__, zip(photos, points)), bool, len(v))
    rejected |= ~np.all(np.isfinite(v), axis=1)
    v = v.copy()
    w = np.asarray(r.w, float)
    w = w.copy() if len(w) == len(v) else np.full(len(v), np.nan)
    if rejected.any():
        i = np.flatnonzero(rejected & have)
        v[i] = reprojection_mm(r, block, [photos[k] for k in i], [points[k] for k in i], xy[i])
        w[rejected] = [rej_w.get((photos[k], points[k]), np.nan) for k in
                       np.flatnonzero(rejected)]
    index = {p: i for i, p in enumerate(r.network.photo_ids)}
    photo = np.fromiter(map(index.get, photos, repeat(-1)), np.int64, len(v))
    k = np.flatnonzero(have & (photo >= 0))
    cam_of = np.array([block.photo_camera.get(p, "") for p in r.network.photo_ids], object)
    cams = cam_of[photo[k]] if len(cam_of) else np.zeros(0, object)
    fmt = {c: tuple(block.cameras[c].format_mm or (180.0, 180.0)) for c in set(cam_of)
           if c in block.cameras}
    return ImageResiduals(tuple(r.network.photo_ids), photo[k],
                          tuple(np.array(points, object)[k]), tuple(cams), xy[k], v[k],
                          rejected[k], w[k], fmt)


def mean_field(xy_mm, v_mm, format_mm, bins: int = 9, min_count: int = 3):
    """The mean residual vector of the observations in each cell of a ``bins`` x ``bins``
    grid over the frame (the format-wide residual field of one camera).

    Returns
    -------
    centres : ndarray, shape (m, 2)
        Cell centres (mm) of the cells with at least ``min_count`` observations.
    mean_mm : ndarray, shape (m, 2)
        Mean residual vector of each, mm.
    count : ndarray of int, shape (m,)
    """
    xy = np.asarray(xy_mm, float).reshape(-1, 2)
    v = np.asarray(v_mm, float).reshape(-1, 2)
    ok = np.all(np.isfinite(xy), axis=1) & np.all(np.isfinite(v), axis=1)
    xy, v = xy[ok], v[ok]
    w, h = format_mm
    edges_x = np.linspace(-w / 2, w / 2, bins + 1)
    edges_y = np.linspace(-h / 2, h / 2, bins + 1)
    ix = np.clip(np.searchsorted(edges_x, xy[:, 0], side="right") - 1, 0, bins - 1)
    iy = np.clip(np.searchsorted(edges_y, xy[:, 1], side="right") - 1, 0, bins - 1)
    cell = iy * bins + ix
    n = np.bincount(cell, minlength=bins * bins)
    sx = np.bincount(cell, v[:, 0], minlength=bins * bins)
    sy = np.bincount(cell, v[:, 1], minlength=bins * bins)
    sel = np.flatnonzero(n >= min_count)
    cx = 0.5 * (edges_x[:-1] + edges_x[1:])
    cy = 0.5 * (edges_y[:-1] + edges_y[1:])
    centres = np.column_stack([cx[sel % bins], cy[sel // bins]])
    mean = np.column_stack([sx[sel] / n[sel], sy[sel] / n[sel]])
    return centres, mean, n[sel]


GRUBER_CELLS = 3
"""Cells along each side of the frame whose occupation :meth:`PhotoPoints.areas_covered`
counts: the 3 x 3 areas of the standard (von Gruber) positions of a model, the columns
of the left photo, the base and the right photo and the rows above, at and below the
base (the areas an operator fills)."""


@dataclass(frozen=True, eq=False)
class PhotoPoints:
    """Where the points of every photo were measured: the block's observations, one row
    each (any block and method; what the tie-point distribution picture is drawn from).

    Attributes
    ----------
    photo_ids : tuple of str
        Photos of the block's observations; ``photo`` indexes it.
    photo_camera : tuple of str
        Camera id of each photo ("" where the block names none).
    photo : ndarray of int, shape (n,)
    xy_mm : ndarray, shape (n, 2)
        Measured photo coordinates reduced to the principal point, mm.
    rays : ndarray of int, shape (n,)
        Kept observations of the row's point in the whole block (its rays).
    role : ndarray of str, shape (n,)
        ``tie``, or the point's role in ground_points.csv (``control``, ``check``, ...).
    rejected : ndarray of bool, shape (n,)
        Rejected by the adjustment (bundle: the photo and point of a rejection).
    format_mm : dict
        Camera id -> (width, height) of the frame, mm (180 x 180 where the camera has none).
    """

    photo_ids: tuple
    photo_camera: tuple
    photo: np.ndarray
    xy_mm: np.ndarray
    rays: np.ndarray
    role: np.ndarray
    rejected: np.ndarray
    format_mm: dict

    def __len__(self):
        return len(self.photo)

    def points_per_photo(self) -> np.ndarray:
        """Kept observations of each photo, shape (len(photo_ids),)."""
        return np.bincount(self.photo[~self.rejected], minlength=len(self.photo_ids))

    def areas_covered(self, cells: int = GRUBER_CELLS) -> np.ndarray:
        """Cells of a ``cells`` x ``cells`` grid over each photo's frame that hold a kept
        point of two rays or more, shape (len(photo_ids),) (0 .. cells^2)."""
        n = len(self.photo_ids)
        keep = ~self.rejected & (self.rays >= 2) & np.all(np.isfinite(self.xy_mm), axis=1)
        fmt = np.array([self.format_mm.get(c, (180.0, 180.0)) for c in self.photo_camera],
                       float).reshape(-1, 2)
        ph = self.photo[keep]
        if not len(ph):
            return np.zeros(n, int)
        # position in the frame as a share 0..1 of its width and height, then the cell
        u = np.clip((self.xy_mm[keep] / fmt[ph] + 0.5) * cells, 0, cells - 1e-9).astype(int)
        cell = ph * cells * cells + u[:, 1] * cells + u[:, 0]
        occupied = np.unique(cell) // (cells * cells)
        return np.bincount(occupied, minlength=n)


def photo_points(block, rejected_pairs=()) -> PhotoPoints:
    """The :class:`PhotoPoints` of ``block``'s observations; ``rejected_pairs``: (photo id,
    point id) of the observations the adjustment rejected."""
    img = block.image
    n_pt = max(len(img.point_ids), 1)
    key = np.asarray(img.photo_idx, np.int64) * n_pt + np.asarray(img.point_idx, np.int64)
    ph = {p: i for i, p in enumerate(img.photo_ids)}
    pt = {p: i for i, p in enumerate(img.point_ids)}
    rej_key = np.array([ph[a] * n_pt + pt[b] for a, b in rejected_pairs
                        if a in ph and b in pt], np.int64)
    rejected = np.isin(key, rej_key)
    rays = np.bincount(img.point_idx[~rejected], minlength=len(img.point_ids))[img.point_idx]
    roles = np.full(len(img.point_ids), "tie", dtype=object)
    if block.ground is not None:
        where = {p: r for p, r in zip(block.ground.ids, block.ground.roles)}
        roles = np.array([where.get(p, "tie") for p in img.point_ids], dtype=object)
    cams = tuple(block.photo_camera.get(p, "") for p in img.photo_ids)
    fmt = {c: tuple(block.cameras[c].format_mm or (180.0, 180.0)) for c in set(cams)
           if c in block.cameras}
    return PhotoPoints(tuple(img.photo_ids), cams, np.asarray(img.photo_idx, np.int64),
                       block.image_xy_reduced(), rays, roles[img.point_idx], rejected, fmt)
