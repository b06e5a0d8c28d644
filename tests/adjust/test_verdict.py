"""The verdict on every result: photos their rays do not fix, rays behind the camera, not
converged, an absurd sigma0, mass rejection; exit 3 with the result written and marked
failed.  And the evidence behind the sigma0 advice."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REPO

import aerotri
from aerotri.adjust.determinacy import behind_camera, photo_strength
from aerotri.adjust.evidence import reduction, systematic_tests
from aerotri.adjust.selfcal import SelfCalOptions
from aerotri.adjust.verdict import MASS_REJECTION_SHARE, Verdict, judge
from aerotri.cli.main import cli
from aerotri.diagnostics import codes as diagnostic_codes
from aerotri.errors import ResultFailedError
from aerotri.geometry.collinearity import project_mm
from aerotri.geometry.rotations import opk_to_matrix, rotvec_to_matrix
from aerotri.io.truth import write_simulation
from aerotri.network import Network
from aerotri.pipeline.frame import localize
from aerotri.simulation import preset, simulate

DEMO = REPO / "sample_blocks" / "demo"
F_MM = 100.0
SIGMA_MM = 0.005


def _photo(n_pts, layout="grid", seed=0):
    """One photo 800 m above flat-ish ground and its points (network, photo/point ids)."""
    rng = np.random.default_rng(seed)
    R = opk_to_matrix(0.01, -0.02, 0.3)
    C = np.array([100.0, 200.0, 900.0])
    if layout == "grid":
        g = np.linspace(-500, 500, int(np.ceil(np.sqrt(n_pts))))
        xy = np.array([(x, y) for x in g for y in g])[:n_pts]
    elif layout == "line":
        t = np.linspace(-1, 1, n_pts)[:, None]
        xy = t * np.array([400.0, 300.0])
    else:
        raise ValueError(layout)
    X = np.c_[xy + C[:2], 95.0 + (rng.normal(0, 20, n_pts) if layout == "grid" else
                                  np.linspace(-10, 10, n_pts))]
    ids = [f"p{i}" for i in range(n_pts)]
    net = Network(("A",), R[None], C[None], tuple(ids), X)
    return net, ["A"] * n_pts, ids


def _numeric_resection_cov(net, sigma):
    """(J^T J)^-1 sigma^2 with J by central differences of project_mm over the photo's
    rotation vector (about the ground axes) and centre: an independent computation."""
    R0, C0, X = net.R_photo_to_frame[0], net.C_m[0], net.XYZ_m

    def proj(p):
        R = rotvec_to_matrix(p[:3]) @ R0
        return project_mm(R[None], (C0 + p[3:])[None], X, F_MM).ravel()

    J = np.zeros((2 * len(X), 6))
    for k in range(6):
        h = 1e-6 if k < 3 else 1e-3
        e = np.zeros(6)
        e[k] = h
        J[:, k] = (proj(e) - proj(-e)) / (2 * h)
    return np.linalg.inv(J.T @ J) * sigma ** 2


def test_resection_sigmas_match_finite_differences():
    net, ph, pt = _photo(16)
    n = len(pt)
    s = photo_strength(net, ph, pt, np.ones(n, bool), np.full(n, F_MM), np.full(n, SIGMA_MM))
    cov = _numeric_resection_cov(net, SIGMA_MM)
    sd = np.sqrt(np.diag(cov))
    assert s.sigma_centre_m[0] == pytest.approx(sd[3:].max(), rel=1e-5)
    assert s.sigma_angle_rad[0] == pytest.approx(sd[:3].max(), rel=1e-5)
    assert s.n_points[0] == 16 and s.undetermined().size == 0
    assert 0.1 < s.ratio[0] < 10                  # a well-spread photo: a few footprints


@pytest.mark.parametrize("case", ["line", "two", "one_position"])
def test_undetermined_photos(case):
    if case == "line":
        net, ph, pt = _photo(6, "line")
    else:
        net, ph, pt = _photo(9)
    n = len(pt)
    active = np.ones(n, bool)
    if case == "two":
        active[2:] = False
    if case == "one_position":
        # every point on the photo's axis line through one ground point: one image position
        C = net.C_m[0]
        X = C + np.outer(np.linspace(700, 850, n), np.array([0.05, 0.02, -1.0]))
        net = Network(net.photo_ids, net.R_photo_to_frame, net.C_m, net.point_ids, X)
    s = photo_strength(net, ph, pt, active, np.full(n, F_MM), np.full(n, SIGMA_MM))
    assert list(s.undetermined()) == [0]
    if case == "two":
        assert s.n_points[0] == 2
    else:
        assert not np.isfinite(s.ratio[0]) or s.ratio[0] > 1e3


def test_behind_camera_names_the_observation():
    net, ph, pt = _photo(9)
    X = net.XYZ_m.copy()
    X[4, 2] = 1500.0                              # above the camera: behind it
    net = Network(net.photo_ids, net.R_photo_to_frame, net.C_m, net.point_ids, X)
    active = np.ones(9, bool)
    assert list(behind_camera(net, ph, pt, active)) == [4]
    active[4] = False                             # a rejected ray is no failure
    assert behind_camera(net, ph, pt, active).size == 0


def _demo_with_exterior(tmp_path, name="b"):
    d = tmp_path / name
    shutil.copytree(DEMO, d)
    shutil.copy(d / "truth" / "exterior.csv", d / "exterior.csv")
    return d


def _rewrite_photo(d, photo, keep):
    rows = list(csv.DictReader(open(d / "image_points.csv")))
    rows = [r for r in rows if r["photo"] != photo or keep(r)]
    with open(d / "image_points.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["photo", "point", "x", "y"])
        w.writeheader()
        w.writerows(rows)


def _demo_with_photo_1006_on_two_points(tmp_path):
    d = _demo_with_exterior(tmp_path)
    rows = [r for r in csv.DictReader(open(d / "image_points.csv")) if r["photo"] == "1006"]
    keep = {r["point"] for r in rows[:2]}
    _rewrite_photo(d, "1006", lambda r: r["point"] in keep)
    return d


def test_a_photo_left_with_two_points_fails_with_exit_3_and_is_written_marked(tmp_path):
    d = _demo_with_photo_1006_on_two_points(tmp_path)
    out = tmp_path / "r.json"
    res = CliRunner().invoke(cli, ["block", str(d), "--json", str(out)])
    assert res.exit_code == 3, res.output
    assert "RESULT FAILED (verdict.photo_undetermined)" in res.stdout
    assert "1006: 2 points" in res.stdout
    assert "failed its verdict (verdict.photo_undetermined); written, marked failed" in res.stderr
    rep = json.loads(out.read_text())
    assert rep["verdict"]["status"] == "failed"
    (f,) = rep["verdict"]["failures"]
    assert f["code"] == "verdict.photo_undetermined" and f["photos"] == ["1006"]
    assert f["severity"] == "failure"


def test_the_demo_block_is_accepted(tmp_path):
    out = tmp_path / "r.json"
    res = CliRunner().invoke(cli, ["block", str(DEMO), "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["verdict"] == {"status": "accepted", "failures": []}
    assert "RESULT FAILED" not in res.stdout


def test_absurd_sigma0_fails(tmp_path):
    d = _demo_with_exterior(tmp_path)
    toml = (d / "block.toml").read_text().replace("sigma = 0.005", "sigma = 0.0002")
    (d / "block.toml").write_text(toml)
    run = aerotri.adjust_block(aerotri.read_block(d))
    assert run.result.sigma0 > 10
    assert "verdict.sigma0_absurd" in run.verdict.codes
    with pytest.raises(ResultFailedError) as e:
        run.accepted()
    assert e.value.code == run.verdict.codes[0] and e.value.exit_code == 3


def test_not_converged_fails_and_huber_alone_converges():
    b = aerotri.read_block(REPO / "sample_blocks" / "area1")
    run = aerotri.adjust_block(b, max_iter=1, reject_threshold=0, robust="none")
    assert not run.result.converged and run.verdict.codes == ("verdict.not_converged",)
    huber = aerotri.adjust_block(b, reject_threshold=0)     # Huber alone: its own minimum
    assert huber.result.converged and huber.verdict.ok
    assert 50 < huber.result.iterations < 300


def test_mass_rejection_threshold():
    def res(n_rej, n_obs):
        return SimpleNamespace(method="independent-models", converged=True, sigma0=1.0,
                               rejected=(None,) * n_rej, n_observations=n_obs)

    block = SimpleNamespace(cameras={})
    n = 1000
    k = int(MASS_REJECTION_SHARE * n)
    assert judge(block, res(k, n - k), None).ok
    v = judge(block, res(k + 1, n - k - 1), None)
    assert v.codes == ("verdict.mass_rejection",) and not v.ok
    assert Verdict().as_dict() == {"status": "accepted", "failures": []}


def test_strip_control_on_one_line_is_refused(tmp_path):
    """All height control of a strip on one straight 3-D line: the strip could roll about
    it (before: exit 0, check errors of hundreds of metres)."""
    d = tmp_path / "s"
    shutil.copytree(DEMO, d)
    ex = list(csv.DictReader(open(d / "truth" / "exterior.csv")))
    ids = [r["photo"] for r in ex]
    C = np.array([[float(r[k]) for k in "XYZ"] for r in ex])
    o = np.radians([[float(r[k]) for k in ("omega", "phi", "kappa")] for r in ex])
    R = opk_to_matrix(o[:, 0], o[:, 1], o[:, 2])
    s1 = [i for i, p in enumerate(ids) if p.startswith("1")]
    a, z = C[s1[0]].copy(), C[s1[-1]].copy()
    a[2] = z[2] = 95.0
    a[1] -= 60
    z[1] -= 60
    line = [a + t * (z - a) for t in np.linspace(0, 1, 9)]
    rows = list(csv.DictReader(open(d / "image_points.csv")))
    for k, X in enumerate(line):
        for i in range(len(ids)):
            xy = project_mm(R[i], C[i], X, F_MM)
            if np.all(np.abs(xy) < 88):
                rows.append({"photo": ids[i], "point": f"L{k}", "x": repr(float(xy[0])),
                             "y": repr(float(xy[1]))})
    with open(d / "image_points.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["photo", "point", "x", "y"])
        w.writeheader()
        w.writerows(rows)
    g = list(csv.DictReader(open(d / "ground_points.csv")))
    s1_pts = {r["point"] for r in rows if r["photo"].startswith("1")}
    for r in g:
        if r["point"] in s1_pts and r["role"] == "control":
            r["role"] = "check"
    g += [{"point": f"L{k}", "role": "control", "X": repr(float(X[0])),
           "Y": repr(float(X[1])), "Z": repr(float(X[2])), "sigma_x": "0.05",
           "sigma_y": "0.05", "sigma_z": "0.05"} for k, X in enumerate(line)]
    with open(d / "ground_points.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(g[0]))
        w.writeheader()
        w.writerows(g)
    res = CliRunner().invoke(cli, ["strip", str(d), "--strip", "1"])
    assert res.exit_code == 1
    assert "strip 1 failed: height control L0" in res.stderr and "lies on one line" in res.stderr


def test_real_and_sample_strips_pass_the_line_check():
    for a in ("area1", "area5"):
        r = aerotri.orient_strips(aerotri.read_block(REPO / "sample_blocks" / a))
        assert not r.failed
        assert not any("on one line" in str(w) for run in r.runs for w in run.warnings)


# --- the evidence behind the sigma0 advice -------------------------------------------

def test_reduction_is_the_exact_drop_of_the_sum_of_squares():
    """One photo, points fixed: delta = g^T (A^T Q A)^-1 g equals the drop of the residual
    sum of squares when A's columns join the pose columns in a least-squares fit."""
    rng = np.random.default_rng(1)
    J, A, lo = rng.normal(size=(40, 6)), rng.normal(size=(40, 3)), rng.normal(size=40)
    v = lo - J @ np.linalg.lstsq(J, lo, rcond=None)[0]          # residuals of the pose fit
    JA = np.c_[J, A]
    v2 = lo - JA @ np.linalg.lstsq(JA, lo, rcond=None)[0]
    QA = A - J @ np.linalg.lstsq(J, A, rcond=None)[0]
    delta = reduction(QA.T @ QA, A.T @ v, range(3))
    assert delta == pytest.approx(v @ v - v2 @ v2, rel=1e-10)


def _simulated(tmp_path, **kw):
    cfg = replace(preset("demo"), **kw)
    write_simulation(simulate(cfg), tmp_path / "sim")
    return aerotri.read_block(tmp_path / "sim")


@pytest.mark.parametrize("k1", [0.0, 6e-8])
def test_radial_distortion_is_found_only_where_it_is(tmp_path, k1):
    b = _simulated(tmp_path, seed=11, k1_per_mm2=k1, film_affinity=0.0, film_shear=0.0,
                   film_sigma=0.0, blunder_rate=0.0, exterior="true")
    local, _ = localize(b)
    run = aerotri.adjust_block(b, reject_threshold=0, robust="none")
    (t,) = systematic_tests(local, run.result)
    names = [n for n, _ in t.significant]
    if k1:
        assert t.supports_calibration and "k1" in names and t.share > 0.1
        # the test is conservative: the self-calibration it suggests takes up at least
        # its share of the sum of squares
        cal = aerotri.adjust_block(b, reject_threshold=0, robust="none",
                                   calibrate=SelfCalOptions(spec=t.spec())).result
        r0, r1 = run.result, cal
        assert r1.sigma0 ** 2 * r1.redundancy <= (
            r0.sigma0 ** 2 * r0.redundancy * (1 - t.share) * 1.001)
    else:
        assert not t.supports_calibration and not t.supports_photo_affinity


def test_the_sample_areas_film_deformation_is_named_not_a_lens():
    """area1 is simulated with a deformation of each film (docs/simulate.md) and no lens
    distortion worth calibrating: brown:k1,b1 moves its sigma0 from 1.50 to 1.49."""
    run = aerotri.adjust_block(aerotri.read_block(REPO / "sample_blocks" / "area1"))
    codes = diagnostic_codes(run.initial_warnings)
    assert "bundle.sigma0_photo_affinity" in codes
    assert "bundle.sigma0_systematic_hint" not in codes


def test_a_failed_report_says_so_at_its_top(tmp_path):
    d = _demo_with_photo_1006_on_two_points(tmp_path)
    rep = tmp_path / "rep"
    res = CliRunner().invoke(cli, ["block", str(d), "--report", str(rep)])
    assert res.exit_code == 3, res.output
    html = (rep / "report.html").read_text()
    assert html.index("RESULT FAILED") < html.index("<h2>Summary</h2>")
    assert "verdict.photo_undetermined" in html
    assert "<td>verdict</td><td class=\"n\">FAILED (verdict.photo_undetermined)</td>" in html
    assert json.loads((rep / "report.json").read_text())["verdict"]["status"] == "failed"
    assert "RESULT FAILED (verdict.photo_undetermined)" in (rep / "summary.txt").read_text()


@pytest.mark.slow
def test_the_failed_gnss_self_calibration_of_issue_23_exits_3(tmp_path):
    """area5, corners, GNSS with shift and drift, self-calibration k1, b1: sigma0 59.6, not
    converged, 168 rejected, check m_z 92 km, and exit 0 before; now four failures."""
    sim = tmp_path / "c5g"
    args = ["simulate", "--preset", "area5", "--control", "corners", "--gnss",
            "--gnss-sigma-xy", "0.05", "--gnss-sigma-z", "0.08", "--gnss-shift", "0.3",
            "--gnss-drift", "0.005", "--lever-arm", "0", "0", "1.5", str(sim)]
    assert CliRunner().invoke(cli, args).exit_code == 0
    out = tmp_path / "r.json"
    r = CliRunner().invoke(cli, ["block", str(sim), "--gnss", "shift-drift", "--calibrate",
                                 "brown:k1,b1", "--json", str(out)])
    assert r.exit_code == 3, r.output
    codes = [f["code"] for f in json.loads(out.read_text())["verdict"]["failures"]]
    assert "verdict.not_converged" in codes and "verdict.sigma0_absurd" in codes
