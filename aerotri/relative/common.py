"""Batched vector and linear-algebra helpers of the condition equations and the engine
(over models and points): rays and rotations, the normal equations in column form and
their one Cholesky factorisation (solve and inverse), ray parameters.

Memory layout: the bulk arrays of shape (m, n) and (m, n, k) are kept in Fortran order
(the model axis m contiguous), so that the many element-wise operations with per-model
values of shape (m, 1) run over long contiguous inner loops; :func:`stack_last` builds
(m, n, k) stacks in that layout.  (With C order the inner loop would be the n ~ 12 points
of one model and numpy's per-loop overhead would dominate.)"""

from __future__ import annotations

import numpy as np

E_X = np.array([1.0, 0.0, 0.0])
E_Y = np.array([0.0, 1.0, 0.0])
E_Z = np.array([0.0, 0.0, 1.0])


TINY = 1e-13
"""A Cholesky pivot below this fraction of its (unit, after Jacobi scaling) diagonal
entry means a singular normal matrix (an eigenvalue that small is a condition number
above 1e13)."""
COND_LIMIT = 1e12
"""Normal matrices whose Jacobi-scaled 1-norm condition number reaches this are not
invertible (degenerate geometry)."""

def stack_last(arrays):
    """Stack equally broadcastable arrays along a new last axis, Fortran order."""
    shape = np.broadcast_shapes(*(np.shape(a) for a in arrays))
    out = np.empty(shape + (len(arrays),), order="F")
    for i, a in enumerate(arrays):
        out[..., i] = a
    return out


def dot_last(a, b):
    """Dot product of 3-vectors along the last axis (broadcasting)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def rays(x_mm, y_mm, f_mm):
    """Photo rays (x, y, -f), shape (m, n, 3), from x, y of shape (m, n), f of shape (m, 1)."""
    return stack_last([x_mm, y_mm, -f_mm])


def rotate(R, v):
    """R (m, 3, 3) applied to vectors v (m, n, 3) -> (m, n, 3)."""
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    return stack_last([R[:, None, k, 0] * v0 + R[:, None, k, 1] * v1 + R[:, None, k, 2] * v2
                       for k in range(3)])


def cross(a, b):
    """Cross product along the last axis (broadcasting); faster than np.cross for small
    stacks."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return stack_last([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def det3(a, b, c):
    """Triple product a . (b x c) along the last axis (broadcasting)."""
    return (a[..., 0] * (b[..., 1] * c[..., 2] - b[..., 2] * c[..., 1])
            + a[..., 1] * (b[..., 2] * c[..., 0] - b[..., 0] * c[..., 2])
            + a[..., 2] * (b[..., 0] * c[..., 1] - b[..., 1] * c[..., 0]))


def soviet_axes(alpha_rad):
    """Rotation axes, in the rectified frame, of the Soviet elements of one image.

    For ``R = Ry(-alpha) Rx(omega) Rz(kappa)`` and U = R r:
    dU/dalpha = (-e_y) x U, dU/domega = (Ry(-alpha) e_x) x U, dU/dkappa = (R e_z) x U.
    Returns the omega axis, shape (m, 3); the others are -e_y and R[..., :, 2].
    """
    a = np.asarray(alpha_rad, float)
    return np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], -1)


def coefficients(A):
    """(m, ...) per-model values -> (..., m, 1), each (m, 1) slice contiguous (a strided
    coefficient doubles the cost of a pass over the (m, n) arrays)."""
    return np.ascontiguousarray(np.moveaxis(A, 0, -1))[..., None]


def vectors(R, x, y, f):
    """U_x, U_y, U_z of U = R (x, y, -f), each (m, n); R as (3, 3, m, 1) coefficients."""
    out = []
    for i in range(3):
        u = R[i, 0] * x
        u += R[i, 1] * y
        u += -f * R[i, 2]
        out.append(u)
    return out


def dot(axis, c):
    """a . c over the leading axis of length 3 (broadcasting the rest: e.g. a (3, m, 1)
    per model and c three (m, n) arrays)."""
    out = axis[0] * c[0]
    out += axis[1] * c[1]
    out += axis[2] * c[2]
    return out


def ray_parameters(U_l, U_r, C_r=None):
    """Ray parameters (lambda, mu) of the closest points of the rays lambda U_l (from 0)
    and C_r + mu U_r, each (m, n): U_l, U_r three (m, n) arrays each (components), C_r
    (3, m, 1), or None for the base e_x of every model (the 1st system:
    ``U . e_x = U_x`` exactly, two products over the arrays fewer)."""
    a = dot(U_l, U_l)
    b = dot(U_l, U_r)
    c = dot(U_r, U_r)
    if C_r is None:
        d, e = U_l[0], U_r[0]
    else:
        d = dot(U_l, C_r)
        e = dot(U_r, C_r)
    den = a * c - b * b
    return (d * c - b * e) / den, (b * d - a * e) / den


def zero_unused(arrays, used):
    """Set the entries of unused points to 0 in place (keeps non-finite values of
    padding out of the sums)."""
    if used.all():
        return
    off = ~used
    for a in arrays:
        np.copyto(a, 0.0, where=off)


def normal_columns(cols, p, phi):
    """The normal equations as contiguous (m,) arrays: ``N[i][j]`` (j >= i, and the same
    object at ``N[j][i]``) and ``g[i]``."""
    k = len(cols)
    N = [[None] * k for _ in range(k)]
    g = []
    for i in range(k):
        cp = cols[i] * p
        g.append(np.einsum("mn,mn->m", cp, phi))     # product and sum in one pass
        for j in range(i, k):
            N[i][j] = N[j][i] = np.einsum("mn,mn->m", cp, cols[j])
    return N, g


def _acc(first, terms):
    """``first - sum(terms)`` over arrays, without the extra pass of ``sum``'s 0 + ..."""
    out = first
    for t in terms:
        out = out - t
    return out


def _total(terms):
    """Sum of a non-empty sequence of arrays, without ``sum``'s extra 0 + ... pass."""
    it = iter(terms)
    out = next(it)
    for t in it:
        out = out + t
    return out


def _cholesky(A, tiny):
    """Cholesky factorisation ``A = L L^T`` of m symmetric k x k matrices in column form
    (``A[i][j]`` (m,) arrays), written out over the model axis (LAPACK's per-matrix call
    costs more than the arithmetic for k = 5).

    Returns the strictly lower triangle ``L[r][j]`` (r > j), the inverse diagonal
    ``1 / L[j][j]`` (list of (m,) arrays) and ``bad`` (m,): a pivot at or below ``tiny``
    times its diagonal entry (singular or indefinite; its rows are then meaningless)."""
    k = len(A)
    L = [[None] * k for _ in range(k)]
    inv = [None] * k
    bad = np.zeros(np.shape(A[0][0]), bool)
    for j in range(k):
        s = _acc(A[j][j], (L[j][t] * L[j][t] for t in range(j)))
        bad |= ~(s > tiny * np.abs(A[j][j]))
        inv[j] = 1.0 / np.sqrt(np.where(s > 0, s, 1.0))
        for r in range(j + 1, k):
            L[r][j] = _acc(A[r][j], (L[r][t] * L[j][t] for t in range(j))) * inv[j]
    return L, inv, bad


def solve_columns(N, g, tiny=TINY):
    """Solve normal equations in column form (``N[i][j]``, ``g[i]`` (m,) arrays) by
    :func:`_cholesky`.  NaN rows where a diagonal is not positive or a pivot falls below
    ``tiny`` of its diagonal entry -- the same test as the pivot of the Jacobi-scaled
    matrix against ``tiny``: the pivots of ``D^-1 N D^-1`` are those of N divided by
    ``d_j^2``, so the scaling is left out (the same solution up to rounding).

    Returns x (m, k)."""
    k = len(g)
    good = np.ones(g[0].shape, bool)
    for i in range(k):
        good &= np.isfinite(N[i][i]) & (N[i][i] > 0)
    A = N
    if not good.all():
        A = [[np.where(good, N[i][j], 1.0 if i == j else 0.0) for j in range(k)]
             for i in range(k)]
    L, inv, bad = _cholesky(A, tiny)
    bad |= ~good
    z = [None] * k
    for r in range(k):                       # L z = g
        z[r] = _acc(g[r], (L[r][t] * z[t] for t in range(r))) * inv[r]
    x = [None] * k
    for r in reversed(range(k)):             # L^T x = z
        x[r] = _acc(z[r], (L[t][r] * x[t] for t in range(r + 1, k))) * inv[r]
    out = np.stack(x, -1)
    out[bad] = np.nan
    return out


def normal_inverse(N, tiny=TINY):
    """Inverse, 1-norm condition number of the Jacobi-scaled matrix and invertibility of
    m normal matrices, by :func:`_cholesky` over the model axis: Jacobi scaling
    ``Ns = N / (d d^T)``, ``d = sqrt(diag N)``; ``Ns = L L^T``; ``Ns^-1 = L^-T L^-1``;
    ``cond = |Ns|_1 |Ns^-1|_1``; invertible when cond < :data:`COND_LIMIT`; then
    ``N^-1 = Ns^-1 / (d d^T)`` (NaN where not invertible).  A failed Cholesky pivot
    counts as not invertible.

    Parameters
    ----------
    N : ndarray, shape (m, k, k), or the nested list of (m,) columns of
        :func:`normal_columns`

    Returns
    -------
    Ninv : ndarray, shape (m, k, k)
    cond : ndarray, shape (m,)
    invertible : ndarray of bool, shape (m,)
    """
    Nt = np.array(N) if isinstance(N, list) else np.ascontiguousarray(N.transpose(1, 2, 0))
    k, m = Nt.shape[0], Nt.shape[2]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        d = np.sqrt(np.stack([Nt[i, i] for i in range(k)]))
        A = Nt / (d[:, None, :] * d[None, :, :])
        okN = np.isfinite(A).all((0, 1))
        if not okN.all():
            A = np.where(okN, A, np.eye(k)[:, :, None])
        L, inv_d, bad = _cholesky([[A[i, j] for j in range(k)] for i in range(k)], tiny)
        M = [[None] * k for _ in range(k)]                  # L^-1 (lower triangular)
        for i in range(k):
            M[i][i] = inv_d[i]
            for j in range(i - 1, -1, -1):
                M[i][j] = -_total(L[i][t] * M[t][j] for t in range(j, i)) * inv_d[i]
        inv = np.empty((k, k, m))
        for i in range(k):
            for j in range(i, k):
                inv[i, j] = inv[j, i] = _total(M[t][i] * M[t][j] for t in range(j, k))
        inv[:, :, bad] = np.nan
        norm_a = np.abs(A).sum(0).max(0)
        norm_i = np.abs(inv).sum(0).max(0)
        cond = norm_a * norm_i
        cond = np.where(okN & np.isfinite(cond), cond, np.inf)
        invertible = cond < COND_LIMIT
        inv /= d[:, None, :] * d[None, :, :]
    inv[:, :, ~invertible] = np.nan
    return np.ascontiguousarray(inv.transpose(2, 0, 1)), cond, invertible
