"""The flight plan, terrain, point grid, control layouts, systematic image errors and
the candidate (photo, point) pairs of a simulated block (see :mod:`aerotri.simulation`)."""

from __future__ import annotations

import math

import numpy as np

from aerotri.adjust.calibration import corrections, model_for_camera, parse_ap_values
from aerotri.crs import LocalFrame
from aerotri.simulation.config import TIE_PATTERNS, SimulationConfig, SimulationError


def _terrain(rng, cfg: SimulationConfig, extent_m):
    """A smooth random surface: a sum of plane waves with wavelengths of 1/3 to 1.5 times
    the block size, scaled so that its maximum over the block is ``relief_m``.  Returns a
    function (X, Y) -> Z."""
    n = 8
    size = max(extent_m)
    wavelength = size * rng.uniform(1 / 3, 1.5, n)
    direction = rng.uniform(0.0, np.pi, n)
    phase = rng.uniform(0.0, 2 * np.pi, n)
    amp = rng.uniform(0.5, 1.0, n)
    kx = 2 * np.pi / wavelength * np.cos(direction)
    ky = 2 * np.pi / wavelength * np.sin(direction)
    X0, Y0 = cfg.origin_m
    pad = 0.1 * size

    def raw(X, Y):
        X = np.asarray(X, float)[..., None] - X0
        Y = np.asarray(Y, float)[..., None] - Y0
        return np.sum(amp * np.cos(kx * X + ky * Y + phase), axis=-1)

    # normalise on a grid over the block so that max |Z - mean| = relief
    gx = np.linspace(X0 - pad, X0 + extent_m[0] + pad, 61)
    gy = np.linspace(Y0 - pad, Y0 + extent_m[1] + pad, 61)
    g = raw(*np.meshgrid(gx, gy))
    mean, peak = g.mean(), np.abs(g - g.mean()).max()
    k = cfg.relief_m / peak if peak > 0 else 0.0

    def surface(X, Y):
        return cfg.terrain_Z_m + k * (raw(X, Y) - mean)

    return surface


def photo_id(strip: int, number: int) -> str:
    """Id of the ``number``-th photo (1-based, flight order) of strip ``strip`` (1-based):
    ``SNNN`` up to 999 photos a strip, ``S-N`` beyond (strip 1's photo 1001 and strip 11's
    photo 1 would both be ``11001``)."""
    return f"{strip}{number:03d}" if number <= 999 else f"{strip}-{number}"


def point_id(row: int, col: int) -> str:
    """Id of the grid point in row ``row`` (1 = south) and column ``col`` (1 = west):
    ``RRCCC`` (five digits) up to row 99 and column 999, ``R-C`` beyond (row 10's column
    1234 and row 101's column 234 would both be ``101234``; a 200 x 500-photo block has
    1,500 columns)."""
    return f"{row:02d}{col:03d}" if row <= 99 and col <= 999 else f"{row}-{col}"


def cross_strip_plan(cfg: SimulationConfig):
    """The flight plan of the ``cfg.cross_strips`` cross strips: flown northward (heading
    pi / 2, photo x along the block's +Y) over the first and the last photo column
    (X0 and X0 + (n - 1) B), at the strips' height, every base ``B`` along Y, centred on
    the block and covering the whole width ``n_strips A`` of the point grid (its outer rows
    lie d = A / 2 outside the outer strip axes), so every row is seen by two cross photos.

    Each cross strip has its own tie points at the standard positions of its models
    (``cfg.tie_points``: along its flight every fraction of the base, across at -d, 0, +d
    with d = A / 2), half of them outside the block, so its models are as well connected
    as the normal strips' ones; they are ties only (never control or check points).

    Returns
    -------
    strips : list of (strip id str, photo ids tuple)
        Strip ids ``n_strips + 1``, ``n_strips + 2``.
    C_nom : ndarray, shape (m, 3)
        Nominal projection centres of their photos (in flight order, strip by strip).
    heading_rad : ndarray, shape (m,)
    point_XY : ndarray, shape (q, 2)
        Standard plan positions of their tie points (before the jitter).
    point_ids : ndarray of str, shape (q,)
        ``SSJJJR``: strip, position along the flight (1-based), position across (1-based);
        six characters, never a grid point's id (:func:`point_id`, five); ``S-J-R`` where
        a part outgrows its digits.
    """
    if not cfg.cross_strips:
        return [], np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2)), np.zeros(0, object)
    ns, n = cfg.n_strips, cfg.photos_per_strip
    B, A = cfg.base_m, cfg.strip_spacing_m
    X0, Y0 = cfg.origin_m
    m = math.ceil(ns * A / B - 1e-9) + 1
    Y = Y0 + 0.5 * (ns - 1) * A + (np.arange(m) - 0.5 * (m - 1)) * B
    Z = cfg.terrain_Z_m + cfg.H_m
    cols, rows = TIE_PATTERNS[cfg.tie_points]
    along = sorted({6 * j + round(6 * c) for j in range(m - 1) for c in cols})
    strips, C, XY, ids = [], [], [], []
    for k, X in enumerate((X0, X0 + (n - 1) * B)[:cfg.cross_strips]):
        sid = ns + k + 1
        strips.append((str(sid), tuple(photo_id(sid, j + 1) for j in range(m))))
        C += [(X, y, Z) for y in Y]
        for a, key in enumerate(along):
            for r, frac in enumerate(rows):
                # photo y (left of a northward flight) is -X
                XY.append((X - frac * A / 2, Y[0] + key * B / 6))
                ids.append(f"{sid:02d}{a + 1:03d}{r + 1}" if sid <= 99 and a < 999 and r < 9
                           else f"{sid}-{a + 1}-{r + 1}")
    C = np.array(C)
    return (strips, C, np.full(len(C), 0.5 * np.pi), np.array(XY),
            np.array(ids, dtype=object))


def _grid(cfg: SimulationConfig):
    """Standard positions of the whole block.

    Returns
    -------
    row_keys : ndarray of int, shape (r,)
        Row positions in units of d/3 from strip 1's axis (strip s axis = 6 s).
    col_keys : ndarray of int, shape (c,)
        Column positions in units of B/6 from the first nadir point.
    """
    cols, rows = TIE_PATTERNS[cfg.tie_points]
    n_models = cfg.photos_per_strip - 1
    col_keys = sorted({6 * j + round(6 * c) for j in range(n_models) for c in cols})
    row_keys = sorted({6 * s + round(3 * r) for s in range(cfg.n_strips) for r in rows})
    return np.array(row_keys), np.array(col_keys)


def _roles(cfg: SimulationConfig, row_keys, col_keys):
    """Ground role of every grid node, shape (r, c) of str ('' = tie)."""
    roles = np.full((len(row_keys), len(col_keys)), "", dtype=object)
    if cfg.control == "none":
        return roles
    n = cfg.photos_per_strip
    nadir = {j: np.flatnonzero(col_keys == 6 * j)[0] for j in range(n)}
    # the side-overlap rows (+-d of a strip axis), shared by neighbouring strips
    edge_rows = [i for i, k in enumerate(row_keys) if (k - 3) % 6 == 0]
    if cfg.control == "strip":
        # both ends and the middle of every strip, in its two side-overlap rows
        for j in (0, (n - 1) // 2, n - 1):
            roles[edge_rows, nadir[j]] = "control"
        return roles
    if cfg.control in ("corners", "corners-chains"):
        if cfg.control == "corners-chains":
            # height control at both ends of every strip: chains across the strips
            roles[edge_rows, nadir[0]] = "vertical"
            roles[edge_rows, nadir[n - 1]] = "vertical"
        for r in (edge_rows[0], edge_rows[-1]):
            roles[r, nadir[0]] = roles[r, nadir[n - 1]] = "control"
        return roles
    # block: horizontal control on the perimeter every k bases, vertical chains across
    # the strips every m bases; full control where a chain meets the perimeter
    outer = [edge_rows[0], edge_rows[-1]]
    xy_cols = sorted({*range(0, n, cfg.block_xy_every), n - 1})
    z_cols = sorted({*range(0, n, cfg.block_z_every), n - 1})
    xy = np.zeros(roles.shape, bool)
    z = np.zeros(roles.shape, bool)
    for j in xy_cols:
        xy[outer, nadir[j]] = True
    xy[edge_rows, nadir[0]] = True
    xy[edge_rows, nadir[n - 1]] = True
    for j in z_cols:
        z[edge_rows, nadir[j]] = True
    roles[xy & ~z] = "horizontal"
    roles[z & ~xy] = "vertical"
    roles[xy & z] = "control"
    return roles


def _gap_nodes(cfg: SimulationConfig, rng, row_keys, col_keys, roles):
    """Grid nodes left unmeasured by ``triple_gaps`` (see :class:`SimulationConfig`).

    Returns
    -------
    gap : ndarray of bool, shape (r * c,)
        Row-major over the grid.
    photos : list of (strip, photo number)
        The photos (1-based) whose connection was cut, in drawing order.
    """
    gap = np.zeros((len(row_keys), len(col_keys)), bool)
    if cfg.triple_gaps == 0:
        return gap.ravel(), []
    n = cfg.photos_per_strip
    interior = [(s, j) for s in range(cfg.n_strips) for j in range(1, n - 1)]
    pick = rng.choice(len(interior), cfg.triple_gaps, replace=False)
    photos = []
    for k in pick:
        s, j = interior[int(k)]
        col = int(np.flatnonzero(col_keys == 6 * j)[0])
        # the rows of strip s, strip axis first (the one point a gap may keep)
        rows = sorted((i for i, key in enumerate(row_keys) if abs(key - 6 * s) <= 3),
                      key=lambda i: abs(row_keys[i] - 6 * s))
        for i in rows[cfg.gap_keep:]:
            gap[i, col] = roles[i, col] == ""
        photos.append((s + 1, j + 1))
    return gap.ravel(), photos


def _move_lost_control(role, measured, n_cols, reach=3):
    """A control node that no two photos see (large swing or tilt at a strip end) hands
    its role to the nearest measured tie node of its row, up to ``reach`` columns toward
    the middle of the block.  role, measured : shape (rows * cols,), row-major."""
    lost = np.flatnonzero((role != "") & ~measured)
    for k in lost:
        r, c = divmod(int(k), n_cols)
        step = 1 if c < n_cols / 2 else -1
        for dc in range(1, reach + 1):
            j = r * n_cols + c + step * dc
            if 0 <= c + step * dc < n_cols and measured[j] and role[j] == "":
                role[j] = role[k]
                break
        else:
            raise SimulationError(f"control point {point_id(r + 1, c + 1)} falls outside the "
                                  "photos; reduce the tilts, the swing or the jitter")
        role[k] = ""
    return role


def _max_image_radius(cfg: SimulationConfig, film) -> tuple[float, float]:
    """``(r_max, r_fold)``: the largest error-free image radius (mm) of a point that can
    be measured, i.e. lie inside the frame after the systematic errors (inf: no bound),
    and the distortion fold radius (inf when ``k1 >= 0``).

    The film deformation ``A = [[1 + affinity + e_x, shear + e_s], [0, 1 + e_y]]`` maps
    the distorted ``d`` into the frame, so ``|d| <= |corner| / sigma_min(A)`` (the
    smallest singular value over all photos).  ``|d| = r |1 + k1 r^2|``: with ``k1 >= 0``
    ``r <= |d|``; with ``k1 < 0`` the first root ``r1`` of ``r (1 + k1 r^2) = |d|``,
    valid only if no ray reaches the fold ``r_f = 1 / sqrt(-3 k1)``, beyond which points
    far off the axis map back into the frame (checked by :func:`window_radius`)."""
    a = 1.0 + cfg.film_affinity + film[:, 0]
    b = cfg.film_shear + film[:, 2]
    c = 1.0 + film[:, 1]
    A = np.zeros((len(film), 2, 2))
    A[:, 0, 0], A[:, 0, 1], A[:, 1, 1] = a, b, c
    smin = np.linalg.svd(A, compute_uv=False)[:, -1].min() if len(film) else 1.0
    if not smin > 0:
        return math.inf, math.inf
    rho = math.hypot(*cfg.format_mm) / 2 / smin
    # a named lens error moves a point by at most the bound: a point that far outside can
    # still come into the frame (generous: only the window widens)
    rho += _lens_bound_mm(cfg, 2.0 * rho)
    k1 = cfg.k1_per_mm2
    if k1 >= 0:
        return rho, math.inf
    r_f = 1.0 / math.sqrt(-3.0 * k1)
    if rho >= r_f * (1.0 + k1 * r_f * r_f):     # the whole curve maps inside
        return math.inf, r_f
    lo, hi = rho, r_f                          # r (1 + k1 r^2) is increasing on [0, r_f]
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid * (1.0 + k1 * mid * mid) < rho else (lo, mid)
    return hi, r_f


def window_radius(cfg: SimulationConfig, R, C, XYZ, film) -> float:
    """Horizontal distance (m, in the simulation frame) beyond which no point can be
    measured on a photo; inf when the geometry gives no bound (then every pair is
    projected).

    A measured point has an image radius ``r <= r_max`` (:func:`_max_image_radius`), so
    its ray makes an angle ``theta <= atan(r_max / f)`` with the optical axis, and an
    angle ``beta <= theta + tau`` with the nadir (``tau``: the largest angle between an
    optical axis and the nadir, i.e. the tilts in the frame used, earth curvature
    included).  With ``h`` the largest height of a projection centre above a point,
    its horizontal distance is ``<= h tan(beta)`` (requires ``beta < 90 deg``).  With
    ``k1 < 0`` the rays must also stay short of the distortion fold over the whole block
    (largest horizontal distance photo-point over the smallest height), or points far
    away could fold back into the frame."""
    if len(C) == 0 or len(XYZ) == 0:
        return math.inf
    r_max, r_fold = _max_image_radius(cfg, film)
    axis = -R[:, :, 2]                          # optical axis (photo -z) in the frame
    tau = float(np.max(np.arccos(np.clip(-axis[:, 2], -1.0, 1.0))))
    h_max = float(C[:, 2].max() - XYZ[:, 2].min())
    h_min = float(C[:, 2].min() - XYZ[:, 2].max())
    beta = math.atan(r_max / cfg.f_mm) + tau
    if not (h_min > 0 and beta < 0.5 * math.pi - 1e-9):
        return math.inf
    if math.isfinite(r_fold):
        lo = np.minimum(C[:, :2].min(0), XYZ[:, :2].min(0))
        hi = np.maximum(C[:, :2].max(0), XYZ[:, :2].max(0))
        theta_all = math.atan(math.hypot(*(hi - lo)) / h_min) + tau
        if theta_all >= 0.5 * math.pi or cfg.f_mm * math.tan(theta_all) >= r_fold:
            return math.inf
    radius = h_max * math.tan(beta)
    return radius * (1.0 + 1e-9) + 1e-6          # rounding margin


def _candidate_pairs(cfg: SimulationConfig, R, C, XYZ, film, window: bool = True):
    """(photo, point) index pairs to project: every pair, or (``window``) those within
    :func:`window_radius` horizontally (a k-d tree).  Any order; int64 arrays."""
    radius = window_radius(cfg, R, C, XYZ, film) if window else math.inf
    if not math.isfinite(radius):
        pi, pj = np.meshgrid(np.arange(len(C)), np.arange(len(XYZ)), indexing="ij")
        return pi.ravel().astype(np.int64), pj.ravel().astype(np.int64)
    from scipy.spatial import cKDTree

    pairs = cKDTree(C[:, :2]).sparse_distance_matrix(cKDTree(XYZ[:, :2]), radius,
                                                     output_type="ndarray")
    return pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)


def lens_displacement(cfg: SimulationConfig, xy) -> np.ndarray | None:
    """The named lens errors of ``cfg.systematic`` at the ideal points xy (n, 2) mm: the
    displacement (n, 2) mm, or None without."""
    parsed = parse_ap_values(cfg.systematic)
    if parsed is None:
        return None
    family, names, values = parsed
    model = model_for_camera(f"{family.value}:{','.join(names)}", cfg.f_mm, cfg.format_mm)
    return corrections(values, np.asarray(xy, float).reshape(-1, 2), model)


def _lens_bound_mm(cfg: SimulationConfig, radius_mm: float) -> float:
    """A bound of |lens_displacement| within ``radius_mm`` (its value on 16 directions of
    that circle and of the half radius, doubled: the terms are polynomials)."""
    if not cfg.systematic:
        return 0.0
    t = np.arange(16) * np.pi / 8
    pts = np.vstack([r * np.column_stack([np.cos(t), np.sin(t)])
                     for r in (radius_mm, 0.5 * radius_mm)])
    return 2.0 * float(np.max(np.hypot(*lens_displacement(cfg, pts).T)))


def _systematic(xy, k1, affinity, shear, film, lens=None):
    """Radial distortion (and the named lens errors ``lens``, (n, 2) mm, when given) then
    film deformation.  xy (n, 2) mm; film (n, 3) per-row random (e_x, e_y, e_s)."""
    r2 = np.sum(xy * xy, axis=1, keepdims=True)
    d = xy * (1.0 + k1 * r2)
    if lens is not None:
        d = d + lens
    x = (1.0 + affinity + film[:, 0]) * d[:, 0] + (shear + film[:, 2]) * d[:, 1]
    y = (1.0 + film[:, 1]) * d[:, 1]
    return np.column_stack([x, y])


_SCAN_SHIFT_MM = 1.0        # film placement on the scanner: uniform shift, mm
_SCAN_ROTATION_DEG = 0.5    # and rotation, degrees
_SCAN_MARGIN_MM = 5.0       # scanned beyond the frame on every side (fiducials at its edge)


def fiducial_marks(cfg: SimulationConfig) -> dict[str, tuple[float, float]]:
    """Calibrated fiducials of a simulated film camera, mm: "1".."4" at the frame corners
    (counter-clockwise from +x +y), "5".."8" at the edge midpoints (+x, +y, -x, -y)."""
    hx, hy = (v / 2 for v in cfg.format_mm)
    marks = [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy), (hx, 0.0), (0.0, hy), (-hx, 0.0),
             (0.0, -hy)][:cfg.fiducials]
    return {str(i + 1): m for i, m in enumerate(marks)}


def _scan(cfg: SimulationConfig, rng, xy_film, photo_of_row, film):
    """Film coordinates to measured pixels (rows down) and the measured fiducial marks.

    The fiducials are deformed with the film (``_systematic`` without the lens term) and get
    ``fiducial_sigma_mm`` of noise; every film is laid on the scanner with a random shift
    and rotation (the interior orientation absorbs both), the scan 5 mm wider than the frame
    on every side.  A digital camera (no fiducials)
    is the sensor: ``col = x / p + W / 2``, ``row = H / 2 - y / p``.

    Returns
    -------
    xy_px : ndarray, shape (n, 2)
    marks : (photo index (m,), fiducial id (m,), measured (m, 2) px)
    """
    p = cfg.pixel_size_mm
    w, h = (v / p for v in cfg.format_mm)
    n_photos = len(film)
    if not cfg.fiducials:
        w, h = round(w), round(h)
        return (np.column_stack([xy_film[:, 0] / p + w / 2, h / 2 - xy_film[:, 1] / p]),
                (np.zeros(0, int), np.zeros(0, object), np.zeros((0, 2))))
    w, h = (v + 2 * _SCAN_MARGIN_MM / p for v in (w, h))
    marks = fiducial_marks(cfg)
    calibrated = np.array(list(marks.values()))
    k = len(calibrated)
    ph = np.repeat(np.arange(n_photos), k)
    fid_film = _systematic(np.tile(calibrated, (n_photos, 1)), 0.0, cfg.film_affinity,
                           cfg.film_shear, film[ph])
    fid_film = fid_film + cfg.fiducial_sigma_mm * rng.standard_normal(fid_film.shape)
    ang = np.radians(_SCAN_ROTATION_DEG) * rng.uniform(-1.0, 1.0, n_photos)
    shift = _SCAN_SHIFT_MM * rng.uniform(-1.0, 1.0, (n_photos, 2))

    def to_px(xy, rows):
        c, s = np.cos(ang[rows]), np.sin(ang[rows])
        u = c * xy[:, 0] - s * xy[:, 1] + shift[rows, 0]
        v = s * xy[:, 0] + c * xy[:, 1] + shift[rows, 1]
        return np.column_stack([u / p + w / 2, h / 2 - v / p])

    ids = np.tile(np.array(list(marks), dtype=object), n_photos)
    return to_px(xy_film, photo_of_row), (ph, ids, to_px(fid_film, ph))


def _earth(cfg: SimulationConfig):
    """The local frame at ``cfg.origin_lonlat_h`` and the map from plan coordinates to it.

    Returns
    -------
    frame : aerotri.crs.LocalFrame
    plan_to_local : callable (XY (n, 2) plan metres, Z (n,) CRS heights) -> (local, crs)
        Points as local ENU and CRS coordinates, both shape (n, 3): the plan is centred on
        the middle of the nominal projection centres and turned so that plan X is grid
        east at the origin; the plan point on the ellipsoid (height 0, found with
        :meth:`LocalFrame.local_at_height`) is the foot of the point, which lies on the
        ellipsoid normal through it (same CRS X, Y) at CRS height Z.  So a camera is
        exactly above the ground point of the same plan position.
    """

    frame = LocalFrame.from_geodetic(cfg.crs, cfg.origin_lonlat_h)
    X0, Y0 = cfg.origin_m
    centre = np.array([X0 + 0.5 * (cfg.photos_per_strip - 1) * cfg.base_m,
                       Y0 + 0.5 * (cfg.n_strips - 1) * cfg.strip_spacing_m])
    # grid axes at the origin in the local frame (a turn about up by the convergence)
    Rg = frame.rotation_crs_to_local(frame.origin_crs)[0, :2, :2]

    def plan_to_local(XY, Z):
        EN = (np.asarray(XY, float) - centre) @ Rg.T
        foot = frame.to_crs(frame.local_at_height(EN, np.zeros(len(EN))))
        XYZ_crs = np.column_stack([foot[:, :2], Z])
        return frame.to_local(XYZ_crs), XYZ_crs

    return frame, plan_to_local
