"""Plausibility checks of a block before any adjustment.

Pure functions on a :class:`~aerotri.block.Block` (no I/O): each check returns
:class:`Finding` objects that name the file, line and field the problem is in and its
likely cause (units mixed up, axes swapped or mirrored, a typo), so that a block with
image coordinates in metres or a control X of 1e30 is refused with that message and not
with "singular normal equations" after the adjustment.  :func:`check_block` runs them all;
the reader (:func:`aerotri.io.read_block`) turns errors into a ``BlockFormatError`` and
warnings into ``Block.warnings``.

Every threshold is a module constant, set with wide margins around metric cameras
(f 50-610 mm, formats 36-240 mm, scans 5-25 um); docs/formats.md lists them with their
messages and what the checks cannot see.
Image coordinates mm, ground coordinates metres.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass

import numpy as np

from aerotri.block import Block
from aerotri.crs import CRSError, resolve_crs
from aerotri.diagnostics import listed

IMAGE_SIGMA_MAX_MM = 1.0
"""An image sigma above this is implausible (micrometres or pixels given as mm)."""
IMAGE_SIGMA_MIN_MM = 1e-5
"""An image sigma below this (10 nm) is implausible (metres given as mm)."""
GROUND_SIGMA_MAX_M = 1e3
"""A ground sigma above this is implausible (mm or cm given as m)."""
COORD_MAX_M = 1e8
"""No terrestrial coordinate (projected, geocentric or local) reaches this, metres."""
IMAGE_COORD_MAX_MM = 1e6
"""No image coordinate reaches this (1 km; a 230 mm frame in micrometres stays below),
mm."""
METRES_RATIO = 0.01
"""All |x|, |y| below this fraction of the half format (or of f): coordinates in metres."""
FAR_OUT_RATIO = 3.0
"""Median |x|, |y| above this many half formats: micrometres or pixels."""
MICROMETRE_RATIO = 200.0
"""Above this many half formats the unit is more likely micrometres than pixels."""
FRAME_TOLERANCE = 0.1
"""A point may lie this fraction of the half format outside the frame (fiducial area)."""
FRAME_SYSTEMATIC = 0.2
"""More than this fraction of a camera's points outside the frame: the format or the
coordinate system is wrong, not single measurements."""
NO_FORMAT_FAR_RATIO = 10.0
"""Without a format: |x| or |y| above this many f lies outside any camera's field."""
F_MIN_MM = 1.0
"""No camera of aerial triangulation has a shorter f, mm."""
F_FORMAT_MIN, F_FORMAT_MAX = 0.05, 20.0
"""Plausible range of f over the larger format side (fisheye ~0.2, 610 mm on 230 mm ~2.7)."""
SWAP_RATIO = 2.0
"""A model's median y-parallax this many times its median x-parallax: x and y swapped."""
SWAP_COHERENCE = 0.9
"""...and the y-parallax has one sign on this fraction of its common points (a base does;
noise does not)."""
MIN_COMMON = 5
"""Common points a model needs to vote in the swap check."""
FIT_GOOD, FIT_BAD = 0.05, 0.25
"""Handedness check: a 2-D similarity explaining all but FIT_GOOD of the variance of the
ground configuration fits; one leaving more than FIT_BAD unexplained does not."""
FAR_DIAMETERS = 3.0
"""A ground point this many block diameters outside the other ground points (or the
projection centres) lies far outside the block."""
FAR_Z_DIAMETERS = 2.0
"""A height this many block diameters from the median height is implausible (no terrain
rises by its block's diameter)."""
MIN_FAR_POINTS = 4
"""Ground points (or centres) needed to estimate the block's footprint."""
MAX_LISTED = 10
"""Single measurements reported per check (the first ones by line)."""


class Severity(enum.Enum):
    """ERROR stops reading; WARNING goes into ``Block.warnings``."""

    ERROR = "error"
    WARNING = "warning"


class Check(enum.Enum):
    """Which plausibility check a finding comes from."""

    SIGMA = "sigma"
    HUGE_COORDINATE = "huge coordinate"
    IMAGE_UNITS = "image units"
    OUTSIDE_FRAME = "outside frame"
    FOCAL_UNITS = "focal length units"
    XY_SWAPPED = "x/y swapped"
    MIRRORED_GROUND = "mirrored ground frame"
    FAR_GROUND_POINT = "far ground point"

    @property
    def code(self) -> str:
        """The code of a warning of this check (``plausibility.mirrored_ground_frame``)."""
        return "plausibility." + self.name.lower()


@dataclass(frozen=True)
class Finding:
    """One implausible value.

    Attributes
    ----------
    check : Check
    severity : Severity
    message : str
        What is implausible, with the values.
    cause : str
        The likely cause and what to do.
    file : str
        File name inside the block directory (``block.toml``, ``image_points.csv``, ...).
    line : int or None
        1-based line in that file (CSV header = line 1); None for block.toml keys (the
        reader looks their line up) or for findings about many lines.
    field : str or None
        Column, or dotted block.toml key (``camera.f``, ``cameras.<id>.sigma``).
    photos, points : tuple of str
        The photos and points the finding names.
    """

    check: Check
    severity: Severity
    message: str
    cause: str
    file: str
    line: int | None = None
    field: str | None = None
    photos: tuple[str, ...] = ()
    points: tuple[str, ...] = ()

    def __str__(self):
        return f"{self.message} (likely cause: {self.cause})"


def check_block(block: Block) -> tuple[Finding, ...]:
    """Run every plausibility check on a block.

    Returns
    -------
    tuple of Finding
        Errors and warnings, in the order of the checks.
    """
    out: list[Finding] = []
    for check in (check_sigmas, check_huge_coordinates, check_image_units, check_focal_length,
                  check_xy_swapped, check_mirrored_ground, check_far_ground_points):
        out += check(block)
        if check is check_huge_coordinates and any(f.severity is Severity.ERROR for f in out):
            break         # the geometric checks would only compute on the absurd values
    if any(f.check is Check.XY_SWAPPED for f in out):
        # swapping image x and y is itself a reflection: the ground looks mirrored through it
        out = [f for f in out if f.check is not Check.MIRRORED_GROUND]
    return tuple(out)


# --------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=32)
def _plan_kind(crs: str | None):
    """("metric", metres per unit) or ("degrees", None) for a ``[ground] crs`` string;
    None when the CRS cannot be resolved (the reader reports that)."""
    if crs is None:
        return ("metric", 1.0)
    try:
        c = resolve_crs(crs)
    except CRSError:
        return None
    if c is None:
        return ("metric", 1.0)
    axis = c.axis_info[0]
    if not c.is_projected and axis.unit_name == "degree":
        return ("degrees", None)
    return ("metric", float(axis.unit_conversion_factor))


def _plan_m(block: Block, xy):
    """Plan coordinates in about metres (shape (n, 2)), so that distances compare with
    heights: geographic longitude and latitude become local east and north metres about
    their median (sphere of the mean earth radius); None for an unusable CRS."""
    kind = _plan_kind(block.crs)
    if kind is None:
        return None
    if kind[0] == "metric":
        return np.asarray(xy, float) * kind[1]
    xy = np.asarray(xy, float)
    ok = np.all(np.isfinite(xy), axis=1)
    if not ok.any():
        return xy
    lon0, lat0 = np.median(xy[ok], axis=0)
    m_per_deg = math.pi / 180 * 6_371_000.0
    return np.column_stack([(xy[:, 0] - lon0) * m_per_deg * math.cos(math.radians(lat0)),
                            (xy[:, 1] - lat0) * m_per_deg])


def _camera_key(block: Block, cid: str) -> str:
    """The block.toml key of a camera's table."""
    return "camera" if cid == "camera" and len(block.cameras) == 1 else f"cameras.{cid}"


def _rows_of_camera(block: Block) -> dict[str, np.ndarray]:
    """Observation rows of each camera's photos."""
    obs = block.image
    cam_of_photo = np.array([block.photo_camera.get(p, "") for p in obs.photo_ids], dtype=object)
    cams = cam_of_photo[obs.photo_idx] if len(obs) else np.zeros(0, object)
    return {cid: np.flatnonzero(cams == cid) for cid in block.cameras}


def _of_camera(block: Block, cid: str) -> str:
    return "" if len(block.cameras) == 1 else f" of camera {cid}"


def _lines(arr, rows) -> str:
    ls = sorted(int(v) for v in np.asarray(arr)[rows][:MAX_LISTED])
    more = f" and {len(rows) - MAX_LISTED} more" if len(rows) > MAX_LISTED else ""
    return ", ".join(map(str, ls)) + more


def check_sigmas(block: Block) -> list[Finding]:
    """Image sigma outside [IMAGE_SIGMA_MIN_MM, IMAGE_SIGMA_MAX_MM]; ground sigma (the
    ``[ground]`` defaults and per-point columns) above GROUND_SIGMA_MAX_M."""
    out = []
    for cid, cam in block.cameras.items():
        key = f"{_camera_key(block, cid)}.sigma"
        if cam.sigma_mm > IMAGE_SIGMA_MAX_MM:
            out.append(Finding(Check.SIGMA, Severity.ERROR,
                               f"image sigma {cam.sigma_mm:g} mm is implausibly large "
                               f"(> {IMAGE_SIGMA_MAX_MM:g} mm)",
                               "given in micrometres or pixels; give mm (5 um = 0.005)",
                               "block.toml", None, key))
        elif cam.sigma_mm < IMAGE_SIGMA_MIN_MM:
            out.append(Finding(Check.SIGMA, Severity.ERROR,
                               f"image sigma {cam.sigma_mm:g} mm is implausibly small "
                               f"(< {IMAGE_SIGMA_MIN_MM:g} mm)",
                               "given in metres; give mm (5 um = 0.005)",
                               "block.toml", None, key))
    for key, v in (("ground.sigma_xy", block.sigma_xy_m), ("ground.sigma_z", block.sigma_z_m)):
        if v > GROUND_SIGMA_MAX_M:
            out.append(Finding(Check.SIGMA, Severity.ERROR,
                               f"ground sigma {v:g} m is implausibly large "
                               f"(> {GROUND_SIGMA_MAX_M:g} m)",
                               "given in mm or cm; give metres", "block.toml", None, key))
    g = block.ground
    if g is not None and len(g):
        used = g.used_mask()
        big = used & (g.sigma_m > GROUND_SIGMA_MAX_M)
        for i, k in zip(*np.nonzero(big)):
            if len(out) > MAX_LISTED:
                break
            out.append(Finding(Check.SIGMA, Severity.ERROR,
                               f"sigma of point {g.ids[i]} is {g.sigma_m[i, k]:g} m, "
                               f"implausibly large (> {GROUND_SIGMA_MAX_M:g} m)",
                               "given in mm or cm; give metres", "ground_points.csv",
                               int(g.line[i]), f"sigma_{'xyz'[k]}"))
    return out


def check_huge_coordinates(block: Block) -> list[Finding]:
    """Finite but astronomically large coordinates (|X| > COORD_MAX_M in ground_points.csv
    or exterior.csv, |x| > IMAGE_COORD_MAX_MM in image_points.csv): one finding per line."""
    out = []
    cause = "a typo or a corrupt file"
    g = block.ground
    if g is not None and len(g):
        big = np.abs(np.nan_to_num(g.XYZ_m)) > COORD_MAX_M
        for i, k in list(zip(*np.nonzero(big)))[:MAX_LISTED]:
            out.append(Finding(Check.HUGE_COORDINATE, Severity.ERROR,
                               f"point {g.ids[i]}: {'XYZ'[k]} = {g.XYZ_m[i, k]:g} m is no "
                               f"ground coordinate (|value| > {COORD_MAX_M:g} m)", cause,
                               "ground_points.csv", int(g.line[i]), "XYZ"[k]))
    e = block.exterior
    if e is not None and len(e.photo_ids):
        big = np.abs(e.XYZ_m) > COORD_MAX_M
        for i, k in list(zip(*np.nonzero(big)))[:MAX_LISTED]:
            out.append(Finding(Check.HUGE_COORDINATE, Severity.ERROR,
                               f"photo {e.photo_ids[i]}: {'XYZ'[k]} = {e.XYZ_m[i, k]:g} m is "
                               f"no ground coordinate (|value| > {COORD_MAX_M:g} m)", cause,
                               "exterior.csv", int(e.line[i]), "XYZ"[k]))
    obs = block.image
    big = np.abs(obs.xy_mm) > IMAGE_COORD_MAX_MM
    for r, k in list(zip(*np.nonzero(big)))[:MAX_LISTED]:
        out.append(Finding(Check.HUGE_COORDINATE, Severity.ERROR,
                           f"point {obs.point_ids[obs.point_idx[r]]} on photo "
                           f"{obs.photo_ids[obs.photo_idx[r]]}: {'xy'[k]} = "
                           f"{obs.xy_mm[r, k]:g} mm is no image coordinate "
                           f"(|value| > {IMAGE_COORD_MAX_MM:g} mm)", cause,
                           "image_points.csv", int(obs.line[r]), "xy"[k]))
    return out


def check_image_units(block: Block) -> list[Finding]:
    """Image coordinates against the camera format (or, without a format, against f).

    Per camera, with the coordinates reduced to the principal point:

    * all |x|, |y| below METRES_RATIO of the half format (of f): metres;
    * median |x|, |y| above FAR_OUT_RATIO half formats (NO_FORMAT_FAR_RATIO f):
      micrometres or pixels;
    * points more than FRAME_TOLERANCE of the half format outside the frame: one error per
      line, or one error for the camera when more than FRAME_SYSTEMATIC of its points are
      (format wrong, or the origin not at the principal point).
    """
    out = []
    obs = block.image
    if not len(obs):
        return out
    xy = block.image_xy_reduced()
    sane = np.all(np.abs(obs.xy_mm) <= IMAGE_COORD_MAX_MM, axis=1)  # else a huge-coordinate
    for cid, rows in _rows_of_camera(block).items():
        rows = rows[sane[rows]]
        if not len(rows):
            continue
        cam = block.cameras[cid]
        first = int(obs.line[rows].min())
        if cam.format_mm is not None:
            half = np.array(cam.format_mm) / 2
            ref = f"the {cam.format_mm[0]:g} x {cam.format_mm[1]:g} mm format"
        else:
            half = np.array([cam.f_mm, cam.f_mm])
            ref = f"f = {cam.f_mm:g} mm"
        r = np.max(np.abs(xy[rows]) / half, axis=1)
        largest = float(np.max(np.abs(xy[rows])))
        if r.max() < METRES_RATIO:
            if cam.format_mm is None and cam.f_mm > 2000:
                continue  # f in micrometres; check_focal_length names it
            out.append(Finding(Check.IMAGE_UNITS, Severity.ERROR,
                               f"image coordinates{_of_camera(block, cid)} look like metres: the "
                               f"largest |x|, |y| is {largest:.4g} with {ref}",
                               "coordinates in metres; give mm (x 1000)",
                               "image_points.csv", first, "x"))
            continue
        far_ratio = FAR_OUT_RATIO if cam.format_mm is not None else NO_FORMAT_FAR_RATIO
        med = float(np.median(r))
        if med > far_ratio:
            if cam.format_mm is None and cam.f_mm < 2:
                continue  # f in metres; check_focal_length names it
            unit = ("micrometres (/ 1000)" if med > MICROMETRE_RATIO
                    else "pixels (x the scan pixel size in mm) or another unit")
            out.append(Finding(Check.IMAGE_UNITS, Severity.ERROR,
                               f"image coordinates{_of_camera(block, cid)} lie far outside {ref}: "
                               f"median |x|, |y| {float(np.median(np.abs(xy[rows]))):.4g}",
                               f"coordinates in {unit}; give mm in the principal-point "
                               f"system", "image_points.csv", first, "x"))
            continue
        if cam.format_mm is not None:
            outside = rows[r > 1.0 + FRAME_TOLERANCE]
            cause = f"a wrong measurement, or {_camera_key(block, cid)}.format too small"
        else:
            outside = rows[r > NO_FORMAT_FAR_RATIO]
            cause = "a wrong measurement (a typo?)"
        if not len(outside):
            continue
        if len(outside) > FRAME_SYSTEMATIC * len(rows):
            positive = np.all(xy[rows] >= 0, axis=0).all()
            why = ("coordinates from a frame corner (all positive): reduce them to the "
                   "principal point" if positive else
                   f"{_camera_key(block, cid)}.format too small, or the coordinates are not "
                   f"in the principal-point system")
            out.append(Finding(Check.OUTSIDE_FRAME, Severity.ERROR,
                               f"{len(outside)} of {len(rows)} image points"
                               f"{_of_camera(block, cid)} lie outside {ref} "
                               f"(lines {_lines(obs.line, outside)})",
                               why, "image_points.csv", int(obs.line[outside].min()), "x"))
            continue
        for row in outside[np.argsort(obs.line[outside])][:MAX_LISTED]:
            k = int(np.argmax(np.abs(xy[row]) / half))
            out.append(Finding(Check.OUTSIDE_FRAME, Severity.ERROR,
                               f"point {obs.point_ids[obs.point_idx[row]]} on photo "
                               f"{obs.photo_ids[obs.photo_idx[row]]} at ({xy[row, 0]:.4g}, "
                               f"{xy[row, 1]:.4g}) mm lies outside {ref}",
                               cause, "image_points.csv", int(obs.line[row]), "xy"[k]))
    return out


def check_focal_length(block: Block) -> list[Finding]:
    """f against the frame: f over the larger format side outside
    [F_FORMAT_MIN, F_FORMAT_MAX]; without a format, f against the extent of the camera's
    image coordinates (below 2 mm with coordinates of tens of mm: metres; above 2000 mm
    with coordinates below METRES_RATIO f: micrometres); f below F_MIN_MM whatever the
    frame (f, format and coordinates all in metres)."""
    out = []
    obs = block.image
    xy = block.image_xy_reduced() if len(obs) else np.zeros((0, 2))
    for cid, rows in _rows_of_camera(block).items():
        cam = block.cameras[cid]
        key = f"{_camera_key(block, cid)}.f"
        if cam.format_mm is not None:
            size = max(cam.format_mm)
            ref = f"a {cam.format_mm[0]:g} x {cam.format_mm[1]:g} mm format"
        elif len(rows):
            size = 2 * float(np.max(np.abs(xy[rows])))
            ref = f"image coordinates up to {size / 2:.4g} mm"
            if not (cam.f_mm < 2 or cam.f_mm > 2000):
                continue  # the coordinates are judged against f (check_image_units)
        else:
            continue
        ratio = cam.f_mm / size
        if ratio < F_FORMAT_MIN:
            if F_FORMAT_MIN <= ratio * 1000 <= F_FORMAT_MAX:
                what, cause = "looks like metres", f"f in metres; give mm ({cam.f_mm * 1e3:g})"
            else:
                what, cause = "is implausibly short", "f in the wrong unit; give mm"
            out.append(Finding(Check.FOCAL_UNITS, Severity.ERROR,
                               f"f = {cam.f_mm:g} {what} for {ref}", cause,
                               "block.toml", None, key))
        elif ratio > F_FORMAT_MAX:
            if F_FORMAT_MIN <= ratio / 1000 <= F_FORMAT_MAX:
                what, cause = ("looks like micrometres",
                               f"f in micrometres; give mm ({cam.f_mm / 1e3:g})")
            else:
                what, cause = "is implausibly long", "f in the wrong unit; give mm"
            out.append(Finding(Check.FOCAL_UNITS, Severity.ERROR,
                               f"f = {cam.f_mm:g} {what} for {ref}", cause,
                               "block.toml", None, key))
        elif cam.f_mm < F_MIN_MM:  # f and the frame agree, both in metres
            out.append(Finding(Check.FOCAL_UNITS, Severity.ERROR,
                               f"f = {cam.f_mm:g} looks like metres (no camera has f below "
                               f"{F_MIN_MM:g} mm), and so does {ref}",
                               "f, format and image coordinates in metres; give mm (x 1000)",
                               "block.toml", None, key))
    return out


def model_parallax(block: Block):
    """Median x- and y-parallax of every model of the block, vectorised over all models.

    For the common points of a model, ``x_left - x_right`` (the x-parallax) has the sign of
    the base in the image and is large when image x runs along the flight;
    ``y_left - y_right`` is then small.

    Returns
    -------
    px_mm, py_mm : ndarray, shape (n_models,)
        Median parallaxes (NaN for a model with fewer than MIN_COMMON common points),
        models in ``block.models`` order.
    n_common : ndarray of int, shape (n_models,)
    coherence : ndarray, shape (n_models, 2)
        Fraction of the common points whose x- (column 0) and y-parallax (column 1) has the
        sign of the median: near 1 for the parallax along the base, near 0.5 for noise.
    """
    obs = block.image
    models = block.models
    n_m = len(models)
    px = np.full(n_m, np.nan)
    py = np.full(n_m, np.nan)
    n_common = np.zeros(n_m, np.int64)
    if not n_m or not len(obs):
        return px, py, n_common, np.zeros((n_m, 2))
    pos = {p: i for i, p in enumerate(obs.photo_ids)}
    left = np.array([pos.get(m.left, -1) for m in models])
    right = np.array([pos.get(m.right, -1) for m in models])
    n_pts = len(obs.point_ids)
    key = obs.photo_idx * n_pts + obs.point_idx
    order = np.argsort(key, kind="stable")
    skey = key[order]
    # rows of every model's left photo: one sort by photo, then the slices concatenated
    by_photo = np.argsort(obs.photo_idx, kind="stable")
    starts = np.searchsorted(obs.photo_idx[by_photo], np.arange(len(obs.photo_ids) + 1))
    ok = (left >= 0) & (right >= 0)
    counts = np.where(ok, starts[np.maximum(left, 0) + 1] - starts[np.maximum(left, 0)], 0)
    model_of = np.repeat(np.arange(n_m), counts)
    offs = np.cumsum(counts) - counts
    within = np.arange(counts.sum()) - np.repeat(offs, counts)
    rows_l = by_photo[starts[np.maximum(left, 0)][model_of] + within]
    want = right[model_of] * n_pts + obs.point_idx[rows_l]
    j = np.minimum(np.searchsorted(skey, want), len(skey) - 1)
    hit = skey[j] == want
    rows_l, rows_r, model_of = rows_l[hit], order[j[hit]], model_of[hit]
    xy = block.image_xy_reduced()
    d = xy[rows_l] - xy[rows_r]
    n_common = np.bincount(model_of, minlength=n_m)
    coherent = np.zeros((n_m, 2))
    for k, out in ((0, px), (1, py)):
        srt = np.lexsort((d[:, k], model_of))
        vals = d[srt, k]
        beg = np.searchsorted(model_of[srt], np.arange(n_m))
        has = n_common >= MIN_COMMON
        lo = beg + (n_common - 1) // 2
        hi = beg + n_common // 2
        out[has] = 0.5 * (vals[lo[has]] + vals[hi[has]])
        agree = np.sign(d[:, k]) == np.sign(out[model_of])
        coherent[:, k] = np.bincount(model_of, agree, n_m) / np.maximum(n_common, 1)
    return px, py, n_common, coherent


def check_xy_swapped(block: Block) -> list[Finding]:
    """x and y swapped: in most models of a strip (those with MIN_COMMON common points) the
    median y-parallax exceeds SWAP_RATIO times the median x-parallax and has one sign on
    SWAP_COHERENCE of the points, i.e. the overlap of successive photos runs along image y,
    not along the flight (image x)."""
    px, py, _, coherence = model_parallax(block)
    out = []
    k = 0
    for s in block.strips:
        n = max(len(s.photos) - 1, 0)
        sx, sy, coh = px[k:k + n], py[k:k + n], coherence[k:k + n, 1]
        k += n
        vote = np.isfinite(sx) & np.isfinite(sy)
        swapped = vote & (np.abs(sy) > SWAP_RATIO * np.abs(sx)) & (coh >= SWAP_COHERENCE)
        if vote.any() and swapped.sum() > 0.5 * vote.sum():
            out.append(Finding(Check.XY_SWAPPED, Severity.ERROR,
                               f"strip {s.id}: the overlap of successive photos runs along "
                               f"image y (median parallax y_left - y_right "
                               f"{float(np.median(sy[swapped])):.4g} mm, x_left - x_right "
                               f"{float(np.median(sx[swapped])):.4g} mm in {swapped.sum()} "
                               f"of {vote.sum()} models)",
                               "x and y swapped (image x must run along the flight), or the "
                               "camera turned in its mount: give its turn as "
                               "mounting_kappa_deg (90 or 270) in block.toml",
                               "image_points.csv", None, "x"))
    return out


def _handedness(group, z, w):
    """Proper against reflected 2-D similarity of image points ``z`` to ground points
    ``w`` (complex), per group, vectorised.

    Returns
    -------
    e_proper, e_reflected : ndarray, shape (n_groups,)
        Fraction of the variance of ``w`` about its mean that ``w = a z + b`` (a rotation
        and scale) or ``w = a conj(z) + b`` (a reflection) leaves unexplained; NaN for a
        group with fewer than 3 points or no spread.
    """
    n_g = int(group.max()) + 1 if len(group) else 0
    cnt = np.bincount(group, minlength=n_g).astype(float)

    def gsum(v):
        return (np.bincount(group, v.real, n_g) + 1j * np.bincount(group, v.imag, n_g))

    with np.errstate(invalid="ignore", divide="ignore"):
        zc = z - (gsum(z) / cnt)[group]
        wc = w - (gsum(w) / cnt)[group]
        szz = np.bincount(group, np.abs(zc) ** 2, n_g)
        sww = np.bincount(group, np.abs(wc) ** 2, n_g)
        p = gsum(np.conj(zc) * wc)
        q = gsum(zc * wc)
        e_p = (sww - np.abs(p) ** 2 / szz) / sww
        e_r = (sww - np.abs(q) ** 2 / szz) / sww
    bad = (cnt < 3) | ~(szz > 0) | ~(sww > 0)
    e_p[bad] = np.nan
    e_r[bad] = np.nan
    return e_p, e_r


def _votes(e_p, e_r):
    """Groups whose configuration clearly fits a reflection / clearly a rotation."""
    mirrored = (e_r < FIT_GOOD) & (e_p > FIT_BAD)
    proper = (e_p < FIT_GOOD) & (e_r > FIT_BAD)
    return mirrored, proper


def check_mirrored_ground(block: Block) -> list[Finding]:
    """A left-handed (mirrored) ground frame: ground X and Y swapped, or one axis reversed.

    Near-vertical photos map the ground to the image by about a rotation and a scale
    (relief and tilt add a few per cent); a mirrored frame needs a reflection instead.
    Two configurations are compared with both on every photo that has them:

    * the ground points with known X, Y (control, horizontal, check) measured on the photo,
      at least 3 and not collinear;
    * with exterior.csv: the photo's projection centre (at the principal point) and those
      of its overlapping photos, placed in the photo by a similarity through their common
      points -- needs neighbours in another strip (a single strip is a line: undecidable).

    An error when more photos fit a reflection than a rotation; a warning naming the photos
    when a few do (a photo scanned mirror-inverted, or wrong control).
    """
    out = []
    obs = block.image
    g = block.ground
    if g is not None and len(g) and len(obs):
        row_of_point = np.full(len(obs.point_ids), -1)
        xy_known = np.all(np.abs(g.XYZ_m[:, :2]) <= COORD_MAX_M, axis=1)  # NaN: False
        for i, p in enumerate(g.ids):
            j = obs._point_pos.get(p)
            if j is not None and xy_known[i]:
                row_of_point[j] = i
        gr = row_of_point[obs.point_idx]
        sel = np.flatnonzero(gr >= 0)
        if len(sel):
            xy = block.image_xy_reduced(sel)
            z = xy[:, 0] + 1j * xy[:, 1]
            plan = _plan_m(block, g.XYZ_m[:, :2])
            if plan is None:
                return out
            w = plan[gr[sel], 0] + 1j * plan[gr[sel], 1]
            e_p, e_r = _handedness(obs.photo_idx[sel], z, w)
            out += _mirror_findings(block, e_p, e_r, "ground_points.csv",
                                    "the ground points with known X, Y")
    e = block.exterior
    if e is not None and len(obs) and _plan_kind(block.crs) is not None:
        groups, zs, ws = _exterior_configurations(block)
        if len(groups):
            e_p, e_r = _handedness(groups, zs, ws)
            out += _mirror_findings(block, e_p, e_r, "exterior.csv",
                                    "the projection centres of the photo and its overlapping "
                                    "neighbours")
    return out


def _mirror_findings(block, e_p, e_r, file, what):
    mirrored, proper = _votes(e_p, e_r)
    n_m, n_p = int(mirrored.sum()), int(proper.sum())
    if not n_m:
        return []
    photos = [block.image.photo_ids[i] for i in np.flatnonzero(mirrored)]
    names = listed(photos, MAX_LISTED)
    if n_m > n_p:
        return [Finding(Check.MIRRORED_GROUND, Severity.ERROR,
                        f"the ground frame looks mirrored: on {n_m} of {n_m + n_p} photos "
                        f"that decide ({names}), {what} match the image only through a "
                        f"reflection", "X and Y swapped, or one axis reversed (a southing "
                        "or westing); the ground frame must be right-handed (east, north, up)",
                        file, None, "X")]
    return [Finding(Check.MIRRORED_GROUND, Severity.WARNING,
                    f"on {n_m} of {n_m + n_p} photos that decide ({names}), {what} match "
                    f"the image only through a reflection",
                    "those photos' image coordinates mirrored (a scan from the wrong side), "
                    "or wrong ground coordinates", file, None, "X", photos=tuple(photos))]


def _exterior_configurations(block: Block):
    """Per photo: image positions (complex, mm) and ground X + iY (m) of its own projection
    centre (at the principal point) and of every photo sharing at least MIN_COMMON points
    with it (its principal point carried into the photo by a 2-D similarity through the
    common points).  Pairs are found from one sort of the observations."""
    obs = block.image
    e = block.exterior
    n_ph = len(obs.photo_ids)
    c = np.full(n_ph, np.nan + 1j * np.nan)
    plan = _plan_m(block, e.XYZ_m[:, :2])
    sane = np.all(np.abs(e.XYZ_m[:, :2]) <= COORD_MAX_M, axis=1)  # else a huge-coordinate
    for k, p in enumerate(obs.photo_ids):
        i = e.get(p)
        if i is not None and sane[i]:
            c[k] = plan[i, 0] + 1j * plan[i, 1]
    # every pair of observations of one point on two photos with a centre
    have = np.isfinite(c[obs.photo_idx])
    rows = np.flatnonzero(have)
    rows = rows[np.lexsort((obs.photo_idx[rows], obs.point_idx[rows]))]
    pt = obs.point_idx[rows]
    starts = np.flatnonzero(np.r_[True, pt[1:] != pt[:-1]])
    lens = np.diff(np.r_[starts, len(rows)])
    longest = int(lens.max()) if len(lens) else 0
    a_list, b_list = [], []
    for k in range(1, longest):          # pair the j-th and (j+k)-th observation of a point
        for j in range(longest - k):
            m = lens > j + k
            a_list.append(rows[starts[m] + j])
            b_list.append(rows[starts[m] + j + k])
    if not a_list:
        return np.zeros(0, np.int64), np.zeros(0, complex), np.zeros(0, complex)
    ra, rb = np.concatenate(a_list), np.concatenate(b_list)
    xy = block.image_xy_reduced()
    # both directions: photo a sees photo b's principal point and vice versa
    src = np.r_[ra, rb]
    dst = np.r_[rb, ra]
    pair = obs.photo_idx[src] * n_ph + obs.photo_idx[dst]
    uniq, inv, cnt = np.unique(pair, return_inverse=True, return_counts=True)
    zi = xy[src, 0] + 1j * xy[src, 1]      # in the photo that gets the point
    zj = xy[dst, 0] + 1j * xy[dst, 1]      # in the neighbour

    # similarity zi = a zj + b per pair; the neighbour's principal point (zj = 0) is at b
    def psum(v):
        return np.bincount(inv, v.real, len(uniq)) + 1j * np.bincount(inv, v.imag, len(uniq))

    mi, mj = psum(zi) / cnt, psum(zj) / cnt
    dzj = zj - mj[inv]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = psum(np.conj(dzj) * (zi - mi[inv])) / np.bincount(inv, np.abs(dzj) ** 2, len(uniq))
    b = mi - a * mj
    keep = (cnt >= MIN_COMMON) & np.isfinite(b)
    gi, gj = uniq[keep] // n_ph, uniq[keep] % n_ph
    groups = np.r_[gi, np.flatnonzero(np.isfinite(c))]
    zs = np.r_[b[keep], np.zeros(int(np.isfinite(c).sum()), complex)]
    ws = np.r_[c[gj], c[np.isfinite(c)]]
    return groups, zs, ws


def _bbox_without_each(P):
    """Bounding box of all rows of ``P`` (shape (n, 2)) but row i, for every i, from one
    sort per axis.  Returns lo, hi of shape (n, 2); needs n >= 2."""
    n = len(P)
    lo, hi = np.empty((n, 2)), np.empty((n, 2))
    for k in range(2):
        order = np.argsort(P[:, k], kind="stable")
        s = P[order, k]
        lo[:, k], hi[:, k] = s[0], s[-1]
        lo[order[0], k], hi[order[-1], k] = s[1], s[-2]
    return lo, hi


def _outside(P, lo, hi):
    """Distance of every row of ``P`` from the box [lo, hi] (0 inside), shape (n,)."""
    return np.hypot(*np.maximum(np.maximum(lo - P, P - hi), 0.0).T)


def _footprint_radius_m(block: Block):
    """Ground radius of one photo, metres: height of the projection centres above the
    ground points (medians) times the largest |x|, |y| over f; None without exterior.csv
    in a metric frame, heights or a positive flying height."""
    e, g = block.exterior, block.ground
    if e is None or _plan_kind(block.crs)[0] != "metric" or not len(block.image):
        return None
    ze = e.XYZ_m[np.abs(e.XYZ_m[:, 2]) <= COORD_MAX_M, 2]
    zg = g.XYZ_m[np.abs(g.XYZ_m[:, 2]) <= COORD_MAX_M, 2]
    if len(ze) < 2 or not len(zg):
        return None
    h = float(np.median(ze) - np.median(zg))
    f = min(cam.f_mm for cam in block.cameras.values())
    xy = np.abs(block.image.xy_mm)
    extent = float(np.max(xy[np.all(xy <= IMAGE_COORD_MAX_MM, axis=1)], initial=0.0))
    return h * extent / f if h > 0 and extent > 0 else None


def check_far_ground_points(block: Block) -> list[Finding]:
    """Ground points far outside the block.

    A point (of known X, Y) lies farther than FAR_DIAMETERS block diameters from the
    bounding box of the other ground points (the block's diameter: that box's diagonal), or
    with exterior.csv from the box of the projection centres grown by a photo's ground
    radius (:func:`_footprint_radius_m`); or its height lies farther
    than FAR_Z_DIAMETERS diameters from the median height.  At least MIN_FAR_POINTS points
    are needed.  Every point is judged against the others, so a cluster of check points in
    a corner of the block does not make the remote control look far; two points with the
    same gross error can hide each other.  An error if the point is measured on a photo (no
    photo of the block can see it), else a warning.
    """
    out = []
    g = block.ground
    if g is None or len(g) < MIN_FAR_POINTS:
        return out
    plan = _plan_m(block, g.XYZ_m[:, :2])
    if plan is None:
        return out
    # NaN (not known) and huge coordinates (check_huge_coordinates names them) stay out
    known = np.flatnonzero(np.all(np.abs(g.XYZ_m[:, :2]) <= COORD_MAX_M, axis=1))
    dist = np.zeros(len(g))
    diam = np.full(len(g), np.nan)
    by_centres = np.zeros(len(g), bool)
    if len(known) >= MIN_FAR_POINTS:
        P = plan[known]
        lo, hi = _bbox_without_each(P)
        diam[known] = np.hypot(*(hi - lo).T)
        dist[known] = _outside(P, lo, hi)
        radius = _footprint_radius_m(block)
        if radius is not None:
            c = block.exterior.XYZ_m
            c = _plan_m(block, c[np.all(np.abs(c) <= COORD_MAX_M, axis=1), :2])
            # the centres' box grown by a photo's ground radius: the block's footprint
            lo_c, hi_c = c.min(axis=0) - radius, c.max(axis=0) + radius
            d_c = _outside(P, lo_c, hi_c)
            diam_c = float(np.hypot(*(hi_c - lo_c)))
            use = d_c / diam_c > dist[known] / diam[known]
            dist[known[use]] = d_c[use]
            diam[known[use]] = diam_c
            by_centres[known[use]] = True
    far = dist > FAR_DIAMETERS * np.nan_to_num(diam, nan=np.inf)
    z = g.XYZ_m[:, 2]
    zk = np.abs(z) <= COORD_MAX_M
    block_diam = float(np.nanmedian(diam)) if np.isfinite(diam).any() else np.nan
    dz = np.zeros(len(g))
    z_med = np.nan
    if zk.sum() >= MIN_FAR_POINTS and block_diam > 0:
        z_med = float(np.median(z[zk]))
        dz[zk] = np.abs(z[zk] - z_med)
    far_z = dz > FAR_Z_DIAMETERS * block_diam if np.isfinite(block_diam) else dz > np.inf
    measured = np.array([p in block.image._point_pos for p in g.ids])
    for i in np.flatnonzero(far | far_z)[:MAX_LISTED]:
        sev = Severity.ERROR if measured[i] else Severity.WARNING
        if far[i]:
            what = ("the photos of exterior.csv" if by_centres[i] else
                    "the other ground points")
            msg = (f"point {g.ids[i]} lies {dist[i]:.4g} m outside the block, "
                   f"{dist[i] / diam[i]:.0f} times its diameter ({diam[i]:.4g} m across "
                   f"{what})")
            field = "XY"[int(np.argmax(np.abs(plan[i] - np.nanmedian(plan, axis=0))))]
        else:
            msg = (f"point {g.ids[i]}: Z = {z[i]:.6g} m is {dz[i]:.4g} m from the median "
                   f"height ({z_med:.6g} m) of a block {block_diam:.4g} m across")
            field = "Z"
        cause = "a typo in the coordinates (a digit dropped or repeated), or another CRS"
        if not measured[i]:
            cause += "; it is measured on no photo"
        out.append(Finding(Check.FAR_GROUND_POINT, sev, msg, cause, "ground_points.csv",
                           int(g.line[i]), field, points=(g.ids[i],)))
    return out
