"""Rotation matrices and angle conventions, in one place.

Conventions (pinned in ``docs/conventions.md``):

* Photo frame: origin at the projection centre, x along the flight line, y to the left
  of it, z toward the projection centre from the image (up for a vertical photo); the
  ray of an image point (x, y) is (x, y, -f).
* Ground frame: X easting, Y northing, Z height (right-handed, local Cartesian metres or
  the local topocentric frame of a CRS).
* Exterior orientation (omega, phi, kappa), radians inside:
  ``R = Rx(omega) @ Ry(phi) @ Rz(kappa)`` maps photo-frame vectors to ground-frame
  vectors (active, right-handed rotations).  This is the transpose of the classical
  Wolf/ASPRS ground-to-image matrix ``M``: ``m11 = cos(phi) cos(kappa)``,
  ``m12 = sin(omega) sin(phi) cos(kappa) + cos(omega) sin(kappa)``, ...
  A strip flown westward has kappa near pi.

All functions accept stacked angles (shape (..., )) and return stacked matrices
(shape (..., 3, 3)).
"""

from __future__ import annotations

import numpy as np


def rot_x(angle_rad):
    """Active rotation about x. angle_rad : array_like, shape (...,). Returns (..., 3, 3)."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1),
                     np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def rot_y(angle_rad):
    """Active rotation about y. angle_rad : array_like, shape (...,). Returns (..., 3, 3)."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1),
                     np.stack([z, o, z], -1),
                     np.stack([-s, z, c], -1)], -2)


def rot_z(angle_rad):
    """Active rotation about z. angle_rad : array_like, shape (...,). Returns (..., 3, 3)."""
    a = np.asarray(angle_rad, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1),
                     np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def opk_to_matrix(omega_rad, phi_rad, kappa_rad):
    """Photo-to-ground rotation ``R = Rx(omega) Ry(phi) Rz(kappa)``.

    Parameters
    ----------
    omega_rad, phi_rad, kappa_rad : array_like, shape (...,)
        Exterior-orientation angles, radians.

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
        Maps photo-frame vectors to the ground frame.
    """
    return rot_x(omega_rad) @ rot_y(phi_rad) @ rot_z(kappa_rad)


def matrix_to_opk(R):
    """Inverse of :func:`opk_to_matrix`.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)

    Returns
    -------
    opk_rad : ndarray, shape (..., 3)
        (omega, phi, kappa) in radians, phi in [-pi/2, pi/2], omega and kappa in
        (-pi, pi].
    """
    R = np.asarray(R, dtype=float)
    # R[0,2] = sin(phi); R[1,2] = -sin(omega)cos(phi); R[2,2] = cos(omega)cos(phi)
    # R[0,0] = cos(phi)cos(kappa); R[0,1] = -cos(phi)sin(kappa)
    phi = np.arcsin(np.clip(R[..., 0, 2], -1.0, 1.0))
    omega = np.arctan2(-R[..., 1, 2], R[..., 2, 2])
    kappa = np.arctan2(-R[..., 0, 1], R[..., 0, 0])
    return np.stack([omega, phi, kappa], -1)


def wrap_angle(angle_rad):
    """Wrap angles to (-pi, pi]."""
    a = np.asarray(angle_rad, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)
