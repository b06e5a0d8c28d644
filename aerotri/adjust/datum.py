"""Datum checks by geometry: is the control able to fix the block, where it lies?

Counting control points (:func:`aerotri.adjust.result.check_datum`) is not enough: two plan
points a metre apart fix the scale and the rotation of a 5 km block only in name, and
height control on one line leaves the block free to roll about that line (the adjustment
then converges to errors of hundreds of metres without a word).  This module looks at the
geometry of the control before an adjustment, against the extent of the block (the plan
spread of the initial point coordinates, robust to a few wild values):

* a control coordinate that is not finite or lies absurdly far from the block
  (:data:`ABSURD_FACTOR` block extents): :class:`DegenerateGeometryError`;
* control far outside the block (:data:`FAR_FACTOR` extents): a warning;
* plan control (roles ``control``, ``horizontal``) spanning less than :data:`DEGENERATE`
  of the block extent: an error; less than :data:`WEAK`: a warning;
* height control (roles ``control``, ``vertical``) whose points lie within
  :data:`DEGENERATE` of the extent of one line in plan (the block can roll about it): an
  error unless three projection-centre priors off one line carry the height datum; within
  :data:`WEAK`: a warning.
"""

from __future__ import annotations

import numpy as np

from aerotri.adjust.noise import AXES_OF_ROLE
from aerotri.diagnostics import Diagnostic, listed, note, warning
from aerotri.errors import DegenerateGeometryError

DEGENERATE = 0.01
"""Control spread (fraction of the block extent) below which the datum is refused."""
WEAK = 0.1
"""Control spread (fraction of the block extent) below which the datum is weak (warning)."""
STRIP_DEGENERATE = 0.05
"""Height control of a single strip within this share of the strip's half-width of one
line: refused (a roll about the line is free; measured: 7 m across a 520 m half-width on
the demo's strip 2 gave check errors of 25 m)."""
STRIP_WEAK = 0.25
"""... within this share: weak (warning).  Measured: the sample areas' strips, control in
pairs at the ends, 0.96-1.01; the real LPS, WHU and RC30 strips 0.79, 0.58 and 0.90."""
FAR_FACTOR = 2.0
"""Control farther than this many block extents from the block centre: a warning."""
ABSURD_FACTOR = 1000.0
"""Control farther than this many block extents from the block centre: refused."""

PLAN_ROLES = ("control", "horizontal")
HEIGHT_ROLES = ("control", "vertical")


def block_extent(XYZ_m):
    """Plan centre (2,) and extent (metres) of a point cloud, robust to a few wild points.

    The 5-95 % range of X and Y (the larger of the two), at least 1 m.
    """
    X = np.asarray(XYZ_m, float).reshape(-1, 3)
    X = X[np.all(np.isfinite(X), axis=1)]
    if len(X) == 0:
        return np.zeros(2), 1.0
    lo, hi = np.percentile(X[:, :2], [5, 95], axis=0)
    return np.median(X[:, :2], axis=0), float(max(np.max(hi - lo), 1.0))


def line_spread(xy):
    """Largest distance (metres) of plan points from their best-fitting line, and the
    largest distance between two of them.

    xy : ndarray, shape (n, 2)
    """
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(xy) < 2:
        return 0.0, 0.0
    c = xy - xy.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    across = np.abs(c @ vt[-1]) if len(xy) > 2 else np.zeros(len(xy))
    along = c @ vt[0]
    return float(across.max()), float(along.max() - along.min())


def _centre_line(control_rows, height_rows, XYZ_m, C, L, point_ids) -> list[Diagnostic]:
    """The datum carried by projection-centre priors and vertical control (no plan
    control): refused when the centres and the height control lie on one line in plan (a
    single strip: the block can roll about its flight line, to first order moving no
    centre and no known height), a warning when nearly."""
    # vertical control has no known plan position: its initial one
    xy = [np.asarray(XYZ_m, float)[control_rows[k][0], :2] for k in height_rows]
    carriers = np.vstack([C[:, :2]] + ([np.array(xy)] if xy else []))
    across, _ = line_spread(carriers)
    ids = [point_ids[control_rows[k][0]] for k in height_rows]
    names = listed(ids)
    figures = {"across_m": across, "extent_m": L, "centres": len(C)}
    what = (f"the height datum is {len(C)} projection-centre priors"
            + (f" and the height control {names}" if height_rows else ""))
    where = f"within {across:.2f} m of one line in plan, in a {L:.0f} m block"
    if across < DEGENERATE * L:
        raise DegenerateGeometryError(
            f"{what}, all {where}: the block can roll about that line (a single strip's "
            "flight line) and the adjustment would not see it; add height control off the "
            "line, a cross strip, or attitude observations (imu.csv)",
            code="datum.centres_collinear", points=ids, figures=figures)
    if across < WEAK * L:
        return [warning("datum.centres_nearly_collinear",
                        f"{what}, nearly on one line ({where}): the tilt across it is weak",
                        points=ids, figures=figures)]
    return []


def check_control_geometry(point_ids, control_rows, XYZ_m, centre_xyz_m=(),
                           attitude_priors: bool = False, width_m: float | None = None):
    """Refuse control that cannot fix the datum by its geometry; warn where it is weak.

    Parameters
    ----------
    point_ids : sequence of str
        Names of the adjustment's points (``control_rows`` index them).
    control_rows : list of (j, role, known (3,), sigma (3,))
        As :func:`aerotri.adjust.noise.control_rows`.
    XYZ_m : ndarray, shape (n_points, 3)
        Initial coordinates of every point of the adjustment (their plan spread is the
        block extent).
    centre_xyz_m : array_like, shape (k, 3)
        Projection centres with a prior: with them the tilts are fixed by plan control, or
        by the centres and the height control off one line together.
    attitude_priors : bool
        Photo attitudes are observed (IMU): they fix the tilts, so centres on one line
        are no defect.
    width_m : float, optional
        A single strip: the half-width of its points (their largest distance from their
        line, :func:`line_spread`).  The height control's spread across its line is then
        judged against it, refused under :data:`STRIP_DEGENERATE` and weak under
        :data:`STRIP_WEAK` of it (default: against the block extent, :data:`DEGENERATE`
        and :data:`WEAK`): a strip is ten times longer than wide, and control in pairs at
        its ends is the standard layout.

    Returns
    -------
    warnings : list of Diagnostic

    Raises
    ------
    DegenerateGeometryError
        Naming the points and what is missing.
    """
    warnings: list[Diagnostic] = []
    centre, L = block_extent(XYZ_m)
    C = np.asarray(centre_xyz_m, float).reshape(-1, 3)
    height_rows = [k for k, (_, r, _, _) in enumerate(control_rows) if r in HEIGHT_ROLES]
    plan_rows = [k for k, (_, r, _, _) in enumerate(control_rows) if r in PLAN_ROLES]
    # with projection-centre priors a roll must keep the centres: its axis is their line.
    # A point known in plan lies a flying height below them and would move sideways, so
    # plan control fixes the roll; without it, only height control off the centres' line
    # does (to first order a roll about a line moves heights in proportion to their plan
    # distance from it)
    centred = len(C) >= 1 and not attitude_priors
    if centred and not plan_rows:
        warnings += _centre_line(control_rows, height_rows, XYZ_m, C, L, point_ids)
    if not control_rows:
        return warnings
    names = [point_ids[j] for j, *_ in control_rows]
    known = np.array([np.where(np.isfinite(k), k, np.nan) for _, _, k, _ in control_rows])
    roles = [r for _, r, _, _ in control_rows]
    used = np.array([[ax in AXES_OF_ROLE[r] for ax in range(3)] for r in roles])
    bad = [n for n, k, u in zip(names, known, used) if not np.all(np.isfinite(k[u]))]
    if bad:
        raise DegenerateGeometryError(f"control point(s) {listed(bad)}: a known coordinate "
                                      "is not a finite number", code="datum.control_not_finite",
                                      points=bad)
    plan_known = np.array([u[0] and u[1] for u in used])
    dist = np.full(len(names), 0.0)
    dist[plan_known] = np.hypot(*(known[plan_known, :2] - centre).T)
    # plan position of every control point: known, else (vertical control) initial
    xy = np.where(plan_known[:, None], known[:, :2],
                  np.asarray(XYZ_m, float)[[j for j, *_ in control_rows], :2])
    absurd = [n for n, d in zip(names, dist) if d > ABSURD_FACTOR * L]
    if absurd:
        raise DegenerateGeometryError(
            f"control point(s) {listed(absurd)} lie {dist.max():.3g} m from the block, "
            f"whose extent is {L:.0f} m: a wrong coordinate (units, a typo, swapped X/Y?)",
            code="datum.control_absurd", points=absurd,
            figures={"distance_m": float(dist.max()), "extent_m": L})
    far = [f"{n} ({d:.0f} m)" for n, d in zip(names, dist) if d > FAR_FACTOR * L]
    if far:
        warnings.append(warning(
            "datum.control_far", f"control far outside the block (extent {L:.0f} m, "
            f"distance from its centre): {listed(far)}",
            points=[n for n, d in zip(names, dist) if d > FAR_FACTOR * L],
            figures={"extent_m": L, "distance_m": float(dist.max())}))
    if len(plan_rows) >= 2:
        warnings += _plan_spread([names[i] for i in plan_rows], xy[plan_rows], L)
    if len(height_rows) >= 3 and len(C) == 0:
        # no centre priors: a roll about a ground line moves no plan point (flat ground)
        # and no height on it; the height control alone must be off one line
        limits = ((L, DEGENERATE, WEAK) if width_m is None else
                  (max(width_m, 1.0), STRIP_DEGENERATE, STRIP_WEAK))
        warnings += _height_line([names[i] for i in height_rows], xy[height_rows], *limits)
    return warnings


def _plan_spread(ids, xy, L) -> list[Diagnostic]:
    """Plan control must span the block to fix its scale and rotation: refused when it
    spans under :data:`DEGENERATE` of the extent ``L``, warned under :data:`WEAK`."""
    _, span = line_spread(xy)
    pts = listed(ids)
    figures = {"span_m": span, "extent_m": L}
    if span < DEGENERATE * L:
        raise DegenerateGeometryError(
            f"plan control {pts} spans only {span:.2f} m of a {L:.0f} m block: it "
            "cannot fix the scale and rotation of the block; add plan control apart",
            code="datum.plan_control_too_close", points=ids, figures=figures)
    if span < WEAK * L:
        return [warning("datum.plan_control_close", f"plan control {pts} spans only "
                        f"{span:.0f} m of a {L:.0f} m block: scale and rotation weakly "
                        "determined", points=ids, figures=figures)]
    return []


def _height_line(ids, xy, L, degenerate=DEGENERATE, weak=WEAK) -> list[Diagnostic]:
    """Height control alone must be off one line: refused within ``degenerate`` of the
    extent ``L`` across it, warned within ``weak``."""
    across, _ = line_spread(xy)
    pts = listed(ids)
    figures = {"across_m": across, "extent_m": L}
    if across < degenerate * L:
        raise DegenerateGeometryError(
            f"height control {pts} lies on one line (within {across:.2f} m, against "
            f"{L:.0f} m of the points): the block can roll about that line; add height "
            "control off the line", code="datum.control_collinear", points=ids,
            figures=figures)
    if across < weak * L:
        return [warning("datum.control_nearly_collinear", f"height control {pts} is nearly "
                        f"on one line ({across:.0f} m, against {L:.0f} m of the points): the "
                        "tilt across it is weak", points=ids, figures=figures)]
    return []


# --- free networks: the gauge, the S-transformation and the choice of the datum ----------

GAUGE_NAMES = ("tX", "tY", "tZ", "rX", "rY", "rZ", "scale")
"""The seven gauge parameters of a similarity increment ``dX = t + r x X + s X`` (shift,
small rotation about the frame's origin, scale), in the column order of
:func:`gauge_points` and :func:`gauge_poses`."""


WEAK_RAY_ANGLE_DEG = 1.0
"""A point whose rays spread less than this (degrees,
:func:`aerotri.geometry.collinearity.ray_spread_deg`) is weak: its depth is barely
determined (a rig's cameras at one position, a short base, a point far away).  Weak points
take no part in a free network's inner constraints (one such point drifted 10^5 times the
block's size along its rays on Ladybug with the cameras calibrated, and the fit over all
points shrank the block 10^5 times), nor in the calibration's covariances where gtsam
finds the system singular with them."""


def gauge_points(X_m, scale: bool = True) -> np.ndarray:
    """The gauge vectors of points: how a similarity increment of the frame moves them.

    Parameters
    ----------
    X_m : array_like, shape (n, 3)
    scale : bool
        Include the scale column (7 parameters); False: 6 (the scale is known).

    Returns
    -------
    G : ndarray, shape (n, 3, 7) or (n, 3, 6)
        ``dX = G @ [t, r, s]``: the columns ``I``, ``-[X]x`` and ``X``.
    """
    X = np.asarray(X_m, float).reshape(-1, 3)
    n = len(X)
    G = np.zeros((n, 3, 7))
    G[:, :, :3] = np.eye(3)
    x, y, z = X.T
    # r x X as a matrix of r: -[X]x
    G[:, 0, 4], G[:, 0, 5] = z, -y
    G[:, 1, 3], G[:, 1, 5] = -z, x
    G[:, 2, 3], G[:, 2, 4] = y, -x
    G[:, :, 6] = X
    return G if scale else G[:, :, :6]


def gauge_poses(R_cam_to_frame, C_m, scale: bool = True) -> np.ndarray:
    """The gauge vectors of camera poses in gtsam's ``Pose3`` tangent space (rotation then
    translation, both in the camera frame: ``R' = R Exp(w)``, ``t' = t + R v``).

    A similarity increment rotates every camera by ``r`` (``w = R^T r``) and moves its
    centre like a point (``v = R^T dC``); the scale leaves the rotation alone.

    Returns
    -------
    G : ndarray, shape (n, 6, 7) or (n, 6, 6)
    """
    R = np.asarray(R_cam_to_frame, float).reshape(-1, 3, 3)
    Rt = np.swapaxes(R, 1, 2)
    G = np.zeros((len(R), 6, 7))
    G[:, :3, 3:6] = Rt
    G[:, 3:, :] = Rt @ gauge_points(C_m)
    return G if scale else G[:, :, :6]


def s_transform(Q, G, weights=None) -> np.ndarray:
    """S-transformation of a covariance matrix to the datum of minimum weighted trace.

    ``S = I - G (G^T W G)^-1 G^T W``; returns ``S Q S^T``.  For any generalised inverse
    ``Q`` of the normal matrix (the covariance of any datum, minimal constraints or soft
    gauge priors), ``S Q S^T`` is the covariance of the datum whose inner constraints are
    ``G^T W dx = 0``: with ``W = I`` the pseudo-inverse (minimum trace over every
    unknown), with ``W`` selecting the points the minimum trace over the points (the
    free network "over all points"), with ``W`` selecting the projection centres the
    minimum trace over them.

    Parameters
    ----------
    Q : array_like, shape (n, n)
    G : array_like, shape (n, d)
        The gauge vectors (the null space of the normal matrix, e.g. :func:`gauge_points`
        and :func:`gauge_poses` stacked in the order of ``Q``).
    weights : array_like, shape (n,), optional
        The diagonal of ``W`` (default 1): 0 for unknowns outside the datum.
    """
    Q = np.asarray(Q, float)
    G = np.asarray(G, float)
    w = np.ones(len(G)) if weights is None else np.asarray(weights, float)
    WG = G * w[:, None]
    S = np.eye(len(G)) - G @ np.linalg.solve(G.T @ WG, WG.T)
    return S @ Q @ S.T


def inner_similarity(X_adjusted, X_approx, weights=None):
    """The similarity that takes an adjusted free network to its minimum-norm datum: the
    least-squares fit of the adjusted datum points (all points, or the projection centres)
    onto their approximate values (the nonlinear form of the inner constraints
    ``G^T W dx = 0``: the corrections have no shift, rotation or scale).

    Returns
    -------
    s, R, T : float, ndarray (3, 3), ndarray (3,)
        ``X_min_norm = T + s R X_adjusted``.
    """
    from aerotri.geometry.similarity import umeyama

    s, R, T = umeyama(np.asarray(X_adjusted, float), np.asarray(X_approx, float), weights)
    return float(s), np.asarray(R), np.asarray(T)


def choose_datum(block, datum: str, centre_sigma_m=None, gnss=None):
    """The datum of ``datum`` (:data:`aerotri.adjust.options.DATUMS`) for ``block``, and a
    note saying why (None when it was asked for, or is the control).

    ``auto``: ``control`` when the block has control points (roles control, horizontal,
    vertical); else ``centres`` when projection-centre priors (``centre_sigma_m`` with
    exterior.csv) or GNSS positions (gnss.csv, ``gnss`` not None) are given; else
    ``free`` when the block has no ground CRS (an imported model, a close-range project:
    the minimum-norm solution over all points); else ``control`` (an aerial block in a
    ground CRS without control: refused by the datum check, which names the ways out).
    """
    if datum != "auto":
        return datum, None
    ground = block.ground
    n_ctrl = 0 if ground is None else sum(r in PLAN_ROLES + ("vertical",)
                                          for r in ground.roles)
    if n_ctrl:
        return "control", None
    centres = (centre_sigma_m is not None and block.exterior is not None) or (
        block.navigation is not None and gnss is not None)
    if centres:
        return "centres", note("datum.auto_centres", "no control point: the datum is the "
                               "projection-centre priors (exterior.csv with --centre-sigma, "
                               "or gnss.csv)")
    if getattr(block, "crs", None) is not None:
        return "control", None
    return "free", note("datum.auto_free", "--datum auto chose a free network: the block "
                        "has no control point, no projection-centre prior and no ground CRS")


def sparse_normal(graph, values):
    """The normal matrix ``A^T A`` of the whitened, linearised ``graph`` (scipy CSC), the
    keys in its column order (gtsam's sparse Jacobian: sorted keys) and each key's first
    column and dimension."""
    from scipy.sparse import csc_matrix

    lin = graph.linearize(values)
    ijs = lin.sparseJacobian_()
    i, j, s = ijs[0].astype(int) - 1, ijs[1].astype(int) - 1, ijs[2]
    grad = lin.gradientAtZero()
    keys = sorted(lin.keys())
    dims = np.array([np.size(grad.at(k)) for k in keys], int)
    start = np.concatenate([[0], np.cumsum(dims)])
    n = int(start[-1])
    keep = j < n                                  # the last column is the right-hand side
    A = csc_matrix((s[keep], (i[keep], j[keep])), shape=(int(i.max()) + 1, n))
    return (A.T @ A).tocsc(), keys, dict(zip(keys, zip(start[:-1], dims)))


def free_covariances(graph, values, pose_keys, point_keys, wanted_keys, point_blocks,
                     pose_blocks=None, over: str = "points", datum_point_keys=None):
    """Covariances of a free network in its minimum-trace datum, from those of the
    adjustment's working datum (soft gauge priors: any datum will do).

    The S-transformation (:func:`s_transform`) of single blocks needs only ``Y = Q W G``
    (seven solves with the sparse normal matrix) and ``H = G^T W Q W G``:
    ``Q'_AA = Q_AA - Y_A M^-1 G_A^T - G_A M^-1 Y_A^T + G_A M^-1 H M^-1 G_A^T`` with
    ``M = G^T W G``.

    Parameters
    ----------
    graph, values : gtsam.NonlinearFactorGraph, gtsam.Values
        The adjustment with its gauge priors, at the solution.
    pose_keys, point_keys : sequence of int
        Every photo's and every point's key (the gauge acts on all of them).
    wanted_keys : sequence of int
        The points whose covariances are transformed.
    point_blocks : ndarray, shape (k, 3, 3)
        Their working-datum covariances.
    pose_blocks : ndarray, shape (p, 6, 6), optional
        Working-datum covariances of every pose (gtsam tangent space).
    over : {"points", "centres"}
        The datum's inner constraints: over every point, or over the projection centres.
    datum_point_keys : sequence of int, optional
        With ``over="points"``: the points of the inner constraints (default every point
        of ``point_keys``; a free network leaves its weak points out).

    Returns
    -------
    points : ndarray, shape (k, 3, 3)
    poses : ndarray, shape (p, 6, 6) or None
    """
    from scipy.sparse.linalg import splu

    N, keys, where = sparse_normal(graph, values)
    n = N.shape[0]
    G = np.zeros((n, 7))
    w = np.zeros(n)
    X = np.array([values.atPoint3(k) for k in point_keys]).reshape(-1, 3)
    poses = [values.atPose3(k) for k in pose_keys]
    Rc = np.array([p.rotation().matrix() for p in poses])
    C = np.array([p.translation() for p in poses]).reshape(-1, 3)
    pcol = np.array([where[k][0] for k in point_keys], int)
    qcol = np.array([where[k][0] for k in pose_keys], int)
    G[pcol[:, None] + np.arange(3)] = gauge_points(X)
    G[qcol[:, None] + np.arange(6)] = gauge_poses(Rc, C)
    if over == "points":
        dcol = pcol if datum_point_keys is None else np.array(
            [where[k][0] for k in datum_point_keys], int)
        w[(dcol[:, None] + np.arange(3)).ravel()] = 1.0
    else:
        w[(qcol[:, None] + np.arange(3, 6)).ravel()] = 1.0   # |v| = |dC|
    WG = G * w[:, None]
    # N is symmetric positive definite (the working datum's gauge priors): a Cholesky in
    # effect (no pivoting) in a minimum-degree order of N, which eliminates the points
    # (3 x 3 blocks) first; SuperLU's default column order with partial pivoting took
    # 30 s for Trafalgar's 34,000 unknowns (BAL, 21 photos), this under a second
    Y = splu(N, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
             options={"SymmetricMode": True}).solve(WG)
    Minv = np.linalg.inv(G.T @ WG)
    H = WG.T @ Y

    def blocks(Q, cols, d):
        idx = cols[:, None] + np.arange(d)
        Ga, Ya = G[idx], Y[idx]                               # (k, d, 7)
        GM = Ga @ Minv
        YMG = Ya @ Minv @ np.swapaxes(Ga, 1, 2)
        return (Q - YMG - np.swapaxes(YMG, 1, 2)
                + GM @ H @ Minv @ np.swapaxes(Ga, 1, 2))

    wcol = np.array([where[k][0] for k in wanted_keys], int)
    pts = blocks(np.asarray(point_blocks, float).reshape(-1, 3, 3), wcol, 3)
    pos = None if pose_blocks is None else blocks(np.asarray(pose_blocks, float), qcol, 6)
    return pts, pos


# --- the datum by geometry: what the datum observations fix of the gauge ------------------

GAUGE_UNDETERMINED_SHARE = 1e-3
"""A gauge motion whose sigma from the datum observations exceeds this share of the block
extent (metres of movement at the extent; 3 m for a 3 km block) leaves the datum
undetermined: refused.  Measured: a 3-strip GNSS block without IMU, one control point,
--gnss shift: the roll about the flight direction is absorbed by the strip shifts (sigma
of the order of the extent); with IMU and opposite flight directions it is fixed to
centimetres."""
GAUGE_MOTIONS = ("shift in X", "shift in Y", "shift in Z", "rotation about X",
                 "rotation about Y", "rotation about Z", "scale")


def _eliminate(rows, w, nuisance):
    """Information ``A^T W A - A^T W B (B^T W B)^-1 B^T W A`` of ``rows`` (m, 7) with weights
    ``w`` (m,) after the nuisance parameters of design ``nuisance`` (m, q)."""
    AW = rows * w[:, None]
    M = rows.T @ AW
    if nuisance is None or nuisance.shape[1] == 0:
        return M
    BWB = nuisance.T @ (nuisance * w[:, None])
    BWA = nuisance.T @ AW
    return M - BWA.T @ np.linalg.lstsq(BWB, BWA, rcond=None)[0]


def datum_information(X_m, extent_m: float, control_rows=(), centres=(),
                      centre_sigma_m=None, gnss=None, C_m=None, R_cam=None) -> np.ndarray:
    """The information (7 x 7) that the datum observations carry on the gauge of the image
    block (a similarity of every photo and point, which the images do not see), with
    their own nuisance parameters eliminated: a strip's GNSS shift (and drift) takes out
    the strip's mean (and linear trend) of the centres' motion, the boresight the common
    part of the attitudes' motion in the camera frames.

    The columns are the gauge parameters of :data:`GAUGE_MOTIONS` about the centroid of the
    points, the rotations and the scale in metres at ``extent_m`` (so every eigenvalue is
    in 1/m^2 and an eigenvector names a motion of the block about its middle).

    Parameters
    ----------
    X_m : ndarray, shape (n, 3)
        Points of the adjustment (the control rows index them).
    control_rows : list of (j, role, known, sigma)
    centres : array_like, shape (k, 3)
        Projection-centre priors (sigma ``centre_sigma_m``).
    gnss : aerotri.adjust.gnss.GnssSetup, optional
        GNSS positions (their strips, times and mode) and IMU attitudes.
    C_m, R_cam : ndarray, shapes (p, 3) and (p, 3, 3)
        The photos' centres and camera-to-ground rotations (gtsam camera frame), with
        ``gnss``.
    """
    L = float(extent_m)
    scale = np.r_[np.ones(3), np.full(4, 1.0 / L)]
    M = np.zeros((7, 7))
    X = np.asarray(X_m, float).reshape(-1, 3)
    mid = X.mean(axis=0) if len(X) else np.zeros(3)
    X = X - mid
    for j, role, _, sigma in control_rows:
        ax = list(AXES_OF_ROLE[role])
        A = gauge_points(X[j:j + 1])[0][ax] * scale
        M += _eliminate(A, 1.0 / np.asarray(sigma, float)[ax] ** 2, None)
    C = np.asarray(centres, float).reshape(-1, 3) - mid
    if len(C):
        A = gauge_points(C).reshape(-1, 7) * scale
        M += _eliminate(A, np.full(len(A), 1.0 / float(centre_sigma_m) ** 2), None)
    if gnss is not None:
        M += _gnss_information(gnss, np.asarray(C_m, float) - mid, scale)
        if len(gnss.imu_photo):
            M += _imu_information(gnss, np.asarray(R_cam, float), scale)
    return M


def _gnss_information(g, C, scale):
    M = np.zeros((7, 7))
    for s in range(len(g.strip_ids)):
        k = np.flatnonzero(g.strip == s)
        if not k.size:
            continue
        G = gauge_points(C[g.photo[k]]) * scale                    # (k, 3, 7)
        B = {"none": np.zeros((k.size, 0)), "shift": np.ones((k.size, 1)),
             "shift-drift": np.column_stack([np.ones(k.size), g.t[k]])}[g.mode]
        for a in range(3):
            M += _eliminate(G[:, a, :], 1.0 / g.sigma_m[k, a] ** 2, B)
    return M


def _imu_information(g, R_cam, scale):
    """Attitudes: a rotation r of the frame turns photo i by ``R_i^T r`` in its camera
    frame; the boresight (a-priori sigma) takes up the part common to every photo."""
    R = R_cam[g.imu_photo]
    A = np.zeros((len(R), 3, 7))
    A[:, :, 3:6] = np.swapaxes(R, 1, 2)
    A = (A * scale).reshape(-1, 7)
    w = np.tile(1.0 / np.asarray(g.imu_sigma_rad, float) ** 2, len(R))
    B = np.tile(-np.eye(3), (len(R), 1))
    # the boresight's prior: three more rows on the nuisance alone
    A = np.vstack([A, np.zeros((3, 7))])
    B = np.vstack([B, np.eye(3)])
    w = np.r_[w, np.full(3, 1.0 / max(float(g.boresight_sigma_rad), 1e-12) ** 2)]
    return _eliminate(A, w, B)


def undetermined_motions(M, extent_m: float):
    """The gauge motions the datum information ``M`` leaves undetermined: a list of
    (description, sigma in metres at the extent) for every eigenvalue whose sigma exceeds
    :data:`GAUGE_UNDETERMINED_SHARE` of the extent, strongest component named."""
    lam, vec = np.linalg.eigh(M)
    out = []
    for k in range(7):
        sig = np.inf if not lam[k] > 0 else 1.0 / np.sqrt(lam[k])
        if sig > GAUGE_UNDETERMINED_SHARE * extent_m:
            v = np.abs(vec[:, k])
            top = [GAUGE_MOTIONS[i] for i in np.argsort(-v)[:2] if v[i] > 0.3]
            out.append((" with ".join(top) or GAUGE_MOTIONS[int(np.argmax(v))], float(sig)))
    return out
