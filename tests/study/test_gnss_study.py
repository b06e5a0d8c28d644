"""The control-reduction study (aerotri/study/gnss.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aerotri.pipeline.block import run_block
from aerotri.simulation import preset, simulate
from aerotri.study.gnss import GNSS_ERRORS, GnssCell, cells_as_dicts, format_gnss_study


def test_table_and_json_rows():
    cells = [GnssCell("area1", "strip", "no GNSS", 0.1, 0.2, 0.3, 10),
             GnssCell("area1", "strip", "shift-drift", 0.1, 0.2, 0.3, 10, warned=True),
             GnssCell("area1", "corners", "none", refused="no start values; add control",
                      refused_code="grow.no_start_value")]
    text = format_gnss_study(cells)
    assert "10.0  20.0  30.0 w" in text and "--" in text and "29.0  22.0  12.0" in text
    rows = cells_as_dicts(cells)
    assert rows[0]["m_x_m"] == 0.1 and rows[2]["m_x_m"] is None
    # the refusal is kept whole, with its code (not cut at its first clause)
    assert rows[2]["refused"] == "no start values; add control"
    assert rows[2]["refused_code"] == "grow.no_start_value" and rows[1]["weak_corrections_warned"]
    assert rows[0]["refused_code"] is None


@pytest.mark.slow
def test_corners_with_chains_and_shift_drift_near_dense_control():
    """Done-when of issue 15 on the area5 geometry (the study's numbers, docs/gnss.md)."""
    dense = simulate(preset("area5", control="strip", **GNSS_ERRORS)).block
    ref = run_block(dataclasses.replace(dense, navigation=None), gnss=None).accuracy
    sparse = simulate(preset("area5", control="corners-chains", **GNSS_ERRORS)).block
    sd = run_block(sparse, gnss="shift-drift").accuracy
    shift = run_block(sparse, gnss="shift").accuracy
    ratio = np.array([sd.m_x, sd.m_y, sd.m_z]) / np.array([ref.m_x, ref.m_y, ref.m_z])
    assert np.all(ratio < 1.5), ratio
    assert np.hypot(sd.m_y, sd.m_z) < 0.9 * np.hypot(shift.m_y, shift.m_z)


def test_cli_rejects_an_unknown_area():
    from click.testing import CliRunner

    from aerotri.cli.main import cli

    res = CliRunner().invoke(cli, ["study", "--table", "gnss", "--areas", "area9"])
    assert res.exit_code == 2 and "area9" in res.output


def test_cross_layouts_in_the_table():
    from aerotri.study.gnss import LAYOUTS, VARIANTS

    assert {"corners+cross", "corners-chains+cross"} <= set(LAYOUTS)
    assert VARIANTS[-1] == "shift-drift+cal"
    cells = [GnssCell("area5", "corners-chains+cross", "shift-drift+cal", 0.061, 0.095, 0.115,
                      55)]
    line = format_gnss_study(cells).splitlines()[2]
    assert line.startswith("area5  corners-chains+cross ") and line.rstrip().endswith(
        "6.1   9.5  11.5")
