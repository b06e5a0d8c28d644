"""A planned block directory: the files of a design before a photo is taken, read into
value objects (:class:`PlannedFiles`); :mod:`aerotri.design.planned` predicts the image
points from them.

The directory holds ``block.toml`` (camera with its frame format and image sigma, strips,
optionally ``[ground] crs``), ``exterior.csv`` (the planned projection centres and
attitudes), ``ground_points.csv`` (control layout and check points with approximate X, Y,
Z), optionally ``tie_points.csv`` (``point,X,Y,Z``: planned tie points, the layout of
``truth/points.csv`` of a simulated block), ``image_points.csv`` (which photo sees which
point) and a DEM, ``dem.asc`` (ESRI ASCII grid) or ``dem.csv`` (``X,Y,Z`` grid), in the
ground CRS (:mod:`aerotri.io.dem`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerotri.block import Exterior, GroundPoints
from aerotri.errors import AerotriError, BlockFormatError
from aerotri.io.dem import read_dem
from aerotri.io.reader import _read_exterior, _read_ground, _read_image, _read_toml
from aerotri.io.text import Problems, float_column, id_column, read_csv
from aerotri.terrain import DemGrid

DEM_FILES = ("dem.asc", "dem.csv")
"""A DEM in the planned block directory, looked for in this order."""


@dataclass(frozen=True, eq=False)
class PlannedFiles:
    """The files of a planned block, as read (coordinates in the ground CRS).

    Attributes
    ----------
    meta : dict
        ``block.toml`` as :mod:`aerotri.io.reader` reads it (name, cameras, strips, crs,
        default sigmas).
    exterior : Exterior
        The planned exterior orientation.
    ground : GroundPoints
        Control layout and check points.
    tie_ids : tuple of str
    tie_xyz_m : ndarray, shape (t, 3)
        Planned tie points of ``tie_points.csv`` (empty without it).
    measured : dict or None
        ``image_points.csv`` as read (which photo sees which point), or None.
    dem : DemGrid or None
    path : Path
    """

    meta: dict
    exterior: Exterior
    ground: GroundPoints
    tie_ids: tuple
    tie_xyz_m: np.ndarray
    measured: dict | None
    dem: DemGrid | None
    path: Path

    @property
    def photos(self) -> list[str]:
        return [p for s in self.meta["strips"] for p in s.photos]

    @property
    def cameras(self) -> dict:
        """Camera of every photo of the strips."""
        return {p: self.meta["cameras"][self.meta["photo_camera"][p]] for p in self.photos}


def _read_ties(path: Path, problems: Problems):
    file = str(path)
    cols, lines = read_csv(path, ("point", "X", "Y", "Z"), problems)
    if cols is None:
        return (), np.zeros((0, 3))
    ids = id_column(cols["point"], lines, problems, file, "point")
    xyz = np.column_stack([float_column(cols[c], lines, problems, file, c)[0] for c in "XYZ"])
    return tuple(ids.tolist()), xyz


def read_planned_files(path, *, geometry_only: bool = False,
                       dem: DemGrid | str | Path | None = None) -> PlannedFiles:
    """Read a planned block directory (module docstring).

    Parameters
    ----------
    path : str or Path
    geometry_only : bool
        Ignore an ``image_points.csv``.
    dem : DemGrid or str or Path, optional
        A DEM (or its file) instead of the directory's ``dem.asc`` / ``dem.csv``.

    Raises
    ------
    BlockFormatError
        A missing or malformed file (file, line, field named).
    AerotriError
        Photos without a planned exterior orientation, a camera without a frame format.
    """
    root = Path(path)
    problems = Problems()
    if not root.is_dir():
        raise BlockFormatError("not a block directory (expected block.toml, exterior.csv "
                               "and ground_points.csv in it)", str(root))
    meta = _read_toml(root / "block.toml", problems)
    for name in ("exterior.csv", "ground_points.csv"):
        if not (root / name).exists():
            problems.add(f"missing required file {name} (a planned block needs the planned "
                         "exterior orientation and the control layout)", str(root / name))
    problems.raise_if_any()
    exterior = _read_exterior(root / "exterior.csv", problems)
    ground = _read_ground(root / "ground_points.csv", problems, meta["sigma_xy_m"],
                          meta["sigma_z_m"])
    tie_ids, tie_xyz = ((), np.zeros((0, 3)))
    if (root / "tie_points.csv").exists():
        tie_ids, tie_xyz = _read_ties(root / "tie_points.csv", problems)
    measured = None
    if (root / "image_points.csv").exists() and not geometry_only:
        measured = _read_image(root / "image_points.csv", problems)
    problems.raise_if_any()
    if dem is None:
        dem = next((root / n for n in DEM_FILES if (root / n).exists()), None)
    if dem is not None and not isinstance(dem, DemGrid):
        dem = read_dem(dem)
    files = PlannedFiles(meta, exterior, ground, tuple(tie_ids), tie_xyz, measured, dem, root)
    missing = [p for p in files.photos if exterior.get(p) is None]
    if missing:
        raise AerotriError(f"{root / 'exterior.csv'}: no planned exterior orientation for "
                           f"photo(s) {', '.join(missing[:10])}")
    nofmt = sorted({c.id for c in files.cameras.values() if c.format_mm is None})
    if nofmt:
        raise AerotriError(f"{root / 'block.toml'}: camera {', '.join(nofmt)} has no format: "
                           "a plan needs the frame size to know which points a photo sees")
    return files
