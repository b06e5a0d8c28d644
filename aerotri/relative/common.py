"""Small vector helpers shared by the condition equations (batched over models, points)."""

from __future__ import annotations

import numpy as np

E_X = np.array([1.0, 0.0, 0.0])
E_Y = np.array([0.0, 1.0, 0.0])
E_Z = np.array([0.0, 0.0, 1.0])


def rays(x_mm, y_mm, f_mm):
    """Photo rays (x, y, -f), shape (m, n, 3), from x, y of shape (m, n), f of shape (m, 1)."""
    return np.stack([x_mm, y_mm, np.broadcast_to(-f_mm, x_mm.shape)], -1)


def rotate(R, v):
    """R (m, 3, 3) applied to vectors v (m, n, 3) -> (m, n, 3)."""
    return v @ np.swapaxes(R, -1, -2)


def cross(a, b):
    """Cross product along the last axis (broadcasting); faster than np.cross for small
    stacks."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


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
    g = np.stack([np.zeros_like(yt), -f_mm * inv, -yt * inv], -1)
    return yt, g


def solve_normal(N, g):
    """Solve the (m, 5, 5) systems after Jacobi scaling; NaN rows where singular."""
    d = np.sqrt(np.einsum("mii->mi", N))
    good = np.all(np.isfinite(d) & (d > 0), 1)
    d = np.where(good[:, None], d, 1.0)
    Ns = N / (d[:, :, None] * d[:, None, :])
    gs = g / d
    Ns = np.where(good[:, None, None], Ns, np.eye(5))
    try:
        x = np.linalg.solve(Ns, gs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        x = np.full_like(gs, np.nan)
        for i in range(len(Ns)):          # rare path: find the singular models
            try:
                x[i] = np.linalg.solve(Ns[i], gs[i])
            except np.linalg.LinAlgError:
                pass
    x = x / d
    x[~good] = np.nan
    return x
