"""The one place where aerotri's photo frame meets gtsam's camera frame.

aerotri (see :mod:`aerotri.geometry.rotations`) uses the photogrammetric photo frame: origin at the
projection centre, x along the flight line, y to the left, z up (toward the projection
centre from the image); the ray of an image point (x, y) in mm is (x, y, -f), and
``R_photo_to_ground`` maps photo vectors to ground vectors.

gtsam's pinhole camera (``PinholeCamera``, ``GenericProjectionFactor``) looks along its
+z axis with x to the right and y down in the image, and projects a camera-frame point
(Xc, Yc, Zc) to ``u = fx Xc / Zc + u0``, ``v = fy Yc / Zc + v0``.  A ``Pose3`` in gtsam is
camera-to-world: world vector = ``pose.rotation() @ camera vector``, and its translation is
the projection centre.

The photo-to-camera rotation is ``P = diag(1, -1, -1)`` (a rotation by pi about x, det +1):

* the ray (x, y, -f) becomes (x, -y, f), which projects with ``fx = fy = f`` and
  ``u0 = v0 = 0`` to ``(u, v) = (x, -y)``: gtsam image coordinates are aerotri's mm
  coordinates with y negated;
* ``R_cam_to_ground = R_photo_to_ground @ P`` (P is its own inverse and transpose).

Calibrated coordinates (what gtsam's ``CalibratedCamera`` projects to) are
``(x / f, -y / f)``; the bundle keeps millimetres with a ``Cal3_S2(f, f, 0, 0, 0)`` so
that the noise model is the camera's sigma in mm directly.
"""

from __future__ import annotations

import numpy as np

from aerotri.geometry.rotations import P_PHOTO_TO_CAM


def photo_to_cam_rotation(R_photo_to_ground):
    """Camera-to-ground rotation of gtsam's ``Pose3`` from aerotri's photo-to-ground one.

    Parameters
    ----------
    R_photo_to_ground : array_like, shape (..., 3, 3)

    Returns
    -------
    R_cam_to_ground : ndarray, shape (..., 3, 3)
    """
    return np.asarray(R_photo_to_ground, float) @ P_PHOTO_TO_CAM


def cam_to_photo_rotation(R_cam_to_ground):
    """Inverse of :func:`photo_to_cam_rotation` (the same product, since P = P^-1)."""
    return np.asarray(R_cam_to_ground, float) @ P_PHOTO_TO_CAM


def mm_to_gtsam_uv(xy_mm):
    """aerotri image coordinates (mm, y left) to gtsam image coordinates (mm, v down).

    xy_mm : array_like, shape (n, 2).  Returns ndarray, shape (n, 2): (x, -y).
    """
    uv = np.array(xy_mm, float, copy=True).reshape(-1, 2)
    uv[:, 1] *= -1.0
    return uv


def gtsam_uv_to_mm(uv):
    """Inverse of :func:`mm_to_gtsam_uv` (the same sign flip)."""
    return mm_to_gtsam_uv(uv)


def mm_to_calibrated(xy_mm, f_mm):
    """aerotri mm coordinates to gtsam calibrated coordinates (x / f, -y / f), shape (n, 2)."""
    return mm_to_gtsam_uv(xy_mm) / float(f_mm)


def pose3(R_photo_to_ground, C_m):
    """gtsam ``Pose3`` of one photo from aerotri's rotation (3, 3) and projection centre (3,)."""
    import gtsam

    return gtsam.Pose3(gtsam.Rot3(photo_to_cam_rotation(R_photo_to_ground)),
                       np.asarray(C_m, float).reshape(3))


def from_pose3(pose):
    """aerotri (R_photo_to_ground (3, 3), C_m (3,)) from a gtsam ``Pose3``."""
    return cam_to_photo_rotation(pose.rotation().matrix()), np.asarray(pose.translation(), float)
