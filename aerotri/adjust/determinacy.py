"""Is every photo of an adjusted bundle determined by its own rays, and does every active
ray look forward?  Pure geometry on the adjusted network and the observations kept.

A bundle can end with a photo that its observations do not fix: two points left after a
rejection, points on one 3-D line (the photo may turn about it), observations all at one
image position.  The normal equations are then singular or nearly so; the optimiser keeps
the start values, or moves the photo along the free direction, and the photo is printed
like any other.  :func:`photo_strength` measures each photo by its *resection*: the
covariance of its six parameters from its own active rays with the points held at their
adjusted coordinates.  Holding the points fixed can only make the photo look stronger than
it is in the block, so a photo this test calls undetermined is undetermined.

:func:`behind_camera` finds active observations whose adjusted point lies behind (or in
the plane of) its photo: no collinearity solution, whatever its residual.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.geometry.collinearity import jacobian_pose, photo_ray

MIN_POINTS = 3
"""Fewest distinct active points that fix a photo's six parameters."""
RESECTION_SIGMA_FACTOR = 50.0
"""A photo whose resection sigma of the centre (or of its angles times the mean depth)
exceeds this many times the ground footprint of one image sigma (``depth sigma / f``) is
undetermined.  Measured: the photos of the sample areas, the demo block and the real
blocks show 0.4-4.3 times; three points nearly on one line (1.6 mm off it across a 180 mm
format), 98 times; points on one line or at one image position, infinity."""


@dataclass(frozen=True, eq=False)
class PhotoStrength:
    """The resection of every photo of a network from its own active rays.

    Attributes
    ----------
    photo_ids : tuple of str
    n_points : ndarray of int
        Distinct active points on each photo.
    sigma_centre_m : ndarray
        Largest a-priori resection sigma of the projection centre, metres (inf where the
        resection is singular, NaN for a photo without rays).
    sigma_angle_rad : ndarray
        Largest a-priori resection sigma of the rotation, radians.
    depth_m : ndarray
        Mean depth of the photo's points along its axis, metres.
    sigma_image_rad : ndarray
        The image sigma over the principal distance (the angle of one image sigma).
    """

    photo_ids: tuple
    n_points: np.ndarray
    sigma_centre_m: np.ndarray
    sigma_angle_rad: np.ndarray
    depth_m: np.ndarray
    sigma_image_rad: np.ndarray

    @property
    def ratio(self) -> np.ndarray:
        """max(sigma of the centre, sigma of the angles x depth) over the ground footprint
        of one image sigma (inf where singular, NaN without rays)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return (np.maximum(self.sigma_centre_m, self.sigma_angle_rad * self.depth_m)
                    / (self.depth_m * self.sigma_image_rad))

    def undetermined(self) -> np.ndarray:
        """Indices of the photos their own rays do not fix."""
        r = self.ratio
        bad = (self.n_points < MIN_POINTS) | ~np.isfinite(r) | (r > RESECTION_SIGMA_FACTOR)
        return np.flatnonzero(bad)


def _rows(network, photo, point):
    """Network indices of each observation's photo and point (-1 where absent)."""
    ph = {p: i for i, p in enumerate(network.photo_ids)}
    pt = {p: i for i, p in enumerate(network.point_ids)}
    return (np.array([ph.get(p, -1) for p in photo], np.int64),
            np.array([pt.get(p, -1) for p in point], np.int64))


def photo_strength(network, photo, point, active, f_mm, sigma_mm) -> PhotoStrength:
    """The resection of every photo of ``network`` from its active observations.

    Parameters
    ----------
    network : aerotri.network.Network
    photo, point : sequence of str, shape (n,)
        The photo and point of each observation.
    active : ndarray of bool, shape (n,)
        Observations in the final adjustment.
    f_mm, sigma_mm : ndarray, shape (n,)
        Principal distance and a-priori image sigma of each observation's camera.
    """
    n_ph = len(network.photo_ids)
    pi, qi = _rows(network, photo, point)
    ok = np.asarray(active, bool) & (pi >= 0) & (qi >= 0)
    pi, qi = pi[ok], qi[ok]
    f = np.asarray(f_mm, float)[ok]
    s = np.asarray(sigma_mm, float)[ok]
    R = network.R_photo_to_frame[pi]
    C = network.C_m[pi]
    X = network.XYZ_m[qi]
    J = jacobian_pose(R, C, X, f) / s[:, None, None]           # (m, 2, 6), whitened
    N = np.zeros((n_ph, 6, 6))
    np.add.at(N, pi, np.einsum("mki,mkj->mij", J, J))
    depth = np.zeros(n_ph)
    np.add.at(depth, pi, np.abs(photo_ray(R, C, X)[:, 2]))
    count = np.bincount(pi, minlength=n_ph).astype(float)
    # distinct points (a point observed twice on one photo counts once)
    n_points = np.bincount(np.unique(pi * (qi.max(initial=0) + 1) + qi)
                           // (qi.max(initial=0) + 1), minlength=n_ph)
    mean_depth = np.where(count > 0, depth / np.maximum(count, 1.0), np.nan)
    s_image = np.zeros(n_ph)
    np.add.at(s_image, pi, s / f)
    s_image = np.where(count > 0, s_image / np.maximum(count, 1.0), np.nan)
    cov = _inverse_or_inf(N)
    d = np.sqrt(np.abs(np.diagonal(cov, axis1=1, axis2=2)))
    d[count == 0] = np.nan
    return PhotoStrength(tuple(network.photo_ids), n_points, d[:, 3:].max(axis=1),
                         d[:, :3].max(axis=1), mean_depth, s_image)


def _inverse_or_inf(N: np.ndarray) -> np.ndarray:
    """Batched inverse of symmetric 6x6 normal matrices; inf where singular (the
    eigenvalues are judged after scaling each matrix to unit diagonal)."""
    diag = np.sqrt(np.clip(np.diagonal(N, axis1=1, axis2=2), 1e-300, None))
    Ns = N / diag[:, :, None] / diag[:, None, :]
    w, V = np.linalg.eigh(Ns)
    singular = ~(w[:, 0] > 1e-12 * np.maximum(w[:, -1], 1e-300))
    inv_w = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), np.inf)
    cov_s = np.einsum("bik,bk,bjk->bij", V, np.where(singular[:, None], 0.0, inv_w), V)
    cov = cov_s / diag[:, :, None] / diag[:, None, :]
    cov[singular] = np.inf
    return cov


def behind_camera(network, photo, point, active) -> np.ndarray:
    """Indices of the active observations whose adjusted point is not in front of its
    photo (``v_z >= 0`` in the photo frame, :func:`aerotri.geometry.collinearity.photo_ray`)."""
    pi, qi = _rows(network, photo, point)
    ok = np.flatnonzero(np.asarray(active, bool) & (pi >= 0) & (qi >= 0))
    v = photo_ray(network.R_photo_to_frame[pi[ok]], network.C_m[pi[ok]],
                  network.XYZ_m[qi[ok]])
    return ok[~(v[:, 2] < 0)]
