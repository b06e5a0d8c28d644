"""The ``truth/`` folder of a simulated block: writer and reader (the value objects,
:class:`aerotri.block.Truth` and :class:`aerotri.block.Blunder`, live in the data model).

``truth/exterior.csv`` (photo,X,Y,Z,omega,phi,kappa; degrees), ``truth/points.csv``
(point,X,Y,Z of every measured point), ``truth/blunders.csv`` (photo,point,dx,dy in mm) and
``truth/README`` (how the block was made).  Adjustments never read it; tests and studies
compare with it.  Floats are written with ``repr`` (exact round trip).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from aerotri.block import Blunder, ControlBlunder, Truth
from aerotri.errors import BlockFormatError
from aerotri.io.atomic import atomic_write_text
from aerotri.io.writer import write_block
from aerotri.navigation import NavigationTruth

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


def _control_blunders_csv(t: Truth) -> str:
    lines = ["point,dX,dY,dZ"]
    lines += [f"{b.point},{_r(b.dX_m)},{_r(b.dY_m)},{_r(b.dZ_m)}" for b in t.control_blunders]
    return "\n".join(lines) + "\n"


def write_truth(truth: Truth, readme: str, block_dir) -> Path:
    """Write ``truth/`` (exterior, points, blunders, README; control_blunders.csv and
    gaps.csv only when the block has such faults) into a block directory, atomically file
    by file.  Returns the truth directory."""
    t = Path(block_dir) / "truth"
    atomic_write_text(t / "exterior.csv", _truth_exterior_csv(truth))
    atomic_write_text(t / "points.csv", _truth_points_csv(truth))
    atomic_write_text(t / "blunders.csv", _blunders_csv(truth))
    if truth.control_blunders:
        atomic_write_text(t / "control_blunders.csv", _control_blunders_csv(truth))
    if truth.gaps:
        atomic_write_text(t / "gaps.csv", "photo\n" + "".join(f"{p}\n" for p in truth.gaps))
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
    cb = _read_rows(t / "control_blunders.csv", ("point", "dX", "dY", "dZ")) \
        if (t / "control_blunders.csv").exists() else []
    gaps = _read_rows(t / "gaps.csv", ("photo",)) if (t / "gaps.csv").exists() else []
    e = np.array([[float(v) for v in r[1:7]] for r in ext]).reshape(-1, 6)
    q = np.array([[float(v) for v in r[1:4]] for r in pts]).reshape(-1, 3)
    return Truth(photo_ids=tuple(r[0] for r in ext), C_m=e[:, :3],
                 opk_rad=np.radians(e[:, 3:]), point_ids=tuple(r[0] for r in pts), XYZ_m=q,
                 blunders=tuple(Blunder(r[0], r[1], float(r[2]), float(r[3])) for r in bl),
                 control_blunders=tuple(ControlBlunder(r[0], *map(float, r[1:4])) for r in cb),
                 gaps=tuple(r[0] for r in gaps))


def truth_files(truth: NavigationTruth) -> dict:
    """``truth/gnss.csv`` (strip,shift_X..Z m,drift_X..Z m/s) and ``truth/imu.csv``
    (boresight omega,phi,kappa deg; lever arm x,y,z m) texts."""
    def r(v):
        return repr(float(v))

    g = ["strip,shift_X,shift_Y,shift_Z,drift_X,drift_Y,drift_Z"]
    g += [",".join([sid, *map(r, truth.shift_m[k]), *map(r, truth.drift_m_per_s[k])])
          for k, sid in enumerate(truth.strip_ids)]
    i = ["boresight_omega,boresight_phi,boresight_kappa,lever_x,lever_y,lever_z",
         ",".join([*map(r, np.degrees(truth.boresight_rad)), *map(r, truth.lever_arm_m)])]
    return {"gnss.csv": "\n".join(g) + "\n", "imu.csv": "\n".join(i) + "\n"}


def write_simulation(sim, path, command: str | None = None) -> Path:
    """Write a simulated block (FORMAT v1) and its ``truth/`` to the directory ``path``.

    Parameters
    ----------
    sim : aerotri.simulation.Simulation
    path : str or Path
    command : str, optional
        The ``aerotri simulate`` command that made it, recorded in truth/README.

    Returns
    -------
    Path of the directory.  Same simulation, same bytes.
    """
    root = write_block(sim.block, path)
    write_truth(sim.truth, sim.readme(command), root)
    if getattr(sim, "navigation_truth", None) is not None:
        for name, text in truth_files(sim.navigation_truth).items():
            atomic_write_text(root / "truth" / name, text)
    return root
