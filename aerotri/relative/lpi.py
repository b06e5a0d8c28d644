"""The LPI (rigorous y-parallax) condition, formulas (2), (7)-(10) of the method.

Condition (2): ``phi = y_t,l - y_t,r = 0`` with (x_t, y_t) the rectified coordinates (4).

* 1st system: the partial derivatives are formulas (7)-(9) (left-image partials with +,
  right-image partials with -, free term (10) ``l = y_t,l - y_t,r``).
* 2nd system: the ideal case is the frame ``T`` with the base along x
  (:func:`aerotri.relative.elements.base_frame`), so that
  ``phi = y_t(T r_l) - y_t(T R_r r_r)``; the partials are the chain rule through T and
  R_r (analytic, no differencing).  phi is then the same function of the model as in the
  1st system, so both systems give the same LPI solution.

Arrays: ``X`` shape (m, n, 4) = (x_l, y_l, x_r, y_r) mm; ``f`` shape (m, 1) mm;
``theta`` shape (m, 5).
"""

from __future__ import annotations

import numpy as np

from aerotri.relative.common import (
    E_Y,
    cross,
    dot_last,
    rays,
    rotate,
    soviet_axes,
    stack_last,
    y_of,
)
from aerotri.relative.elements import base_angles, geometry
from aerotri.relative.rectify import rectify, soviet_matrix
from aerotri.rotations import rot_y, rot_z


def partials_7_9(rec, f_mm, alpha_rad, omega_rad):
    """Formulas (7), (8), (9): dy_t/dalpha, dy_t/domega, dy_t/dkappa of one image.

    Parameters
    ----------
    rec : aerotri.relative.rectify.Rectified
    f_mm, alpha_rad, omega_rad : broadcasting to rec arrays (shape (m, 1) usually)

    Returns three arrays of the shape of ``rec.y_t``.
    """
    f = f_mm
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    cw, sw = np.cos(omega_rad), np.sin(omega_rad)
    xt, yt = rec.x_t, rec.y_t
    d_alpha = xt * yt / f                                              # (7)
    d_omega = f * f / rec.f_alpha + yt * yt * ca / f                   # (8)
    d_kappa = ((rec.x1 * (f * cw + yt * ca * sw) - yt * rec.y1 * sa)
               / (rec.f_omega * ca - rec.x1 * sa))                     # (9)
    return d_alpha, d_omega, d_kappa


def _rectified_vectors(theta, X, f, system):
    """Model vectors of both rays in the ideal-case frame, shapes (m, n, 3)."""
    R_l, R_r, _ = geometry(theta, system)
    if system == "dependent":
        alpha_b, kappa_b = base_angles(theta[:, 3], theta[:, 4])[:2]
        T = rot_y(-alpha_b) @ rot_z(kappa_b)
        R_l, R_r = T, T @ R_r
    U_l = rotate(R_l, rays(X[..., 0], X[..., 1], f))
    U_r = rotate(R_r, rays(X[..., 2], X[..., 3], f))
    return R_l, R_r, U_l, U_r


def residual(theta, X, f, system):
    """y-parallax phi = y_t,l - y_t,r (mm), shape (m, n)."""
    _, _, U_l, U_r = _rectified_vectors(theta, X, f, system)
    return y_of(U_l, f)[0] - y_of(U_r, f)[0]


def residual_jacobian(theta, X, f, system):
    """phi (m, n) and dphi/dtheta (m, n, 5)."""
    if system == "independent":
        al, kl, ar, wr, kr = (theta[:, i:i + 1] for i in range(5))
        zero = np.zeros_like(al)
        rl = rectify(X[..., 0], X[..., 1], f, al, zero, kl)
        rr = rectify(X[..., 2], X[..., 3], f, ar, wr, kr)
        dla, _, dlk = partials_7_9(rl, f, al, zero)
        dra, drw, drk = partials_7_9(rr, f, ar, wr)
        phi = rl.y_t - rr.y_t
        J = stack_last([dla, dlk, -dra, -drw, -drk])
        return phi, J
    # 2nd system: chain rule, dU/dq = axis_q x U for each rotation parameter q.
    alpha_b, kappa_b, da_dby, da_dbz, dk_dby = base_angles(theta[:, 3], theta[:, 4])
    T = rot_y(-alpha_b) @ rot_z(kappa_b)
    R_r0 = soviet_matrix(theta[:, 0], theta[:, 1], theta[:, 2])
    R_r = T @ R_r0
    U_l = rotate(T, rays(X[..., 0], X[..., 1], f))
    U_r = rotate(R_r, rays(X[..., 2], X[..., 3], f))
    yl, gl = y_of(U_l, f)
    yr, gr = y_of(U_r, f)
    a_alpha = -T[:, :, 1]
    a_omega = np.einsum("mij,mj->mi", T, soviet_axes(theta[:, 0]))
    a_kappa = R_r[:, :, 2]
    Tz = T[:, :, 2]
    a_by = -E_Y * da_dby[:, None] + Tz * dk_dby[:, None]
    a_bz = -E_Y * da_dbz[:, None]
    cols = []
    for a in (a_alpha, a_omega, a_kappa):
        cols.append(-dot_last(gr, cross(a[:, None, :], U_r)))
    for a in (a_by, a_bz):
        A = a[:, None, :]
        cols.append(dot_last(gl, cross(A, U_l)) - dot_last(gr, cross(A, U_r)))
    return yl - yr, stack_last(cols)


def _ideal_matrices(theta, system):
    """Matrices taking each photo ray into the ideal-case frame, (m, 3, 3) each."""
    R_l, R_r, _ = geometry(theta, system)
    if system == "dependent":
        alpha_b, kappa_b = base_angles(theta[:, 3], theta[:, 4])[:2]
        T = rot_y(-alpha_b) @ rot_z(kappa_b)
        R_l, R_r = T, T @ R_r
    return R_l, R_r


def _dy_dxy(R, x, y, f):
    """dy_t/dx and dy_t/dy of y_t = -f U_y / U_z, U = R (x, y, -f); shapes (m, n)."""
    r = R[:, None]                                   # (m, 1, 3, 3)
    U_y = r[..., 1, 0] * x + r[..., 1, 1] * y - f * r[..., 1, 2]
    U_z = r[..., 2, 0] * x + r[..., 2, 1] * y - f * r[..., 2, 2]
    inv = 1.0 / U_z
    yt = -f * U_y * inv
    return ((-f * r[..., 1, 0] - yt * r[..., 2, 0]) * inv,
            (-f * r[..., 1, 1] - yt * r[..., 2, 1]) * inv)


def obs_partials(theta, X, f, system):
    """dphi / d(x_l, y_l, x_r, y_r), shape (m, n, 4), for the propagated weights:
    ``dy_t/dx = (-f R_10 - y_t R_20) / U_z``, ``dy_t/dy = (-f R_11 - y_t R_21) / U_z``."""
    R_l, R_r = _ideal_matrices(theta, system)
    lx, ly = _dy_dxy(R_l, X[..., 0], X[..., 1], f)
    rx, ry = _dy_dxy(R_r, X[..., 2], X[..., 3], f)
    return stack_last([lx, ly, -rx, -ry])

