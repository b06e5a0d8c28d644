"""Synthetic stereo pairs for the relative-orientation experiments of the method.

The paper studied 120 stereo pairs of different areas, each measured in 16 standard
positions and solved with 6, 9, 12 and 16 of them.  :func:`make_pairs` makes such a set:
vertical photography with random tilts, swings, base components and terrain relief, the
16 standard points measured on both photos with Gaussian noise.

Standard positions (left-photo coordinates, image base ``b`` mm, half-height ``d`` mm of the
measured band across the flight):

======  ===============================  ===============================
points  columns (x, mm)                  rows (y, mm)
======  ===============================  ===============================
6       0, b                             -d, 0, d        (von Gruber)
9       0, b/2, b                        -d, 0, d
12      0, b/2, b                        -d, -d/3, d/3, d
16      0, b/3, 2b/3, b                  -d, -d/3, d/3, d
======  ===============================  ===============================

Every point set is a subset of the 16-point layout grown by :data:`SUBSETS`, except that the
9- and 12-point columns at b/2 are their own points (a real operator picks them anew);
:func:`make_pairs` therefore measures the union of all layouts (22 points) and
:data:`SUBSETS` indexes into it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.geometry.collinearity import project_mm
from aerotri.geometry.rotations import opk_to_matrix


def _layout(cols, rows):
    return [(c, r) for r in rows for c in cols]


def standard_positions(b_mm: float, d_mm: float):
    """The union of the standard layouts and the index set of each.

    Returns
    -------
    xy : ndarray, shape (k, 2)
        Left-photo positions of every standard point, mm.
    subsets : dict of int to ndarray of int
        Rows of ``xy`` that form the 6, 9, 12 and 16-point layouts.
    """
    layouts = {
        6: _layout((0.0, b_mm), (-d_mm, 0.0, d_mm)),
        9: _layout((0.0, b_mm / 2, b_mm), (-d_mm, 0.0, d_mm)),
        12: _layout((0.0, b_mm / 2, b_mm), (-d_mm, -d_mm / 3, d_mm / 3, d_mm)),
        16: _layout((0.0, b_mm / 3, 2 * b_mm / 3, b_mm), (-d_mm, -d_mm / 3, d_mm / 3, d_mm)),
    }
    pts: list[tuple[float, float]] = []
    subsets = {}
    for n, lay in layouts.items():
        idx = []
        for p in lay:
            key = (round(p[0], 9), round(p[1], 9))
            if key not in pts:
                pts.append(key)
            idx.append(pts.index(key))
        subsets[n] = np.array(idx)
    return np.array(pts, float), subsets


@dataclass(frozen=True)
class PairSet:
    """Stereo pairs measured in the standard positions.

    Attributes
    ----------
    xy_left_mm, xy_right_mm : ndarray, shape (m, k, 2)
        Noisy measurements, reduced to the principal point.
    xy_left_true_mm, xy_right_true_mm : ndarray, shape (m, k, 2)
        The same without noise.
    f_mm : float
    subsets : dict of int to ndarray of int
        Point indices of the 6/9/12/16-point layouts.
    R_left, R_right : ndarray, shape (m, 3, 3)
        True photo-to-ground rotations.
    base_m : ndarray, shape (m, 3)
        True base vectors C_right - C_left, metres.
    sigma_mm : float
    """

    xy_left_mm: np.ndarray
    xy_right_mm: np.ndarray
    xy_left_true_mm: np.ndarray
    xy_right_true_mm: np.ndarray
    f_mm: float
    subsets: dict
    R_left: np.ndarray
    R_right: np.ndarray
    base_m: np.ndarray
    sigma_mm: float


def make_pairs(n_pairs: int = 120, *, seed: int = 0, f_mm: float = 100.0,
               H_m: float = 800.0, frame_mm: float = 180.0, overlap: float = 0.6,
               sigma_mm: float = 0.010, tilt_sigma_deg: float = 1.0,
               kappa_range_deg: tuple[float, float] = (-3.0, 3.0),
               base_sigma: float = 0.02, relief_m: float = 40.0) -> PairSet:
    """Random stereo pairs measured in the standard positions.

    Parameters
    ----------
    n_pairs : int
    seed : int
        Seed of the numpy Generator; the same seed gives the same pairs.
    f_mm, H_m, frame_mm, overlap :
        Camera constant, flying height over the datum, frame size and forward overlap; the
        image base is ``b = frame_mm * (1 - overlap)``.
    sigma_mm : float
        Standard deviation of one measured image coordinate.
    tilt_sigma_deg : float
        Standard deviation of omega and phi of each photo.
    kappa_range_deg : (float, float)
        Uniform range of the swing of each photo (the paper's hard case: 20-25 deg).
    base_sigma : float
        Standard deviation of b_y/b_x and b_z/b_x (flight-line wander, height change).
    relief_m : float
        Terrain heights are uniform in [-relief_m, relief_m].
    """
    rng = np.random.default_rng(seed)
    b_mm = frame_mm * (1.0 - overlap)
    d_mm = 0.4 * frame_mm
    pos, subsets = standard_positions(b_mm, d_mm)
    k = len(pos)
    B = b_mm * H_m / f_mm  # air base, metres (H/f is metres of ground per mm of image)

    tilt = np.radians(tilt_sigma_deg)
    kap = np.radians(np.asarray(kappa_range_deg, float))
    R_l = opk_to_matrix(rng.normal(0, tilt, n_pairs), rng.normal(0, tilt, n_pairs),
                        rng.uniform(kap[0], kap[1], n_pairs))
    R_r = opk_to_matrix(rng.normal(0, tilt, n_pairs), rng.normal(0, tilt, n_pairs),
                        rng.uniform(kap[0], kap[1], n_pairs))
    base = np.column_stack([np.full(n_pairs, B), rng.normal(0, base_sigma, n_pairs) * B,
                            rng.normal(0, base_sigma, n_pairs) * B])
    C_l = np.zeros((n_pairs, 3))
    C_l[:, 2] = H_m
    C_r = C_l + base
    # ground points: the nominal positions on a vertical left photo, on random terrain
    Z = rng.uniform(-relief_m, relief_m, (n_pairs, k))
    XY = pos[None] * (H_m - Z)[..., None] / f_mm  # vertical-photo back projection
    X = np.concatenate([XY, Z[..., None]], -1)

    def project(R, C):
        return project_mm(R[:, None], C[:, None, :], X, f_mm)

    xl, xr = project(R_l, C_l), project(R_r, C_r)
    nl = rng.normal(0, sigma_mm, xl.shape)
    nr = rng.normal(0, sigma_mm, xr.shape)
    return PairSet(xy_left_mm=xl + nl, xy_right_mm=xr + nr, xy_left_true_mm=xl,
                   xy_right_true_mm=xr, f_mm=f_mm, subsets=subsets, R_left=R_l, R_right=R_r,
                   base_m=base, sigma_mm=sigma_mm)
