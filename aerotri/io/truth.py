"""The ``truth/`` folder of a simulated block: value objects, writer and reader.

``truth/exterior.csv`` (photo,X,Y,Z,omega,phi,kappa; degrees), ``truth/points.csv``
(point,X,Y,Z of every measured point), ``truth/blunders.csv`` (photo,point,dx,dy in mm) and
``truth/README`` (how the block was made).  Adjustments never read it; tests and studies
compare with it.  Floats are written with ``repr`` (exact round trip).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerotri.errors import BlockFormatError
from aerotri.io.atomic import atomic_write_text
from aerotri.rotations import opk_to_matrix


@dataclass(frozen=True)
class Blunder:
    """A gross error added to one image observation (mm)."""

    photo: str
    point: str
    dx_mm: float
    dy_mm: float


@dataclass(frozen=True)
class Truth:
    """True values of a simulated block.

    Attributes
    ----------
    photo_ids : tuple of str, shape (n,)
        Every photo, in strip and flight order.
    C_m : ndarray, shape (n, 3)
        Projection centres.
    opk_rad : ndarray, shape (n, 3)
        (omega, phi, kappa); ``R = opk_to_matrix(*opk.T)`` maps photo to ground.
    point_ids : tuple of str, shape (k,)
        Every measured point (tie, control and check).
    XYZ_m : ndarray, shape (k, 3)
    blunders : tuple of Blunder
    """

    photo_ids: tuple[str, ...]
    C_m: np.ndarray
    opk_rad: np.ndarray
    point_ids: tuple[str, ...]
    XYZ_m: np.ndarray
    blunders: tuple[Blunder, ...] = ()

    @property
    def R_photo_to_ground(self) -> np.ndarray:
        """shape (n, 3, 3)."""
        return opk_to_matrix(self.opk_rad[:, 0], self.opk_rad[:, 1], self.opk_rad[:, 2])

    def point_xyz(self, ids) -> np.ndarray:
        """True XYZ of the given point ids, shape (len(ids), 3)."""
        pos = {p: i for i, p in enumerate(self.point_ids)}
        return self.XYZ_m[[pos[p] for p in ids]]

    def photo_pose(self, photo: str):
        """(R (3, 3), C (3,)) of one photo."""
        i = self.photo_ids.index(photo)
        return self.R_photo_to_ground[i], self.C_m[i]



# --------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------

def _r(v) -> str:
    return repr(float(v))


def _truth_exterior_csv(t: Truth) -> str:
    deg = np.degrees(t.opk_rad)
    lines = ["photo,X,Y,Z,omega,phi,kappa"]
    lines += [",".join([pid, *map(_r, t.C_m[i]), *map(_r, deg[i])])
              for i, pid in enumerate(t.photo_ids)]
    return "\n".join(lines) + "\n"


def _truth_points_csv(t: Truth) -> str:
    lines = ["point,X,Y,Z"]
    lines += [",".join([pid, *map(_r, t.XYZ_m[i])]) for i, pid in enumerate(t.point_ids)]
    return "\n".join(lines) + "\n"


def _blunders_csv(t: Truth) -> str:
    lines = ["photo,point,dx,dy"]
    lines += [f"{b.photo},{b.point},{_r(b.dx_mm)},{_r(b.dy_mm)}" for b in t.blunders]
    return "\n".join(lines) + "\n"


def write_truth(truth: Truth, readme: str, block_dir) -> Path:
    """Write ``truth/`` (exterior, points, blunders, README) into a block directory,
    atomically file by file.  Returns the truth directory."""
    t = Path(block_dir) / "truth"
    atomic_write_text(t / "exterior.csv", _truth_exterior_csv(truth))
    atomic_write_text(t / "points.csv", _truth_points_csv(truth))
    atomic_write_text(t / "blunders.csv", _blunders_csv(truth))
    atomic_write_text(t / "README", readme)
    return t


def _read_rows(path: Path, header):
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as e:
        raise BlockFormatError(f"cannot read truth file ({e.strerror or e})", str(path)) from e
    if not rows or [c.strip() for c in rows[0][:len(header)]] != list(header):
        raise BlockFormatError(f"expected the header {','.join(header)}", str(path), 1)
    return rows[1:]


def load_truth(block_dir) -> Truth:
    """Read ``truth/`` of a simulated block.

    Parameters
    ----------
    block_dir : str or Path

    Returns
    -------
    Truth
        Angles converted from the file's degrees to radians.
    """
    t = Path(block_dir) / "truth"
    ext = _read_rows(t / "exterior.csv", ("photo", "X", "Y", "Z", "omega", "phi", "kappa"))
    pts = _read_rows(t / "points.csv", ("point", "X", "Y", "Z"))
    bl = _read_rows(t / "blunders.csv", ("photo", "point", "dx", "dy")) \
        if (t / "blunders.csv").exists() else []
    e = np.array([[float(v) for v in r[1:7]] for r in ext]).reshape(-1, 6)
    q = np.array([[float(v) for v in r[1:4]] for r in pts]).reshape(-1, 3)
    return Truth(photo_ids=tuple(r[0] for r in ext), C_m=e[:, :3],
                 opk_rad=np.radians(e[:, 3:]), point_ids=tuple(r[0] for r in pts), XYZ_m=q,
                 blunders=tuple(Blunder(r[0], r[1], float(r[2]), float(r[3])) for r in bl))
