"""Tie points where the method wants them: the standard (von Gruber) positions of a model.

A model is two successive photos of a strip, left ``a`` and right ``b``.  Its image base
``bvec`` (pixels, in the left photo) is the median of ``xy_a - xy_b`` over the tracks the
two share: the right photo's centre lies at ``c + bvec`` in the left one (``c`` the image
centre).  With ``u = bvec / |bvec|`` and ``n`` perpendicular to it, the standard positions
of :func:`aerotri.study.pairs.standard_positions` are ``c + s u + t n`` for the layout's
columns ``s`` (0, b/2, b; 0, b/3, 2b/3, b) and rows ``t`` (-d, 0, d; -d, -d/3, d/3, d),
``d = band`` times the half extent of the frame across the base (the measured band:
0.85; a position without a point is moved toward the strip axis, to 0.65 and then 0.45,
as an operator moves a point off a field without texture).

For each position the tracks the model shares that lie within ``radius`` of it in the left
photo are candidates (0.45 of the 16-point layout's smallest spacing, at least a tenth of
the shorter frame side: with a short base the positions are areas, as the von Gruber
areas of a plotter operator); each track serves one position of a model (the position
with the best candidate chooses first); the best is the one
with the lowest ``distance / radius - 0.25 min(rays - 2, 4)``: a track on more photos
(triple overlap, neighbouring strips) is preferred over a nearer one of two rays when it
is at most a quarter radius farther per extra ray (up to four).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.study.pairs import standard_positions

LAYOUTS = (6, 9, 12, 16)
BAND = 0.85
BANDS = (BAND, 0.65, 0.45)
RAY_BONUS = 0.25
RADIUS_FRAME = 0.1
N_POSITIONS = len(standard_positions(1.0, 1.0)[0])  # the union of the layouts


@dataclass(frozen=True)
class ModelPoints:
    """The standard points of one model.

    Attributes
    ----------
    left, right : int
        Photo indices.
    base_px : ndarray (2,)
        Image base in the left photo, pixels (NaN without common tracks).
    common : int
        Tracks the two photos share.
    chosen : ndarray of int
        Track chosen at each standard position (-1: none within the radius), in the order
        of the union layout of :func:`aerotri.study.pairs.standard_positions`.
    filled : dict of int to int
        Positions of each layout (6, 9, 12, 16) that have a point.
    """

    left: int
    right: int
    base_px: np.ndarray
    common: int
    chosen: np.ndarray
    filled: dict

    def complete(self, layout: int) -> bool:
        return self.filled.get(layout, 0) == layout


def common_tracks(tracks, a: int, b: int):
    """Tracks seen on photos a and b: (track ids, xy on a, xy on b)."""
    ma, mb = tracks.photo == a, tracks.photo == b
    ta, tb = tracks.track[ma], tracks.track[mb]
    common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    return common, tracks.xy_px[ma][ia], tracks.xy_px[mb][ib]


def positions_px(base_px, size_px, band: float = BAND):
    """Standard positions in the left photo, pixels, and the index sets of the layouts."""
    w, h = float(size_px[0]), float(size_px[1])
    b = float(np.hypot(*base_px))
    u = np.asarray(base_px, float) / max(b, 1e-9)
    # perpendicular, pointing to the left of the base in photo axes (row down: flip)
    n = np.array([u[1], -u[0]])
    half_across = 0.5 * (w * abs(n[0]) + h * abs(n[1]))
    st, subsets = standard_positions(b, band * half_across)
    c = np.array([w / 2, h / 2])
    xy = c + st[:, :1] * u + st[:, 1:] * n
    return xy, subsets


def select_model(tracks, rays, a: int, b: int, size_px) -> ModelPoints:
    """Choose the best track at every standard position of the model (a, b)."""
    common, xa, xb = common_tracks(tracks, a, b)
    nan = np.full(2, np.nan)
    if len(common) < 2:
        return ModelPoints(a, b, nan, len(common), np.full(N_POSITIONS, -1),
                           {k: 0 for k in LAYOUTS})
    base = np.median(xa - xb, axis=0)
    chosen = np.full(N_POSITIONS, -1)
    free = np.ones(len(common), bool)
    for band in BANDS:  # a position with no point moves toward the strip axis
        pos, subsets = positions_px(base, size_px, band)
        # spacing of the densest layout (16: b/3 and 2d/3) bounds the search radius, and a
        # tenth of the shorter frame side keeps it useful when the base is short
        spacing = min(np.hypot(*base) / 3.0, np.linalg.norm(pos[subsets[16][4]]
                                                            - pos[subsets[16][0]]))
        radius = max(0.45 * spacing, RADIUS_FRAME * min(size_px))
        d = np.linalg.norm(xa[None, :, :] - pos[:, None, :], axis=2)  # positions x tracks
        score = d / radius - RAY_BONUS * np.minimum(rays[common] - 2, 4)[None, :]
        score[(d > radius) | ~free[None, :]] = np.inf
        score[chosen >= 0] = np.inf
        for k in np.argsort(score.min(axis=1)):  # the best-served position first
            j = int(np.argmin(score[k]))
            if np.isfinite(score[k, j]):
                chosen[k] = common[j]
                free[j] = False
                score[:, j] = np.inf  # one position per track in a model
    filled = {k: int(np.sum(chosen[subsets[k]] >= 0)) for k in LAYOUTS}
    return ModelPoints(a, b, base, len(common), chosen, filled)


def layout_tracks(model: ModelPoints, layout: int) -> np.ndarray:
    """The tracks a model contributes with ``layout`` standard positions."""
    _, subsets = standard_positions(1.0, 1.0)
    c = model.chosen[subsets[layout]]
    return c[c >= 0]


def spread_tracks(tracks, rays, a: int, b: int, size_px, per_pair: int) -> np.ndarray:
    """Up to ``per_pair`` tracks of a photo pair spread over their overlap: the best
    (most rays, then nearest the cell centre) in each cell of a grid over the bounding box
    of the shared tracks in photo a."""
    common, xa, _ = common_tracks(tracks, a, b)
    if len(common) == 0 or per_pair <= 0:
        return np.zeros(0, int)
    g = max(1, int(np.ceil(np.sqrt(per_pair))))
    lo, hi = xa.min(axis=0), xa.max(axis=0)
    span = np.maximum(hi - lo, 1e-9)
    cell = np.minimum((g * (xa - lo) / span).astype(int), g - 1)
    cid = cell[:, 0] * g + cell[:, 1]
    centre = lo + (cell + 0.5) * span / g
    dist = np.hypot(*(xa - centre).T) / np.hypot(*(span / g))
    key = np.lexsort((dist, -rays[common], cid))
    first = np.ones(len(key), bool)
    first[1:] = cid[key][1:] != cid[key][:-1]
    picked = key[first]
    picked = picked[np.lexsort((dist[picked], -rays[common][picked]))][:per_pair]
    return common[picked]
