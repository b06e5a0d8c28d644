"""The collinearity projection and its analytic Jacobians, in aerotri's frames.

A ground point X (metres) seen from the projection centre C (metres) by a photo with the
photo-to-ground rotation R (``docs/conventions.md``) lies on the ray

    v = R^T (X - C)                    (photo frame, metres; v_z < 0 in front),

and its image coordinates, reduced to the principal point, are

    x = -f v_x / v_z,    y = -f v_y / v_z          (mm, f the camera constant in mm).

Every function broadcasts over leading axes: ``R`` (..., 3, 3), ``C`` and ``X`` (..., 3),
``f_mm`` a float or (...,); a single observation is a batch of one.  The Jacobians are
those of ``(x, y)`` (mm) with respect to:

* the ground point X (:func:`jacobian_point`), shape (..., 2, 3), mm per metre;
* the pose (:func:`jacobian_pose`), shape (..., 2, 6): a small rotation (radians, three
  columns) and the centre C (metres, three columns).  The rotation is either about the
  ground axes, ``R' = (I + [dtheta]x) R`` (``rotation="ground"``), or about the photo
  axes, ``R' = R (I + [dtheta]x)`` (``rotation="photo"``, what an update
  ``R @ rotvec_to_matrix(dtheta)`` linearises).
"""

from __future__ import annotations

import numpy as np

from aerotri.geometry.rotations import skew


def photo_ray(R_photo_to_ground, C_m, X_m):
    """The ray ``v = R^T (X - C)`` in the photo frame, metres, shape (..., 3).

    Parameters
    ----------
    R_photo_to_ground : array_like, shape (3, 3) or (..., 3, 3)
        One photo (a matrix product over the points) or one rotation per observation.
    C_m, X_m : array_like, shape (..., 3)
    """
    R = np.asarray(R_photo_to_ground, float)
    d = np.asarray(X_m, float) - np.asarray(C_m, float)
    if R.ndim == 2:
        return d @ R                 # rows (X - C)^T R = (R^T (X - C))^T
    return np.einsum("...ji,...j->...i", R, d)


def ray_spread_deg(C_m, X_m, obs_point, n_points: int):
    """How widely each point's rays spread: twice the largest angle of a ray to their
    mean direction, degrees (0 for one ray, NaN for a point without any).

    A point whose rays spread little has a barely determined depth (a short base, a
    rig's cameras at one position, a point far away).

    Parameters
    ----------
    C_m, X_m : array_like, shape (m, 3)
        Projection centre and point of each observation.
    obs_point : array_like of int, shape (m,)
        The point index of each observation.
    n_points : int
    """
    d = np.asarray(X_m, float) - np.asarray(C_m, float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    q = np.asarray(obs_point, int)
    mean = np.zeros((n_points, 3))
    np.add.at(mean, q, d)
    norm = np.linalg.norm(mean, axis=1, keepdims=True)
    mean = mean / np.where(norm > 0, norm, 1.0)
    ang = np.degrees(np.arccos(np.clip(np.sum(d * mean[q], axis=1), -1.0, 1.0)))
    spread = np.full(n_points, np.nan)
    spread[np.unique(q)] = 0.0
    np.fmax.at(spread, q, 2 * ang)
    return spread


def project_mm(R_photo_to_ground, C_m, X_m, f_mm, *, return_ray: bool = False):
    """Collinearity projection of ground points into photos.

    Parameters
    ----------
    R_photo_to_ground : array_like, shape (..., 3, 3)
        Photo-to-ground rotation of the photo of each observation.
    C_m : array_like, shape (..., 3)
        Projection centres, metres.
    X_m : array_like, shape (..., 3)
        Ground points, metres.
    f_mm : float or array_like, shape (...)
        Camera constant, mm.
    return_ray : bool
        Also return the ray in the photo frame.

    Returns
    -------
    xy_mm : ndarray, shape (..., 2)
        ``x = -f v_x / v_z``, ``y = -f v_y / v_z``, mm (infinite or NaN where ``v_z = 0``).
    v : ndarray, shape (..., 3)
        Only with ``return_ray``: :func:`photo_ray`, metres (``v_z < 0``: in front).
    """
    v = photo_ray(R_photo_to_ground, C_m, X_m)
    xy = -_f_column(f_mm) * v[..., :2] / v[..., 2:3]
    return (xy, v) if return_ray else xy


def _f_column(f_mm):
    """f as a float, or (..., 1) to broadcast against (..., 2)."""
    return np.asarray(f_mm, float)[..., None] if np.ndim(f_mm) else float(f_mm)


def _d_xy_d_ray(v, f_mm):
    """d(x, y)/dv of ``x = -f v_x / v_z``, ``y = -f v_y / v_z``, shape (..., 2, 3)."""
    f = np.broadcast_to(np.asarray(f_mm, float), v.shape[:-1])
    z = v[..., 2]
    d = np.zeros(v.shape[:-1] + (2, 3))
    d[..., 0, 0] = -f / z
    d[..., 1, 1] = -f / z
    d[..., 0, 2] = f * v[..., 0] / z ** 2
    d[..., 1, 2] = f * v[..., 1] / z ** 2
    return d


def jacobian_point(R_photo_to_ground, C_m, X_m, f_mm):
    """Jacobian of :func:`project_mm` with respect to the ground point.

    Parameters are those of :func:`project_mm`.

    Returns
    -------
    J : ndarray, shape (..., 2, 3)
        ``d(x, y)/dX = d(x, y)/dv R^T``, mm per metre.  With respect to the centre it is
        ``-J``.
    """
    R = np.asarray(R_photo_to_ground, float)
    v = photo_ray(R, C_m, X_m)
    return _d_xy_d_ray(v, f_mm) @ np.swapaxes(R, -1, -2)


def jacobian_pose(R_photo_to_ground, C_m, X_m, f_mm, *, rotation: str = "ground"):
    """Jacobian of :func:`project_mm` with respect to the pose of the photo.

    Parameters
    ----------
    R_photo_to_ground, C_m, X_m, f_mm :
        As in :func:`project_mm`.
    rotation : {"ground", "photo"}
        The axes of the small rotation (module docstring): ``"ground"``,
        ``R' = (I + [dtheta]x) R`` gives ``dv = R^T [X - C]x dtheta``; ``"photo"``,
        ``R' = R (I + [dtheta]x)`` gives ``dv = [v]x dtheta``.

    Returns
    -------
    J : ndarray, shape (..., 2, 6)
        Columns: the small rotation about x, y, z (mm per radian), then the centre
        X, Y, Z (mm per metre).
    """
    R = np.asarray(R_photo_to_ground, float)
    d = np.asarray(X_m, float) - np.asarray(C_m, float)
    v = photo_ray(R, C_m, X_m)
    Jv = _d_xy_d_ray(v, f_mm)
    JX = Jv @ np.swapaxes(R, -1, -2)
    if rotation == "ground":
        Jt = JX @ skew(d)
    elif rotation == "photo":
        Jt = Jv @ skew(v)
    else:
        raise ValueError(f"rotation must be 'ground' or 'photo', got {rotation!r}")
    return np.concatenate([Jt, -JX], axis=-1)
