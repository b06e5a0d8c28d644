"""Terrain heights from a regular grid (a DEM): the grid and its bilinear interpolation.

The data model only; :mod:`aerotri.io.dem` reads the files (ESRI ASCII grid, CSV grid).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class DemGrid:
    """Terrain heights at the nodes of a regular grid aligned with the X, Y axes.

    Attributes
    ----------
    x0_m, y0_m : float
        X, Y of node (0, 0), the node with the smallest X and Y (ground CRS units, metres
        in a local frame).
    dx_m, dy_m : float
        Node spacing along X and Y, > 0.
    Z_m : ndarray, shape (ny, nx)
        Height of node (i, j) at ``X = x0 + j dx``, ``Y = y0 + i dy`` (row 0 is the
        southern edge); NaN where the grid has no data.
    source : str
        Where the grid came from (a file name), for messages.
    """

    x0_m: float
    y0_m: float
    dx_m: float
    dy_m: float
    Z_m: np.ndarray = field(repr=False)
    source: str = ""

    def __post_init__(self):
        z = np.asarray(self.Z_m, float)
        if z.ndim != 2 or z.shape[0] < 2 or z.shape[1] < 2:
            raise ValueError(f"a DEM needs at least 2 x 2 nodes, got shape {z.shape}")
        if not (self.dx_m > 0 and self.dy_m > 0):
            raise ValueError(f"DEM spacing must be > 0, got {self.dx_m}, {self.dy_m}")
        object.__setattr__(self, "Z_m", z)

    def __repr__(self):
        ny, nx = self.Z_m.shape
        return (f"DemGrid({self.source or 'grid'}: {nx} x {ny} nodes, spacing {self.dx_m:g} x "
                f"{self.dy_m:g}, X {self.x0_m:g}..{self.x0_m + (nx - 1) * self.dx_m:g}, "
                f"Y {self.y0_m:g}..{self.y0_m + (ny - 1) * self.dy_m:g})")

    def heights_m(self, XY) -> np.ndarray:
        """Bilinear interpolation of the grid at points.

        Parameters
        ----------
        XY : array_like, shape (n, 2)
            X, Y of the points (the grid's units).

        Returns
        -------
        Z_m : ndarray, shape (n,)
            ``(1-u)(1-v) Z00 + u(1-v) Z01 + (1-u) v Z10 + u v Z11`` in the grid cell of
            each point, ``u``, ``v`` its fractional position in the cell; NaN outside the
            grid or where a corner of the cell has no data.
        """
        XY = np.asarray(XY, float).reshape(-1, 2)
        ny, nx = self.Z_m.shape
        fx = (XY[:, 0] - self.x0_m) / self.dx_m
        fy = (XY[:, 1] - self.y0_m) / self.dy_m
        # a point on the last node line belongs to the last cell
        inside = (fx >= 0) & (fx <= nx - 1) & (fy >= 0) & (fy <= ny - 1)
        j = np.clip(np.floor(np.where(inside, fx, 0)), 0, nx - 2).astype(int)
        i = np.clip(np.floor(np.where(inside, fy, 0)), 0, ny - 2).astype(int)
        u, v = fx - j, fy - i
        Z = self.Z_m
        z = ((1 - u) * (1 - v) * Z[i, j] + u * (1 - v) * Z[i, j + 1]
             + (1 - u) * v * Z[i + 1, j] + u * v * Z[i + 1, j + 1])
        return np.where(inside, z, np.nan)

    def median_height_m(self) -> float:
        """Median of the nodes with data."""
        return float(np.nanmedian(self.Z_m))
