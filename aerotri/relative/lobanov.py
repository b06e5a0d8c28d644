"""Lobanov's coplanarity condition, formula (1) of the method.

1st system (base along x): ``phi = Y Z' - Z Y'`` with (X, Y, Z) = R_l (x, y, -f) and
(X', Y', Z') = R_r (x', y', -f).  2nd system: the same triple product with the base
(1, b_y, b_z), ``phi = det[b; U_l; U_r]`` (which reduces to Y Z' - Z Y' for b = e_x).
Units mm^2 (base of length b_x = 1).  The exact relation to the y-parallax,
``y_t,l - y_t,r = -f (Y Z' - Z Y') / (Z Z')`` in the frame with the base along x, is used
only to report residuals in mm (see :func:`aerotri.relative.lpi.residual`).

Derivatives are analytic: each rotation parameter q turns a model vector about an axis
a_q, dU/dq = a_q x U, so dphi/dq = det[b; dU_l/dq; U_r] + det[b; U_l; dU_r/dq].

Arrays: ``X`` (m, n, 4) = (x_l, y_l, x_r, y_r) mm; ``f`` (m, 1); ``theta`` (m, 5).
"""

from __future__ import annotations

import numpy as np

from aerotri.relative.common import (
    E_Y,
    E_Z,
    cross,
    det3,
    dot_last,
    rays,
    rotate,
    soviet_axes,
    stack_last,
)
from aerotri.relative.elements import geometry


def _vectors(theta, X, f, system):
    R_l, R_r, b = geometry(theta, system)
    U_l = rotate(R_l, rays(X[..., 0], X[..., 1], f))
    U_r = rotate(R_r, rays(X[..., 2], X[..., 3], f))
    return R_l, R_r, b[:, None, :], U_l, U_r


def residual(theta, X, f, system):
    """Coplanarity misclosure, shape (m, n), mm^2."""
    _, _, b, U_l, U_r = _vectors(theta, X, f, system)
    return det3(b, U_l, U_r)


def residual_jacobian(theta, X, f, system):
    """phi (m, n) and dphi/dtheta (m, n, 5)."""
    R_l, R_r, b, U_l, U_r = _vectors(theta, X, f, system)
    phi = det3(b, U_l, U_r)
    m = theta.shape[0]
    a_y = np.broadcast_to(-E_Y, (m, 1, 3))
    if system == "independent":
        cols = [det3(b, cross(a_y, U_l), U_r),                              # alpha_l
                det3(b, cross(R_l[:, None, :, 2], U_l), U_r),               # kappa_l
                det3(b, U_l, cross(a_y, U_r)),                              # alpha_r
                det3(b, U_l, cross(soviet_axes(theta[:, 2])[:, None, :], U_r)),  # omega_r
                det3(b, U_l, cross(R_r[:, None, :, 2], U_r))]               # kappa_r
    else:
        cols = [det3(b, U_l, cross(a_y, U_r)),
                det3(b, U_l, cross(soviet_axes(theta[:, 0])[:, None, :], U_r)),
                det3(b, U_l, cross(R_r[:, None, :, 2], U_r)),
                det3(np.broadcast_to(E_Y, b.shape), U_l, U_r),              # b_y
                det3(np.broadcast_to(E_Z, b.shape), U_l, U_r)]              # b_z
    return phi, stack_last(cols)


def obs_partials(theta, X, f, system):
    """dphi / d(x_l, y_l, x_r, y_r), shape (m, n, 4): det[b; R_l e_x; U_r] etc."""
    R_l, R_r, b, U_l, U_r = _vectors(theta, X, f, system)
    c_r = cross(U_r, b)        # det[b; u; U_r] = u . (U_r x b)
    c_l = cross(b, U_l)        # det[b; U_l; w] = w . (b x U_l)
    return stack_last([dot_last(c_r, R_l[:, None, :, 0]), dot_last(c_r, R_l[:, None, :, 1]),
                       dot_last(c_l, R_r[:, None, :, 0]), dot_last(c_l, R_r[:, None, :, 1])])
