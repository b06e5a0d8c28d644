"""The study mode: simulated pairs in standard positions and the RO experiments."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.relative import ROOptions
from aerotri.study import experiments as E
from aerotri.study.pairs import make_pairs, standard_positions


def test_standard_layouts():
    xy, subsets = standard_positions(72.0, 72.0)
    assert {n: len(set(s.tolist())) for n, s in subsets.items()} == {6: 6, 9: 9, 12: 12, 16: 16}
    # von Gruber: the 6 points sit under both principal points, top, middle and bottom
    six = xy[subsets[6]]
    assert sorted(set(six[:, 0])) == [0.0, 72.0] and sorted(set(six[:, 1])) == [-72.0, 0.0, 72.0]


def test_pairs_deterministic_and_projective():
    a, b = make_pairs(5, seed=3), make_pairs(5, seed=3)
    np.testing.assert_array_equal(a.xy_left_mm, b.xy_left_mm)
    assert not np.array_equal(a.xy_left_mm, make_pairs(5, seed=4).xy_left_mm)
    # noise-free right coordinates satisfy coplanarity with the true geometry
    p = make_pairs(4, seed=1, sigma_mm=0.0)
    rl = np.concatenate([p.xy_left_mm, np.full(p.xy_left_mm.shape[:2] + (1,), -p.f_mm)], -1)
    rr = np.concatenate([p.xy_right_mm, np.full(p.xy_right_mm.shape[:2] + (1,), -p.f_mm)], -1)
    ul = np.einsum("mij,mkj->mki", p.R_left, rl)
    ur = np.einsum("mij,mkj->mki", p.R_right, rr)
    cop = np.einsum("mkj,mkj->mk", np.cross(p.base_m[:, None, :], ul), ur)
    assert np.max(np.abs(cop) / (np.linalg.norm(ul, axis=-1) * np.linalg.norm(ur, axis=-1))) < 1e-12


def test_noise_free_errors_vanish():
    p = make_pairs(10, seed=2, sigma_mm=0.0)
    errs = E.element_errors(p, ROOptions(weights="equal", reject="none"), counts=(6, 12))
    for e in errs.values():
        assert e["ok"].all()
        assert np.max(np.abs(e["vs_truth"])) < 1e-6  # arc seconds


def test_accuracy_grows_with_points_and_methods_agree():
    p = make_pairs(60, seed=5, sigma_mm=0.010)
    t1 = E.table1(p, ROOptions(sigma_mm=0.010, weights="equal", reject="none"))
    for m in ("lobanov", "lpi"):
        total = {n: np.sqrt(np.mean(np.square(list(t1[m][n]["vs_truth"].values()))))
                 for n in (6, 16)}
        assert total[16] < 0.8 * total[6]
        assert all(v == 0 for v in t1[m][16]["vs_16"].values())
    diff = [abs(t1["lpi"][n]["vs_truth"][k] - t1["lobanov"][n]["vs_truth"][k])
            for n in (6, 9, 12, 16) for k in t1["lpi"][n]["vs_truth"]]
    assert max(diff) < 5.0  # the paper: the methods differ by <= 5"


def test_iterations_strategies_reach_same_solution():
    p = make_pairs(30, seed=7, sigma_mm=0.005, kappa_range_deg=(20, 25))
    it = E.iterations(p, ROOptions(sigma_mm=0.005))
    for k in ("zero", "dorozhinsky", "closed-form"):
        assert it[k]["failed"] == 0
        assert it[k]["agree_arcsec"] < 0.01
    assert it["closed-form"]["mean"] <= it["zero"]["mean"]


def test_study_cli_json():
    res = CliRunner().invoke(cli, ["study", "--pairs", "8", "--table", "1", "--json", "-"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)            # the document alone on stdout
    assert data["schema"] == "aerotri.study/1" and data["provenance"]["options"]
    assert set(data["table1_rms_arcsec"]) == {"lobanov", "lpi"}


def test_study_table4_on_a_block(tmp_path):
    from pathlib import Path
    demo = Path(__file__).resolve().parents[2] / "sample_blocks" / "demo"
    res = CliRunner().invoke(cli, ["study", "--table", "4", "--blocks", str(demo),
                                   "--json", str(tmp_path / "t4.json")])
    assert res.exit_code == 0, res.output
    data = json.loads((tmp_path / "t4.json").read_text())
    cells = data["table4"][0]["cells"]
    # the bundle: one block column (the weights reach it only through the initial values)
    assert set(cells) == {"single, with weights", "single, without", "block"}
    assert set(cells["block"]) >= {"n", "m_x_m", "m_y_m", "m_z_m"}
    assert "demo" in res.output


def test_study_table4_outside_the_checkout_simulates_the_areas(tmp_path, monkeypatch):
    """Where sample_blocks/ is absent, Table 4 is not dropped: the six areas are simulated
    from their presets, which give the shipped blocks exactly (same numbers)."""
    shipped = Path(__file__).resolve().parents[2] / "sample_blocks" / "area5"
    ref = CliRunner().invoke(cli, ["study", "--table", "4", "--blocks", str(shipped),
                                   "--json", str(tmp_path / "ref.json")])
    assert ref.exit_code == 0, ref.output
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(cli, ["study", "--table", "4", "--json", "t4.json"])
    assert res.exit_code == 0, res.output
    assert "simulating them from the presets" in res.stderr
    rows = json.loads((tmp_path / "t4.json").read_text())["table4"]
    assert [r["block"] for r in rows] == [f"area{k}" for k in range(1, 7)]
    want = json.loads((tmp_path / "ref.json").read_text())["table4"][0]
    assert rows[4]["cells"] == want["cells"]
