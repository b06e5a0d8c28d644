"""DEM files: an ESRI ASCII grid (``.asc``) or a CSV grid (``X,Y,Z``, ``.csv``), read into
a :class:`aerotri.terrain.DemGrid` (docs/formats.md, "DEM grids").

ESRI ASCII grid: a header of ``key value`` lines (``ncols``, ``nrows``, ``xllcorner`` or
``xllcenter``, ``yllcorner`` or ``yllcenter``, ``cellsize`` or ``dx`` and ``dy``, optional
``nodata_value``; keys in any case), then ``nrows`` rows of ``ncols`` heights, the northern
row first.  The heights are those of the cell centres, which are the grid's nodes.

CSV grid: header ``X,Y,Z`` (extra columns ignored), one row per node of a complete regular
grid in any order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aerotri.errors import BlockFormatError
from aerotri.io.text import Problems, float_column, read_csv
from aerotri.terrain import DemGrid

SPACING_TOLERANCE = 1e-6
"""Relative tolerance on the node spacing of a CSV grid."""
_INT_KEYS = ("ncols", "nrows")


def read_dem(path) -> DemGrid:
    """Read a DEM grid; the format from the suffix (``.asc``: ESRI ASCII grid, else CSV).

    Raises
    ------
    BlockFormatError
        Unreadable file, a missing or bad header key, a bad height (file, line and field
        named), a CSV grid that is not regular or complete.
    """
    p = Path(path)
    return _read_asc(p) if p.suffix.lower() == ".asc" else _read_csv_grid(p)


def _read_text(p: Path) -> str:
    try:
        return p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise BlockFormatError("missing DEM file", str(p)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise BlockFormatError(f"cannot read the DEM: {e}", str(p)) from None


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def _read_asc(p: Path) -> DemGrid:
    file = str(p)
    lines = _read_text(p).splitlines()
    head: dict[str, tuple[float, int]] = {}
    k = 0
    while k < len(lines):
        tok = lines[k].split()
        if not tok:
            k += 1
            continue
        if _is_number(tok[0]):
            break
        if len(tok) != 2 or not _is_number(tok[1]):
            raise BlockFormatError("expected a header line 'key value' (ncols, nrows, "
                                   "xllcorner, yllcorner, cellsize, nodata_value)", file,
                                   k + 1, tok[0])
        head[tok[0].lower()] = (float(tok[1]), k + 1)
        k += 1

    def need(*names):
        for n in names:
            if n in head:
                return n, head[n][0]
        raise BlockFormatError(f"missing header key {' or '.join(names)} of an ESRI ASCII "
                               "grid", file, field=names[0])

    _, nx = need("ncols")
    _, ny = need("nrows")
    for key in _INT_KEYS:
        v, line = head[key]
        if v != int(v) or v < 2:
            raise BlockFormatError(f"expected an integer >= 2, got {v:g}", file, line, key)
    nx, ny = int(nx), int(ny)
    xk, x = need("xllcorner", "xllcenter")
    yk, y = need("yllcorner", "yllcenter")
    if "cellsize" in head:
        dx = dy = head["cellsize"][0]
    else:
        dx, dy = need("dx")[1], need("dy")[1]
    if not (dx > 0 and dy > 0):
        raise BlockFormatError(f"cell size must be > 0, got {dx:g}, {dy:g}", file,
                               field="cellsize")
    # heights are at the cell centres: half a cell in from the lower-left corner
    x0 = x + 0.5 * dx if xk == "xllcorner" else x
    y0 = y + 0.5 * dy if yk == "yllcorner" else y
    body = lines[k:]
    counts = np.array([len(ln.split()) for ln in body], int)
    toks = [t for ln in body for t in ln.split()]
    if len(toks) != nx * ny:
        raise BlockFormatError(f"expected nrows x ncols = {ny} x {nx} = {nx * ny} heights, "
                               f"found {len(toks)}", file, k + 1)
    try:
        z = np.array(toks, float)
    except ValueError:
        line_of = np.repeat(np.arange(len(body)) + k + 1, counts)
        bad = next(i for i, t in enumerate(toks) if not _is_number(t))
        raise BlockFormatError(f"expected a height, got {toks[bad]!r}", file,
                               int(line_of[bad]), "Z") from None
    if "nodata_value" in head:
        z[z == head["nodata_value"][0]] = np.nan
    # the file's first row is the northern one: row 0 of the grid is the southern
    Z = z.reshape(ny, nx)[::-1]
    return DemGrid(x0, y0, dx, dy, Z, p.name)


def _axis(values, file, name):
    """Sorted distinct node coordinates of one axis and their constant spacing."""
    u = np.unique(values)
    if len(u) < 2:
        raise BlockFormatError(f"a DEM grid needs at least two distinct {name} values", file,
                               field=name)
    d = np.diff(u)
    if np.ptp(d) > SPACING_TOLERANCE * max(abs(d.mean()), 1.0):
        raise BlockFormatError(f"the {name} values are not evenly spaced (spacings "
                               f"{d.min():g} to {d.max():g}): a DEM must be a regular grid",
                               file, field=name)
    return u, float(d.mean())


def _read_csv_grid(p: Path) -> DemGrid:
    file = str(p)
    problems = Problems()
    cols, lines = read_csv(p, ("X", "Y", "Z"), problems)
    problems.raise_if_any()
    X, Y, Z = (float_column(cols[c], lines, problems, file, c)[0] for c in "XYZ")
    problems.raise_if_any()
    ux, dx = _axis(X, file, "X")
    uy, dy = _axis(Y, file, "Y")
    j = np.rint((X - ux[0]) / dx).astype(int)
    i = np.rint((Y - uy[0]) / dy).astype(int)
    flat = i * len(ux) + j
    seen, first, count = np.unique(flat, return_index=True, return_counts=True)
    if np.any(count > 1):
        r = first[np.flatnonzero(count > 1)[0]]
        raise BlockFormatError(f"node X={X[r]:g}, Y={Y[r]:g} given twice", file,
                               int(lines[r]), "X")
    if len(seen) != len(ux) * len(uy):
        raise BlockFormatError(f"{len(ux) * len(uy) - len(seen)} of the {len(ux)} x "
                               f"{len(uy)} grid nodes are missing (give every node; an "
                               "unknown height as an empty Z is not allowed: leave the "
                               "block inside the grid)", file)
    grid = np.empty((len(uy), len(ux)))
    grid[i, j] = Z
    return DemGrid(float(ux[0]), float(uy[0]), dx, dy, grid, p.name)
