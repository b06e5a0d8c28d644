"""Check-point and control-point statistics: differences adjusted minus known.

The numbers of the paper's Table 4 are the RMS errors m_x, m_y, m_z of check points,
points never used in any estimate whose adjusted coordinates are compared with their
known ground coordinates.  The same statistics of control points are their residuals.

Conventions
-----------
* ``d = adjusted - known`` in metres, in the ground CRS.
* A coordinate the role does not know (Z of a ``horizontal`` point, X and Y of a
  ``vertical`` one) gives NaN and is left out of that axis' statistics; ``n`` counts
  points, ``n_x``, ``n_y``, ``n_z`` the coordinates that entered each axis.
* RMS is about zero (``m = sqrt(mean(d**2))``), not about the mean, as in the paper.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from aerotri.geometry.robust import robust_scale

CHECK_ROLES = ("check",)
CONTROL_ROLES = ("control", "horizontal", "vertical")


@dataclass(frozen=True, eq=False)
class PointDifferences:
    """Adjusted and known coordinates of a set of ground points.

    Attributes
    ----------
    ids : tuple of str, shape (j,)
    roles : tuple of str, shape (j,)
        Ground role of each point (``check``, ``control``, ``horizontal``, ``vertical``).
    XYZ_m : ndarray, shape (j, 3)
        Adjusted coordinates, metres.
    known_m : ndarray, shape (j, 3)
        Known coordinates, NaN where the role ignores a coordinate.
    dXYZ_m : ndarray, shape (j, 3)
        ``XYZ_m - known_m`` (NaN where unknown).
    """

    ids: tuple[str, ...]
    roles: tuple[str, ...]
    XYZ_m: np.ndarray
    known_m: np.ndarray
    dXYZ_m: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "ids", tuple(map(str, self.ids)))
        object.__setattr__(self, "roles", tuple(map(str, self.roles)))
        n = len(self.ids)
        for name in ("XYZ_m", "known_m", "dXYZ_m"):
            a = np.array(getattr(self, name), float).reshape(-1, 3)
            if len(a) != n:
                raise ValueError(f"{name} must have shape ({n}, 3), got {a.shape}")
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        if len(self.roles) != n:
            raise ValueError("ids and roles must have the same length")

    def __len__(self):
        return len(self.ids)

    def __repr__(self) -> str:
        return f"PointDifferences({len(self.ids)} points)"

    def select(self, roles: Sequence[str]) -> PointDifferences:
        """The subset of points whose role is one of ``roles``."""
        return self.take(np.isin(np.array(self.roles, dtype=object), tuple(roles)))

    def take(self, rows) -> PointDifferences:
        """The points of ``rows`` (a boolean mask or indices), in their order."""
        return PointDifferences(tuple(np.array(self.ids, dtype=object)[rows]),
                                tuple(np.array(self.roles, dtype=object)[rows]),
                                self.XYZ_m[rows], self.known_m[rows], self.dXYZ_m[rows])


def point_differences(point_ids, XYZ_adjusted_m, ground, roles=CHECK_ROLES) -> PointDifferences:
    """Differences adjusted minus known of the points that have a ground role in ``roles``.

    Parameters
    ----------
    point_ids : sequence of str, shape (k,)
    XYZ_adjusted_m : array_like, shape (k, 3)
        Adjusted coordinates, metres, ground CRS.
    ground : aerotri.block.GroundPoints or None
    roles : sequence of str
        Ground roles to keep (``("check",)`` by default).

    Returns
    -------
    PointDifferences
        One row per point of ``point_ids`` found in ``ground`` with one of ``roles``, in
        the order of ``point_ids``.  Known coordinates the role ignores are NaN.
    """
    ids = [str(p) for p in point_ids]
    XYZ = np.asarray(XYZ_adjusted_m, float).reshape(-1, 3)
    if len(XYZ) != len(ids):
        raise ValueError("point_ids and XYZ_adjusted_m must have the same length")
    if ground is None or not ids:
        e = np.zeros((0, 3))
        return PointDifferences((), (), e, e, e)
    rows = np.array([ground.get(p) if ground.get(p) is not None else -1 for p in ids], int)
    has = rows >= 0
    g_roles = np.array(ground.roles, dtype=object)
    keep = has.copy()
    keep[has] = np.isin(g_roles[rows[has]], tuple(roles))
    r = rows[keep]
    known = np.where(ground.used_mask()[r], ground.XYZ_m[r], np.nan)
    adj = XYZ[keep]
    return PointDifferences(tuple(np.array(ids, dtype=object)[keep]), tuple(g_roles[r]),
                            adj, known, adj - known)


def concat(parts: Sequence[PointDifferences]) -> PointDifferences:
    """Stack several PointDifferences (e.g. of every strip) into one.

    A point present in several parts stays once per part: this is how a check point seen
    in several strips counts once per strip in the overall statistics.
    """
    parts = list(parts)
    if not parts:
        e = np.zeros((0, 3))
        return PointDifferences((), (), e, e, e)
    return PointDifferences(sum((p.ids for p in parts), ()), sum((p.roles for p in parts), ()),
                            np.vstack([p.XYZ_m for p in parts]),
                            np.vstack([p.known_m for p in parts]),
                            np.vstack([p.dXYZ_m for p in parts]))


def _nan_stat(fn, a):
    a = a[np.isfinite(a)]
    return float(fn(a)) if a.size else float("nan")


@dataclass(frozen=True)
class Accuracy:
    """The headline accuracy of a set of differences (the paper's m_x, m_y, m_z), metres.

    The fields are in the order of the JSON statistics sections (``check_points``,
    ``control_points``), so ``dataclasses.asdict`` gives that layout.

    Attributes
    ----------
    n : int
        Points.
    n_x, n_y, n_z : int
        Coordinates that entered each axis.
    m_x, m_y, m_z : float
        RMS about zero of the differences in each axis, metres (NaN without data).
    mean_x, mean_y, mean_z : float
        Mean differences, metres.
    max_xy : float
        Largest horizontal distance sqrt(dX^2 + dY^2), metres.
    max_z : float
        Largest |dZ|, metres.
    """

    n: int
    n_x: int
    n_y: int
    n_z: int
    m_x: float
    m_y: float
    m_z: float
    mean_x: float = float("nan")
    mean_y: float = float("nan")
    mean_z: float = float("nan")
    max_xy: float = float("nan")
    max_z: float = float("nan")

    def __repr__(self) -> str:
        return (f"Accuracy(m_x={self.m_x:.3f} m, m_y={self.m_y:.3f} m, "
                f"m_z={self.m_z:.3f} m, n={self.n})")

    def as_dict(self) -> dict:
        """The JSON layout of a statistics section, metres."""
        return asdict(self)


def accuracy(d: PointDifferences) -> Accuracy:
    """Statistics of differences (see :class:`Accuracy`); a statistic with no data is NaN."""
    dx = np.asarray(d.dXYZ_m, float).reshape(-1, 3)
    n_ax = [int(np.isfinite(dx[:, j]).sum()) for j in range(3)]
    rms = [_nan_stat(lambda a: np.sqrt(np.mean(a * a)), dx[:, j]) for j in range(3)]
    mean = [_nan_stat(np.mean, dx[:, j]) for j in range(3)]
    return Accuracy(len(dx), *n_ax, *rms, *mean,
                    max_xy=_nan_stat(np.max, np.hypot(dx[:, 0], dx[:, 1])),
                    max_z=_nan_stat(np.max, np.abs(dx[:, 2])))


def summarize(d: PointDifferences) -> dict:
    """:func:`accuracy` as the dict of the JSON reports (:meth:`Accuracy.as_dict`)."""
    return accuracy(d).as_dict()


FAR_CHECK_FACTOR = 8.0
"""A check-point difference further than this many robust spreads from the median of its
axis is named (:func:`far_check_points`).  Measured: on the clean sample areas 1-6 (whose
unmodelled film deformation gives heavy tails) the largest is 6.0; a check point with a
blunder on its own rays is at 10-80."""
FAR_CHECK_MIN_POINTS = 8
"""Fewest check coordinates of an axis for its robust spread."""


@dataclass(frozen=True, eq=False)
class FarCheckPoints:
    """Check points whose differences stand far from the others'.

    Attributes
    ----------
    index : ndarray of int, shape (k,)
        Rows of the :class:`PointDifferences` tested.
    ratio : ndarray, shape (k, 3)
        ``|d - median| / spread`` per axis (NaN where unknown).
    spread_m : ndarray, shape (3,)
        The robust spread of each axis, ``1.4826 median |d - median|``, metres (NaN with
        fewer than :data:`FAR_CHECK_MIN_POINTS` coordinates).
    """

    index: np.ndarray
    ratio: np.ndarray
    spread_m: np.ndarray


def far_check_points(d: PointDifferences, factor: float = FAR_CHECK_FACTOR) -> FarCheckPoints:
    """The check points lying ``factor`` robust spreads or more from the median
    difference of an axis.

    A check point whose own rays carry a blunder is off by the blunder's effect, which
    its adjustment cannot show when the point has two rays (a blunder along the base moves
    its height with redundancy zero); a wrong known coordinate looks the same.  Either way
    one such point can rule the check RMS (a 3 m height among 5 cm ones), so it is named
    rather than left to the RMS.  The scale is the check points' own (median absolute
    deviation), not their predicted sigmas: a block's systematic errors widen every
    difference alike and must not name points.
    """
    dx = np.asarray(d.dXYZ_m, float).reshape(-1, 3)
    spread = np.full(3, np.nan)
    ratio = np.full(dx.shape, np.nan)
    for j in range(3):
        v = dx[:, j]
        ok = np.isfinite(v)
        if ok.sum() < FAR_CHECK_MIN_POINTS:
            continue
        med = np.median(v[ok])
        s = robust_scale(v[ok])
        if not s > 0:
            continue
        spread[j] = s
        ratio[:, j] = np.abs(v - med) / s
    far = np.flatnonzero(np.nanmax(np.nan_to_num(ratio, nan=0.0), axis=1, initial=0.0)
                         >= factor)
    return FarCheckPoints(far, ratio[far], spread)
