"""Rotation matrices in every parameterisation aerotri uses, in one place.

* omega-phi-kappa of exterior orientation (:func:`opk_to_matrix`, :func:`matrix_to_opk`);
* the method's alpha-omega-kappa of relative orientation (:func:`soviet_matrix`,
  :func:`matrix_to_soviet`; formulas (4) of the method apply kappa, omega, alpha);
* roll-pitch-heading of navigation (:func:`rph_to_matrix`, :func:`matrix_to_rph`);
* rotation vectors (Rodrigues: axis times angle, :func:`rotvec_to_matrix`,
  :func:`matrix_to_rotvec`) and unit quaternions (w, x, y, z) (:func:`quat_to_matrix`,
  :func:`matrix_to_quat`), as COLMAP and BAL store them;
* the nearest rotation of a matrix (:func:`nearest_rotation`) and the cross-product
  matrix (:func:`skew`).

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
(shape (..., 3, 3)); angles in radians.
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
P_PHOTO_TO_CAM = np.diag([1.0, -1.0, -1.0])
"""aerotri's photo frame (x along the flight, y left, z up; rays (x, y, -f)) to the camera
frame of gtsam and COLMAP (z forward, y down): a half turn about x, its own inverse."""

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


# The method's elements of relative orientation (alpha, omega, kappa): formulas (4) apply
# kappa, then omega, then alpha; (4') is an active rotation about y by *minus* alpha, so the
# method's longitudinal tilt alpha is -phi of an Ry(phi) rotation (docs/conventions.md).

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
    return soviet_matrix_cs((np.cos(a), np.sin(a)), (np.cos(w), np.sin(w)),
                            (np.cos(k), np.sin(k)))


def soviet_axis(alpha_cs, omega_cs):
    """Third column of :func:`soviet_matrix` (the camera axis R e_z in the rectified
    frame; kappa does not enter), from the (cos, sin) of alpha and omega (omega_cs None
    for omega = 0): ``(-sin a cos w, -sin w, cos a cos w)``."""
    ca, sa = alpha_cs
    if omega_cs is None:
        return -sa, np.zeros_like(sa), ca
    cw, sw = omega_cs
    return -sa * cw, -sw, ca * cw


def soviet_matrix_cs(alpha_cs, omega_cs, kappa_cs):
    """:func:`soviet_matrix` from the (cos, sin) pairs of the three angles (arrays that
    broadcast together), shape (..., 3, 3)."""
    ca, sa, cw, sw, ck, sk = np.broadcast_arrays(*alpha_cs, *omega_cs, *kappa_cs)
    R = np.empty(ca.shape + (3, 3))
    sa_sw, ca_sw = sa * sw, ca * sw
    # the product Ry(-a) Rx(w) Rz(k) written out (checked against it in the tests)
    R[..., 0, 0] = ca * ck - sa_sw * sk
    R[..., 0, 1] = -ca * sk - sa_sw * ck
    R[..., 1, 0] = cw * sk
    R[..., 1, 1] = cw * ck
    R[..., 2, 0] = sa * ck + ca_sw * sk
    R[..., 2, 1] = -sa * sk + ca_sw * ck
    R[..., 0, 2], R[..., 1, 2], R[..., 2, 2] = soviet_axis((ca, sa), (cw, sw))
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


def skew(v):
    """Cross-product matrices ``[v]x`` (``[v]x @ u = v x u``): (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, float)
    K = np.zeros(v.shape + (3,))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    return K


def matrix_to_quat(R):
    """Unit quaternion (w, x, y, z), w >= 0, of rotation matrices (Shepperd's method).

    R : array_like, shape (..., 3, 3).  Returns ndarray, shape (..., 4).
    """
    R = np.asarray(R, float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    t = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                  1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(t, -1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(t, k[..., None], -1)[..., 0], 1e-300))
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], \
        R[..., 1, 0] - R[..., 0, 1]
    s01, s02, s12 = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], \
        R[..., 1, 2] + R[..., 2, 1]
    # the largest of w, x, y, z is s / 4; the others follow from it without cancellation
    cand = np.stack([np.stack([s / 4, d21 / s, d02 / s, d10 / s], -1),
                     np.stack([d21 / s, s / 4, s01 / s, s02 / s], -1),
                     np.stack([d02 / s, s01 / s, s / 4, s12 / s], -1),
                     np.stack([d10 / s, s02 / s, s12 / s, s / 4], -1)], -2)
    q = np.take_along_axis(cand, k[..., None, None], -2)[..., 0, :]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_to_matrix(q):
    """Rotation matrices of quaternions (w, x, y, z) (normalised first).

    q : array_like, shape (..., 4).  Returns ndarray, shape (..., 3, 3).
    """
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def rotvec_to_matrix(r):
    """Rotation matrices of rotation vectors (Rodrigues: axis times angle, radians).

    r : array_like, shape (..., 3).  Returns ndarray, shape (..., 3, 3).
    """
    r = np.asarray(r, float)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    # quaternion (cos(theta/2), sin(theta/2) r / theta); np.sinc keeps theta -> 0 exact
    half = 0.5 * np.sinc(theta / (2 * np.pi))
    return quat_to_matrix(np.concatenate([np.cos(theta / 2), r * half], -1))


def matrix_to_rotvec(R):
    """Rotation vectors of rotation matrices, (..., 3, 3) -> (..., 3), angle in [0, pi]."""
    q = matrix_to_quat(R)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2 * np.arctan2(s, q[..., :1])
    factor = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0 / q[..., :1])
    return q[..., 1:] * factor


def nearest_rotation(A):
    """The rotation nearest to each matrix in the Frobenius norm (polar decomposition by
    SVD, the sign of the last singular vector fixed so that det = +1).

    A : array_like, shape (..., 3, 3).  Returns ndarray, shape (..., 3, 3).
    """
    U, _, Vt = np.linalg.svd(np.asarray(A, float))
    D = np.ones(U.shape[:-1])
    D[..., -1] = np.sign(np.linalg.det(U @ Vt))
    return (U * D[..., None, :]) @ Vt
