"""Multi-image tracks from verified pairwise matches, with consistency checks.

Every (photo, feature) that takes part in a verified match is a node, every match an edge;
a track is a connected component (scipy's ``connected_components``, no loop over matches).
Before that, features of one photo at the same position (SIFT gives a keypoint one
descriptor per dominant orientation) are merged into one node: they are one image point.
A track is **consistent** when it holds at most one feature of each photo; a component
through two different points of one photo (a wrong match somewhere on its chain) is
dropped whole, and counted, since which of its edges is wrong cannot be told from the
graph alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


@dataclass(frozen=True)
class Tracks:
    """Consistent tracks, one row per observation, sorted by track.

    Attributes
    ----------
    track : ndarray of int, shape (m,)
        Track index 0..n_tracks-1 of each observation.
    photo : ndarray of int, shape (m,)
        Photo index.
    xy_px : ndarray, shape (m, 2)
        Keypoint position (column, row), pixels from the top-left corner.
    n_tracks : int
    n_inconsistent : int
        Components dropped because they hold two points of one photo.
    """

    track: np.ndarray
    photo: np.ndarray
    xy_px: np.ndarray
    n_tracks: int
    n_inconsistent: int

    @property
    def rays(self) -> np.ndarray:
        """Number of photos of each track."""
        return np.bincount(self.track, minlength=self.n_tracks)

    def subset(self, keep) -> Tracks:
        """The tracks whose indices are in ``keep``, renumbered in that order."""
        keep = np.asarray(keep, int)
        new = np.full(self.n_tracks, -1)
        new[keep] = np.arange(len(keep))
        m = new[self.track] >= 0
        order = np.argsort(new[self.track][m], kind="stable")
        return Tracks(track=new[self.track][m][order], photo=self.photo[m][order],
                      xy_px=self.xy_px[m][order], n_tracks=len(keep),
                      n_inconsistent=self.n_inconsistent)


def _canonical(xy: np.ndarray, tol_px: float = 0.01) -> np.ndarray:
    """Index of the first feature at the same position (within tol) for every feature."""
    if len(xy) == 0:
        return np.zeros(0, int)
    key = np.round(np.asarray(xy, float) / tol_px).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first[inv.ravel()]


def build_tracks(keypoints: list[np.ndarray], matches: dict) -> Tracks:
    """Tracks of a block.

    Parameters
    ----------
    keypoints : list of ndarray (k_i, 2)
        Feature positions of each photo, pixels.
    matches : dict of (int, int) to ndarray (m, 2) of int
        Verified matches of photo pair (a, b): feature of a, feature of b.
    """
    sizes = np.array([len(k) for k in keypoints], int)
    offset = np.concatenate([[0], np.cumsum(sizes)])
    canon = np.concatenate([_canonical(k) for k in keypoints]) if len(keypoints) else []
    canon = np.asarray(canon, int) + np.repeat(offset[:-1], sizes)
    rows, cols = [], []
    for (a, b), m in matches.items():
        m = np.asarray(m, int).reshape(-1, 2)
        rows.append(canon[offset[a] + m[:, 0]])
        cols.append(canon[offset[b] + m[:, 1]])
    empty = Tracks(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 2)), 0, 0)
    if not rows:
        return empty
    r, c = np.concatenate(rows), np.concatenate(cols)
    n = int(offset[-1])
    g = coo_matrix((np.ones(len(r)), (r, c)), shape=(n, n))
    _, label = connected_components(g, directed=False)
    used = np.zeros(n, bool)
    used[r] = used[c] = True
    nodes = np.flatnonzero(used)
    comp = label[nodes]
    photo = np.searchsorted(offset, nodes, side="right") - 1
    # consistency: one node per photo per component
    _, inv_c = np.unique(comp, return_inverse=True)
    pair_key = inv_c.astype(np.int64) * len(keypoints) + photo
    dup = np.bincount(pair_key.astype(np.int64) - 0, minlength=0)
    bad_keys = np.flatnonzero(dup > 1)
    bad_comp = np.unique(bad_keys // len(keypoints))
    ok = ~np.isin(inv_c, bad_comp)
    nodes, photo, inv_c = nodes[ok], photo[ok], inv_c[ok]
    kept, track = np.unique(inv_c, return_inverse=True)
    order = np.lexsort((photo, track))
    allxy = np.concatenate([np.asarray(k, float).reshape(-1, 2) for k in keypoints])
    return Tracks(track=track[order], photo=photo[order], xy_px=allxy[nodes[order]],
                  n_tracks=len(kept), n_inconsistent=len(bad_comp))
