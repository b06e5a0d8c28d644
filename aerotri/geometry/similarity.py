"""Weighted 7-parameter spatial similarity (Helmert) transformation, one implementation.

The model is ::

    X_target = T + s * R @ x_source,      R = Rx(omega) Ry(phi) Rz(kappa)

with the rotation convention of :mod:`aerotri.geometry.rotations` (R maps source-frame vectors to
target-frame vectors; DeWitt's 3DCONF writes the same thing as ``X = s M^T x + T``).

Estimation, :func:`fit_similarity_batch` of k problems at once (:func:`fit_similarity` is
a batch of one):

1. a closed-form start: Umeyama (:func:`umeyama`) on the points known in all three axes
   (weighted);
   when fewer than three such points exist (horizontal-only and vertical-only control),
   a plane Helmert fit on the horizontally known points for s, kappa, T_x, T_y and the
   mean height offset for T_z, tilts zero (a strip or model frame has z roughly up);
2. weighted Gauss-Newton on (T, omega, phi, kappa, s) with per-axis weights, so a
   horizontal point enters with its X and Y only and a vertical point with Z only
   (weight 0 = coordinate not used);
3. optional robust reweighting (Huber, :func:`aerotri.geometry.robust.huber_weight`) of
   whole points by their standardised residual.

Residuals are minimised in the target space.  To minimise in the source space (the
source coordinates being the observations, as some implementations do), fit the inverse
direction and call :meth:`Similarity.inverse`.

Both centroids are removed before the iteration so that large map coordinates do not
spoil the conditioning; the covariance is propagated back to T at the target origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from aerotri.geometry.robust import HUBER_K_START, huber_weight, sigma0
from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix, rot_x, rot_y, rot_z

PARAMETERS = ("T_x", "T_y", "T_z", "omega", "phi", "kappa", "scale")
"""Order of the parameters in :attr:`SimilarityFit.covariance`."""


@dataclass(frozen=True)
class Similarity:
    """``X = T + scale * R @ x``.

    Attributes
    ----------
    scale : float
    R : ndarray, shape (3, 3)
        Rotation source frame -> target frame.
    T : ndarray, shape (3,)
        Translation, target units.
    """

    scale: float
    R: np.ndarray
    T: np.ndarray

    def __post_init__(self):
        R = np.array(self.R, float).reshape(3, 3)
        T = np.array(self.T, float).reshape(3)
        R.flags.writeable = False
        T.flags.writeable = False
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "T", T)
        object.__setattr__(self, "scale", float(self.scale))

    @classmethod
    def identity(cls) -> Similarity:
        return cls(1.0, np.eye(3), np.zeros(3))

    @classmethod
    def from_opk(cls, scale, omega_rad, phi_rad, kappa_rad, T) -> Similarity:
        return cls(scale, opk_to_matrix(omega_rad, phi_rad, kappa_rad), T)

    @property
    def opk_rad(self) -> np.ndarray:
        """(omega, phi, kappa) of R, radians, shape (3,)."""
        return matrix_to_opk(self.R)

    def apply(self, xyz) -> np.ndarray:
        """Transform points, shape (..., 3) -> (..., 3)."""
        xyz = np.asarray(xyz, float)
        return self.T + self.scale * xyz @ self.R.T

    def rotate(self, R_in) -> np.ndarray:
        """Carry rotations into the target frame: ``R @ R_in``, shape (..., 3, 3)."""
        return self.R @ np.asarray(R_in, float)

    def inverse(self) -> Similarity:
        Rt = self.R.T
        return Similarity(1.0 / self.scale, Rt, -(Rt @ self.T) / self.scale)

    def compose(self, inner: Similarity) -> Similarity:
        """The transformation ``self(inner(x))``."""
        return Similarity(self.scale * inner.scale, self.R @ inner.R,
                          self.T + self.scale * self.R @ inner.T)


@dataclass(frozen=True)
class SimilarityFit:
    """Result of :func:`fit_similarity` (one problem of :func:`fit_similarity_batch`).

    Attributes
    ----------
    ok : bool
        False when the points do not determine the transformation; ``reason`` says why
        and ``transform`` is the identity.
    reason : str
    transform : Similarity
    residuals : ndarray, shape (n, 3)
        ``transform(source) - target`` (NaN where the weight is 0); target units.
    sigma0 : float
        A-posteriori standard error of unit weight, ``sqrt(v' P v / r)`` (NaN when r = 0).
    redundancy : int
        Number of used coordinates minus 7.
    covariance : ndarray, shape (7, 7)
        Of (T_x, T_y, T_z, omega, phi, kappa, scale): ``sigma0**2 N^-1`` (or ``N^-1``
        when there is no redundancy), T referring to the target origin.
    robust_weights : ndarray, shape (n,)
        Final robust weight factor of each point (1 without robust estimation).
    iterations : int
    """

    ok: bool
    reason: str
    transform: Similarity
    residuals: np.ndarray
    sigma0: float
    redundancy: int
    covariance: np.ndarray
    robust_weights: np.ndarray
    iterations: int = 0
    warnings: list = field(default_factory=list)

    def __bool__(self):
        return self.ok

    @property
    def sigmas(self) -> dict:
        """Standard deviations of the parameters, by name (angles in radians)."""
        return dict(zip(PARAMETERS, np.sqrt(np.diag(self.covariance))))


MEDIAN_POINT_RMS = 0.89
"""Median of the per-point RMS ``sqrt(v' P v / 3)`` of a normal sample, in sigmas (three
axes): the robust scale of the Huber reweighting is that median over this."""

MAX_CONDITION = 1e12
"""Largest condition number of the scaled normal matrix of a determined fit."""

_UNDETERMINED = "the points do not determine all 7 parameters"


def umeyama(source, target, weights=None):
    """Weighted closed-form similarity ``target = T + s R source`` (Umeyama 1991).

    Parameters
    ----------
    source, target : array_like, shape (..., n, 3)
        Corresponding points (no NaN; rows of weight 0 take no part).
    weights : array_like, shape (..., n), optional
        Weight of each point (default 1); a positive sum per problem.

    Returns
    -------
    s : ndarray, shape (...)
        Scale.
    R : ndarray, shape (..., 3, 3)
        Rotation source frame -> target frame (det +1).
    T : ndarray, shape (..., 3)
        Translation, target units.
    """
    x, X = np.asarray(source, float), np.asarray(target, float)
    if weights is None:
        # plain means and sums (the weighted form with w = 1/n rounds differently)
        n = x.shape[-2]
        mx, mX = x.mean(axis=-2), X.mean(axis=-2)
        dx, dX = x - mx[..., None, :], X - mX[..., None, :]
        S = np.swapaxes(dX, -1, -2) @ dx / n
        var_x = np.sum(dx ** 2, axis=(-2, -1)) / n
    else:
        wn = np.asarray(weights, float)
        wn = wn / wn.sum(axis=-1, keepdims=True)
        mx = np.einsum("...n,...nj->...j", wn, x)
        mX = np.einsum("...n,...nj->...j", wn, X)
        dx, dX = x - mx[..., None, :], X - mX[..., None, :]
        S = np.einsum("...ni,...nj->...ij", dX * wn[..., None], dx)
        var_x = np.einsum("...n,...n->...", wn, np.sum(dx * dx, axis=-1))
    U, D, Vt = np.linalg.svd(S)
    sgn = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    E = np.zeros(sgn.shape + (3, 3))
    E[..., 0, 0] = E[..., 1, 1] = 1.0
    E[..., 2, 2] = np.where(sgn == 0, 1.0, sgn)
    R = U @ E @ Vt
    s = np.einsum("...ii->...", D[..., :, None] * np.eye(3) @ E) / var_x
    return s, R, mX - ((s[..., None, None] * R) @ mx[..., :, None])[..., 0]


def _cond_spd(Ns):
    """2-norm condition number of symmetric positive semi-definite matrices (..., m, m):
    the ratio of the extreme eigenvalues (their singular values), inf when singular."""
    ev = np.linalg.eigvalsh(Ns)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.abs(ev[..., -1]) / np.abs(ev[..., 0])
    return np.where(np.isfinite(c), c, np.inf)


def _fail(n, reason):
    return SimilarityFit(False, reason, Similarity.identity(), np.full((n, 3), np.nan),
                         float("nan"), 0, np.full((7, 7), np.nan), np.ones(n))


def _jacobian(x, s, ang):
    """d(T + s R x)/d(T, omega, phi, kappa, s) of k problems: x (k, n, 3), s (k,),
    ang (k, 3).  Returns J (k, n, 3, 7) and R (k, 3, 3)."""
    Rx, Ry, Rz = _axes(ang)
    Gx = np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]], float)   # d rot_x / d angle at 0
    Gy = np.array([[0, 0, 1], [0, 0, 0], [-1, 0, 0]], float)
    Gz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 0]], float)
    RyRz = Ry @ Rz
    R = Rx @ RyRz
    dR = (Gx @ R, Rx @ Gy @ RyRz, Rx @ Ry @ Gz @ Rz)
    k, n = x.shape[:2]
    J = np.zeros((k, n, 3, 7))
    J[:, :, :, :3] = np.eye(3)
    for a in range(3):
        J[:, :, :, 3 + a] = s[:, None, None] * x @ np.swapaxes(dR[a], 1, 2)
    J[:, :, :, 6] = x @ np.swapaxes(R, 1, 2)
    return J, R


def _axes(ang):
    """The factors Rx(omega), Ry(phi), Rz(kappa) of k rotations, ang (k, 3)."""
    return rot_x(ang[:, 0]), rot_y(ang[:, 1]), rot_z(ang[:, 2])


def _rotation(ang):
    """``Rx (Ry Rz)`` of k rotations, shape (k, 3, 3) (the product as :func:`_jacobian`
    forms it)."""
    Rx, Ry, Rz = _axes(ang)
    return Rx @ (Ry @ Rz)


def _residuals(p, xc, Xc, R):
    """``T + s R x - X`` of k problems, shape (k, n, 3)."""
    return p[:, None, :3] + p[:, 6, None, None] * xc @ np.swapaxes(R, 1, 2) - Xc


def _row_median(q, valid):
    """Median of the valid entries of each row of q (k, n), as np.median of each row's
    valid entries (NaN for a row without any)."""
    srt = np.sort(np.where(valid, q, np.inf), axis=1)
    c = valid.sum(axis=1)
    rows = np.arange(len(q))
    lo = srt[rows, np.maximum((c - 1) // 2, 0)]
    hi = srt[rows, np.maximum(c // 2, 0)]
    with np.errstate(invalid="ignore"):
        med = np.where(c % 2 == 1, lo, (lo + hi) / 2)
    return np.where(c > 0, med, np.nan)


def _prepare(source, target, weights, robust, mask):
    """Arrays of :func:`fit_similarity_batch`, checked: x, X (k, n, 3), W (k, n, 3)
    (0 on padding and non-finite coordinates), mask (k, n), huber (k,)."""
    x = np.asarray(source, float)
    X = np.asarray(target, float)
    k, n = x.shape[:2]
    if X.shape[:2] != (k, n):
        raise ValueError("source and target must have the same number of points")
    mask = np.ones((k, n), bool) if mask is None else np.asarray(mask, bool)
    W = np.ones((k, n)) if weights is None else np.asarray(weights, float)
    if W.ndim == 2:
        W = np.repeat(W[:, :, None], 3, axis=2)
    finite = np.isfinite(X) & np.isfinite(x).all(axis=2, keepdims=True)
    W = np.where(mask[:, :, None] & finite, W, 0.0)
    if np.any(W < 0):
        raise ValueError("weights must be >= 0")
    robust = [robust] * k if isinstance(robust, str) else list(robust)
    if not set(robust) <= {"none", "huber"}:
        bad = robust[0] if len(set(robust)) == 1 else sorted(set(robust))
        raise ValueError(f"robust must be 'none' or 'huber', got {bad!r}")
    return x, X, W, mask, np.array([r == "huber" for r in robust], bool)


def _centred(x, X, W, mask):
    """Both centroids removed (the gauge of the iteration, undone at the end): xc, Xc
    (k, n, 3, padding rows at the centroid: no influence on the start, the step size or
    the sums), cx, cX (k, 3)."""
    x = np.where(np.isfinite(x), x, 0.0)
    X0 = np.where(W > 0, X, 0.0)
    wpt = W.sum(axis=2)
    cx = np.einsum("kn,knj->kj", wpt, x) / np.maximum(wpt.sum(axis=1), 1e-300)[:, None]
    wsum = W.sum(axis=1)
    cX = np.where(wsum > 0, np.einsum("knj,knj->kj", W, X0) / np.where(wsum > 0, wsum, 1.0),
                  0.0)
    xc = np.where(mask[:, :, None], x - cx[:, None, :], 0.0)
    Xc = np.where(W > 0, X0 - cX[:, None, :], 0.0)
    return xc, Xc, cx, cX


def _start(xc, Xc, W, reason):
    """Closed-form initial values (k, 7) of (T, omega, phi, kappa, s): Umeyama on the
    fully known points (three or more, not on a line), else the plane start
    (:func:`_plane_start`); ``reason`` (k,) gets why a problem has none."""
    k = len(xc)
    p = np.zeros((k, 7))
    full = np.all(W > 0, axis=2)
    nf = full.sum(axis=1)
    spatial = (reason == "") & (nf >= 3)
    c = np.flatnonzero(spatial)
    if c.size:
        # three or more full points, not on a line
        mxf = np.einsum("kn,knj->kj", full[c], xc[c]) / nf[c, None]
        xf = np.where(full[c, :, None], xc[c] - mxf[:, None, :], 0.0)
        sv = np.linalg.svd(xf, compute_uv=False)
        spatial[c] = sv[:, 1] > 1e-9 * np.maximum(1.0, np.abs(xf).max(axis=(1, 2)))
    idx = np.flatnonzero(spatial)
    if idx.size:
        wf = np.where(full[idx], W[idx].min(axis=2), 0.0)
        s, R0, T = umeyama(xc[idx], Xc[idx], wf)
        p[idx] = np.concatenate([T, matrix_to_opk(R0), s[:, None]], axis=1)
    for i in np.flatnonzero((reason == "") & ~spatial):
        start, reason[i] = _plane_start(xc[i], Xc[i], W[i])
        if start is not None:
            s, R0, T = start
            p[i] = np.concatenate([T, matrix_to_opk(R0), [s]])
    return p


def _plane_start(x, X, W):
    """Start of one problem without three full points not on a line: a plane Helmert fit
    on the horizontally known points for s, kappa, T_x, T_y and the mean height offset for
    T_z, tilts zero (a strip or model frame has z roughly up).  Returns ((s, R, T), "")
    or (None, reason)."""
    full = np.all(W > 0, axis=1)
    hor = (W[:, 0] > 0) & (W[:, 1] > 0)
    ver = W[:, 2] > 0
    if hor.sum() < 2 or not ver.any():
        return None, (f"too little control: {int(full.sum())} full, {int(hor.sum())} "
                      f"horizontally and {int(ver.sum())} vertically known points; a spatial "
                      "similarity needs 3 full points, or 2 horizontal and 3 vertical ones, "
                      "not on a line")
    # plane Helmert on the horizontal points: X + iY = c (x + iy) + t
    z = x[hor, 0] + 1j * x[hor, 1]
    Z = X[hor, 0] + 1j * X[hor, 1]
    wh = np.minimum(W[hor, 0], W[hor, 1])
    zm, Zm = np.average(z, weights=wh), np.average(Z, weights=wh)
    den = np.sum(wh * np.abs(z - zm) ** 2)
    if den <= 0:
        return None, "the horizontally known points coincide: scale and azimuth undetermined"
    c = np.sum(wh * np.conj(z - zm) * (Z - Zm)) / den
    s = abs(c)
    tz = np.average(X[ver, 2] - s * x[ver, 2], weights=W[ver, 2])
    t = Zm - c * zm
    return (s, rot_z(np.angle(c)), np.array([t.real, t.imag, tz])), ""


def _gauss_newton(xc, Xc, Wr, p, live, reason, iters, *, max_iter, tol):
    """Weighted Gauss-Newton of the ``live`` problems (k,) in place on p (k, 7), each until
    its own largest relative update is below ``tol``; an undetermined problem gets its
    reason and leaves."""
    live = live.copy()
    size = np.maximum(1.0, np.abs(xc).max(axis=(1, 2), initial=0.0) * p[:, 6])
    for _ in range(max_iter):
        idx = np.flatnonzero(live)
        if not idx.size:
            break
        iters[idx] += 1
        J, R = _jacobian(xc[idx], p[idx, 6], p[idx, 3:6])
        Jf = J.reshape(len(idx), -1, 7)
        wf = Wr[idx].reshape(len(idx), -1)
        v = _residuals(p[idx], xc[idx], Xc[idx], R).reshape(len(idx), -1)
        N = np.einsum("kri,krj->kij", Jf, Jf * wf[:, :, None])
        g = np.einsum("kri,kr->ki", Jf, wf * v)
        d = np.sqrt(np.einsum("kii->ki", N))
        zero = np.any(d <= 0, axis=1)
        d = np.where(zero[:, None], 1.0, d)
        Ns = N / (d[:, :, None] * d[:, None, :])
        flat = ~zero & (_cond_spd(Ns) > MAX_CONDITION)
        reason[idx[zero]] = _UNDETERMINED
        reason[idx[flat]] = _UNDETERMINED + " (collinear or too few in some axis)"
        ok = ~(zero | flat)
        live[idx[~ok]] = False
        idx, Ns, g, d = idx[ok], Ns[ok], g[ok], d[ok]
        dp = -np.linalg.solve(Ns, (g / d)[..., None])[..., 0] / d
        p[idx] = p[idx] + dp
        step = np.maximum(np.maximum(np.abs(dp[:, :3]).max(axis=1, initial=0.0) / size[idx],
                                     np.abs(dp[:, 3:6]).max(axis=1, initial=0.0)),
                          np.abs(dp[:, 6]) / np.abs(p[idx, 6]))
        live[idx[step < tol]] = False


def _huber_weights(v, W, huber_k):
    """Huber weights (k, n) of whole points from their residuals v (k, n, 3) and whether
    each problem has a scale (the median per-point RMS over :data:`MEDIAN_POINT_RMS`)."""
    npt = np.maximum((W > 0).sum(axis=2), 1)
    q = np.sqrt(np.sum(W * v * v, axis=2) / npt)
    s0 = _row_median(q, (W > 0).any(axis=2)) / MEDIAN_POINT_RMS
    scaled = s0 > 0
    return huber_weight(q / np.where(scaled, s0, 1.0)[:, None], huber_k), scaled


def _estimate(xc, Xc, W, p, huber, reason, *, huber_k, max_iter, tol):
    """Gauss-Newton, then (Huber problems) reweighting until the weights settle (at most
    20 rounds).  Returns the robust weights (k, n) and the iterations (k,)."""
    k, n = xc.shape[:2]
    rw = np.ones((k, n))
    iters = np.zeros(k, int)
    live = reason == ""
    for _outer in range(20 if huber.any() else 1):
        if not live.any():
            break
        _gauss_newton(xc, Xc, W * rw[:, :, None], p, live, reason, iters,
                      max_iter=max_iter, tol=tol)
        live &= (reason == "") & huber
        idx = np.flatnonzero(live)
        if not idx.size:
            break
        v = _residuals(p[idx], xc[idx], Xc[idx], _rotation(p[idx, 3:6]))
        new, scaled = _huber_weights(v, W[idx], huber_k)
        same = np.all(np.abs(new - rw[idx]) <= 1e-6 + 1e-5 * np.abs(rw[idx]), axis=1)
        rw[idx[scaled]] = new[scaled]
        live[idx[~scaled | same]] = False
    return rw, iters


def _fits(xc, Xc, cx, cX, W, p, rw, iters, good):
    """SimilarityFit of the problems ``good`` (indices), in the original origins; the
    covariance propagated to T at the target origin."""
    Wr = W[good] * rw[good, :, None]
    J, R = _jacobian(xc[good], p[good, 6], p[good, 3:6])
    v = _residuals(p[good], xc[good], Xc[good], R)
    Jf = J.reshape(len(good), -1, 7)
    Q = np.linalg.inv(np.einsum("kri,krj->kij", Jf, Jf * Wr.reshape(len(good), -1)[:, :, None]))
    r = (W[good] > 0).sum(axis=(1, 2)) - 7
    s0 = sigma0(np.sum(Wr * v * v, axis=(1, 2)), r)
    C = Q * np.where(r > 0, s0 ** 2, 1.0)[:, None, None]
    sc = p[good, 6]
    # back to the original origins: T = cX + T' - s R cx
    T_final = cX[good] + p[good, :3] - sc[:, None] * np.einsum("kij,kj->ki", R, cx[good])
    Jc, _ = _jacobian(cx[good, None, :], sc, p[good, 3:6])
    Jt = np.zeros((len(good), 7, 7))
    Jt[:, :3, :3] = np.eye(3)
    Jt[:, :3, 3:] = -Jc[:, 0, :, 3:]
    Jt[:, 3:, 3:] = np.eye(4)
    C = Jt @ C @ np.swapaxes(Jt, 1, 2)
    res = np.where(W[good] > 0, v, np.nan)
    return [SimilarityFit(True, "", Similarity(sc[a], R[a], T_final[a]), res[a], float(s0[a]),
                          int(r[a]), C[a], rw[i].copy(), int(iters[i]))
            for a, i in enumerate(good)]


def fit_similarity_batch(source, target, weights=None, robust="none", mask=None, *,
                         huber_k: float = HUBER_K_START, max_iter: int = 50,
                         tol: float = 1e-13, min_redundancy: int = 0) -> list:
    """Estimate ``target = T + s R source`` of k independent problems at once.

    Parameters
    ----------
    source, target : array_like, shape (k, n, 3)
        Corresponding points, stacked and padded; target coordinates whose weight is 0
        may be NaN, padding rows are arbitrary.
    weights : array_like, shape (k, n) or (k, n, 3), optional
        Weight (inverse variance, target units) of each target coordinate; 0 = the
        coordinate is not known (horizontal-only or vertical-only control).  Default 1.
    robust : {"none", "huber"} or sequence of them, shape (k,)
        Iteratively reweight whole points: a point whose standardised residual
        (``sqrt(v' P v / k)`` over k used axes, divided by a median-based robust scale)
        exceeds ``huber_k`` gets its weights scaled by ``huber_k / that``.
    mask : array_like of bool, shape (k, n), optional
        True on the rows of each problem, False on padding (default: all rows).
    max_iter : int
        Gauss-Newton iterations per (re)weighting.
    tol : float
        Convergence: largest relative parameter update.
    min_redundancy : int
        Fail unless the used coordinates exceed 7 by at least this.

    Returns
    -------
    list of SimilarityFit, length k
        Problem i's fit on its rows ``mask[i]`` (residuals and robust weights in that
        order); ``ok=False`` and a reason where the points do not determine the 7
        parameters.
    """
    x, X, W, mask, huber = _prepare(source, target, weights, robust, mask)
    m = (W > 0).sum(axis=(1, 2))
    reason = np.array([f"too little control: {c} known coordinates for 7 parameters "
                       f"(need {7 + min_redundancy})" if c - 7 < min_redundancy else ""
                       for c in m], object)
    xc, Xc, cx, cX = _centred(x, X, W, mask)
    p = _start(xc, Xc, W, reason)
    rw, iters = _estimate(xc, Xc, W, p, huber, reason, huber_k=huber_k, max_iter=max_iter,
                          tol=tol)
    good = np.flatnonzero(reason == "")
    out = dict(zip(good, _fits(xc, Xc, cx, cX, W, p, rw, iters, good) if good.size else []))
    return [_crop(out[i], mask[i]) if i in out else _fail(int(mask[i].sum()), reason[i])
            for i in range(len(x))]


def _crop(fit: SimilarityFit, rows) -> SimilarityFit:
    """A fit's residuals and robust weights on its own rows (no padding)."""
    return replace(fit, residuals=fit.residuals[rows], robust_weights=fit.robust_weights[rows])


def fit_similarity(source, target, weights=None, *, robust: str = "none",
                   huber_k: float = HUBER_K_START, max_iter: int = 50, tol: float = 1e-13,
                   min_redundancy: int = 0) -> SimilarityFit:
    """:func:`fit_similarity_batch` of one problem.

    Parameters
    ----------
    source, target : array_like, shape (n, 3)
    weights : array_like, shape (n,) or (n, 3), optional
    robust : {"none", "huber"}
    huber_k, max_iter, tol, min_redundancy :
        As in :func:`fit_similarity_batch`.

    Returns
    -------
    SimilarityFit
        With ``ok=False`` and a reason when the points do not determine the 7 parameters.
    """
    x = np.asarray(source, float).reshape(-1, 3)
    X = np.asarray(target, float).reshape(-1, 3)
    if len(X) != len(x):
        raise ValueError("source and target must have the same number of points")
    W = None if weights is None else np.asarray(weights, float)[None]
    return fit_similarity_batch(x[None], X[None], W, [robust], huber_k=huber_k,
                                max_iter=max_iter, tol=tol, min_redundancy=min_redundancy)[0]
