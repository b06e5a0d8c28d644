"""Image pairs to match, from the footprints the flight predicts (never all pairs).

A nadir photo at height ``H`` above the ground covers ``W p H / f`` by ``Hpx p H / f``
metres (``W``, ``Hpx`` the image size in pixels, ``p`` the pixel pitch).  Its heading is
not known before matching, so the footprint is taken as the circle of the mean half side
``r``, and two photos ``d`` apart are predicted to overlap by ``1 - d / (2 r)`` (the share
of the footprint along the line joining them).  Pairs, each once:

- ``model``: successive photos of a strip (always: they are the models);
- ``triple``: photos two apart in a strip whose predicted overlap exceeds ``min_overlap``
  (the triple overlap that chains the models);
- ``cross``: for every photo, its ``neighbours`` nearest photos of other strips whose
  predicted overlap exceeds ``min_overlap`` (the side overlap that ties the strips).

Their number grows as ``n (1 + 1 + neighbours)``, not ``n^2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

KINDS = ("model", "triple", "cross")


@dataclass(frozen=True)
class PairPlan:
    """The pairs to match.

    Attributes
    ----------
    pairs : ndarray of int, shape (m, 2)
        Photo indices, the first the smaller.
    kind : ndarray of str, shape (m,)
        ``model``, ``triple`` or ``cross`` (module docstring).
    overlap : ndarray, shape (m,)
        Predicted overlap of each pair (fraction of the footprint).
    """

    pairs: np.ndarray
    kind: np.ndarray
    overlap: np.ndarray

    def count(self, kind: str) -> int:
        return int(np.sum(self.kind == kind))


def footprint_radius_m(width_px, height_px, pixel_mm, f_mm, height_m):
    """Mean half side of each photo's ground footprint, m (module docstring)."""
    w, h, p, f, hh = (np.asarray(v, float) for v in (width_px, height_px, pixel_mm, f_mm,
                                                       height_m))
    return 0.25 * (w + h) * p * np.abs(hh) / f


def predicted_overlap(xy_m, radius_m, i, j):
    """``1 - d / (2 r)`` of photos i and j (r the mean of their radii), clipped to [0, 1]."""
    xy = np.asarray(xy_m, float)
    r = np.asarray(radius_m, float)
    i, j = np.asarray(i), np.asarray(j)
    d = np.hypot(*(xy[i] - xy[j]).T)
    return np.clip(1.0 - d / (r[i] + r[j]), 0.0, 1.0)


def plan_pairs(xy_m, radius_m, strips, neighbours: int = 6,
               min_overlap: float = 0.2) -> PairPlan:
    """Choose the pairs of a block (module docstring).

    Parameters
    ----------
    xy_m : ndarray, shape (n, 2)
        Plan positions, m.
    radius_m : ndarray, shape (n,)
        Footprint radii (:func:`footprint_radius_m`), m.
    strips : list of list of int
        Photo indices of each strip in flight order.
    """
    xy = np.asarray(xy_m, float)
    n = len(xy)
    strip_of = np.full(n, -1)
    for k, s in enumerate(strips):
        strip_of[list(s)] = k
    found: dict[tuple[int, int], str] = {}
    for s in strips:
        for a, b in zip(s[:-1], s[1:]):
            found[(min(a, b), max(a, b))] = "model"
    for s in strips:
        for a, b in zip(s[:-2], s[2:]):
            key = (min(a, b), max(a, b))
            if key not in found and predicted_overlap(xy, radius_m, a, b) > min_overlap:
                found[key] = "triple"
    if n > 1 and neighbours > 0:
        tree = cKDTree(xy)
        k = min(n, neighbours * 4 + 1)  # enough candidates to find the other strips'
        _, idx = tree.query(xy, k=k)
        idx = np.atleast_2d(idx)
        for a in range(n):
            others = [int(b) for b in idx[a] if b < n and strip_of[b] != strip_of[a]]
            for b in others[:neighbours]:
                key = (min(a, b), max(a, b))
                if key not in found and predicted_overlap(xy, radius_m, a, b) > min_overlap:
                    found[key] = "cross"
    keys = sorted(found)
    pairs = np.array(keys, int).reshape(-1, 2)
    kinds = np.array([found[k] for k in keys], dtype=object)
    ov = predicted_overlap(xy, radius_m, pairs[:, 0], pairs[:, 1]) if len(keys) else np.zeros(0)
    return PairPlan(pairs=pairs, kind=kinds, overlap=ov)
