"""block.gpkg of --report: written with pyogrio and read back with it (layers, CRS,
feature counts, attribute units, values against report.json); skipped without pyogrio."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.report import gpkg
from aerotri.report.gpkg import LAYERS, points_wkb, polygons_wkb

pyogrio = pytest.importorskip("pyogrio")
from pyogrio import raw  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CRS = "EPSG:32633"


def _run(args):
    res = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return res


@pytest.fixture(scope="module")
def crs_report(tmp_path_factory):
    """area5 simulated on the earth in UTM 33N, adjusted with --report."""
    d = tmp_path_factory.mktemp("gpkg")
    _run(["-q", "simulate", "--preset", "area5", "--crs", CRS, "--origin", "15,45",
          str(d / "blk")])
    _run(["-q", "block", str(d / "blk"), "--report", str(d / "rep")])
    return d / "rep"


def _layer(path, name):
    meta, _, geom, fields = raw.read(str(path), layer=name)
    return meta, geom, dict(zip(meta["fields"], fields))


def _xyz(wkb):
    """X, Y, Z of WKB points: ISO (type 1001, as written) or GDAL's read-back form with
    the Z flag (0x80000001)."""
    a = np.array([np.frombuffer(g[5:29], "<f8") for g in wkb]).reshape(-1, 3)
    assert all(int.from_bytes(g[1:5], "little") in (1001, 0x80000001) for g in wkb)
    return a


def test_layers_crs_and_counts(crs_report):
    path = crs_report / "block.gpkg"
    rep = json.loads((crs_report / "report.json").read_text())
    assert rep["crs"] is not None and CRS in rep["crs"]
    assert [tuple(x) for x in pyogrio.list_layers(path)] == [
        ("photo_centres", "Point Z"), ("footprints", "Polygon"), ("control_points", "Point Z"),
        ("check_points", "Point Z"), ("tie_points", "Point Z"),
        ("rejected_observations", "Point Z")]
    roles = [p["role"] for p in rep["points"]]
    n = {"photo_centres": len(rep["photos"]), "footprints": len(rep["photos"]),
         "control_points": sum(r in ("control", "horizontal", "vertical") for r in roles),
         "check_points": roles.count("check"),
         "tie_points": roles.count("tie"),
         "rejected_observations": len(rep["adjustment"]["rejected"])}
    assert n["rejected_observations"] >= 1 and n["check_points"] == 55
    for name in LAYERS:
        info = pyogrio.read_info(path, layer=name)
        assert info["crs"] == CRS, name
        assert info["features"] == n[name], name
        # every attribute a name, a count, a flag or with its unit
        for f in info["fields"]:
            assert f in {"photo", "strip", "camera", "point", "role", "n_obs", "n_rejected",
                         "rays", "suspect", "rejected", "round", "w", "max_w"} \
                or f.startswith(("w_", "r_")) or f.endswith(("_m", "_deg", "_mm", "_um")), f


def test_values_against_the_report(crs_report):
    path = crs_report / "block.gpkg"
    rep = json.loads((crs_report / "report.json").read_text())
    _, geom, f = _layer(path, "photo_centres")
    xyz = _xyz(geom)
    ph = {p["photo"]: p for p in rep["photos"]}
    for i, p in enumerate(f["photo"]):
        assert xyz[i] == pytest.approx([ph[p]["X_m"], ph[p]["Y_m"], ph[p]["Z_m"]], abs=1e-9)
        assert f["sigma_omega_deg"][i] == pytest.approx(ph[p]["somega_deg"], rel=1e-12)
        assert f["kappa_deg"][i] == pytest.approx(ph[p]["kappa_deg"], abs=1e-12)
    pts = {p["point"]: p for p in rep["points"]}
    _, geom, f = _layer(path, "check_points")
    xyz = _xyz(geom)
    for i, q in enumerate(f["point"]):
        p = pts[q]
        assert f["dZ_m"][i] == pytest.approx(p["dZ_m"], abs=1e-12)
        # the geometry is the known position: adjusted minus the difference
        assert xyz[i] == pytest.approx([p["X_m"] - p["dX_m"], p["Y_m"] - p["dY_m"],
                                        p["Z_m"] - p["dZ_m"]], abs=1e-6)
    _, _, f = _layer(path, "control_points")
    tests = {t["point"]: t for t in rep["control_tests"]}
    for i, q in enumerate(f["point"]):
        w = tests[q]["w_X"]
        assert (np.isnan(f["w_X"][i]) if w is None else f["w_X"][i] == pytest.approx(w))
    _, geom, f = _layer(path, "rejected_observations")
    rej = rep["adjustment"]["rejected"]
    assert list(f["photo"]) == [r["photo"] for r in rej]
    assert list(f["w"]) == pytest.approx([r["w"] for r in rej])
    assert np.all(np.isfinite(f["v_x_mm"])) and np.all(np.hypot(f["v_x_mm"], f["v_y_mm"]) > 0.02)
    _, geom, f = _layer(path, "footprints")
    # each footprint holds its photo's nadir (near-vertical photos)
    for g, p in zip(geom, f["photo"]):
        ring = np.frombuffer(g[13:], "<f8").reshape(-1, 2)
        assert ring.shape == (5, 2) and np.all(ring[0] == ring[-1])
        c = ph[p]
        assert ring[:, 0].min() < c["X_m"] < ring[:, 0].max()
        assert ring[:, 1].min() < c["Y_m"] < ring[:, 1].max()


def test_a_block_without_crs_writes_layers_without_srs_and_says_so(tmp_path):
    res = _run(["block", str(ROOT / "sample_blocks" / "demo"), "--report", str(tmp_path / "r")])
    assert "note: block.gpkg: the block has no CRS" in res.output
    info = pyogrio.read_info(tmp_path / "r" / "block.gpkg", layer="photo_centres")
    assert info["crs"] is None and info["features"] > 0
    assert "block.gpkg: the block has no CRS" in (tmp_path / "r" / "report.html").read_text()


def test_without_pyogrio_the_report_says_so(tmp_path, monkeypatch):
    monkeypatch.setattr(gpkg, "gis_available", lambda: False)
    notes = gpkg.write_geopackage(tmp_path / "x.gpkg", {"photos": []})
    assert [n.code for n in notes] == ["report.gpkg_unavailable"]
    assert notes[0].severity == "note" and not (tmp_path / "x.gpkg").exists()


def test_wkb_reads_back():
    g = points_wkb([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert _xyz(g).tolist() == [[1, 2, 3], [4, 5, 6]]
    (p,) = polygons_wkb(np.array([[[0, 0], [1, 0], [1, 1], [0, 1]]], float))
    assert int.from_bytes(p[1:5], "little") == 3 and int.from_bytes(p[9:13], "little") == 5
    assert len(points_wkb(np.zeros((0, 3)))) == 0


def test_independent_models_name_the_model_of_a_rejection():
    pt = {"point": "p1", "role": "tie", "X_m": 1.0, "Y_m": 2.0, "Z_m": 3.0, "sX_m": None,
          "sY_m": None, "sZ_m": None, "rays": 2}
    rep = {"photos": [], "points": [pt], "control_tests": [],
           "adjustment": {"method": "independent-models",
                          "rejected": [{"photo": "2:0", "point": "p1", "w": 5.0, "round": 1}]}}
    gtype, wkb, names, cols = gpkg.layer_tables(rep)["rejected_observations"]
    assert names[0] == "model" and list(cols[0]) == ["2:0"]
    assert _xyz(wkb).tolist() == [[1.0, 2.0, 3.0]] and np.isnan(cols[6][0])
    rep["adjustment"]["method"] = "bundle"
    assert gpkg.layer_tables(rep)["rejected_observations"][2][0] == "photo"
