"""`aerotri block` and `aerotri report table4` end to end (click's CliRunner)."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from adjust_synth import make_block
from click.testing import CliRunner
from conftest import REALDATA

from aerotri.block import ImageObservations
from aerotri.cli.main import cli

ROOT = Path(__file__).resolve().parents[2]
RC30 = REALDATA / "thai_rc30_62_63" / "block_6tp"
SAMPLES = ROOT / "sample_blocks"

# published bundle results (PROVENANCE.md, README at 1088dda): X, Y, Z (m), omega, phi,
# kappa (degrees); tie points are the block's check points
RC30_EO = {"p62_15": (3708.694, 2100.753, 2258.511, 2.195264, -0.433633, -2.216406),
           "p63_15": (4908.025, 2089.883, 2257.377, 2.401673, -0.309957, -1.771746)}
RC30_SIGMA_TP = {"t1": (0.037, 0.043, 0.102), "t4": (0.030, 0.032, 0.101)}


def _run(args):
    res = CliRunner().invoke(cli, args, catch_exceptions=False)
    return res


@pytest.mark.skipif(not RC30.is_dir(), reason="real data not present")
def test_rc30_pair_reproduces_published_bundle(tmp_path):
    out = tmp_path / "rc30.json"
    res = _run(["block", str(RC30), "--method", "bundle", "--json", str(out)])
    assert res.exit_code == 0, res.output
    rep = json.loads(out.read_text())
    eo = {p["photo"]: p for p in rep["photos"]}
    for ph, (X, Y, Z, om, phi, ka) in RC30_EO.items():
        e = eo[ph]
        # published to 1 mm and 1e-6 degree; GCP sigma 1 mm here instead of fixed
        assert abs(e["X_m"] - X) < 3e-3 and abs(e["Y_m"] - Y) < 3e-3 and abs(e["Z_m"] - Z) < 3e-3
        for a, b in ((e["omega_deg"], om), (e["phi_deg"], phi), (e["kappa_deg"], ka)):
            assert abs(a - b) < 3e-5   # 0.1"
    # tie points (check points here) within a few mm of the published ones
    chk = [p for p in rep["points"] if p["role"] == "check"]
    assert len(chk) == 6
    assert max(abs(p[k]) for p in chk for k in ("dX_m", "dY_m", "dZ_m")) < 3e-3
    # a-posteriori sigma0 of the author: 0.00288 mm with 0.003 mm a priori
    s0 = rep["adjustment"]["sigma0"]
    assert abs(s0 * 0.003 - 0.00288) < 0.00005
    assert rep["adjustment"]["redundancy"] == 18
    # published standard deviations of tie points = a-priori marginals x sigma0
    for p in chk:
        if p["point"] in RC30_SIGMA_TP:
            pub = RC30_SIGMA_TP[p["point"]]
            got = [s0 * p[k] for k in ("sX_apriori_m", "sY_apriori_m", "sZ_apriori_m")]
            np.testing.assert_allclose(got, [p[k] for k in ("sX_m", "sY_m", "sZ_m")])
            np.testing.assert_allclose(got, pub, atol=1.5e-3)


def _write(block, path):
    from aerotri.io.writer import write_block

    write_block(block, path)
    return str(path)


def test_block_command_on_synthetic_block_with_report(tmp_path):
    syn = make_block(n_strips=2, n_photos=5, sigma_mm=0.005, seed=7, sigma_ctrl_m=0.01)
    path = _write(syn.block, tmp_path / "blk")
    res = _run(["block", path, "--json", str(tmp_path / "o.json"), "--csv",
                str(tmp_path / "o.csv"), "--report", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "o.json").read_text())
    for key in ("check_points", "control_points", "points", "adjustment", "predicted"):
        assert key in rep
    assert {"X_m", "Y_m", "Z_m", "dX_m", "dY_m", "dZ_m"} <= set(rep["points"][0])
    assert rep["schema"] == "aerotri.block/2" and rep["provenance"]["input"]["sha256"]
    # every adjusted point, tie points included, each with its sigmas (--report: all)
    assert len(rep["points"]) == len(set(syn.block.image.point_ids))
    assert all(p["sX_m"] is not None for p in rep["points"])
    assert rep["check_points"]["n"] == syn.block.ground.roles.count("check")
    # noise 5 um at scale 1:8000: the check errors are the predicted sigmas (a-priori
    # marginals of the adjustment, a few cm), within the scatter of ~90 correlated points
    chk, pred = rep["check_points"], rep["predicted"]
    for ax in "XYZ":
        assert 0.6 < chk[f"m_{ax.lower()}_m"] / pred[f"check_s{ax}_apriori_m"] < 1.6, \
            (ax, chk, pred)
    assert 0.7 < rep["adjustment"]["sigma0"] < 1.3
    for f in ("summary.txt", "points.txt", "report.json", "points.csv", "residuals.png",
              "report.html", "exterior.csv", "observations.csv"):
        assert (tmp_path / "rep" / f).stat().st_size > 0
    assert (tmp_path / "rep" / "residuals.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "m_x" in (tmp_path / "rep" / "summary.txt").read_text()
    assert (tmp_path / "o.csv").read_text().startswith("point,role,X_m,Y_m,Z_m,dX_m,dY_m,dZ_m")


@pytest.mark.parametrize("method", ["bundle", "independent-models"])
def test_block_command_noise_free_recovered(tmp_path, method):
    syn = make_block(n_strips=2, n_photos=5, seed=8)
    path = _write(syn.block, tmp_path / "blk")
    res = _run(["block", path, "--method", method, "--json", str(tmp_path / "o.json")])
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "o.json").read_text())
    d = np.array([[p["dX_m"], p["dY_m"], p["dZ_m"]] for p in rep["points"]
                  if p["role"] == "check"])
    assert np.abs(d).max() < 1e-3


def test_block_with_untied_strip_fails_naming_it(tmp_path):
    syn = make_block(n_strips=3, n_photos=4, tie_between=False)
    b = syn.block
    from aerotri.block import Block, GroundPoints

    on3 = {b.image.point_ids[q] for q, ph in zip(b.image.point_idx, b.image.photo_idx)
           if b.image.photo_ids[ph].startswith("3")}
    keep = [i for i, p in enumerate(b.ground.ids) if p not in on3]
    g = GroundPoints(tuple(b.ground.ids[i] for i in keep), tuple(b.ground.roles[i] for i in keep),
                     b.ground.XYZ_m[keep], b.ground.sigma_m[keep])
    path = _write(Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, g), tmp_path / "b")
    res = CliRunner().invoke(cli, ["block", path])
    assert res.exit_code == 1
    assert "strip 3" in res.output


@pytest.mark.skipif(not (SAMPLES / "area5").is_dir(), reason="sample blocks not present")
def test_block_beats_single_strips_on_sample_area():
    from aerotri.io.reader import read_block
    from aerotri.pipeline.table4 import columns_for, paper_for, table4_row
    from aerotri.report.tables import format_table4

    row = table4_row(read_block(SAMPLES / "area5"))
    cols = columns_for(None)
    text = format_table4([row], columns=cols, paper=paper_for(cols))
    assert "paper" in text
    for w in ("with weights", "without"):
        # the bundle: one block column (the weights reach it only through the start values)
        s, b = row.cells[f"single, {w}"], row.cells["block"]
        assert np.hypot(b.m_x, b.m_y) < np.hypot(s.m_x, s.m_y)
        assert b.m_z < s.m_z


def test_report_table4_command_runs(tmp_path):
    if not (SAMPLES / "demo").is_dir():
        pytest.skip("sample blocks not present")
    res = _run(["report", "table4", str(SAMPLES / "demo"), "--json", str(tmp_path / "t.json")])
    assert res.exit_code == 0, res.output
    assert "single, with weights" in res.output
    rep = json.loads((tmp_path / "t.json").read_text())
    row = rep["rows"][0]
    assert row["block"] == "demo" and row["n_check"] == 8 and row["strips"] == 2
    # demo: f = 100 mm, H = 800 m, sigma 5 um: image noise of 4 cm on the ground; the
    # check errors are of that size in plan and 1-4 times it in height (H / B ~ 1.7)
    noise_m = 0.005e-3 * 800.0 / 0.1
    for col, c in row["cells"].items():
        for ax in ("m_x_m", "m_y_m"):
            assert 0.5 * noise_m < c[ax] < 2.5 * noise_m, (col, c)
        assert 1.0 * noise_m < c["m_z_m"] < 4.0 * noise_m, (col, c)
    cells = row["cells"]
    # the block is at least as good as the single strips; the weights change little here
    for w in ("with weights", "without"):
        assert cells["block"]["m_z_m"] <= cells[f"single, {w}"]["m_z_m"]
    a, b = cells["single, with weights"], cells["single, without"]
    np.testing.assert_allclose([a["m_x_m"], a["m_y_m"], a["m_z_m"]],
                               [b["m_x_m"], b["m_y_m"], b["m_z_m"]], rtol=0.1)


def _with_blunders(block, seed=1, fraction=0.02, size_mm=0.1):
    """The block with blunders of +-size_mm (20 sigma) in x and y on a fixed-seed sample of
    the image observations of points with 4 or more rays (on a 2-ray point a blunder along
    the base goes into the point's height: no estimator can tell it)."""
    img = block.image
    rng = np.random.default_rng(seed)
    rays = np.bincount(img.point_idx, minlength=len(img.point_ids))
    cand = np.flatnonzero(rays[img.point_idx] >= 4)
    rows = rng.choice(cand, max(1, int(fraction * len(img))), replace=False)
    xy = np.array(img.xy_mm, float)
    xy[rows] += rng.choice([-1.0, 1.0], (len(rows), 2)) * size_mm
    return replace(block, image=ImageObservations(img.photo_ids, img.point_ids,
                                                  img.photo_idx, img.point_idx, xy))


@pytest.mark.parametrize("robust", ["huber", "cauchy"])
def test_block_command_robust_kernels_resist_blunders(tmp_path, robust):
    """Without rejection, a robust kernel keeps the check errors of the clean block on a
    block with 2 % blunders; the plain least-squares adjustment is pulled away."""
    syn = make_block(n_strips=2, n_photos=5, sigma_mm=0.005, seed=9, sigma_ctrl_m=0.01)
    clean = _write(syn.block, tmp_path / "clean")
    bad = _write(_with_blunders(syn.block), tmp_path / "bad")

    def check_rms(path, kernel):
        res = _run(["block", path, "--robust", kernel, "--reject-threshold", "0",
                    "--covariance", "none", "--json", "-"])
        assert res.exit_code == 0, res.output
        rep = json.loads(res.stdout)
        assert rep["adjustment"]["robust"] == kernel and not rep["adjustment"]["rejected"]
        c = rep["check_points"]
        return np.array([c["m_x_m"], c["m_y_m"], c["m_z_m"]])

    ref = check_rms(clean, "none")
    plain, rob = check_rms(bad, "none"), check_rms(bad, robust)
    np.testing.assert_allclose(rob, ref, rtol=0.15)
    assert np.linalg.norm(plain) > 1.3 * np.linalg.norm(ref), (plain, ref)


@pytest.mark.skipif(not RC30.is_dir(), reason="real data not present")
def test_rc30_pair_independent_model_is_close_to_published(tmp_path):
    # RO + one model + similarity to the control: PROVENANCE.md expects a few cm
    out = tmp_path / "rc30.json"
    res = _run(["block", str(RC30), "--method", "independent-models", "--json", str(out)])
    assert res.exit_code == 0, res.output
    rep = json.loads(out.read_text())
    chk = [p for p in rep["points"] if p["role"] == "check"]
    assert len(chk) == 6
    assert max(abs(p[k]) for p in chk for k in ("dX_m", "dY_m", "dZ_m")) < 0.05
