"""Weighted 7-parameter spatial similarity (Helmert) transformation.

The model is ::

    X_target = T + s * R @ x_source,      R = Rx(omega) Ry(phi) Rz(kappa)

with the rotation convention of :mod:`aerotri.geometry.rotations` (R maps source-frame vectors to
target-frame vectors; DeWitt's 3DCONF writes the same thing as ``X = s M^T x + T``).

Estimation, :func:`fit_similarity`:

1. a closed-form start: Horn/Umeyama on the points known in all three axes (weighted);
   when fewer than three such points exist (horizontal-only and vertical-only control),
   a plane Helmert fit on the horizontally known points for s, kappa, T_x, T_y and the
   mean height offset for T_z, tilts zero (a strip or model frame has z roughly up);
2. weighted Gauss-Newton on (T, omega, phi, kappa, s) with per-axis weights, so a
   horizontal point enters with its X and Y only and a vertical point with Z only
   (weight 0 = coordinate not used);
3. optional robust reweighting (Huber) of whole points by their standardised residual.

Residuals are minimised in the target space.  To minimise in the source space (the
source coordinates being the observations, as some implementations do), fit the inverse
direction and call :meth:`Similarity.inverse`.

Both centroids are removed before the iteration so that large map coordinates do not
spoil the conditioning; the covariance is propagated back to T at the target origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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
    """Result of :func:`fit_similarity`.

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


def _umeyama(x, X, w):
    """Weighted closed-form similarity (Umeyama 1991).  x, X: (k, 3), w: (k,)."""
    wn = w / w.sum()
    mx, mX = wn @ x, wn @ X
    dx, dX = x - mx, X - mX
    S = (dX * wn[:, None]).T @ dx
    U, D, Vt = np.linalg.svd(S)
    E = np.diag([1.0, 1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt)) or 1.0])
    R = U @ E @ Vt
    var_x = wn @ np.sum(dx * dx, axis=1)
    s = np.trace(np.diag(D) @ E) / var_x
    return s, R, mX - s * R @ mx


def _start(x, X, W):
    """Closed-form initial values, or a reason why none exists."""
    full = np.all(W > 0, axis=1)
    if full.sum() >= 3:
        xf = x[full] - x[full].mean(0)
        if np.linalg.svd(xf, compute_uv=False)[1] > 1e-9 * max(1.0, np.abs(xf).max()):
            return _umeyama(x[full], X[full], W[full].min(axis=1)), ""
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
    R = rot_z(np.angle(c))
    tz = np.average(X[ver, 2] - s * x[ver, 2], weights=W[ver, 2])
    t = Zm - c * zm
    return (s, R, np.array([t.real, t.imag, tz])), ""


def _jacobian(x, s, ang):
    """d(T + s R x)/d(T, omega, phi, kappa, s), shape (n, 3, 7)."""
    om, ph, ka = ang
    Rx, Ry, Rz = rot_x(om), rot_y(ph), rot_z(ka)
    Gx = np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]], float)   # d rot_x / d angle at 0
    Gy = np.array([[0, 0, 1], [0, 0, 0], [-1, 0, 0]], float)
    Gz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 0]], float)
    R = Rx @ Ry @ Rz
    dR = (Gx @ R, Rx @ Gy @ Ry @ Rz, Rx @ Ry @ Gz @ Rz)
    n = len(x)
    J = np.zeros((n, 3, 7))
    J[:, :, :3] = np.eye(3)
    for k in range(3):
        J[:, :, 3 + k] = s * x @ dR[k].T
    J[:, :, 6] = x @ R.T
    return J, R


def fit_similarity(source, target, weights=None, *, robust: str = "none",
                   huber_k: float = 2.0, max_iter: int = 50, tol: float = 1e-13,
                   min_redundancy: int = 0) -> SimilarityFit:
    """Estimate ``target = T + s R source`` by weighted least squares.

    Parameters
    ----------
    source, target : array_like, shape (n, 3)
        Corresponding points.  Target coordinates whose weight is 0 may be NaN.
    weights : array_like, shape (n,) or (n, 3), optional
        Weight (inverse variance, target units) of each target coordinate; 0 = the
        coordinate is not known (horizontal-only or vertical-only control).  Default 1.
    robust : {"none", "huber"}
        Iteratively reweight whole points: a point whose standardised residual
        (``sqrt(v' P v / k)`` over k used axes, divided by a median-based robust scale)
        exceeds ``huber_k`` gets its weights scaled by ``huber_k / that``.
    max_iter : int
        Gauss-Newton iterations per (re)weighting.
    tol : float
        Convergence: largest relative parameter update.
    min_redundancy : int
        Fail unless the used coordinates exceed 7 by at least this.

    Returns
    -------
    SimilarityFit
        With ``ok=False`` and a reason when the points do not determine the 7 parameters.
    """
    x = np.asarray(source, float).reshape(-1, 3)
    X = np.asarray(target, float).reshape(-1, 3)
    n = len(x)
    if len(X) != n:
        raise ValueError("source and target must have the same number of points")
    W = np.ones((n, 3)) if weights is None else np.asarray(weights, float)
    if W.ndim == 1:
        W = np.repeat(W[:, None], 3, axis=1)
    W = np.where(np.isfinite(X) & np.isfinite(x).all(axis=1, keepdims=True), W, 0.0)
    if np.any(W < 0):
        raise ValueError("weights must be >= 0")
    if robust not in ("none", "huber"):
        raise ValueError(f"robust must be 'none' or 'huber', got {robust!r}")
    m = int((W > 0).sum())
    if m - 7 < min_redundancy:
        return _fail(n, f"too little control: {m} known coordinates for 7 parameters "
                        f"(need {7 + min_redundancy})")
    x = np.where(np.isfinite(x), x, 0.0)
    X0 = np.where(W > 0, X, 0.0)
    # remove centroids: the gauge of the iteration, undone at the end
    wpt = W.sum(axis=1)
    cx = (wpt @ x) / wpt.sum()
    cX = np.array([(W[:, j] @ X0[:, j]) / W[:, j].sum() if W[:, j].sum() > 0 else 0.0
                   for j in range(3)])
    xc, Xc = x - cx, np.where(W > 0, X0 - cX, 0.0)
    start, reason = _start(xc, Xc, W)
    if start is None:
        return _fail(n, reason)
    s, R0, T = start
    ang = matrix_to_opk(R0)
    p = np.concatenate([T, ang, [s]])
    rw = np.ones(n)
    size = max(1.0, float(np.abs(xc).max()) * s)
    it_total = 0
    for _outer in range(1 if robust == "none" else 20):
        Wr = W * rw[:, None]
        for _ in range(max_iter):
            it_total += 1
            J, R = _jacobian(xc, p[6], p[3:6])
            v = p[:3] + p[6] * xc @ R.T - Xc
            Jf = J.reshape(-1, 7)
            wf = Wr.reshape(-1)
            N = Jf.T @ (Jf * wf[:, None])
            g = Jf.T @ (wf * v.reshape(-1))
            d = np.sqrt(np.diag(N))
            if np.any(d <= 0):
                return _fail(n, "the points do not determine all 7 parameters")
            Ns = N / np.outer(d, d)
            if _cond_spd(Ns) > 1e12:
                return _fail(n, "the points do not determine all 7 parameters "
                                "(collinear or too few in some axis)")
            dp = -np.linalg.solve(Ns, g / d) / d
            p = p + dp
            step = max(np.abs(dp[:3]).max() / size, np.abs(dp[3:6]).max(),
                       abs(dp[6]) / abs(p[6]))
            if step < tol:
                break
        J, R = _jacobian(xc, p[6], p[3:6])
        v = p[:3] + p[6] * xc @ R.T - Xc
        if robust == "none":
            break
        npt = np.maximum((W > 0).sum(axis=1), 1)
        q = np.sqrt(np.sum(W * v * v, axis=1) / npt)
        # robust scale: the median per-point RMS of a normal sample is 0.89 sigma (3 axes)
        s0 = np.median(q[(W > 0).any(axis=1)]) / 0.89
        if not s0 > 0:
            break
        t = q / s0
        new = np.where(t > huber_k, huber_k / np.maximum(t, 1e-300), 1.0)
        if np.allclose(new, rw, atol=1e-6):
            rw = new
            break
        rw = new
    Wr = W * rw[:, None]
    J, R = _jacobian(xc, p[6], p[3:6])
    v = p[:3] + p[6] * xc @ R.T - Xc
    Jf = J.reshape(-1, 7)
    N = Jf.T @ (Jf * Wr.reshape(-1)[:, None])
    Q = np.linalg.inv(N)
    r = m - 7
    s0 = float(np.sqrt(np.sum(Wr * v * v) / r)) if r > 0 else float("nan")
    C = Q * (s0 ** 2 if r > 0 else 1.0)
    s = p[6]
    # back to the original origins: T = cX + T' - s R cx
    T_final = cX + p[:3] - s * R @ cx
    Jt = np.zeros((7, 7))
    Jt[:3, :3] = np.eye(3)
    Jc, _ = _jacobian(cx[None, :], s, p[3:6])
    Jt[:3, 3:] = -Jc[0, :, 3:]
    Jt[3:, 3:] = np.eye(4)
    C = Jt @ C @ Jt.T
    res = np.where(W > 0, v, np.nan)
    return SimilarityFit(True, "", Similarity(s, R, T_final), res, s0, r, C, rw, it_total)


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


def _jacobian_batch(x, s, ang):
    """:func:`_jacobian` for k problems at once: x (k, n, 3), s (k,), ang (k, 3).

    Returns J (k, n, 3, 7) and R (k, 3, 3).
    """
    Rx, Ry, Rz = rot_x(ang[:, 0]), rot_y(ang[:, 1]), rot_z(ang[:, 2])
    Gx = np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]], float)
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


def fit_similarity_batch(source, target, weights, robust, mask=None, *,
                         huber_k: float = 2.0, max_iter: int = 50,
                         tol: float = 1e-13) -> list:
    """:func:`fit_similarity` of k independent problems at once (stacked, padded).

    The same estimate as k calls of :func:`fit_similarity` (same start, same Gauss-Newton
    and reweighting steps, each problem stopping on its own test), vectorised over the
    problems: numpy work per iteration instead of per problem and iteration.  Problems
    whose start is not the closed-form 3-D one (fewer than 3 fully weighted points, or
    those on a line) and problems that turn out undetermined are handed to
    :func:`fit_similarity` one by one, so every failure keeps its reason.

    Parameters
    ----------
    source, target : ndarray, shape (k, n, 3)
        Corresponding points; padding rows arbitrary (finite or NaN).
    weights : ndarray, shape (k, n) or (k, n, 3)
        As in :func:`fit_similarity`; 0 on padding rows.
    robust : sequence of str, shape (k,)
        ``"none"`` or ``"huber"`` per problem.
    mask : ndarray of bool, shape (k, n), optional
        True on the rows of each problem, False on padding (default: all rows).

    Returns
    -------
    list of SimilarityFit, shape (k,)
        Problem i's fit on its rows ``mask[i]`` (residuals and robust weights in that
        order), as ``fit_similarity(source[i][mask[i]], ...)`` returns it.
    """
    x = np.asarray(source, float)
    X = np.asarray(target, float)
    k, n = x.shape[:2]
    mask = np.ones((k, n), bool) if mask is None else np.asarray(mask, bool)
    W = np.asarray(weights, float)
    if W.ndim == 2:
        W = np.repeat(W[:, :, None], 3, axis=2)
    finite = np.isfinite(X) & np.isfinite(x).all(axis=2, keepdims=True)
    W = np.where(mask[:, :, None] & finite, W, 0.0)
    if np.any(W < 0):
        raise ValueError("weights must be >= 0")
    robust = np.asarray(list(robust), object)
    if not set(robust) <= {"none", "huber"}:
        raise ValueError(f"robust must be 'none' or 'huber', got {sorted(set(robust))}")
    huber = robust == "huber"
    out = [None] * k

    def single(i):
        r = mask[i]
        return fit_similarity(x[i][r], X[i][r], W[i][r], robust=robust[i], huber_k=huber_k,
                              max_iter=max_iter, tol=tol)

    x_in = x
    m = (W > 0).sum(axis=(1, 2))
    x = np.where(np.isfinite(x), x, 0.0)
    X0 = np.where(W > 0, X, 0.0)
    wpt = W.sum(axis=2)
    cx = np.einsum("kn,knj->kj", wpt, x) / np.maximum(wpt.sum(axis=1), 1e-300)[:, None]
    wsum = W.sum(axis=1)
    cX = np.where(wsum > 0, np.einsum("knj,knj->kj", W, X0) / np.where(wsum > 0, wsum, 1.0),
                  0.0)
    # padding rows at the centroid: no influence on the start, the step size or the sums
    xc = np.where(mask[:, :, None], x - cx[:, None, :], 0.0)
    Xc = np.where(W > 0, X0 - cX[:, None, :], 0.0)
    # the closed-form start of _start (Umeyama on the fully weighted points)
    full = np.all(W > 0, axis=2)
    nf = full.sum(axis=1)
    ok = (m - 7 >= 0) & (nf >= 3)
    wf = np.where(full, W.min(axis=2), 0.0)
    mxf = np.einsum("kn,knj->kj", full, xc) / np.maximum(nf, 1)[:, None]
    xf = np.where(full[:, :, None], xc - mxf[:, None, :], 0.0)
    sv = np.linalg.svd(xf, compute_uv=False)
    ok &= sv[:, 1] > 1e-9 * np.maximum(1.0, np.abs(xf).max(axis=(1, 2)))
    wn = wf / np.where(ok, wf.sum(axis=1), 1.0)[:, None]
    mx = np.einsum("kn,knj->kj", wn, xc)
    mX = np.einsum("kn,knj->kj", wn, Xc)
    dx = np.where(full[:, :, None], xc - mx[:, None, :], 0.0)
    dX = np.where(full[:, :, None], Xc - mX[:, None, :], 0.0)
    S = np.einsum("knj,kni->kji", dX * wn[:, :, None], dx)
    S[~ok] = np.eye(3)
    U, D, Vt = np.linalg.svd(S)
    sgn = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    sgn[sgn == 0] = 1.0
    E = np.zeros((k, 3, 3))
    E[:, 0, 0] = E[:, 1, 1] = 1.0
    E[:, 2, 2] = sgn
    R0 = U @ E @ Vt
    var_x = np.einsum("kn,kn->k", wn, np.sum(dx * dx, axis=2))
    s = np.einsum("kii->k", D[:, :, None] * np.eye(3) @ E) / np.where(ok, var_x, 1.0)
    T = mX - s[:, None] * np.einsum("kij,kj->ki", R0, mx)
    p = np.concatenate([T, matrix_to_opk(R0), s[:, None]], axis=1)
    rw = np.ones((k, n))
    size = np.maximum(1.0, np.abs(xc).max(axis=(1, 2)) * s)
    iters = np.zeros(k, int)
    outer_live = ok.copy()
    for _outer in range(20 if huber.any() else 1):
        if not outer_live.any():
            break
        Wr = W * rw[:, :, None]
        live = outer_live.copy()
        for _ in range(max_iter):
            if not live.any():
                break
            idx = np.flatnonzero(live)
            iters[idx] += 1
            J, R = _jacobian_batch(xc[idx], p[idx, 6], p[idx, 3:6])
            v = p[idx][:, None, :3] + p[idx][:, 6, None, None] * xc[idx] @ np.swapaxes(R, 1, 2) \
                - Xc[idx]
            Jf = J.reshape(len(idx), -1, 7)
            wfl = Wr[idx].reshape(len(idx), -1)
            N = np.einsum("kri,krj->kij", Jf, Jf * wfl[:, :, None])
            g = np.einsum("kri,kr->ki", Jf, wfl * v.reshape(len(idx), -1))
            d = np.sqrt(np.einsum("kii->ki", N))
            bad = np.any(d <= 0, axis=1)
            dd = np.where(bad[:, None], 1.0, d)
            Ns = N / (dd[:, :, None] * dd[:, None, :])
            bad |= _cond_spd(Ns) > 1e12
            if bad.any():
                # undetermined: fit_similarity says why
                ok[idx[bad]] = False
                outer_live[idx[bad]] = False
                live[idx[bad]] = False
                idx, Ns, g, dd = idx[~bad], Ns[~bad], g[~bad], dd[~bad]
                if not idx.size:
                    break
            dp = -np.linalg.solve(Ns, (g / dd)[..., None])[..., 0] / dd
            p[idx] = p[idx] + dp
            step = np.maximum(np.maximum(np.abs(dp[:, :3]).max(axis=1) / size[idx],
                                         np.abs(dp[:, 3:6]).max(axis=1)),
                              np.abs(dp[:, 6]) / np.abs(p[idx, 6]))
            live[idx[step < tol]] = False
        idx = np.flatnonzero(outer_live)
        if not idx.size:
            break
        J, R = _jacobian_batch(xc[idx], p[idx, 6], p[idx, 3:6])
        v = (p[idx][:, None, :3] + p[idx][:, 6, None, None] * xc[idx] @ np.swapaxes(R, 1, 2)
             - Xc[idx])
        hub = huber[idx]
        outer_live[idx[~hub]] = False
        idx, v = idx[hub], v[hub]
        if not idx.size:
            break
        Wi = W[idx]
        npt = np.maximum((Wi > 0).sum(axis=2), 1)
        q = np.sqrt(np.sum(Wi * v * v, axis=2) / npt)
        s0 = _row_median(q, (Wi > 0).any(axis=2)) / 0.89
        stop = ~(s0 > 0)
        t = q / np.where(stop, 1.0, s0)[:, None]
        new = np.where(t > huber_k, huber_k / np.maximum(t, 1e-300), 1.0)
        same = np.all(np.abs(new - rw[idx]) <= 1e-6 + 1e-5 * np.abs(rw[idx]), axis=1)
        upd = ~stop
        rw[idx[upd]] = new[upd]
        outer_live[idx[stop | same]] = False
    # final quantities as fit_similarity
    good = np.flatnonzero(ok)
    if good.size:
        Wr = W[good] * rw[good, :, None]
        J, R = _jacobian_batch(xc[good], p[good, 6], p[good, 3:6])
        v = p[good][:, None, :3] + p[good][:, 6, None, None] * xc[good] @ np.swapaxes(R, 1, 2) \
            - Xc[good]
        Jf = J.reshape(len(good), -1, 7)
        N = np.einsum("kri,krj->kij", Jf, Jf * Wr.reshape(len(good), -1)[:, :, None])
        Q = np.linalg.inv(N)
        r = m[good] - 7
        s0 = np.where(r > 0, np.sqrt(np.sum(Wr * v * v, axis=(1, 2)) / np.maximum(r, 1)),
                      np.nan)
        C = Q * np.where(r > 0, s0 ** 2, 1.0)[:, None, None]
        sc = p[good, 6]
        T_final = cX[good] + p[good, :3] - sc[:, None] * np.einsum("kij,kj->ki", R, cx[good])
        Jc, _ = _jacobian_batch(cx[good, None, :], sc, p[good, 3:6])
        Jt = np.zeros((len(good), 7, 7))
        Jt[:, :3, :3] = np.eye(3)
        Jt[:, :3, 3:] = -Jc[:, 0, :, 3:]
        Jt[:, 3:, 3:] = np.eye(4)
        C = Jt @ C @ np.swapaxes(Jt, 1, 2)
        res = np.where(W[good] > 0, v, np.nan)
        for a, i in enumerate(good):
            rows = mask[i]
            out[i] = SimilarityFit(True, "", Similarity(sc[a], R[a], T_final[a]),
                                   res[a][rows], float(s0[a]), int(r[a]), C[a],
                                   rw[i][rows].copy(), int(iters[i]))
    x = x_in
    for i in np.flatnonzero(~ok):
        out[i] = single(i)
    return out
