"""Rectification to the ideal (normal) case, formulas (4) of the method.

The Soviet elements (alpha, omega, kappa) of one image are applied in the order kappa,
omega, alpha.  In the project's right-handed convention (:mod:`aerotri.geometry.rotations`) this is

    R = Ry(-alpha) @ Rx(omega) @ Rz(kappa),     model vector = R @ (x, y, -f),

(:func:`aerotri.geometry.rotations.soviet_matrix`)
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


def trig(angle_rad):
    """(cos, sin) of an angle array: the cosine as ``sqrt(1 - sin^2)`` when every
    |angle| < 1 rad (cos > 0.54: within 5e-16 of numpy's cos, and several times cheaper
    per model in the engine's iterations), else numpy's cos."""
    a = np.asarray(angle_rad, float)
    s = np.sin(a)
    if np.abs(a).max(initial=0.0) < 1.0:
        return np.sqrt(1.0 - s * s), s
    return np.cos(a), s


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
    return rectify_parts(x_mm, y_mm, f_mm, trig(alpha_rad), trig(omega_rad),
                         trig(kappa_rad))[0]


def rectify_parts(x_mm, y_mm, f_mm, alpha_cs, omega_cs, kappa_cs, need_x_t=True,
                  keep_stages=True):
    """:func:`rectify` from the (cos, sin) of each element (computed once per model by
    the caller), and the ratios ``f / f_omega`` and ``f / f_alpha`` (the partials (7)-(9)
    reuse them); ``omega_cs`` None for an image without transverse tilt (the left image of
    the 1st system: f_omega = f, x2 = x1, y2 = y1, f / f_omega = 1); ``need_x_t`` False
    leaves x_t None (the y-parallax alone); ``keep_stages`` False lets x_t and y_t take
    the buffers of x2 and y2 (then ``rec.x2``, ``rec.y2`` are x_t, y_t: a smaller working
    set for the engine).  In place, one pass over the (m, n) arrays per operation; at zero
    elements (the first iteration from the zero start) the identity, the same numbers the
    formulas give (x cos 0 - y sin 0 = x exactly, f / f = 1).

    Returns
    -------
    rec : Rectified
    f_over_f_omega, f_over_f_alpha : ndarray (or 1.0)
    """
    f = f_mm
    ck, sk = kappa_cs
    ca, sa = alpha_cs
    if _all_zero(alpha_cs, omega_cs, kappa_cs):
        f_omega = np.empty_like(x_mm)
        f_omega[...] = f
        rec = Rectified(np.array(x_mm), np.array(y_mm), f_omega, x_mm, y_mm,
                        np.broadcast_to(f, np.shape(x_mm)),
                        np.array(x_mm) if need_x_t else None, np.array(y_mm))
        return rec, 1.0, 1.0
    # (4''') rotation by kappa in the image plane: x1 = x cos k - y sin k,
    # y1 = y cos k + x sin k
    x1 = x_mm * ck
    x1 -= y_mm * sk
    y1 = y_mm * ck
    y1 += x_mm * sk
    # (4'') transverse tilt omega: f_omega = f cos w - y1 sin w, x2 = f x1 / f_omega,
    # y2 = f (y1 cos w + f sin w) / f_omega
    if omega_cs is None:
        f_omega, x2, y2, ifo = f, x1, y1, 1.0
    else:
        cw, sw = omega_cs
        f_omega = y1 * -sw
        f_omega += f * cw
        ifo = np.divide(f, f_omega)
        x2 = x1 * ifo
        y2 = y1 * cw
        y2 += f * sw
        y2 *= ifo
    # (4') longitudinal tilt alpha: f_alpha = f cos a - x2 sin a,
    # x_t = f (x2 cos a + f sin a) / f_alpha, y_t = f y2 / f_alpha
    f_alpha = x2 * -sa
    f_alpha += f * ca
    ifa = np.divide(f, f_alpha)
    in_place = not keep_stages and omega_cs is not None       # (x2, y2 are not x1, y1)
    x_t = None
    if need_x_t:
        x_t = np.multiply(x2, ca, out=x2 if in_place else None)
        x_t += f * sa
        x_t *= ifa
    y_t = np.multiply(y2, ifa, out=y2 if in_place else None)
    return Rectified(x1, y1, f_omega, x2, y2, f_alpha, x_t, y_t), ifo, ifa


def _all_zero(*cs):
    """Whether every angle of the (cos, sin) pairs is zero (None: no such angle)."""
    return all(c is None or (not np.any(c[1]) and np.all(np.asarray(c[0]) == 1.0))
               for c in cs)


def project(U, f_mm):
    """Central projection of model-frame vectors onto z = -f.

    Parameters
    ----------
    U : ndarray, shape (..., 3)
    Returns x_t, y_t : ndarray, shape (...,)
    """
    s = -f_mm / U[..., 2]
    return U[..., 0] * s, U[..., 1] * s
