"""The gtsam block adjustment in a real CRS: it runs in the local topocentric frame and
reports in the CRS (issue 6)."""

from __future__ import annotations

import numpy as np
import pytest

from aerotri.accuracy import summarize
from aerotri.io.reader import read_block
from aerotri.io.truth import write_simulation
from aerotri.pipeline.block import run_block
from aerotri.relative import ROOptions
from aerotri.simulation import SimulationConfig, simulate

GK = "EPSG:28404"
ORIGIN = (21.0, 55.0, 100.0)
# 2 strips x 21 photos at H = 1500 m: 21.6 km long; control at the strip ends and middles
BLOCK = {"seed": 3, "n_strips": 2, "photos_per_strip": 21, "H_m": 1500.0, "relief_m": 50.0,
         "n_check": 30, "control": "strip", "sigma_mm": 0.005}
R_EARTH = 6_371_000.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("crsblock")
    gk = write_simulation(simulate(SimulationConfig(**BLOCK, crs=GK, origin_lonlat_h=ORIGIN,
                                                    name="gk")), tmp / "gk")
    loc = write_simulation(simulate(SimulationConfig(**BLOCK, name="loc")), tmp / "loc")
    opts = ROOptions(sigma_mm=0.005)
    b_gk = read_block(gk)
    out = {"gk": run_block(b_gk, ro=opts), "gk_block": b_gk,
           "local": run_block(read_block(loc), ro=opts),
           # the same files with the CRS ignored: map coordinates taken as Cartesian
           "misread": run_block(_without_crs(b_gk), ro=opts)}
    return out


def _without_crs(block):
    from dataclasses import replace
    return replace(block, crs=None)


def test_crs_block_matches_local_block(runs):
    gk, loc = summarize(runs["gk"].check), summarize(runs["local"].check)
    assert gk["n"] == loc["n"] == BLOCK["n_check"]
    # same noise draws, same geometry up to tilts of d/R: the errors agree point by point
    d = runs["gk"].check.dXYZ_m - runs["local"].check.dXYZ_m
    assert np.nanmax(np.abs(d)) < 0.01
    for k in ("m_x", "m_y", "m_z"):
        assert abs(gk[k] - loc[k]) < loc[k] / np.sqrt(2 * loc["n"])


def test_map_coordinates_as_cartesian_fail_in_height(runs):
    """Read as Cartesian, the map coordinates put the control on a plane while the images
    see the curved earth (9 m drop at the ends of 21.6 km).  A bundle bends the strips
    towards the control and hides much of it, but the check heights still move by
    decimetres, where the correct run and the local simulation agree to millimetres."""
    gk, bad = summarize(runs["gk"].check), summarize(runs["misread"].check)
    drop = 10_800.0 ** 2 / (2 * R_EARTH)
    extra = runs["misread"].check.dXYZ_m[:, 2] - runs["gk"].check.dXYZ_m[:, 2]
    assert np.sqrt(np.mean(extra ** 2)) > 0.03 * drop     # > 0.27 m of curvature error
    assert bad["m_z"] > 1.5 * gk["m_z"]
    # plan is barely touched: the Gauss-Krueger scale is 1 on the central meridian
    assert abs(bad["m_x"] - gk["m_x"]) < 0.05 and abs(bad["m_y"] - gk["m_y"]) < 0.05


def test_photos_reported_in_crs(runs):
    rep = runs["gk"].report(runs["gk_block"])
    assert rep["crs"].startswith("EPSG:28404")
    X = np.array([p["X_m"] for p in rep["photos"]])
    # Gauss-Krueger zone 4 eastings carry the 4,500 km false easting
    assert np.all((X > 4.4e6) & (X < 4.6e6))
