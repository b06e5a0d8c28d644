"""The self-calibrating bundle (aerotri.adjust.selfcal): Jacobians against finite
differences, noise-free recovery, recovery of the simulator's named systematic errors within
their sigmas, check-point accuracy of a block with undeclared errors, the outputs."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from aerotri.adjust.apfactor import (
    Layout,
    brown_gradient,
    corrected,
    pose_jacobians,
    residual_uv,
)
from aerotri.adjust.bundle import adjust_bundle
from aerotri.adjust.calibration import APFamily, APModel, jacobian
from aerotri.adjust.selfcal import SelfCalOptions, adjust_selfcal
from aerotri.cli.main import cli
from aerotri.errors import DegenerateGeometryError
from aerotri.network import Network
from aerotri.pipeline.block import run_block
from aerotri.simulation import SimulationConfig, preset, simulate

BROWN = APModel(APFamily.BROWN, ("dc", "dx0", "dy0", "k1", "k2", "k3", "p1", "p2", "b1", "b2"),
                f_mm=100.0, r0_mm=90.0)
BROWN_P = np.array([0.05, 0.02, -0.03, 3e-4, -1e-4, 5e-5, 2e-5, -3e-5, 2e-4, -1e-4])
EBNER = APModel(APFamily.EBNER, tuple(f"e{i}" for i in range(1, 13)), b_mm=72.0)
BAL = APModel(APFamily.BROWN, ("dc", "k1", "k2", "k3"), f_mm=100.0, r0_mm=100.0,
              at_projection=True)
BAL_P = np.array([0.7, -0.12, 0.05, -0.02])


def _fd(fun, x, h):
    x = np.asarray(x, float)
    cols = []
    for i in range(len(x)):
        d = np.zeros_like(x)
        d[i] = h if np.ndim(h) == 0 else h[i]
        cols.append((fun(x + d) - fun(x - d)) / (2 * d[i]))
    return np.stack(cols, -1)


@pytest.mark.parametrize("model, params", [(BROWN, BROWN_P),
                                            (EBNER, np.linspace(-0.01, 0.012, 12)),
                                            (BAL, BAL_P)])
def test_residual_jacobians_match_finite_differences(model, params):
    rng = np.random.default_rng(1)
    lay = Layout.of(model, model.f_mm)
    q = np.column_stack([rng.uniform(-300, 300, (5, 2)), rng.uniform(700, 900, 5)])
    xy = rng.uniform(-85, 85, (5, 2))
    e, dq, dp = residual_uv(q, xy, params, lay)
    for n in range(5):
        qn, xyn = q[n:n + 1], xy[n:n + 1]
        num_q = _fd(lambda v, xyn=xyn: residual_uv(v[None], xyn, params, lay)[0][0], q[n],
                    1e-3)
        num_p = _fd(lambda a, qn=qn, xyn=xyn: residual_uv(qn, xyn, a, lay)[0][0], params,
                    1e-6 * np.maximum(1.0, np.abs(params)))
        np.testing.assert_allclose(dq[n], num_q, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(dp[n], num_p, rtol=1e-6, atol=1e-8)


def test_bal_form_is_snavelys_camera():
    """``--calibrate bal``: the projection distorted in normalised coordinates, minus the
    measurement as it is (Ceres' BAL residual, written out here in aerotri's frame: the
    camera looks down -z with y up, gtsam's camera frame is diag(1, -1, -1) of it)."""
    rng = np.random.default_rng(2)
    lay = Layout.of(BAL, BAL.f_mm)
    P = np.column_stack([rng.uniform(-300, 300, (6, 2)), -rng.uniform(700, 900, 6)])
    xy = rng.uniform(-30, 30, (6, 2))
    p = -P[:, :2] / P[:, 2:3]                                # BAL's p = -P / P_z
    r2 = (p ** 2).sum(1, keepdims=True)
    dc, k1, k2, k3 = BAL_P
    proj = (BAL.f_mm + dc) * (1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3) * p
    q = P * np.array([1.0, -1.0, -1.0])                      # gtsam's camera frame
    e, _, _ = residual_uv(q, xy, BAL_P, lay)
    np.testing.assert_allclose(np.column_stack([e[:, 0], -e[:, 1]]), proj - xy,
                               rtol=0, atol=1e-12)


def test_brown_gradient_matches_finite_differences():
    d_model = replace(BROWN, names=BROWN.names[3:])
    pd = BROWN_P[3:]
    xy = np.array([[60.0, -40.0], [-10.0, 85.0], [0.0, 0.0]])
    G = brown_gradient(pd, xy, d_model)
    for n in range(len(xy)):
        num = _fd(lambda v: (jacobian(None, v[None], d_model)[0] @ pd), xy[n], 1e-4)
        np.testing.assert_allclose(G[n], num, rtol=1e-7, atol=1e-11)


def test_corrected_is_the_first_order_inverse_of_corrections():
    # the correction form w - D(w) undoes the displacement of calibration.corrections to
    # first order (second order: D's gradient times D, below 1e-3 um here)
    lay = Layout.of(replace(BROWN, names=("k1", "p1", "b1")), 100.0)
    a = np.array([2e-5, 1e-6, 1e-5])
    ideal = np.array([[80.0, 60.0], [-30.0, 10.0]])
    measured = ideal + jacobian(None, ideal, lay.d_model) @ a
    back, _ = corrected(measured, a, lay)
    np.testing.assert_allclose(back, ideal, atol=1e-6)


def test_pose_jacobians_equal_gtsam():
    import gtsam

    rng = np.random.default_rng(2)
    for _ in range(3):
        pose = gtsam.Pose3(gtsam.Rot3.RzRyRx(*rng.normal(0, 0.5, 3)), rng.normal(0, 10, 3))
        X = rng.normal(0, 10, 3)
        H1, H2 = np.zeros((3, 6), order="F"), np.zeros((3, 3), order="F")
        q = pose.transformTo(X, H1, H2)
        a, b = pose_jacobians(pose.rotation().matrix()[None], q[None])
        np.testing.assert_allclose(a[0], H1, atol=1e-12)
        np.testing.assert_allclose(b[0], H2, atol=1e-12)


def _sim(**kw):
    base = dict(n_strips=3, photos_per_strip=8, seed=5, relief_m=80.0, control="block",
                n_check=20, sigma_mm=0.005)
    base.update(kw)
    return simulate(SimulationConfig(**base))


def _truth_network(sim):
    t = sim.truth
    ids = set(sim.block.image.point_ids)
    pts = [p for p in t.point_ids if p in ids]
    return Network(t.photo_ids, t.R_photo_to_ground, t.C_m, pts, t.point_xyz(pts))


def test_noise_free_recovery():
    sim = _sim(sigma_mm=0.0)
    names = ("dc", "dx0", "dy0", "k1", "k2", "p1", "p2", "b1", "b2")
    model = APModel(APFamily.BROWN, names, f_mm=100.0, r0_mm=90.0)
    lay = Layout.of(model, 100.0)
    true = np.array([0.03, 0.015, -0.02, 2e-4, -5e-5, 1e-5, -2e-5, 2e-4, 1e-4])
    # measurements in the bundle's correction form: w - D(w) = (f + dc) / f x_exact
    target = sim.xy_exact_mm * (100.0 + true[0]) / 100.0
    xm = target.copy()
    for _ in range(60):
        xc, _ = corrected(xm, true, lay)
        xm = xm + (target - xc)
    assert np.abs(corrected(xm, true, lay)[0] - target).max() < 1e-12
    block = replace(sim.block, image=replace(sim.block.image, xy_mm=xm))
    res = adjust_selfcal(block, _truth_network(sim),
                         calibrate=SelfCalOptions("brown:" + ",".join(names), prior_mm=1e4,
                                        select="flag"), reject_threshold=None, robust="none")
    (cc,) = res.calibration
    scale = np.array([1, 1, 1, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3])
    assert np.abs((cc.value - true) * 1e-3 / scale).max() < 1e-8 * 1e3
    assert np.abs(cc.value - true).max() < 1e-8
    assert res.sigma0 < 1e-5


def test_simulated_distortion_and_affinity_recovered_within_sigmas():
    k1, aff, shear = 1.5e-8, 3e-4, 1.5e-4
    sim = _sim(k1_per_mm2=k1, film_affinity=aff, film_shear=shear)
    res = adjust_selfcal(sim.block, _truth_network(sim),
                         calibrate=SelfCalOptions("brown:k1,b1,b2", select="flag"),
                         reject_threshold=None, robust="none")
    (cc,) = res.calibration
    r0 = cc.model.r0_mm
    expected = {"k1": k1 * r0 ** 2, "b1": aff, "b2": shear}
    for name, want in expected.items():
        v, s = cc.get(name)
        assert abs(v - want) < 3 * s, (name, v, want, s)
        assert s < 0.5 * abs(want)            # and the sigmas say they are determined
    assert 0.85 < res.sigma0 < 1.15
    assert cc.correlation.shape == (3, 3) and np.all(np.abs(np.diag(cc.correlation) - 1)
                                                      < 1e-9)


def test_undeclared_errors_calibrated_block_as_accurate_as_error_free():
    kw = dict(seed=11, n_strips=4, photos_per_strip=8, sigma_mm=0.006, n_check=30)
    clean = _sim(**kw)
    dirty = _sim(k1_per_mm2=2e-8, film_affinity=4e-4, film_shear=2e-4, **kw)
    init = _truth_network(clean)
    ref = run_block(clean.block, initial=init, reject_threshold=None)
    plain = run_block(dirty.block, initial=init, reject_threshold=None)
    cal = run_block(dirty.block, initial=init, reject_threshold=None,
                    calibrate=SelfCalOptions("brown"))
    rms = {k: float(np.sqrt(np.mean(np.square([r.accuracy.m_x, r.accuracy.m_y,
                                                r.accuracy.m_z]))))
           for k, r in (("ref", ref), ("plain", plain), ("cal", cal))}
    assert rms["plain"] > 1.5 * rms["ref"]         # the errors matter without calibration
    assert rms["cal"] < 1.25 * rms["ref"], rms
    assert 0.85 < cal.result.sigma0 < 1.15
    assert plain.result.sigma0 > 1.3
    (cc,) = cal.result.calibration
    assert {"k1", "b1", "b2"} <= set(cc.model.names)
    assert {d["name"] for d in cc.dropped} >= {"dc"}   # dc goes with the flying height


def test_calibrate_none_is_the_plain_bundle():
    sim = _sim()
    init = _truth_network(sim)
    a = adjust_bundle(sim.block, init, robust="none", reject_threshold=None)
    b = run_block(sim.block, initial=init, reject_threshold=None, robust="none",
                  calibrate=SelfCalOptions("none")).result
    assert b.calibration == () and a.sigma0 == pytest.approx(b.sigma0, rel=1e-12)


def _nominal(block):
    """``block`` with its cameras marked uncalibrated (as aerotri measure writes them)."""
    return replace(block, cameras={c: replace(cam, calibrated=False)
                                   for c, cam in block.cameras.items()})


def test_auto_calibrates_the_uncalibrated_cameras_and_leaves_calibrated_ones():
    from aerotri.adjust.selfcal import AUTO_SPEC

    # a lens with radial and decentring distortion the block does not declare
    sim = _sim(systematic="brown:p1=2e-4,p2=-1.5e-4", k1_per_mm2=3e-8, film_affinity=0.0)
    init = _truth_network(sim)
    kw = dict(initial=init, reject_threshold=None, robust="none")
    plain = run_block(sim.block, **kw)                           # calibrated: default = none
    none = run_block(sim.block, calibrate=None, **kw)
    assert plain.result.calibration == () and plain.options.calibrate is None
    assert plain.result.sigma0 == none.result.sigma0
    assert "selfcal.auto" not in [w.code for w in plain.initial_warnings]
    auto = run_block(_nominal(sim.block), **kw)
    explicit = run_block(sim.block, calibrate=SelfCalOptions(AUTO_SPEC), **kw)
    (cc,) = auto.result.calibration
    assert auto.options.calibrate.spec == AUTO_SPEC
    assert auto.result.sigma0 == pytest.approx(explicit.result.sigma0, rel=1e-9)
    assert plain.result.sigma0 > 1.3 and 0.85 < auto.result.sigma0 < 1.15
    for name, want in (("k1", 3e-8 * cc.model.r0_mm ** 2), ("p1", 2e-4), ("p2", -1.5e-4)):
        v, sd = cc.get(name)
        assert abs(v - want) < 3 * sd and sd < 0.3 * abs(want), (name, v, sd)
    (n,) = [w for w in auto.initial_warnings if w.code == "selfcal.auto"]
    assert n.severity == "note" and AUTO_SPEC in n.message and "camera" in n.message


def test_auto_resolves_per_camera_and_never_for_independent_models():
    from types import SimpleNamespace

    from aerotri.adjust.selfcal import AUTO_CALIBRATE, AUTO_SPEC, resolve_calibration
    from aerotri.block import Camera

    blk = SimpleNamespace(cameras={"drone": Camera("drone", 3.6, calibrated=False),
                                   "rc30": Camera("rc30", 153.0)})
    cal, (n,) = resolve_calibration(blk, AUTO_CALIBRATE)
    assert cal.spec == AUTO_SPEC and cal.cameras == ("drone",) and n.code == "selfcal.auto"
    assert resolve_calibration(blk, SelfCalOptions("brown:k1")) == (
        SelfCalOptions("brown:k1"), ())                      # an explicit choice is kept
    assert resolve_calibration(blk, None) == (None, ())
    off, (m,) = resolve_calibration(blk, AUTO_CALIBRATE, "independent-models")
    assert off is None and m.code == "selfcal.auto_not_possible" and "drone" in m.message
    calibrated = SimpleNamespace(cameras={"rc30": Camera("rc30", 153.0)})
    assert resolve_calibration(calibrated, AUTO_CALIBRATE) == (None, ())


def test_cli_block_calibrate_outputs(tmp_path):
    sim = _sim()
    from aerotri.io.truth import write_simulation

    write_simulation(sim, tmp_path / "blk", command="test")
    out = tmp_path / "r.json"
    res = CliRunner().invoke(cli, ["-q", "block", str(tmp_path / "blk"), "--calibrate",
                                   "brown:k1,b1", "--ap-select", "flag", "--json", str(out),
                                   "--report", str(tmp_path / "rep")],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "self-calibration, camera" in res.output and "max corr EO" in res.output
    rep = json.loads(out.read_text())
    (cam,) = rep["calibration"]
    assert [p["name"] for p in cam["parameters"]] == ["k1", "b1"]
    assert {"value", "sigma", "t", "unit", "max_corr_eo", "flag"} <= set(cam["parameters"][0])
    assert rep["provenance"]["options"]["calibrate"]["spec"] == "brown:k1,b1"
    assert "self-calibration" in (tmp_path / "rep" / "summary.txt").read_text()
    assert "Self-calibration, camera" in (tmp_path / "rep" / "report.html").read_text()
    bad = CliRunner().invoke(cli, ["block", str(tmp_path / "blk"), "--calibrate", "brown:k9"])
    assert bad.exit_code == 2 and "valid:" in bad.output


@pytest.mark.parametrize("systematic, spec, other", [
    ("brown:p1=6e-5,p2=-5e-5", "brown:k1,p1,p2,b1",
     {"k1_per_mm2": 1.5e-8, "film_affinity": 3e-4}),
    # Ebner's set has no cubic radial term: the other errors are left out
    ("ebner:e3=0.004,e6=-0.005,e9=0.006", "ebner:e2,e3,e6,e9", {}),
])
def test_named_lens_errors_of_the_simulator_recovered(systematic, spec, other):
    from aerotri.adjust.calibration import parse_ap_values

    sim = _sim(systematic=systematic, **other)
    res = adjust_selfcal(sim.block, _truth_network(sim), calibrate=SelfCalOptions(spec,
                                                                                  select="flag"),
                         reject_threshold=None, robust="none")
    (cc,) = res.calibration
    _, names, values = parse_ap_values(systematic)
    expected = dict(zip(names, values))
    if other:
        expected.update(k1=1.5e-8 * cc.model.r0_mm ** 2, b1=3e-4)
    for name in cc.model.names:
        v, s = cc.get(name)
        want = expected.get(name, 0.0)
        assert abs(v - want) < 3 * s, (name, v, want, s)
        if want:
            assert s < 0.5 * abs(want), (name, s)
    assert 0.85 < res.sigma0 < 1.15


def test_simulator_systematic_spec_is_checked():
    from aerotri.simulation import SimulationError

    with pytest.raises(SimulationError, match="valid: dc"):
        SimulationConfig(systematic="brown:p9=1")
    with pytest.raises(SimulationError, match="name=value"):
        SimulationConfig(systematic="brown:p1")


def test_per_strip_parameters():
    # strip 2's film has an affinity the others lack: per strip it shows there only
    sim = _sim(film_affinity=0.0)
    b = sim.block
    s2 = set(b.strip("2").photos)
    rows = np.array([b.image.photo_ids[i] in s2 for i in b.image.photo_idx])
    xy = b.image.xy_mm.copy()
    xy[rows, 0] *= 1.0 + 4e-4
    block = replace(b, image=replace(b.image, xy_mm=xy))
    res = adjust_selfcal(block, _truth_network(sim),
                         calibrate=SelfCalOptions("brown:b1", select="flag", per="strip"),
                         reject_threshold=None, robust="none")
    got = {cc.camera: cc.get("b1") for cc in res.calibration}
    assert set(got) == {f"camera strip {s.id}" for s in b.strips}
    for g, (v, s) in got.items():
        want = 4e-4 if g.endswith("strip 2") else 0.0
        assert abs(v - want) < 3 * s, (g, v, s)
    assert got["camera strip 2"][0] > 5 * got["camera strip 2"][1]


def test_table4_self_calibration_column(tmp_path):
    from aerotri.io.truth import write_simulation
    from aerotri.simulation import preset

    sim = simulate(preset("demo", k1_per_mm2=1.5e-8, film_affinity=3e-4))
    write_simulation(sim, tmp_path / "demo", command="test")
    res = CliRunner().invoke(cli, ["report", "table4", str(tmp_path / "demo"), "--calibrate",
                                   "brown:k1,b1", "--json", str(tmp_path / "t4.json")],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "block, self-calibrated" in res.output and "sigma0" in res.output
    (row,) = json.loads((tmp_path / "t4.json").read_text())["rows"]
    cell = row["cells"]["block, self-calibrated"]
    assert cell["m_z_m"] < row["cells"]["block"]["m_z_m"]
    assert set(row["sigma0"]) >= {"block", "block, self-calibrated"}


def test_selection_conditions_on_the_dropped_parameters():
    from aerotri.adjust.selfcal import CameraCalibration, to_drop

    # k1 and k2 correlated -0.95, each t < 3 alone; fixing k2 at 0 leaves k1 with sigma
    # 0.5 sqrt(1 - 0.95^2) = 0.156 and t 6.4: k2 goes, k1 stays
    model = APModel(APFamily.BROWN, ("k1", "k2"), f_mm=100.0, r0_mm=90.0)
    S = 0.25 * np.array([[1.0, -0.95], [-0.95, 1.0]])
    x = np.array([1.0, 0.0])
    cc = CameraCalibration("c", model, x, np.sqrt(np.diag(S)), x / np.sqrt(np.diag(S)),
                           np.array([[1.0, -0.95], [-0.95, 1.0]]), np.zeros(2), ("", ""),
                           np.ones(2), 100.0, joint_cov=S)
    (d,) = to_drop(cc, SelfCalOptions("brown:k1,k2"))
    assert d["name"] == "k2" and d["reason"] == "correlated with another parameter"
    assert d["correlated_with"] == "k1" and d["correlation"] == pytest.approx(0.95)
    # an insignificant k2 uncorrelated with a significant k1: dropped as insignificant,
    # with its unconditioned figures
    S2 = np.diag([0.01, 0.25])
    cc2 = replace(cc, joint_cov=S2, value=np.array([1.0, 0.3]))
    (d2,) = to_drop(cc2, SelfCalOptions("brown:k1,k2"))
    assert d2["name"] == "k2" and d2["reason"] == "insignificant"
    assert d2["t"] == pytest.approx(0.6) and d2["sigma"] == pytest.approx(0.5)


def test_indeterminate_calibration_is_a_clear_error_not_a_traceback():
    # 4 corner points, GNSS shift-drift and the full Brown set: the marginals are singular
    cfg = replace(preset("area5"), control="corners", gnss=True, gnss_drift_m_per_s=0.005)
    with pytest.raises(DegenerateGeometryError, match="singular normal equations.*fewer"):
        run_block(simulate(cfg).block, gnss="shift-drift", calibrate=SelfCalOptions("brown"))


def test_schur_marginals_equal_gtsams(monkeypatch):
    """Where gtsam cannot factor the system (forced here), the parameters' sigmas,
    correlations and correlations with the exterior orientation come from the reduced
    camera system (selfcal.SchurMarginals): on a regular block they are gtsam's."""
    import gtsam

    sim = _sim(k1_per_mm2=1.5e-8, film_affinity=3e-4)
    kw = dict(calibrate=SelfCalOptions("brown:dc,k1,b1", select="flag"),
              reject_threshold=None, robust="none", covariance="none")
    (ref,) = adjust_selfcal(sim.block, _truth_network(sim), **kw).calibration

    def refuse(graph, values):
        raise RuntimeError("IndeterminateSystemException (simulated)")

    monkeypatch.setattr(gtsam, "Marginals", refuse)
    res = adjust_selfcal(sim.block, _truth_network(sim), **kw)
    (cc,) = res.calibration
    assert not [w for w in res.warnings if w.code.startswith("selfcal.")
                and "left_out" in w.code]                  # nothing undetermined here
    np.testing.assert_allclose(cc.sigma, ref.sigma, rtol=1e-6)
    np.testing.assert_allclose(cc.correlation, ref.correlation, rtol=0, atol=1e-6)
    np.testing.assert_allclose(cc.corr_eo, ref.corr_eo, rtol=0, atol=1e-6)
    assert cc.corr_eo_with == ref.corr_eo_with
