"""gnss.csv, imu.csv and [gnss]: round trip, one test per validation error (file, line,
field), the local frame, the CLI and the report sections."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from test_reader import TOML, make_block

from aerotri.cli.main import cli
from aerotri.diagnostics import with_code
from aerotri.errors import BlockFormatError
from aerotri.io import read_block, write_block
from aerotri.io.truth import write_simulation
from aerotri.pipeline.frame import localize
from aerotri.simulation import SimulationConfig, simulate

GNSS = "photo,X,Y,Z,sigma_X,sigma_Y,sigma_Z,time\na,0,0,900,0.05,0.05,0.1,0\n" \
       "b,500,0,900,,,,8\nc,1000,0,900,,,,16\n"
IMU = "photo,omega,phi,kappa\na,0.1,0.2,0.3\nb,0,0,0\nc,0,0,1\n"
GNSS_TOML = TOML + """
[gnss]
sigma_xy = 0.03
sigma_z = 0.06
lever_arm = [0.1, 0.2, 1.5]
imu_sigma_deg = 0.004
boresight_deg = [0.01, 0.02, 0.03]
"""


def _block(tmp_path, toml=GNSS_TOML, gnss=GNSS, imu=IMU):
    d = make_block(tmp_path, toml=toml)
    if gnss is not None:
        (d / "gnss.csv").write_text(gnss)
    if imu is not None:
        (d / "imu.csv").write_text(imu)
    return d


def test_read_and_round_trip(tmp_path):
    b = read_block(_block(tmp_path))
    nav = b.navigation
    assert nav.gnss.photo_ids == ("a", "b", "c") and nav.gnss.has_time
    assert nav.gnss.sigma_m[0, 2] == 0.1 and np.isnan(nav.gnss.sigma_m[1, 0])
    assert nav.settings.lever_arm_m == (0.1, 0.2, 1.5)
    assert nav.settings.imu_sigma_rad == pytest.approx(tuple(np.radians([0.004] * 3)))
    assert nav.imu.opk_rad[2, 2] == pytest.approx(np.radians(1.0))
    out = write_block(b, tmp_path / "copy")
    assert read_block(out) == b
    assert not with_code(b.warnings, "read.gnss_table_without_file", "read.unknown_key")
    res = CliRunner().invoke(cli, ["info", str(tmp_path / "copy")])
    assert res.exit_code == 0 and "3 antenna positions with exposure times" in res.output
    assert "IMU attitudes of 3 photos" in res.output


@pytest.mark.parametrize("file,text,line,field,match", [
    ("gnss.csv", "photo,X,Y,Z\na,0,0,x\n", 2, "Z", "expected a number"),
    ("gnss.csv", "photo,X,Y\na,0,0\n", 1, "Z", "missing column"),
    ("gnss.csv", "photo,X,Y,Z\na,0,0,0\na,1,1,1\n", 3, "photo", "listed twice"),
    ("gnss.csv", "photo,X,Y,Z\nzz,0,0,0\n", 2, "photo", "in no strip"),
    ("gnss.csv", "photo,X,Y,Z,sigma_X\na,0,0,0,-1\n", 2, "sigma_X", "> 0"),
    ("gnss.csv", "photo,X,Y,Z,time\na,0,0,0,1\nb,0,0,0,\n", 3, "time", "some rows only"),
    ("imu.csv", "photo,omega,phi,kappa,convention\na,0,0,0,rph\n", 2, "convention",
     "disagrees"),
    ("imu.csv", "photo,omega,phi,kappa,convention\na,0,0,0,ypr\n", 2, "convention",
     "roll-pitch-heading"),
    ("imu.csv", "photo,roll,pitch,heading\na,0,0,x\n", 2, "heading", "expected a number"),
])
def test_errors_name_file_line_field(tmp_path, file, text, line, field, match):
    d = _block(tmp_path)
    (d / file).write_text(text)
    with pytest.raises(BlockFormatError, match=match) as e:
        read_block(d)
    assert e.value.file.endswith(file) and e.value.line == line and e.value.field == field


def test_toml_errors(tmp_path):
    d = _block(tmp_path, toml=TOML + "\n[gnss]\nlever_arm = [1, 2]\nsigma_z = -1\n")
    with pytest.raises(BlockFormatError) as e:
        read_block(d)
    fields = {p.field for p in e.value.problems}
    assert {"gnss.lever_arm", "gnss.sigma_z"} <= fields


def test_imu_without_gnss_and_unknown_key(tmp_path):
    with pytest.raises(BlockFormatError, match="imu.csv needs gnss.csv"):
        read_block(_block(tmp_path, gnss=None))
    (tmp_path / "x").mkdir()
    b = read_block(_block(tmp_path / "x", toml=GNSS_TOML + "lever = 1\n", imu=None))
    assert any("'gnss.lever'" in w.message for w in with_code(b.warnings, "read.unknown_key"))


def test_localize_moves_gnss_like_control(tmp_path):
    cfg = SimulationConfig(gnss=True, imu=True, crs="EPSG:28404", origin_lonlat_h=(21, 55),
                           control="corners-chains")
    sim = simulate(cfg)
    local, frame = localize(sim.block)
    A = local.navigation.gnss.XYZ_m
    # the same transformation as the truth (and the control): within the GNSS noise
    C = frame.to_local(sim.truth.C_m)
    assert np.max(np.abs(A - C)) < 0.5
    opk = frame.opk_to_local(sim.truth.opk_rad, sim.truth.C_m)
    assert np.max(np.abs(local.navigation.imu.opk_rad - opk)) < np.radians(0.05)


def test_cli_block_gnss_json_and_table(tmp_path):
    sim = simulate(SimulationConfig(gnss=True, gnss_shift_m=0.2, n_strips=3,
                                    photos_per_strip=8, control="corners-chains", n_check=8))
    d = write_simulation(sim, tmp_path / "g")
    assert (d / "truth" / "gnss.csv").read_text().startswith("strip,shift_X")
    res = CliRunner().invoke(cli, ["block", str(d), "--gnss", "shift", "--json",
                                   str(tmp_path / "r.json")])
    assert res.exit_code == 0, res.output
    assert "GNSS corrections (shift)" in res.output
    rep = json.loads((tmp_path / "r.json").read_text())
    g = rep["gnss"]
    assert g["mode"] == "shift" and len(g["strips"]) == 3
    assert {"shift_X_m", "shift_X_sigma_m", "drift_X_m_per_s"} <= set(g["strips"][0])
    assert len(g["correlation"]) == 9 and len(g["photos"]) == 24
    res = CliRunner().invoke(cli, ["block", str(d), "--gnss", "bogus"])
    assert res.exit_code == 2
    res = CliRunner().invoke(cli, ["block", str(d), "--gnss", "shift-drift", "--report",
                                   str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    csv = (tmp_path / "rep" / "gnss_corrections.csv").read_text().splitlines()
    assert csv[0].startswith("strip,shift_X_m,shift_X_sigma_m") and len(csv) == 4
    assert "GNSS corrections (shift-drift)" in (tmp_path / "rep" / "report.html").read_text()


def test_roll_pitch_heading(tmp_path):
    (tmp_path / "y").mkdir()
    from aerotri.geometry.rotations import (
        matrix_to_opk,
        matrix_to_rph,
        opk_to_matrix,
        rph_to_matrix,
    )

    # level flight due east: the photo frame is the ground frame (omega = phi = kappa = 0);
    # nose up tilts the optical axis forward, right wing down tilts it to the left
    assert np.allclose(matrix_to_opk(rph_to_matrix(0.0, 0.0, np.pi / 2)), 0.0, atol=1e-15)
    axis = rph_to_matrix(0.0, 0.01, np.pi / 2) @ [0, 0, -1]
    assert axis[0] > 0.009 and abs(axis[1]) < 1e-12
    axis = rph_to_matrix(0.01, 0.0, np.pi / 2) @ [0, 0, -1]
    assert axis[1] > 0.009 and abs(axis[0]) < 1e-12
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(-0.5, 0.5, (50, 2)), rng.uniform(0, 2 * np.pi, 50)])
    assert np.allclose(matrix_to_rph(rph_to_matrix(*a.T)), a, atol=1e-12)
    d = _block(tmp_path, imu="photo,roll,pitch,heading\na,1,2,30\nb,0,0,90\nc,0,0,270\n")
    b = read_block(d)
    assert b.navigation.settings.imu_convention == "rph"
    o = b.navigation.imu.opk_rad
    assert np.allclose(opk_to_matrix(*o[0]), rph_to_matrix(*np.radians([1, 2, 30])))
    assert np.allclose(o[1], 0.0, atol=1e-12)
    out = write_block(b, tmp_path / "copy")
    assert (out / "imu.csv").read_text().startswith("photo,roll,pitch,heading")
    assert read_block(out).equals(b, atol=1e-12)
    with pytest.raises(BlockFormatError, match="imu_convention"):
        read_block(_block(tmp_path / "y", toml=GNSS_TOML + 'imu_convention = "rph"\n'))
