"""The classical small-angle equation (11) of the method, iterated with re-rectification.

At each iteration both images are rectified with the current elements (formulas (4); in
the 2nd system into the frame with the base along x), the free term is the exact
y-parallax of the rectified images, and the coefficients are those of (11) evaluated at
the rectified coordinates (x, y) and (x', y'):

    (x y / f) d alpha_l + x d kappa_l - (x' y' / f) d alpha_r - (f + y'^2 / f) d omega_r
    - x' d kappa_r + q = 0,       q = y - y'.

In the 2nd system the left terms are replaced by the base terms of the same linearisation
(a turn of both rays about z by -d b_y and about y by d b_z):
``-(x - x') d b_y - (x y - x' y') / f d b_z``.

The corrections are applied by :func:`update`.  (11) is the exact Jacobian at zero elements,
so the iteration converges to the exact solution of noise-free data; with noise its fixed
point differs from the rigorous LPI solution by terms of order (tilt x noise).
"""

from __future__ import annotations

import numpy as np

from aerotri.geometry.rotations import (
    matrix_to_opk,
    matrix_to_soviet,
    rot_x,
    rot_y,
    rot_z,
    soviet_matrix,
)
from aerotri.relative import lpi
from aerotri.relative.common import E_X, stack_last
from aerotri.relative.elements import base_frame


def residual_jacobian(theta, X, f, system):
    """phi = q (m, n) and the coefficients of (11) at the rectified points (m, n, 5)."""
    xl, yl, xr, yr = lpi.rectified(theta, X, f, system)
    cols_r = [-xr * yr / f, -(f + yr * yr / f), -xr]
    if system == "independent":
        cols = [xl * yl / f, xl] + cols_r
    else:
        cols = cols_r + [-(xl - xr), -(xl * yl - xr * yr) / f]
    return yl - yr, stack_last(cols)


def update(theta, delta, system):
    """Apply the corrections of (11) to the elements, shape (m, 5).

    The corrections are rotations of the rectified images, where (11) holds, so they are
    composed there.  1st system: ``R_l' = Q_l R_l``, ``R_r' = Q_r R_r`` with
    ``Q = Ry(-d alpha) Rx(d omega) Rz(d kappa)``, then the model is turned about the base
    (the x axis) so that omega_l = 0 again (``R_l' = Rx(g) Ry(-alpha_l) Rz(kappa_l)``,
    both images turned by ``Rx(-g)``).  2nd system: the base turns by
    ``Q_b = Rz(-d b_y) Ry(d b_z)`` and the right image by
    ``Q_r = Ry(-d alpha) Rx(d omega) Rz(d kappa)`` after it, so that
    ``b' = T^T Q_b^T e_x`` and ``R_r' = T^T Q_b^T Q_r Q_b T R_r`` (an additive update
    would mix the swing of the base into the right image's tilts).
    """
    if system == "independent":
        R_l = soviet_matrix(delta[:, 0], 0.0 * delta[:, 0], delta[:, 1]) @ soviet_matrix(
            theta[:, 0], 0.0 * theta[:, 0], theta[:, 1])
        R_r = soviet_matrix(delta[:, 2], delta[:, 3], delta[:, 4]) @ soviet_matrix(
            theta[:, 2], theta[:, 3], theta[:, 4])
        # gauge: turn the model about the base (x) so that omega_l = 0 again;
        # R_l = Rx(g) Ry(-alpha_l) Rz(kappa_l) is the omega-phi-kappa sequence
        opk = matrix_to_opk(R_l)
        awk = matrix_to_soviet(rot_x(-opk[:, 0]) @ R_r)
        return np.column_stack([-opk[:, 1], opk[:, 2], awk])
    T = base_frame(theta[:, 3], theta[:, 4])
    Qb = rot_z(-delta[:, 3]) @ rot_y(delta[:, 4])
    Qr = soviet_matrix(delta[:, 0], delta[:, 1], delta[:, 2])
    Tt = np.swapaxes(T, -1, -2)
    QbT = np.swapaxes(Qb, -1, -2)
    b = np.einsum("mij,mj->mi", Tt @ QbT, np.broadcast_to(E_X, (len(theta), 3)))
    R_r = Tt @ QbT @ Qr @ Qb @ T @ soviet_matrix(theta[:, 0], theta[:, 1], theta[:, 2])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.column_stack([matrix_to_soviet(R_r), b[:, 1] / b[:, 0], b[:, 2] / b[:, 0]])
