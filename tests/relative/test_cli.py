"""``aerotri ro`` end to end (click's CliRunner) on the demo block, against its truth."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.relative import convert, matrix_to_soviet

DEMO = Path(__file__).resolve().parents[2] / "sample_blocks" / "demo"
pytestmark = pytest.mark.skipif(not DEMO.exists(), reason="sample block missing")


def true_elements(left, right, system):
    """RO elements of a pair from the true exterior orientation (ground frame)."""
    with open(DEMO / "truth" / "exterior.csv") as fh:
        eo = {r["photo"]: r for r in csv.DictReader(fh)}

    def pose(p):
        r = eo[p]
        C = np.array([float(r["X"]), float(r["Y"]), float(r["Z"])])
        return C, opk_to_matrix(*np.deg2rad([float(r["omega"]), float(r["phi"]),
                                             float(r["kappa"])]))
    C_l, R_l = pose(left)
    C_r, R_r = pose(right)
    b = R_l.T @ (C_r - C_l)
    t2 = np.concatenate([matrix_to_soviet(R_l.T @ R_r), [b[1] / b[0], b[2] / b[0]]])
    return convert(t2, "dependent", system)


@pytest.mark.parametrize("system", ["independent", "dependent"])
def test_ro_json_against_truth(tmp_path, system):
    out = tmp_path / "ro.json"
    res = CliRunner().invoke(cli, ["ro", str(DEMO), "--system", system, "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert "alpha_r" in res.output and "sigma0" in res.output
    doc = json.loads(out.read_text())
    assert len(doc["models"]) == 10
    for m in doc["models"]:
        assert m["ok"] and m["converged"] and m["system"] == system
        est = np.array(list(m["elements"].values()))
        sig = np.array(list(m["sigmas"].values()))
        truth = true_elements(m["left"], m["right"], system)
        assert np.all(np.abs(est - truth) < 5 * sig), (m["left"], est - truth, sig)
        assert set(m["residuals_mm"]) and 0.002 < m["sigma0_mm"] < 0.012


def test_ro_pair_strip_and_stdout():
    r = CliRunner().invoke(cli, ["ro", str(DEMO), "--pair", "1001", "1002", "--json", "-",
                                 "--method", "lobanov", "--init", "closed-form"])
    assert r.exit_code == 0
    doc = json.loads(r.stdout)
    assert [(m["left"], m["right"], m["strip"]) for m in doc["models"]] == [("1001", "1002",
                                                                              "1")]
    r = CliRunner().invoke(cli, ["ro", str(DEMO), "--strip", "2", "--angles", "arcsec"])
    assert r.exit_code == 0
    assert sum(line.startswith("2 ") for line in r.output.splitlines()) == 5


def test_ro_errors():
    r = CliRunner().invoke(cli, ["ro", str(DEMO), "--strip", "nope"])
    assert r.exit_code == 1 and "no strip" in r.output
    r = CliRunner().invoke(cli, ["ro", str(DEMO), "--pair", "1001", "9999"])
    assert r.exit_code == 1 and "9999" in r.output
    r = CliRunner().invoke(cli, ["ro", str(DEMO), "--method", "bogus"])
    assert r.exit_code == 2
    r = CliRunner().invoke(cli, ["ro", str(DEMO), "--tolerance", "-1"])
    assert r.exit_code == 2


def test_table_and_json_of_a_failed_model():
    from aerotri.relative import ROOptions, solve_pair
    from aerotri.relative.block import ModelRO
    from aerotri.report.build import ro_report
    from aerotri.report.tables import format_angle, format_ro_table, table
    xy = np.array([[0.0, 0.0], [10, 0], [0, 10], [10, 10]])
    r = solve_pair(xy, xy - [5, 0], 100.0, ROOptions(), point_ids=list("abcd"))
    good = solve_pair(*_demo_pair(), 100.0, ROOptions())
    models = [ModelRO("1", "A", "B", tuple("abcd"), xy, xy, 100.0, r),
              ModelRO("1", "B", "C", tuple(good.point_ids), None, None, 100.0, good)]
    header, rows = format_ro_table(models)
    text = table(header, rows)
    assert "FAILED: only 4 common points" in text
    doc = ro_report(models)
    assert doc["models"][0]["ok"] is False
    assert doc["models"][0]["elements"]["alpha_l_rad"] is None
    assert doc["models"][0]["opk"]["elements"]["kappa_deg"] is None
    assert "FAILED" in table(*format_ro_table(models, elements="opk"))
    json.dumps(doc)                                   # NaN-free
    assert format_angle(np.deg2rad(-(1 + 2 / 60 + 3.4 / 3600))) == "-1°02'03.4\""
    assert format_angle(np.deg2rad(1 / 3600), "arcsec") == '1.0"'
    assert format_angle(np.deg2rad(3.15754), "deg") == "3.1575°"


def _demo_pair():
    from aerotri.io.reader import read_block
    _, xl, xr = read_block(DEMO).pair("1001", "1002")
    return xl, xr


def test_failed_model_is_reported_and_exits_1(tmp_path):
    import shutil
    from pathlib import Path

    from aerotri.cli.main import cli as main_cli
    demo = Path(__file__).resolve().parents[2] / "sample_blocks" / "demo"
    d = tmp_path / "demo"
    shutil.copytree(demo, d)
    r = CliRunner().invoke(main_cli, ["ro", str(d), "--pair", "1001", "2001",
                                      "--json", str(tmp_path / "ro.json")])
    assert r.exit_code == 1
    assert "1 of 1 model(s) failed: 1001-2001" in r.output and "Traceback" not in r.output
    doc = json.loads((tmp_path / "ro.json").read_text())
    assert doc["models"][0]["ok"] is False and "common points" in doc["models"][0]["reason"]
