"""``aerotri strip`` through click's CliRunner, and the report writers."""

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from aerotri.accuracy import point_differences
from aerotri.block import GroundPoints
from aerotri.cli.main import cli
from aerotri.io.writer import write_block
from aerotri.report.build import GroupDifferences, differences_report
from aerotri.report.tables import format_table

from .synth import make_block

DEMO = Path(__file__).resolve().parents[2] / "sample_blocks" / "demo"


def _write(tmp_path, **kw):
    syn = make_block(**kw)
    path = tmp_path / "blk"
    write_block(syn.block, path)
    return syn, path


def test_strip_json_csv_and_table(tmp_path):
    syn, path = _write(tmp_path, n_strips=2, n_photos=5, westward=(1,))
    out_json, out_csv = tmp_path / "r.json", tmp_path / "r.csv"
    r = CliRunner().invoke(cli, ["strip", str(path), "--json", str(out_json), "--csv",
                                 str(out_csv)])
    assert r.exit_code == 0, r.output
    assert "check points (cm)" in r.output and "all" in r.output
    rep = json.loads(out_json.read_text())
    assert set(rep) >= {"check_points", "control_points", "strips", "points"}
    assert [s["id"] for s in rep["strips"]] == ["1", "2"]
    assert rep["strips"][0]["models"] == 4
    md = rep["strips"][0]["model_details"]
    assert [d["model"] for d in md] == [1, 2, 3, 4] and md[0]["connection_rms"] is None
    assert len(md[1]["connection_points"]) == 3 and md[1]["connection_rms"] < 1e-9
    assert md[0]["y_parallax_rms_mm"] < 1e-6
    assert rep["schema"] == "aerotri.strip/2" and rep["provenance"]["tool"] == "aerotri"
    for k in ("n", "m_x_m", "m_y_m", "m_z_m", "mean_x_m", "max_xy_m", "max_xy_point",
              "max_z_m"):
        assert k in rep["check_points"]
    assert rep["check_points"]["max_xy_m"] < 1e-3            # noise-free
    pts = rep["points"]
    assert set(pts[0]) == {"point", "role", "strip", "X_m", "Y_m", "Z_m", "dX_m", "dY_m",
                           "dZ_m"}
    # a check point of the side overlap is listed (and counted) once per strip
    per_point = {}
    for p in pts:
        if p["role"] == "check":
            per_point.setdefault(p["point"], []).append(p["strip"])
    assert any(sorted(v) == ["1", "2"] for v in per_point.values())
    assert rep["check_points"]["n"] == sum(len(v) for v in per_point.values())
    assert rep["check_points"]["n"] == sum(s["check_points"]["n"] for s in rep["strips"])
    # X, Y, Z are the adjusted coordinates in the ground frame
    tr = syn.truth
    for p in pts[:5]:
        np.testing.assert_allclose([p["X_m"], p["Y_m"], p["Z_m"]],
                                   tr.XYZ_m[tr.point_index(p["point"])], atol=1e-3)
    rows = list(csv.DictReader(io.StringIO(out_csv.read_text())))
    assert len(rows) == len(pts) and rows[0].keys() == pts[0].keys()


def test_strip_json_to_stdout_one_strip_and_method(tmp_path):
    _, path = _write(tmp_path, n_strips=2, n_photos=5, control_photos=(0, 2, 4))
    r = CliRunner().invoke(cli, ["strip", str(path), "--strip", "2", "--method", "polynomial2",
                                 "--ro-method", "lobanov", "--weights", "equal", "--json", "-"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert [s["id"] for s in rep["strips"]] == ["2"]
    assert rep["method"] == "polynomial2" and rep["ro_options"]["method"] == "lobanov"
    assert rep["ro_options"]["weights"] == "equal"


def test_strip_with_too_little_control_fails_naming_it(tmp_path):
    _, path = _write(tmp_path, n_strips=2, n_photos=4, no_control=(1,))
    out_json = tmp_path / "r.json"
    r = CliRunner().invoke(cli, ["strip", str(path), "--json", str(out_json)])
    assert r.exit_code == 3              # a result (strip 1) written, strip 2 marked failed
    assert "strip 2" in r.stderr and "too little control" in r.stderr
    assert "model 1 (201-202)" in r.stderr or "none in any model" in r.stderr
    rep = json.loads(out_json.read_text())           # the good strip is still reported
    assert rep["strips"][0]["check_points"]["n"] > 0 and "error" in rep["strips"][1]


def test_bad_options_exit_2(tmp_path):
    r = CliRunner().invoke(cli, ["strip", str(DEMO), "--method", "affine"])
    assert r.exit_code == 2
    r = CliRunner().invoke(cli, ["strip", str(DEMO), "--strip", "9"])
    assert r.exit_code == 1 and "no strip 9" in r.stderr


def test_demo_block_runs():
    r = CliRunner().invoke(cli, ["strip", str(DEMO)])
    assert r.exit_code == 0, r.output
    assert r.output.count("\n") >= 6


def test_report_layout_and_table_are_general():
    g = GroundPoints(["a", "b", "h"], ["check", "check", "horizontal"],
                     [[0, 0, 0], [1, 1, 1], [5, 5, math.nan]], np.full((3, 3), 0.01))
    chk = point_differences(["a", "b"], [[0.1, 0, 0], [1, 1, 1.2]], g)
    ctl = point_differences(["h"], [[5.0, 5.05, 3.0]], g, roles=("horizontal",))
    groups = [GroupDifferences("block", chk, ctl, {"photos": 12})]
    rep = differences_report(groups, group_key="blocks", group_field="block",
                             extra={"name": "x"})
    assert rep["name"] == "x" and rep["blocks"][0]["photos"] == 12
    assert rep["points"][2] == {"point": "h", "role": "horizontal", "block": "block",
                                "X_m": 5.0, "Y_m": 5.05, "Z_m": 3.0, "dX_m": 0.0,
                                "dY_m": rep["points"][2]["dY_m"], "dZ_m": None}
    assert abs(rep["points"][2]["dY_m"] - 0.05) < 1e-12
    assert rep["control_points"]["m_z_m"] is None              # NaN -> null
    assert rep["check_points"]["max_xy_point"] == "a"
    json.dumps(rep, allow_nan=False)
    t = format_table(groups, group_label="block", columns=("photos",))
    assert "photos" in t and "12" in t
    assert " 7.1 " in t and " 10.0 " in t       # check m_x = RMS(0.1, 0) m, max_xy = 0.1 m, in cm


def test_points_csv_leaves_unknown_differences_empty(tmp_path):
    from aerotri.report.build import write_points_csv

    g = GroundPoints(["h", "v"], ["horizontal", "vertical"],
                     [[5, 5, math.nan], [math.nan, math.nan, 2.0]], np.full((2, 3), 0.01))
    ctl = point_differences(["h", "v"], [[5.0, 5.1, 3.0], [1.0, 1.0, 2.5]], g,
                            roles=("horizontal", "vertical"))
    chk = point_differences([], np.zeros((0, 3)), g)
    path = tmp_path / "p.csv"
    write_points_csv([GroupDifferences("7", chk, ctl)], path)
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    assert rows[0]["strip"] == "7" and rows[0]["dZ_m"] == "" and rows[0]["dY_m"] == "0.1000"
    assert rows[1]["dX_m"] == "" and rows[1]["dZ_m"] == "0.5000" and rows[1]["Z_m"] == "2.5000"
