"""DEM grids: bilinear interpolation against a hand computation, the ESRI ASCII and CSV
readers, and their errors."""

from __future__ import annotations

import numpy as np
import pytest

from aerotri.errors import BlockFormatError
from aerotri.io.dem import read_dem
from aerotri.terrain import DemGrid


def test_bilinear_by_hand():
    g = DemGrid(100.0, 200.0, 10.0, 20.0, np.array([[1.0, 2.0, 4.0], [3.0, 5.0, 9.0]]))
    # in the first cell at u = 0.25, v = 0.5: (1-u)(1-v) 1 + u(1-v) 2 + (1-u) v 3 + u v 5
    z = g.heights_m([[102.5, 210.0], [100.0, 200.0], [120.0, 220.0], [115.0, 200.0],
                     [99.9, 210.0], [100.0, 220.1]])
    expect = [0.375 * 1 + 0.125 * 2 + 0.375 * 3 + 0.125 * 5, 1.0, 9.0, 3.0]
    np.testing.assert_allclose(z[:4], expect, rtol=0, atol=1e-12)
    assert np.isnan(z[4:]).all()                  # off the grid


def test_bilinear_reproduces_planes_and_nan_next_to_no_data():
    x = np.arange(5.0)
    Z = 3.0 + 0.5 * x[None, :] - 0.25 * x[:, None]
    Z[4, 4] = np.nan
    g = DemGrid(0.0, 0.0, 1.0, 1.0, Z)
    rng = np.random.default_rng(1)
    XY = rng.uniform(0, 3, (50, 2))
    np.testing.assert_allclose(g.heights_m(XY), 3.0 + 0.5 * XY[:, 0] - 0.25 * XY[:, 1],
                               atol=1e-12)
    assert np.isnan(g.heights_m([[3.5, 3.5]]))[0]


def test_esri_ascii_corner_and_centre_north_row_first(tmp_path):
    body = "1 2 3\n4 5 6\n"               # northern row first
    a = tmp_path / "a.asc"
    a.write_text(f"NCOLS 3\nNROWS 2\nXLLCORNER 0\nYLLCORNER 0\nCELLSIZE 2\n{body}")
    g = read_dem(a)
    assert (g.x0_m, g.y0_m, g.dx_m, g.dy_m) == (1.0, 1.0, 2.0, 2.0)   # cell centres
    np.testing.assert_array_equal(g.Z_m, [[4, 5, 6], [1, 2, 3]])
    c = tmp_path / "c.asc"
    c.write_text("ncols 3\nnrows 2\nxllcenter 1\nyllcenter 1\ndx 2\ndy 2\n"
                 "nodata_value -9999\n1 2 -9999\n4 5 6\n")
    gc = read_dem(c)
    assert (gc.x0_m, gc.y0_m) == (1.0, 1.0) and np.isnan(gc.Z_m[1, 2])


def test_csv_grid_in_any_order(tmp_path):
    X, Y = np.meshgrid([10.0, 20.0, 30.0], [5.0, 7.5])
    Z = X / 10 + Y
    rows = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])[::-1]
    p = tmp_path / "g.csv"
    p.write_text("X,Y,Z\n" + "".join(f"{a!r},{b!r},{c!r}\n" for a, b, c in rows.tolist()))
    g = read_dem(p)
    assert (g.x0_m, g.y0_m, g.dx_m, g.dy_m) == (10.0, 5.0, 10.0, 2.5)
    np.testing.assert_array_equal(g.Z_m, Z)


@pytest.mark.parametrize("text, match", [
    ("ncols 2\nnrows 2\nxllcorner 0\ncellsize 1\n1 2\n3 4\n", "yllcorner"),
    ("ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2\n3\n", "found 3"),
    ("ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2\n3 x\n", ":7"),
    ("ncols 2.5\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2\n3 4\n", "integer"),
])
def test_esri_ascii_errors_name_the_line_or_key(tmp_path, text, match):
    p = tmp_path / "bad.asc"
    p.write_text(text)
    with pytest.raises(BlockFormatError, match=match):
        read_dem(p)


@pytest.mark.parametrize("rows, match", [
    ("0,0,1\n1,0,1\n0,1,1\n", "missing"),
    ("0,0,1\n1,0,1\n3,0,1\n0,1,1\n1,1,1\n3,1,1\n", "evenly spaced"),
    ("0,0,1\n1,0,1\n0,1,1\n1,1,1\n1,1,2\n", "twice"),
])
def test_csv_grid_errors(tmp_path, rows, match):
    p = tmp_path / "bad.csv"
    p.write_text("X,Y,Z\n" + rows)
    with pytest.raises(BlockFormatError, match=match):
        read_dem(p)
