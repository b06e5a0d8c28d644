"""Rectification to the ideal (normal) case, formulas (4) of the method.

The Soviet elements (alpha, omega, kappa) of one image are applied in the order kappa,
omega, alpha.  In the project's right-handed convention (:mod:`aerotri.rotations`) this is

    R = Ry(-alpha) @ Rx(omega) @ Rz(kappa),     model vector = R @ (x, y, -f),

and the rectified coordinates (x_t, y_t) are the central projection of that vector onto
the plane z = -f.  Note the sign of alpha: (4') is an active rotation about y by
*minus* alpha, so the Soviet longitudinal tilt alpha equals -phi of an ``Ry(phi)``
rotation (checked in ``tests/relative/test_rectify.py``).  omega and kappa have the
signs of ``Rx`` and ``Rz``.

All functions broadcast over leading axes: angles of shape (...,) or (..., 1) against
coordinates of shape (..., n).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def soviet_matrix(alpha_rad, omega_rad, kappa_rad):
    """Rotation matrix of Soviet elements, ``Ry(-alpha) Rx(omega) Rz(kappa)``.

    Parameters
    ----------
    alpha_rad, omega_rad, kappa_rad : array_like, shape (...,)

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
        Maps the photo-frame ray (x, y, -f) to the rectified (model) frame.
    """
    a, w, k = np.broadcast_arrays(*(np.asarray(v, float) for v in (alpha_rad, omega_rad,
                                                                   kappa_rad)))
    ca, sa, cw, sw, ck, sk = np.cos(a), np.sin(a), np.cos(w), np.sin(w), np.cos(k), np.sin(k)
    R = np.empty(a.shape + (3, 3))
    # the product Ry(-a) Rx(w) Rz(k) written out (checked against it in the tests)
    R[..., 0, 0] = ca * ck - sa * sw * sk
    R[..., 0, 1] = -ca * sk - sa * sw * ck
    R[..., 0, 2] = -sa * cw
    R[..., 1, 0] = cw * sk
    R[..., 1, 1] = cw * ck
    R[..., 1, 2] = -sw
    R[..., 2, 0] = sa * ck + ca * sw * sk
    R[..., 2, 1] = -sa * sk + ca * sw * ck
    R[..., 2, 2] = ca * cw
    return R


def matrix_to_soviet(R):
    """Inverse of :func:`soviet_matrix`.

    ``R = Ry(-a) Rx(w) Rz(k)``: R[1,2] = -sin w; R[0,2] = -sin a cos w;
    R[2,2] = cos a cos w; R[1,0] = cos w sin k; R[1,1] = cos w cos k.

    Returns
    -------
    awk_rad : ndarray, shape (..., 3)
        (alpha, omega, kappa), omega in [-pi/2, pi/2].
    """
    R = np.asarray(R, dtype=float)
    omega = np.arcsin(np.clip(-R[..., 1, 2], -1.0, 1.0))
    alpha = np.arctan2(-R[..., 0, 2], R[..., 2, 2])
    kappa = np.arctan2(R[..., 1, 0], R[..., 1, 1])
    return np.stack([alpha, omega, kappa], -1)


@dataclass(frozen=True)
class Rectified:
    """Intermediate and final quantities of formulas (4), each of shape (..., n)."""

    x1: np.ndarray
    y1: np.ndarray
    f_omega: np.ndarray
    x2: np.ndarray
    y2: np.ndarray
    f_alpha: np.ndarray
    x_t: np.ndarray
    y_t: np.ndarray


def rectify(x_mm, y_mm, f_mm, alpha_rad, omega_rad, kappa_rad) -> Rectified:
    """Formulas (4''') (4'') (4'): rectify image coordinates to the ideal case.

    Parameters
    ----------
    x_mm, y_mm : ndarray, shape (..., n)
    f_mm : float or ndarray broadcasting to (..., n)
    alpha_rad, omega_rad, kappa_rad : ndarray broadcasting to (..., n)
        Usually shape (..., 1).
    """
    f = f_mm
    ck, sk = np.cos(kappa_rad), np.sin(kappa_rad)
    cw, sw = np.cos(omega_rad), np.sin(omega_rad)
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    # (4''') rotation by kappa in the image plane
    x1 = x_mm * ck - y_mm * sk
    y1 = y_mm * ck + x_mm * sk
    # (4'') transverse tilt omega
    f_omega = f * cw - y1 * sw
    x2 = f * x1 / f_omega
    y2 = f * (y1 * cw + f * sw) / f_omega
    # (4') longitudinal tilt alpha
    f_alpha = f * ca - x2 * sa
    x_t = f * (x2 * ca + f * sa) / f_alpha
    y_t = f * y2 / f_alpha
    return Rectified(x1, y1, f_omega, x2, y2, f_alpha, x_t, y_t)


def project(U, f_mm):
    """Central projection of model-frame vectors onto z = -f.

    Parameters
    ----------
    U : ndarray, shape (..., 3)
    Returns x_t, y_t : ndarray, shape (...,)
    """
    s = -f_mm / U[..., 2]
    return U[..., 0] * s, U[..., 1] * s
