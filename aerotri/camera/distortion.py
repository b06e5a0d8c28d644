"""Lens distortion formulas: displacement, its Jacobians, distortion and its exact inverse.

The model (radial after Brown, decentering after Brown-Conrady, normalised by ``r0``) is
defined on :class:`aerotri.camera.model.LensDistortion`.  Direction: the lens *displaces*
an ideal (collinear) image point, ``x_measured = x_ideal + d(x_ideal)``; :func:`distort`
applies that, :func:`undistort` solves it for ``x_ideal`` by Newton's method to 1e-12 mm,
so that ``distort(undistort(x)) = x`` holds to rounding.  A bundle that projects ground
points uses :func:`distort`; corrected photo coordinates come from :func:`undistort`.

All coordinates are photo coordinates reduced to the principal point, mm, shape (..., 2);
``centre_mm`` is the distortion centre relative to the principal point
(:attr:`CameraModel.distortion_centre_mm`).
"""

from __future__ import annotations

import numpy as np

from aerotri.camera.model import LensDistortion
from aerotri.errors import NotConvergedError

COEFFICIENTS = ("k0", "k1", "k2", "k3", "p1", "p2")
"""Order of the columns of :func:`coefficient_jacobian`."""

_UNDISTORT_TOL_MM = 1e-12
_UNDISTORT_MAX_ITER = 30


def _normalised(lens: LensDistortion, xy_mm, centre_mm):
    xy = np.asarray(xy_mm, dtype=float)
    uv = (xy - np.asarray(centre_mm, dtype=float)) / lens.r0_mm
    return uv[..., 0], uv[..., 1]


def displacement_mm(lens: LensDistortion, xy_mm, centre_mm=(0.0, 0.0)) -> np.ndarray:
    """Displacement ``d(x)`` of ideal image points by the lens, shape (..., 2), mm.

    ``d = r0 [u s(rho) + p1 (rho^2 + 2u^2) + 2 p2 u v,  v s(rho) + 2 p1 u v + p2 (rho^2 + 2v^2)]``
    with ``s = k0 + k1 rho^2 + k2 rho^4 + k3 rho^6`` (see :class:`LensDistortion`).
    """
    u, v = _normalised(lens, xy_mm, centre_mm)
    rho2 = u * u + v * v
    s = lens.k0 + rho2 * (lens.k1 + rho2 * (lens.k2 + rho2 * lens.k3))
    dx = u * s + lens.p1 * (rho2 + 2 * u * u) + 2 * lens.p2 * u * v
    dy = v * s + 2 * lens.p1 * u * v + lens.p2 * (rho2 + 2 * v * v)
    return lens.r0_mm * np.stack([dx, dy], -1)


def displacement_jacobian(lens: LensDistortion, xy_mm, centre_mm=(0.0, 0.0)) -> np.ndarray:
    """Derivative of :func:`displacement_mm` with respect to (x, y), shape (..., 2, 2).

    ``J[..., i, j] = d d_i / d x_j`` (dimensionless); r0 cancels: d/dx = (1/r0) d/du.
    """
    u, v = _normalised(lens, xy_mm, centre_mm)
    rho2 = u * u + v * v
    s = lens.k0 + rho2 * (lens.k1 + rho2 * (lens.k2 + rho2 * lens.k3))
    ds = lens.k1 + rho2 * (2 * lens.k2 + 3 * rho2 * lens.k3)  # ds / d(rho^2)
    p1, p2 = lens.p1, lens.p2
    dxu = s + 2 * u * u * ds + 6 * p1 * u + 2 * p2 * v
    dxv = 2 * u * v * ds + 2 * p1 * v + 2 * p2 * u
    dyu = 2 * u * v * ds + 2 * p1 * v + 2 * p2 * u
    dyv = s + 2 * v * v * ds + 2 * p1 * u + 6 * p2 * v
    return np.stack([np.stack([dxu, dxv], -1), np.stack([dyu, dyv], -1)], -2)


def coefficient_jacobian(lens: LensDistortion, xy_mm, centre_mm=(0.0, 0.0)) -> np.ndarray:
    """Derivative of :func:`displacement_mm` with respect to the coefficients
    ``COEFFICIENTS`` = (k0, k1, k2, k3, p1, p2), shape (..., 2, 6), mm per unit coefficient
    (what a self-calibrating bundle needs)."""
    u, v = _normalised(lens, xy_mm, centre_mm)
    rho2 = u * u + v * v
    radial = [rho2 ** i for i in range(4)]
    jx = [u * t for t in radial] + [rho2 + 2 * u * u, 2 * u * v]
    jy = [v * t for t in radial] + [2 * u * v, rho2 + 2 * v * v]
    return lens.r0_mm * np.stack([np.stack(jx, -1), np.stack(jy, -1)], -2)


def distort(lens: LensDistortion | None, xy_ideal_mm, centre_mm=(0.0, 0.0)) -> np.ndarray:
    """Ideal image points to where the lens images them, ``x + d(x)``, shape (..., 2), mm."""
    xy = np.array(xy_ideal_mm, dtype=float)
    if lens is None:
        return xy
    return xy + displacement_mm(lens, xy, centre_mm)


def undistort(lens: LensDistortion | None, xy_measured_mm, centre_mm=(0.0, 0.0)) -> np.ndarray:
    """Measured image points corrected for distortion: solves ``x + d(x) = x_measured``.

    Newton's method from ``x = x_measured`` with the analytic Jacobian ``I + dd/dx``;
    quadratic convergence, 2-3 iterations for aerial lenses (|d| of a few um).

    Parameters
    ----------
    lens : LensDistortion or None
        None returns a copy of the input.
    xy_measured_mm : array_like, shape (..., 2)
        Reduced to the principal point, mm.
    centre_mm : (float, float)
        Distortion centre relative to the principal point, mm.

    Returns
    -------
    xy_ideal_mm : ndarray, shape (..., 2)

    Raises
    ------
    NotConvergedError
        When the iteration does not reach 1e-12 mm (a distortion so strong that it is not
        invertible over the given points: the Jacobian ``I + dd/dx`` is singular there).
    """
    target = np.array(xy_measured_mm, dtype=float)
    if lens is None:
        return target
    xy = target.copy()
    eye = np.eye(2)
    for _ in range(_UNDISTORT_MAX_ITER):
        resid = xy + displacement_mm(lens, xy, centre_mm) - target
        jac = eye + displacement_jacobian(lens, xy, centre_mm)
        step = np.linalg.solve(jac, resid[..., None])[..., 0]
        xy = xy - step
        if not np.all(np.isfinite(xy)):
            break
        if np.max(np.abs(step), initial=0.0) <= _UNDISTORT_TOL_MM:
            return xy
    raise NotConvergedError("distortion correction did not converge: the distortion is not "
                            "invertible over these image points (check the coefficients, their "
                            f"signs and r0 = {lens.r0_mm:g} mm)", code="distortion.not_invertible")
