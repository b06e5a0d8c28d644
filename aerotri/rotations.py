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


# Navigation attitudes (IMU): roll, pitch, heading of a body frame x forward, y right,
# z down, relative to north-east-down axes; the ground frame is east-north-up (X, Y, Z).
_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_BODY_TO_PHOTO = np.diag([1.0, -1.0, -1.0])   # x forward, y right, z down -> y left, z up


def rph_to_matrix(roll_rad, pitch_rad, heading_rad):
    """Photo-to-ground rotation from navigation angles.

    ``R = N Rz(heading) Ry(pitch) Rx(roll) B`` with ``N`` north-east-down to the ground's
    east-north-up and ``B`` the photo frame to the body frame (x forward, y right, z down):
    heading clockwise from the ground Y axis (grid north), pitch nose up, roll right wing
    down.  Level flight due east (0, 0, 90 deg) gives omega = phi = kappa = 0.

    Parameters
    ----------
    roll_rad, pitch_rad, heading_rad : array_like, shape (...,)

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
    """
    return _NED_TO_ENU @ rot_z(heading_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad) @ _BODY_TO_PHOTO


def matrix_to_rph(R):
    """Inverse of :func:`rph_to_matrix`: (roll, pitch, heading), shape (..., 3), radians;
    pitch in [-pi/2, pi/2], heading in [0, 2 pi)."""
    M = _NED_TO_ENU.T @ np.asarray(R, dtype=float) @ _BODY_TO_PHOTO
    # M = Rz(h) Ry(p) Rx(r): M[2,0] = -sin p, M[2,1] = cos p sin r, M[1,0] = sin h cos p
    pitch = np.arcsin(np.clip(-M[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(M[..., 2, 1], M[..., 2, 2])
    heading = np.mod(np.arctan2(M[..., 1, 0], M[..., 0, 0]), 2.0 * np.pi)
    return np.stack([roll, pitch, heading], -1)
