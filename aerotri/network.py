"""Photos and points in one Cartesian frame: what chaining produces and adjustment uses.

A :class:`Network` is the hand-over between stages: model chaining builds one for a strip
or a block (in the ground frame after orientation), the gtsam adjustment takes one as
initial values and returns an adjusted one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Network:
    """Exterior orientation of photos and coordinates of points in one frame.

    Attributes
    ----------
    photo_ids : tuple of str, shape (n,)
    R_photo_to_frame : ndarray, shape (n, 3, 3)
        Rotation of each photo: frame vector = R @ photo vector, the photo frame being
        (x along flight, y left, z up; ray (x, y, -f)); see :mod:`aerotri.geometry.rotations`.
    C_m : ndarray, shape (n, 3)
        Projection centres in the frame, metres (or model units before scaling).
    point_ids : tuple of str, shape (k,)
    XYZ_m : ndarray, shape (k, 3)
        Point coordinates in the frame.
    frame : str
        What the frame is: ``"ground"`` (the block's ground frame), ``"strip"``,
        ``"model"``, ...
    """

    photo_ids: tuple[str, ...]
    R_photo_to_frame: np.ndarray
    C_m: np.ndarray
    point_ids: tuple[str, ...]
    XYZ_m: np.ndarray
    frame: str = "ground"

    def __post_init__(self):
        object.__setattr__(self, "photo_ids", tuple(map(str, self.photo_ids)))
        object.__setattr__(self, "point_ids", tuple(map(str, self.point_ids)))
        R = np.array(self.R_photo_to_frame, float).reshape(-1, 3, 3)
        C = np.array(self.C_m, float).reshape(-1, 3)
        X = np.array(self.XYZ_m, float).reshape(-1, 3)
        if len(R) != len(self.photo_ids) or len(C) != len(self.photo_ids):
            raise ValueError("photo_ids, R_photo_to_frame and C_m must have the same length")
        if len(X) != len(self.point_ids):
            raise ValueError("point_ids and XYZ_m must have the same length")
        for a in (R, C, X):
            a.flags.writeable = False
        object.__setattr__(self, "R_photo_to_frame", R)
        object.__setattr__(self, "C_m", C)
        object.__setattr__(self, "XYZ_m", X)
        object.__setattr__(self, "_photo_pos", {p: i for i, p in enumerate(self.photo_ids)})
        object.__setattr__(self, "_point_pos", {p: i for i, p in enumerate(self.point_ids)})

    def __repr__(self) -> str:
        return (f"Network({len(self.photo_ids)} photos, {len(self.point_ids)} points, "
                f"frame={self.frame!r})")

    def photo_index(self, photo: str) -> int:
        return self._photo_pos[photo]

    def point_index(self, point: str):
        """Row of a point or None."""
        return self._point_pos.get(point)


def footprints(block, net, Z_m: float | None = None, frame=None):
    """Ground outline of every adjusted photo (frame corners projected to height Z).

    Returns
    -------
    photo_ids : tuple of str
    corners : ndarray, shape (n, 4, 2)
        X, Y of the four frame corners, metres (format from the camera, 180 mm if absent);
        in the CRS when ``frame`` (the local frame of ``net``) is given.
    """
    if Z_m is None:
        Z_m = float(np.nanmedian(net.XYZ_m[:, 2])) if len(net.point_ids) else 0.0
    out = []
    for p, R, C in zip(net.photo_ids, net.R_photo_to_frame, net.C_m):
        cam = block.camera_of(p)
        w, h = cam.format_mm or (180.0, 180.0)
        xy = np.array([[sx * w / 2, sy * h / 2] for sx, sy in ((-1, -1), (1, -1), (1, 1),
                                                                 (-1, 1))])
        turn = cam.mounting_matrix          # the frame's corners in the photo frame
        xy = xy if turn is None else xy @ turn.T
        rays = np.column_stack([xy, np.full(4, -cam.f_mm)]) @ R.T
        lam = (Z_m - C[2]) / rays[:, 2]
        out.append(C[:2] + lam[:, None] * rays[:, :2])
    corners = np.array(out).reshape(-1, 4, 2)
    if frame is not None and not frame.is_identity and len(corners):
        flat = np.column_stack([corners.reshape(-1, 2), np.full(corners.size // 2, Z_m)])
        corners = frame.to_crs(flat)[:, :2].reshape(-1, 4, 2)
    return net.photo_ids, corners
