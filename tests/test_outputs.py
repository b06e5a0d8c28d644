"""The outputs of ``aerotri block --report DIR`` and ``aerotri ro``: every file, every
field with its unit, report.html parsed (tables, inline PNGs, escaped names) and, where
chromium is installed, rendered by a real headless browser."""

from __future__ import annotations

import base64
import csv
import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REALDATA

from aerotri.cli.main import cli
from aerotri.exchange.common import load_oriented
from aerotri.pipeline.table4 import COLUMNS, Table4Row
from aerotri.report.tables import format_table4

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "sample_blocks" / "demo"
EVIL = "<script>alert(1)</script>"
PNG = b"\x89PNG\r\n\x1a\n"


def _run(args):
    return CliRunner().invoke(cli, args, catch_exceptions=False)


@pytest.fixture(scope="module")
def evil_block(tmp_path_factory):
    """The demo block with check point 01002 renamed to a piece of markup."""
    d = tmp_path_factory.mktemp("evil") / "blk"
    shutil.copytree(DEMO, d, ignore=shutil.ignore_patterns("truth"))
    for name in ("image_points.csv", "ground_points.csv"):
        p = d / name
        p.write_text(p.read_text().replace(",01002,", f",{EVIL},").replace(
            "\n01002,", f"\n{EVIL},"))
    return d


@pytest.fixture(scope="module")
def report_dir(evil_block, tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "report"
    res = _run(["-q", "block", str(evil_block), "--report", str(out)])
    assert res.exit_code == 0, res.output
    return out


class _Tables(HTMLParser):
    """Rows of every table by id, the text of every cell, and the inline images."""

    def __init__(self):
        super().__init__()
        self.tables, self.images, self.text = {}, [], []
        self._table = self._row = None
        self._cell = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self._table = self.tables.setdefault(a.get("id"), [])
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = True
            self._row.append("")
        elif tag == "img":
            self.images.append(a["src"])
        elif tag == "script":
            raise AssertionError("report.html holds a <script> element")

    def handle_endtag(self, tag):
        if tag == "table":
            self._table = None
        elif tag == "tr" and self._row is not None and self._table is not None:
            self._table.append(self._row)
            self._row = None
        elif tag in ("td", "th"):
            self._cell = False

    def handle_data(self, data):
        self.text.append(data)
        if self._cell and self._row is not None:
            self._row[-1] += data


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_report_dir_has_every_file(report_dir):
    for name in ("report.html", "report.json", "exterior.csv", "points.csv",
                 "observations.csv", "summary.txt", "points.txt", "residuals.png",
                 "photo_rms.png"):
        assert (report_dir / name).stat().st_size > 0, name
    assert (report_dir / "residuals.png").read_bytes()[:8] == PNG


def test_json_is_versioned_with_units_and_provenance(report_dir, evil_block):
    rep = json.loads((report_dir / "report.json").read_text())
    assert rep["schema"] == "aerotri.block/2"
    prov = rep["provenance"]
    assert prov["tool"] == "aerotri" and prov["command"].startswith("aerotri ")
    assert set(prov["input"]["files"]) >= {"block.toml", "image_points.csv"}
    assert prov["options"]["covariance"] == "all"
    adj = rep["adjustment"]
    assert adj["sigma0_um"] == pytest.approx(adj["sigma0"] * adj["image_sigma_apriori_um"])
    assert adj["rms_vx_um"] > 0 and "gtsam_cost_final" in adj
    assert rep["check_points"]["max_xy_point"] in {p["point"] for p in rep["points"]}
    photo = rep["photos"][0]
    assert {"X_m", "omega_deg", "sX_m", "somega_deg", "rms_vx_um"} <= set(photo)
    # every key of a point, photo and observation names its unit (or is a count/name)
    unitless = {"point", "role", "rays", "photo", "strip", "camera", "n_obs", "n_rejected",
                "r", "w", "rejected"}
    for rows in (rep["points"], rep["photos"], rep["observations"]):
        for k in rows[0]:
            assert k in unitless or k.endswith(("_m", "_deg", "_um")), k


def test_points_csv_holds_every_adjusted_point_with_sigmas(report_dir, evil_block):
    rows = _csv(report_dir / "points.csv")
    img = _csv(evil_block / "image_points.csv")
    assert {r["point"] for r in rows} == {r["point"] for r in img}
    assert {"tie", "check", "control"} <= {r["role"] for r in rows}
    for r in rows:
        s, s_ap = float(r["sX_m"]), float(r["sX_apriori_m"])
        assert s > 0 and s_ap > 0
    rep = json.loads((report_dir / "report.json").read_text())
    s0 = rep["adjustment"]["sigma0"]
    r = rows[0]
    assert float(r["sZ_m"]) == pytest.approx(s0 * float(r["sZ_apriori_m"]), abs=2e-4)


def test_observations_csv_has_every_observation(report_dir, evil_block):
    rows = _csv(report_dir / "observations.csv")
    assert len(rows) == len(_csv(evil_block / "image_points.csv"))
    assert set(rows[0]) == {"photo", "point", "role", "vx_um", "vy_um", "r", "w", "rejected"}
    v = np.array([[float(r["vx_um"]), float(r["vy_um"])] for r in rows if r["rejected"] == "0"])
    rep = json.loads((report_dir / "report.json").read_text())
    assert np.sqrt(np.mean(v[:, 0] ** 2)) == pytest.approx(rep["adjustment"]["rms_vx_um"],
                                                           abs=0.01)


def test_exterior_csv_reads_back_for_the_exchange(report_dir, evil_block):
    rows = _csv(report_dir / "exterior.csv")
    assert list(rows[0])[:8] == ["photo", "strip", "X_m", "Y_m", "Z_m", "omega_deg",
                                 "phi_deg", "kappa_deg"]
    o = load_oriented(report_dir, evil_block)
    C = {p: c for p, c in zip(o.photo_ids, o.C_m)}
    for r in rows:
        np.testing.assert_allclose(C[r["photo"]], [float(r[k]) for k in ("X_m", "Y_m", "Z_m")])
    assert EVIL in o.point_ids


def test_html_tables_images_and_escaping(report_dir, evil_block):
    text = (report_dir / "report.html").read_text()
    assert EVIL not in text and "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert "http://" not in text and "https://" not in text      # self-contained
    p = _Tables()
    p.feed(text)
    ground = _csv(evil_block / "ground_points.csv")
    rep = json.loads((report_dir / "report.json").read_text())
    n_check = sum(r["role"] == "check" for r in ground)
    n_control = sum(r["role"] != "check" for r in ground)
    assert len(p.tables["check"]) == 1 + n_check
    assert len(p.tables["control"]) == 1 + n_control
    assert len(p.tables["photos"]) == 1 + len(rep["photos"])
    assert len(p.tables["predicted"]) == 4 and len(p.tables["accuracy"]) == 3
    assert len(p.tables["strips"]) == 1 + len(rep["strips"])
    assert EVIL in {row[0] for row in p.tables["check"]}   # shown as text
    assert len(p.images) >= 2
    for src in p.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == PNG


def test_html_shows_rejected_observations(tmp_path):
    from aerotri.report.html import render_report_html

    out = tmp_path / "r"
    res = _run(["-q", "block", str(ROOT / "sample_blocks" / "area1"), "--report", str(out)])
    assert res.exit_code == 0, res.output
    report = json.loads((out / "report.json").read_text())
    p = _Tables()
    p.feed((out / "report.html").read_text())
    assert len(p.tables["rejected"]) == 1 + len(report["adjustment"]["rejected"]) > 1
    # the same page again from the dict alone, with a rejected point named as markup
    report["adjustment"]["rejected"][0]["point"] = EVIL
    html = render_report_html(report, {})
    assert EVIL not in html


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium not installed")
def test_report_renders_in_a_headless_browser(report_dir, tmp_path):
    shot = tmp_path / "shot.png"
    subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu",
                    f"--screenshot={shot}", "--window-size=1200,2400",
                    (report_dir / "report.html").resolve().as_uri()],
                   capture_output=True, timeout=120, check=False)
    assert shot.read_bytes()[:8] == PNG
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)
    # the page is drawn (not blank): text, tables and the plots make many dark pixels
    dark = (img[..., :3].mean(axis=-1) < 0.5).mean()
    assert 0.005 < dark < 0.5, dark


def test_summary_text_speaks_photogrammetry(evil_block):
    res = _run(["block", str(evil_block)])
    assert res.exit_code == 0
    out = res.stdout
    assert "sigma0 = " in out and " um; a priori " in out and "RMS image residuals" in out
    assert "error " not in out and "->" not in out          # no gtsam cost by default
    assert "largest check-point errors: plan" in out and " cm at " in out
    assert "chaining of 1 models" not in res.stderr


def test_verbose_logs_stages_and_details(evil_block):
    res = _run(["-vv", "block", str(evil_block)])
    assert res.exit_code == 0
    assert "INFO aerotri.pipeline.block: bundle adjustment: sigma0" in res.stderr
    assert "INFO aerotri.pipeline.block: gtsam cost" in res.stderr
    quiet = _run(["block", str(evil_block)])
    assert "gtsam cost" not in quiet.stderr and "INFO" not in quiet.stderr


def test_independent_models_report(evil_block, tmp_path):
    out = tmp_path / "im"
    res = _run(["-q", "block", str(evil_block), "--method", "independent-models",
                "--report", str(out)])
    assert res.exit_code == 0, res.output
    rows = _csv(out / "observations.csv")
    assert {"model", "vX_model", "vY_model", "vZ_model"} <= set(rows[0])
    assert (out / "report.html").stat().st_size > 0


def test_table4_keeps_its_columns_on_long_block_names():
    rows = [Table4Row("a-very-long-block-name-from-a-user", 2, 5, {c: "failed" for c in COLUMNS}),
            Table4Row("b", 2, 5, {c: "failed" for c in COLUMNS})]
    lines = [ln for ln in format_table4(rows, columns=COLUMNS).splitlines() if "|" in ln]
    assert len({ln.index("|") for ln in lines}) == 1


def test_table4_fails_when_every_run_failed(tmp_path):
    # a block in a ground CRS without control: no strip orients and the bundle's datum
    # (control: an aerial block) is refused
    d = tmp_path / "noground"
    shutil.copytree(DEMO, d, ignore=shutil.ignore_patterns("truth", "ground_points.csv"))
    toml = d / "block.toml"
    toml.write_text(toml.read_text().replace("[ground]\n", '[ground]\ncrs = "EPSG:32637"\n'))
    res = CliRunner().invoke(cli, ["report", "table4", str(d)])
    assert res.exit_code == 1, res.output
    assert "every run failed (3 of 3)" in res.output


def test_table4_of_a_block_without_ground_points(tmp_path):
    # the strips cannot be oriented without control (failed cells, the reason printed);
    # the block adjusts as a free network (datum auto, issue 26) and has no check point to
    # compare: its cells are empty, not numbers (before free networks every run failed)
    d = tmp_path / "noground"
    shutil.copytree(DEMO, d, ignore=shutil.ignore_patterns("truth", "ground_points.csv"))
    res = CliRunner().invoke(cli, ["report", "table4", str(d)])
    assert res.exit_code == 0, res.output
    row = next(ln for ln in res.stdout.splitlines() if ln.startswith("demo "))
    assert row.split("|")[1].split() == ["failed"] and row.split("|")[2].split() == ["failed"]
    assert row.split("|")[3].split() == ["-", "-", "-"]
    assert "strips cannot be oriented without control" in res.output


@pytest.mark.skipif(not (REALDATA / "engo431_ro_testdata").is_dir(),
                    reason="real data not present")
def test_ro_gives_the_published_engo431_elements():
    blk = REALDATA / "engo431_ro_testdata" / "block"
    args = ["ro", str(blk), "--method", "lobanov", "--system", "dependent", "--weights",
            "equal", "--reject", "none", "--init", "zero"]
    res = _run([*args, "--elements", "opk", "--angles", "deg"])
    assert res.exit_code == 0, res.output
    row = next(ln.split() for ln in res.stdout.splitlines() if ln.startswith("1 "))
    # published: omega 0.4392, phi 1.508, kappa 3.1575 deg, by 5.0455, bz 2.1725 mm (b_x 92)
    assert row[4:9:2] == ["0.4392°", "1.5080°", "3.1575°"]
    assert round(float(row[10]) * 92, 3) == 5.045 and round(float(row[12]) * 92, 3) == 2.172
    doc = json.loads(_run([*args, "--json", "-"]).stdout)
    assert doc["schema"] == "aerotri.ro/2" and doc["provenance"]["input"]["sha256"]
    m = doc["models"][0]
    el = m["opk"]["elements"]
    assert (round(el["omega_deg"], 4), round(el["phi_deg"], 3), round(el["kappa_deg"], 4)) \
        == (0.4392, 1.508, 3.1575)
    assert (round(el["b_y_bx"] * 92, 4), round(el["b_z_bx"] * 92, 4)) == (5.0455, 2.1725)
    assert all(v > 0 for v in m["opk"]["sigmas"].values())
    assert set(m["elements"]) == {"alpha_r_rad", "omega_r_rad", "kappa_r_rad", "b_y_bx",
                                  "b_z_bx"}
    # the method's own system: kappa 3.169 deg is another angle of the same model
    method = _run(args + ["--angles", "deg"]).stdout
    assert "3.1575°" not in method


def test_large_block_report_computes_check_sigmas_only_and_says_so(tmp_path, monkeypatch):
    import aerotri.pipeline.report as pipeline_report

    monkeypatch.setattr(pipeline_report, "ALL_POINTS_MAX", 10)
    out = tmp_path / "r"
    res = _run(["block", str(DEMO), "--report", str(out)])
    assert res.exit_code == 0, res.output
    assert "sigmas of the check points only" in res.stderr
    rep = json.loads((out / "report.json").read_text())
    n_check = sum(p["role"] == "check" for p in rep["points"])
    assert rep["adjustment"]["computed"]["point_sigmas"] == \
        f"{n_check} of {len(rep['points'])} points"
    assert all((p["sX_m"] is None) == (p["role"] != "check") for p in rep["points"])
