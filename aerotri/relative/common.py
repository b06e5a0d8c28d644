"""Small vector helpers shared by the condition equations (batched over models, points).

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


SMALL_BATCH = 64
"""Below this many models the per-call cost of the element-wise formulations exceeds that
of numpy's batched LAPACK / matmul paths."""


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


def ray_parameters(U_l, U_r, C_r):
    """Ray parameters (lambda, mu) of the closest points of the rays lambda U_l (from 0)
    and C_r + mu U_r, shapes (m, n); U (m, n, 3), C_r broadcasting to them."""
    a = dot_last(U_l, U_l)
    b = dot_last(U_l, U_r)
    c = dot_last(U_r, U_r)
    d = dot_last(U_l, C_r)
    e = dot_last(U_r, C_r)
    with np.errstate(invalid="ignore", divide="ignore"):
        den = a * c - b * b
        return (d * c - b * e) / den, (b * d - a * e) / den


def normal_equations(J, p, phi):
    """``N = sum_n p J^T J`` (m, k, k) and ``g = sum_n p J^T phi`` (m, k), one entry at a
    time over the contiguous model axis."""
    k = J.shape[-1]
    if J.shape[0] < SMALL_BATCH:                 # few models: one matmul is cheaper
        Jp = J * p[..., None]
        return np.swapaxes(Jp, 1, 2) @ J, np.einsum("mni,mn->mi", Jp, phi)
    cols = [J[..., i] * p for i in range(k)]
    N = np.empty((J.shape[0], k, k))
    for i in range(k):
        for j in range(i, k):
            N[:, i, j] = N[:, j, i] = (cols[i] * J[..., j]).sum(1)
    g = np.stack([(c * phi).sum(1) for c in cols], -1)
    return N, g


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


def y_of(U, f_mm):
    """y_t = -f U_y / U_z and its gradient dy_t/dU, shapes (m, n) and (m, n, 3).

    f_mm : shape (m, 1).
    """
    inv = 1.0 / U[..., 2]
    yt = -f_mm * U[..., 1] * inv
    g = stack_last([np.zeros_like(yt), -f_mm * inv, -yt * inv])
    return yt, g


def cholesky_solve(A, b, tiny=1e-13):
    """Solve symmetric positive definite systems A x = b, A (m, k, k), b (m, k), by a
    Cholesky factorisation written over the model axis (LAPACK's per-matrix call costs
    more than the arithmetic for k = 5).  NaN rows where a pivot is below ``tiny`` times
    the diagonal (singular or indefinite)."""
    m, k = b.shape
    L = np.zeros((k, k, m))
    bad = np.zeros(m, bool)
    for j in range(k):
        s = A[:, j, j] - sum(L[j, i] * L[j, i] for i in range(j))
        bad |= ~(s > tiny * np.abs(A[:, j, j]))
        L[j, j] = np.sqrt(np.where(s > 0, s, 1.0))
        for r in range(j + 1, k):
            L[r, j] = (A[:, r, j] - sum(L[r, i] * L[j, i] for i in range(j))) / L[j, j]
    z = [None] * k
    for r in range(k):                       # L z = b
        z[r] = (b[:, r] - sum(L[r, i] * z[i] for i in range(r))) / L[r, r]
    x = [None] * k
    for r in reversed(range(k)):             # L^T x = z
        x[r] = (z[r] - sum(L[i, r] * x[i] for i in range(r + 1, k))) / L[r, r]
    out = np.stack(x, -1)
    out[bad] = np.nan
    return out


def solve_normal(N, g):
    """Solve the (m, 5, 5) normal equations after Jacobi scaling; NaN rows where
    singular."""
    d = np.sqrt(np.einsum("mii->mi", N))
    good = np.all(np.isfinite(d) & (d > 0), 1)
    d = np.where(good[:, None], d, 1.0)
    Ns = N / (d[:, :, None] * d[:, None, :])
    Ns = np.where(good[:, None, None], Ns, np.eye(N.shape[-1]))
    if len(N) < SMALL_BATCH:                     # few models: LAPACK per matrix is cheaper
        x = np.full_like(g, np.nan)
        try:
            x = np.linalg.solve(Ns, (g / d)[..., None])[..., 0]
        except np.linalg.LinAlgError:
            for i in range(len(Ns)):
                try:
                    x[i] = np.linalg.solve(Ns[i], g[i] / d[i])
                except np.linalg.LinAlgError:
                    pass
        x = x / d
    else:
        x = cholesky_solve(Ns, g / d) / d
    x[~good] = np.nan
    return x
