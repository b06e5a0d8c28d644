"""Model formation: space intersection of the rays of relatively oriented pairs, and the
precision of the model coordinates.  The one model class, :class:`StereoModel`, is what
chaining (:mod:`aerotri.chaining`) and the independent-model adjustment
(:mod:`aerotri.adjust.independent`) both take.

Model frame (as :class:`aerotri.relative.ROResult`): origin at the left projection centre;
in the 1st system x along the base and the left photo's omega = 0; in the 2nd system the
left photo frame (x along the left photo's x axis) with the base (1, b_y, b_z) b_x.
Units: the base length (default 1, unitless model) -- with ``base_length = B`` in mm the
model is at image scale.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.collinearity import jacobian_point
from aerotri.relative import lpi, solve_batch
from aerotri.relative.block import BlockRO

COVARIANCES = ("none", "intersection", "propagated")


@dataclass(frozen=True, eq=False)
class StereoModel:
    """One stereo model in its own frame: the points its relative orientation kept.

    Attributes
    ----------
    strip : str
    index : int
        0-based position of the model in its strip.
    left, right : str
        Photo ids.
    point_ids : tuple of str, shape (n,)
        The points of the model: used by the RO and intersected in front of both photos.
    XYZ : ndarray, shape (n, 3)
        Model coordinates, model units (base length 1 unless stated).
    C_left, C_right : ndarray, shape (3,)
        Projection centres in the model frame, model units (C_left = 0 when formed).
    R_left, R_right : ndarray, shape (3, 3)
        Photo-to-model rotations: model vector = R @ (x, y, -f).
    rejected : tuple of str
        Common points of the pair left out of the model (rejected by the RO, or rays that
        do not meet in front of the photos).
    y_parallax_mm : ndarray, shape (n,)
        Residual y-parallax of each point (rectified left minus right ordinate), mm.
    sigma0_mm : float
        RO standard error of unit weight, mm (NaN if unknown).
    f_mm, sigma_mm : float
        Camera constant and image precision the model was formed with, mm.
    cov : ndarray, shape (n, 3, 3), or None
        Covariance of each point from its own two rays (:func:`intersection_covariance`),
        model units squared; None when not asked for.
    full_cov : ndarray, shape (3 (n + 2), 3 (n + 2)), or None
        Joint covariance through the RO (:func:`propagated_model_covariance`), order: the
        n points, then C_left and C_right; None when not asked for or when it failed.
    """

    strip: str
    index: int
    left: str
    right: str
    point_ids: tuple[str, ...]
    XYZ: np.ndarray
    C_left: np.ndarray
    C_right: np.ndarray
    R_left: np.ndarray
    R_right: np.ndarray
    rejected: tuple[str, ...] = ()
    y_parallax_mm: np.ndarray | None = None
    sigma0_mm: float = float("nan")
    f_mm: float = float("nan")
    sigma_mm: float = float("nan")
    cov: np.ndarray | None = None
    full_cov: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "point_ids", tuple(map(str, self.point_ids)))
        object.__setattr__(self, "rejected", tuple(map(str, self.rejected)))
        X = np.array(self.XYZ, float).reshape(-1, 3)
        if len(X) != len(self.point_ids):
            raise ValueError("point_ids and XYZ must have the same length")
        object.__setattr__(self, "XYZ", X)
        for k in ("C_left", "C_right"):
            object.__setattr__(self, k, np.array(getattr(self, k), float).reshape(3))
        for k in ("R_left", "R_right"):
            object.__setattr__(self, k, np.array(getattr(self, k), float).reshape(3, 3))
        yp = np.zeros(len(X)) if self.y_parallax_mm is None else self.y_parallax_mm
        object.__setattr__(self, "y_parallax_mm", np.array(yp, float).reshape(len(X)))
        if self.cov is not None:
            object.__setattr__(self, "cov", np.array(self.cov, float).reshape(len(X), 3, 3))

    @property
    def label(self) -> str:
        """``model 2 (a-b)``: the model in messages."""
        return f"model {self.index + 1} ({self.left}-{self.right})"

    @property
    def name(self) -> str:
        """``strip:index``: the model in adjustment results (``Rejection.photo``)."""
        return f"{self.strip}:{self.index}"

    @property
    def centre_sigma(self) -> float:
        """Sigma of the projection centres in the model, model units (isotropic): the
        median planimetric sigma of its points (NaN without ``cov``)."""
        if self.cov is None or not len(self.cov):
            return float("nan")
        return float(np.sqrt(np.median(self.cov[:, 0, 0])))

    def __repr__(self) -> str:
        cov = "joint" if self.full_cov is not None else (
            "intersection" if self.cov is not None else "none")
        return (f"StereoModel(strip={self.strip!r}, {self.label}, {len(self.point_ids)} "
                f"points, {len(self.rejected)} rejected, cov={cov})")


def intersect(U_l, U_r, C_r):
    """Midpoints of the shortest segments between rays from 0 along U_l and from C_r along
    U_r.  U_l, U_r : (..., n, 3); C_r : (..., 3).  Returns points (..., n, 3), the ray
    parameters lambda, mu (..., n) and the gaps (..., n)."""
    C = np.broadcast_to(np.asarray(C_r, float)[..., None, :], U_l.shape)
    a = np.einsum("...i,...i->...", U_l, U_l)
    b = np.einsum("...i,...i->...", U_l, U_r)
    c = np.einsum("...i,...i->...", U_r, U_r)
    d = np.einsum("...i,...i->...", U_l, C)
    e = np.einsum("...i,...i->...", U_r, C)
    den = a * c - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        lam = (d * c - b * e) / den
        mu = (b * d - a * e) / den
    P_l = lam[..., None] * U_l
    P_r = C + mu[..., None] * U_r
    return 0.5 * (P_l + P_r), lam, mu, np.linalg.norm(P_l - P_r, axis=-1)


def intersect_rays(R_photo_to_ground, C_m, xy_mm, f_mm, point_idx, n_points: int,
                   min_eigenvalue: float | None = None):
    """Least-squares intersection of the image rays of many points at once (linear).

    Minimises the sum of squared distances of each point from its rays,
    ``sum (I - d d^T) (X - C) = 0`` over the rays of the point.

    Parameters
    ----------
    R_photo_to_ground : ndarray, shape (n, 3, 3)
        Rotation of the photo of each ray (photo to ground frame).
    C_m : ndarray, shape (n, 3)
        Projection centre of the photo of each ray.
    xy_mm : ndarray, shape (n, 2)
        Image coordinates reduced to the principal point.
    f_mm : ndarray, shape (n,)
    point_idx : ndarray of int, shape (n,)
        Point of each ray, 0 .. n_points - 1.
    n_points : int
    min_eigenvalue : float, optional
        Smallest eigenvalue of a point's normal matrix that counts as determined.  The
        smallest eigenvalue is about n sin^2 of the angle between the rays; the default is
        1e-6 per ray (rays about 1 mrad apart).

    Returns
    -------
    XYZ_m : ndarray, shape (n_points, 3)
        NaN for points on fewer than two rays or with near-parallel rays.
    """
    d = np.einsum("nij,nj->ni", R_photo_to_ground,
                  np.column_stack([xy_mm, -np.asarray(f_mm, float)]))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    P = np.eye(3) - d[:, :, None] * d[:, None, :]
    A = np.zeros((n_points, 3, 3))
    b = np.zeros((n_points, 3))
    np.add.at(A, point_idx, P)
    np.add.at(b, point_idx, np.einsum("nij,nj->ni", P, C_m))
    n = np.bincount(point_idx, minlength=n_points)
    limit = 1e-6 * np.maximum(n, 1) if min_eigenvalue is None else min_eigenvalue
    ok = (n >= 2) & (np.linalg.eigvalsh(A)[:, 0] > limit)
    X = np.full((n_points, 3), np.nan)
    if ok.any():
        X[ok] = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    return X


def _rays(xy_mm, f_mm):
    """Photo rays (x, y, -f), shape (k, n, 3), of image points (k, n, 2) and f (k,)."""
    xy = np.asarray(xy_mm, float)
    f = np.broadcast_to(np.asarray(f_mm, float)[:, None], xy.shape[:2])
    return np.concatenate([xy, -f[..., None]], axis=-1)


def intersect_models(xy_left_mm, xy_right_mm, f_mm, results, mask=None,
                     base_length: float = 1.0, bx: float | None = None):
    """Space intersection of k relatively oriented models at once (a pair is a batch of 1).

    Parameters
    ----------
    xy_left_mm, xy_right_mm : array_like, shape (k, n, 2), mm
        The (padded) points given to the RO, same order.
    f_mm : array_like, shape (k,), mm
    results : sequence of k ROResult
        Successful relative orientations.
    mask : array_like of bool, shape (k, n), optional
        False for padding rows (their outputs are meaningless).
    base_length : float
        Length of the base |C_right - C_left| in model units (default 1).
    bx : float, optional
        Instead of the length, the x component of the base (C_right = bx (1, b_y, b_z),
        the dependent-pair convention with b_x fixed).

    Returns
    -------
    XYZ : ndarray, shape (k, n, 3)
        Midpoint of the shortest segment between the two rays, model units; NaN where
        the rays do not meet in front of both photos.
    C_right : ndarray, shape (k, 3)
    y_parallax_mm : ndarray, shape (k, n)
    gap : ndarray, shape (k, n)
        Length of the shortest segment between the rays, model units.

    Raises
    ------
    DegenerateGeometryError
        If a relative orientation failed.
    """
    for r in results:
        if not r.ok:
            raise DegenerateGeometryError(f"cannot form a model from a failed relative "
                                          f"orientation: {r.reason}", code="model.ro_failed")
    XL = np.asarray(xy_left_mm, float)
    XR = np.asarray(xy_right_mm, float)
    f = np.asarray(f_mm, float).reshape(-1)
    valid = np.ones(XL.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    R_l = np.array([r.R_left for r in results], float).reshape(-1, 3, 3)
    R_r = np.array([r.R_right for r in results], float).reshape(-1, 3, 3)
    U_l = _rays(XL, f) @ np.swapaxes(R_l, 1, 2)
    U_r = _rays(XR, f) @ np.swapaxes(R_r, 1, 2)
    d = np.array([r.base_dir for r in results], float).reshape(-1, 3)
    C_r = float(bx) * d / d[:, :1] if bx is not None else float(base_length) * d
    XYZ, lam, mu, gap = intersect(U_l, U_r, C_r)
    front = (lam > 0) & (mu > 0)
    # the coplanarity condition does not fix the sign of the base: if the rays meet
    # behind the photos, the right photo is on the other side
    XYZ2, lam2, mu2, gap2 = intersect(U_l, U_r, -C_r)
    front2 = (lam2 > 0) & (mu2 > 0)
    flip = (front2 & valid).sum(axis=1) > (front & valid).sum(axis=1)
    C_r = np.where(flip[:, None], -C_r, C_r)
    XYZ = np.where(flip[:, None, None], XYZ2, XYZ)
    gap = np.where(flip[:, None], gap2, gap)
    front = np.where(flip[:, None], front2, front)
    XYZ[~front] = np.nan
    X = np.concatenate([XL, XR], -1)
    ypar = np.zeros(XL.shape[:2])
    systems = np.array([r.system for r in results], object)
    for system in dict.fromkeys(systems):
        sel = np.flatnonzero(systems == system)
        theta = np.array([results[i].theta for i in sel], float)
        ypar[sel] = lpi.residual(theta, X[sel], f[sel, None], system)
    return XYZ, C_r, ypar, gap


def form_models(block_ro: BlockRO, *, base_length: float = 1.0,
                covariance: str = "none") -> tuple[StereoModel, ...]:
    """The model coordinates of every successful model of a block's relative orientation,
    all intersected in one batch.

    Parameters
    ----------
    block_ro : aerotri.relative.block.BlockRO
        From :func:`aerotri.relative.block.orient_block`.  Failed models are skipped
        (``block_ro.failed`` names them; the caller decides what a failure means).
    base_length : float
        Base length of every model, model units.
    covariance : {"none", "intersection", "propagated"}
        ``intersection``: each point's covariance from its own two rays (``cov``);
        ``propagated``: also the joint covariance through the RO (``full_cov``, None for
        a model where a perturbed RO failed).

    Returns
    -------
    tuple of StereoModel
        In the order of ``block_ro``; only the points the RO kept and whose rays meet in
        front of both photos, the others in ``rejected``.
    """
    if covariance not in COVARIANCES:
        raise ValueError(f"unknown covariance {covariance!r}; valid: {', '.join(COVARIANCES)}")
    ok = [m for m in block_ro if m.ok]
    if not ok:
        return ()
    n = max(len(m.point_ids) for m in ok)
    XL, XR = np.zeros((len(ok), n, 2)), np.zeros((len(ok), n, 2))
    mask = np.zeros((len(ok), n), bool)
    for i, m in enumerate(ok):
        k = len(m.point_ids)
        XL[i, :k], XR[i, :k], mask[i, :k] = m.xy_left_mm, m.xy_right_mm, True
    f = np.array([m.f_mm for m in ok], float)
    XYZ, C_r, ypar, _ = intersect_models(XL, XR, f, [m.result for m in ok], mask,
                                         base_length=base_length)
    out = []
    for i, m in enumerate(ok):
        k = len(m.point_ids)
        # a point whose rays do not meet in front of the cameras cannot be used either
        used = np.asarray(m.result.used, bool)[:k] & np.all(np.isfinite(XYZ[i, :k]), axis=1)
        X = XYZ[i, :k][used]
        cov = full = None
        if covariance != "none":
            cov = intersection_covariance(m.result.R_left, m.result.R_right, np.zeros(3),
                                          C_r[i], X, m.f_mm, m.sigma_mm)
        if covariance == "propagated":
            full = propagated_model_covariance(
                m.xy_left_mm[used], m.xy_right_mm[used], m.f_mm,
                replace(block_ro.options, sigma_mm=m.sigma_mm), m.sigma_mm, base_length)
        out.append(StereoModel(
            m.strip, m.index, m.left, m.right,
            tuple(p for p, u in zip(m.point_ids, used) if u), X, np.zeros(3), C_r[i],
            m.result.R_left, m.result.R_right,
            rejected=tuple(p for p, u in zip(m.point_ids, used) if not u),
            y_parallax_mm=ypar[i, :k][used], sigma0_mm=float(m.result.sigma0_mm),
            f_mm=m.f_mm, sigma_mm=m.sigma_mm, cov=cov, full_cov=full))
    return tuple(out)


def intersection_covariance(R_left, R_right, C_left, C_right, XYZ, f_mm, sigma_mm):
    """Covariance of intersected model points from the image-coordinate precision.

    The relative orientation is held fixed (its own error is common to all points of a
    model and is left out); the four collinearity equations of the point are linearised
    in its coordinates, ``cov = sigma^2 (A^T A)^-1``.

    Parameters
    ----------
    R_left, R_right : ndarray, shape (3, 3)
        Photo-to-model rotations.
    C_left, C_right : ndarray, shape (3,)
    XYZ : ndarray, shape (n, 3)
    f_mm, sigma_mm : float

    Returns
    -------
    cov : ndarray, shape (n, 3, 3), model units squared
    """
    XYZ = np.asarray(XYZ, float).reshape(-1, 3)
    A = np.concatenate([jacobian_point(R, C, XYZ, f_mm)
                        for R, C in ((R_left, C_left), (R_right, C_right))], axis=1)  # (n, 4, 3)
    N = np.einsum("nki,nkj->nij", A, A) / sigma_mm ** 2
    return np.linalg.inv(N)


def propagated_model_covariance(xl_mm, xr_mm, f_mm, ro_options, sigma_mm: float,
                                base_length: float = 1.0, h_mm: float = 1e-3):
    """Joint covariance of a model's coordinates from the image precision, through the
    whole model formation (relative orientation with its weights, then intersection).

    Every image coordinate of the model is perturbed by +-h and the model re-formed (one
    batched RO of 8 n models, reject = none on the points given); central differences
    give J = d(model coordinates)/d(image coordinates) and ``cov = sigma^2 J J^T``.  The
    result is exact to first order, includes the correlations the relative orientation
    puts between the points of a model, and is singular in the seven directions of the
    model's datum (left centre at 0, base of length ``base_length`` along the base, the
    system's fixed angle).

    Parameters
    ----------
    xl_mm, xr_mm : ndarray, shape (n, 2)
        The points that formed the model (used ones only).
    f_mm : float
    ro_options : ROOptions
    sigma_mm : float
    base_length : float
    h_mm : float

    Returns
    -------
    cov : ndarray, shape (3 (n + 2), 3 (n + 2)) or None when a perturbed RO failed
        Order: points, C_left, C_right.
    """
    xl = np.asarray(xl_mm, float)
    xr = np.asarray(xr_mm, float)
    n = len(xl)
    K = 4 * n
    obs = np.concatenate([xl, xr], axis=1)                     # (n, 4)
    d = (h_mm * np.eye(K)).reshape(K, n, 4)
    pert = np.concatenate([obs[None] + d, obs[None] - d])      # (2K, n, 4)
    sol = solve_batch(pert[..., :2], pert[..., 2:], f_mm, replace(ro_options, reject="none"))
    if not all(r.ok for r in sol):
        return None
    R_l = np.array([r.R_left for r in sol])
    R_r = np.array([r.R_right for r in sol])
    f = np.full(2 * K, float(f_mm))
    U_l = _rays(pert[..., :2], f) @ np.swapaxes(R_l, -1, -2)
    U_r = _rays(pert[..., 2:], f) @ np.swapaxes(R_r, -1, -2)
    b = np.array([r.base_dir for r in sol], float)
    C_r = base_length * b / np.linalg.norm(b, axis=1, keepdims=True)
    XYZ = intersect(U_l, U_r, C_r)[0]                          # (2K, n, 3)
    vec = np.concatenate([XYZ.reshape(2 * K, 3 * n), np.zeros((2 * K, 3)), C_r], axis=1)
    J = (vec[:K] - vec[K:]) / (2.0 * h_mm)                     # (K, 3 (n + 2))
    if not np.all(np.isfinite(J)):
        return None
    return sigma_mm ** 2 * J.T @ J
