"""Photo axes along the flight: x must run along the strip (FORMAT, METHOD).

A drone camera is often mounted with the image's top toward the nose, so successive
photos of a strip overlap along image rows, where aerotri (and the method's relative
orientation, and the reader's plausibility check) wants them along x.  From the matches:
the parallax of a model (left photo a, right photo b) is the median of ``xy_a - xy_b``
over the points they share, in photo axes (x = column, y = -row).  For each camera, when
its models' parallaxes run mostly along y, its photos are turned by 90 degrees: the
measurement (column, row) of a ``W x H`` image becomes ``(H - row, column)`` of an
``H x W`` image (x' = y, y' = -x in photo axes: a rotation of the photo frame, the same for
every photo of the camera, so its calibration stays a calibration of one frame).  Then each
strip whose parallaxes are negative along x (flown toward -x) is listed in the opposite
order, so that x runs along the flight in every model.
"""

from __future__ import annotations

import numpy as np

from aerotri.measure.gruber import common_tracks
from aerotri.measure.tracks import Tracks


def model_parallax(tracks: Tracks, a: int, b: int) -> np.ndarray:
    """Median ``xy_a - xy_b`` in photo axes (x = column, y = -row), pixels; NaN without
    common points."""
    _, xa, xb = common_tracks(tracks, a, b)
    if len(xa) == 0:
        return np.full(2, np.nan)
    d = np.median(xa - xb, axis=0)
    return np.array([d[0], -d[1]])


def turn_photos(tracks: Tracks, turned: np.ndarray, height_px: np.ndarray) -> Tracks:
    """Measurements of the photos with ``turned[photo]`` as ``(H - row, column)``."""
    m = turned[tracks.photo]
    xy = tracks.xy_px.copy()
    xy[m] = np.column_stack([height_px[tracks.photo[m]] - tracks.xy_px[m, 1],
                             tracks.xy_px[m, 0]])
    return Tracks(tracks.track, tracks.photo, xy, tracks.n_tracks, tracks.n_inconsistent)


def orient(tracks: Tracks, strips, camera_of, height_px):
    """Turn the cameras that fly along y, reverse the strips flown toward -x.

    Parameters
    ----------
    camera_of : sequence of str
        Camera id of every photo.
    height_px : sequence of int
        Image height (rows) of every photo as stored.

    Returns
    -------
    tracks : Tracks
        Measurements in the turned frames.
    strips : list of list of int
        Strips in the order that makes the parallax positive along x.
    turned : set of str
        Cameras turned by 90 degrees.
    """
    camera_of = np.asarray(camera_of, dtype=object)
    models = [(a, b) for s in strips for a, b in zip(s[:-1], s[1:])]
    par = np.array([model_parallax(tracks, a, b) for a, b in models]).reshape(-1, 2)
    turned = set()
    for cam in sorted(set(camera_of)):
        rows = [k for k, (a, _) in enumerate(models) if camera_of[a] == cam]
        p = par[rows]
        p = p[np.isfinite(p).all(axis=1)]
        if len(p) and np.sum(np.abs(p[:, 1])) > np.sum(np.abs(p[:, 0])):
            turned.add(cam)
    is_turned = np.array([c in turned for c in camera_of], bool)
    tracks = turn_photos(tracks, is_turned, np.asarray(height_px, float))
    out = []
    for s in strips:
        px = [model_parallax(tracks, a, b)[0] for a, b in zip(s[:-1], s[1:])]
        px = [v for v in px if np.isfinite(v)]
        out.append(list(s)[::-1] if px and np.median(px) < 0 else list(s))
    return tracks, out, turned
