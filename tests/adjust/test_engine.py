"""The Schur engine (aerotri/adjust/engine.py) held to gtsam's bundle.

* its Jacobians against central differences through its own retraction (gtsam's Pose3
  Expmap in aerotri's frames), compiled kernel and numpy formulas alike;
* its cost and linear system against gtsam's graph error and linearisation, under every
  robust kernel;
* noise-free recovery of a synthetic block to 1e-8;
* the engine against gtsam on every sample block and the real blocks the bundle applies to
  (default options of ``aerotri block``: adjusted parameters to 1e-6 relative, check-point
  and photo sigmas to 1e-4, the same rejections), with GNSS and self-calibration refused
  with a note (gtsam adjusts, the same result);
* a real BAL problem to the minimum Ceres reaches.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aerotri.adjust import bundle as B
from aerotri.adjust import engine as E
from aerotri.adjust.options import AdjustOptions
from aerotri.diagnostics import codes
from aerotri.io.reader import read_block
from aerotri.pipeline.block import run_block, start_values
from tests.adjust.adjust_synth import make_block

ROOT = Path(__file__).resolve().parents[2]
REALDATA = ROOT.parent / "shared" / "realdata"
SAMPLES = ("demo", "area1", "area2", "area3", "area4", "area5", "area6")
REAL_BLOCKS = ("lps_addis_rmk_strip/block", "whu_strip_method_4photo/block")
BAL = REALDATA / "bal_trafalgar_ladybug" / "problem-21-11315-pre.txt"

PARAM_REL = 1e-6
SIGMA_REL = 1e-4


def _engine_and_state(seed=0, kernel="none", sigma_mm=0.004, n_strips=2, n_photos=4):
    syn = make_block(n_strips=n_strips, n_photos=n_photos, sigma_mm=sigma_mm, seed=seed)
    t = syn.truth
    prob = B._Problem(syn.block, t, tuple(syn.block.photos), [])
    eng = E.SchurEngine(prob.obs_photo, prob.obs_point, prob.xy_mm, prob.photo_f,
                        prob.photo_sigma, len(prob.point_ids))
    eng.set_problem(np.ones(len(prob.rows), bool), prob.control, kernel=kernel)
    rng = np.random.default_rng(seed + 7)
    R = prob.R0 @ E.rotvec_to_matrix(rng.normal(0, 2e-3, (len(prob.R0), 3)))
    C = prob.C0 + rng.normal(0, 0.5, prob.C0.shape)
    X = prob.X0 + rng.normal(0, 0.3, prob.X0.shape)
    return syn, prob, eng, (R, C, X)


def _residuals(eng, R, C, X):
    r, *_ = eng._project(R, C, X)
    return r


@pytest.mark.parametrize("compiled", [True, False])
def test_jacobians_match_central_differences(compiled):
    _, _, eng, (R, C, X) = _engine_and_state()
    if compiled and E._schur is None:
        pytest.skip("the compiled kernel is not built")
    eng.compiled = compiled
    lin = eng.linearise(R, C, X)
    h = 1e-6
    n_ph, n_pt = len(R), len(X)
    for k in range(6):
        d = np.zeros((n_ph, 6))
        d[:, k] = h
        zero = np.zeros((n_pt, 3))
        rp = _residuals(eng, *eng.retract(R, C, X, d, zero))
        rm = _residuals(eng, *eng.retract(R, C, X, -d, zero))
        num = (rp - rm) / (2 * h)
        np.testing.assert_allclose(lin.Jp[:, :, k], num, rtol=1e-5, atol=1e-6 * np.abs(num).max())
    for k in range(3):
        d = np.zeros((n_pt, 3))
        d[:, k] = h
        num = (_residuals(eng, R, C, X + d) - _residuals(eng, R, C, X - d)) / (2 * h)
        np.testing.assert_allclose(lin.Jx[:, :, k], num, rtol=1e-5, atol=1e-6 * np.abs(num).max())


def test_compiled_kernel_and_numpy_formulas_agree():
    if E._schur is None:
        pytest.skip("the compiled kernel is not built")
    for kernel in ("none", "huber", "cauchy"):
        _, _, eng, (R, C, X) = _engine_and_state(kernel=kernel, sigma_mm=0.05)
        eng.compiled = True
        a = eng.linearise(R, C, X)
        Sa, ra, *_ = eng._reduced(a, 1e-3)
        ca = eng.cost(R, C, X)
        eng.compiled = False
        b = eng.linearise(R, C, X)
        Sb, rb, *_ = eng._reduced(b, 1e-3)
        for name in ("r", "Jp", "Jx", "U", "V", "W", "gc", "gx"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-10,
                                       atol=1e-12 * np.abs(getattr(b, name)).max(), err_msg=name)
        np.testing.assert_allclose(a.error0, b.error0, rtol=1e-12)
        np.testing.assert_allclose(ca, eng.cost(R, C, X), rtol=1e-12)
        Sa = eng._dense(Sa.blocks) if isinstance(Sa, E._Blocks) else Sa
        Sb = Sb if isinstance(Sb, np.ndarray) else Sb.toarray()
        # the block Cholesky solves as the dense one
        eng.compiled = True
        x = eng._factor(E._Blocks(np.array(eng._reduced(a, 1e-3)[0].blocks)))(ra)
        np.testing.assert_allclose(Sb @ x, ra, rtol=1e-8, atol=1e-10 * np.abs(ra).max())
        np.testing.assert_allclose(Sa, Sb, rtol=1e-9, atol=1e-12 * np.abs(Sb).max())
        np.testing.assert_allclose(ra, rb, rtol=1e-9, atol=1e-12 * np.abs(rb).max())


@pytest.mark.parametrize("kernel", ["none", "huber", "cauchy"])
def test_cost_and_linear_system_are_gtsams(kernel):
    """The engine's cost is gtsam's graph error and its whitened system gtsam's (the same
    0.5 |b|^2 and the same normal matrix up to the orthogonal map between the tangents)."""
    _, prob, eng, (R, C, X) = _engine_and_state(kernel=kernel, sigma_mm=0.05)
    graph = B._build_graph(prob, np.ones(len(prob.rows), bool), kernel, [], None)
    values = B._values(R, C, X, np.ones(len(X), bool))
    assert eng.cost(R, C, X) == pytest.approx(graph.error(values), rel=1e-10)
    lin_g = graph.linearize(values)
    lin = eng.linearise(R, C, X)
    assert lin.error0 == pytest.approx(lin_g.error(values.zeroVectors()), rel=1e-10)
    # the gradient norm is invariant under the orthogonal change of tangent coordinates
    g = lin_g.gradientAtZero()
    gn = sum(float(np.sum(np.asarray(g.at(k)) ** 2)) for k in values.keys())
    mine = float(np.sum(lin.gc ** 2) + np.sum(lin.gx ** 2))
    assert mine == pytest.approx(gn, rel=1e-8)


def test_noise_free_recovery():
    syn, prob, eng, (R, C, X) = _engine_and_state(sigma_mm=0.0, n_strips=3, n_photos=5)
    run = eng.adjust(R, C, X, max_iter=50)
    t = syn.truth
    Xt = np.array([t.XYZ_m[t.point_index(p)] for p in prob.point_ids])
    Ct = np.array([t.C_m[t.photo_index(p)] for p in prob.photo_ids])
    Rt = np.array([t.R_photo_to_frame[t.photo_index(p)] for p in prob.photo_ids])
    scale = np.abs(Xt).max()
    assert np.abs(run.X - Xt).max() < 1e-8 * scale
    assert np.abs(run.C - Ct).max() < 1e-8 * scale
    assert np.abs(run.R - Rt).max() < 1e-8
    assert run.final_error < 1e-12 * run.initial_error


def _compare(a, b):
    """Engine ``b`` against gtsam ``a``: the same points and photos, parameters to
    PARAM_REL relative (coordinates against the block's extent), sigmas to SIGMA_REL."""
    na, nb = a.network, b.network
    assert na.point_ids == nb.point_ids and na.photo_ids == nb.photo_ids
    ext = max(np.ptp(na.XYZ_m, axis=0).max(), 1.0)
    assert np.abs(na.XYZ_m - nb.XYZ_m).max() < PARAM_REL * ext
    assert np.abs(na.C_m - nb.C_m).max() < PARAM_REL * ext
    assert np.abs(na.R_photo_to_frame - nb.R_photo_to_frame).max() < PARAM_REL
    assert a.sigma0 == pytest.approx(b.sigma0, rel=PARAM_REL)
    assert [(r.photo, r.point) for r in a.rejected] == [(r.photo, r.point) for r in b.rejected]
    assert a.predicted_ids == b.predicted_ids
    if a.predicted_sigma_m.size:
        np.testing.assert_allclose(b.predicted_sigma_m, a.predicted_sigma_m, rtol=SIGMA_REL)
    fin = np.isfinite(a.photo_sigma)
    assert np.array_equal(fin, np.isfinite(b.photo_sigma))
    np.testing.assert_allclose(b.photo_sigma[fin], a.photo_sigma[fin], rtol=SIGMA_REL)
    np.testing.assert_allclose(b.w, a.w, rtol=1e-4, atol=1e-4)
    assert codes(a.warnings) == codes(b.warnings)


def _both(block, **kw):
    net = start_values(block).network
    return [run_block(block, AdjustOptions(engine=e, **kw), initial=net).result
            for e in ("gtsam", "schur")]


@pytest.mark.parametrize("name", SAMPLES)
def test_sample_blocks_match_gtsam(name):
    blk = read_block(ROOT / "sample_blocks" / name)
    a, b = _both(blk)
    assert a.method == "bundle"
    _compare(a, b)


@pytest.mark.parametrize("rel", REAL_BLOCKS)
def test_real_blocks_match_gtsam(rel):
    path = REALDATA / rel
    if not path.is_dir():
        pytest.skip(f"{path} is absent")
    a, b = _both(read_block(path))
    _compare(a, b)


def test_all_covariances_and_centre_priors_match_gtsam():
    syn = make_block(n_strips=3, n_photos=6, sigma_mm=0.005, seed=4)
    net = syn.truth
    kw = dict(covariance="all")
    res = [B.adjust_bundle(syn.block, net, AdjustOptions(engine=e, **kw)) for e in
           ("gtsam", "schur")]
    _compare(*res)
    assert np.isfinite(res[1].photo_sigma).all()


def test_gnss_and_self_calibration_fall_back_to_gtsam_with_a_note():
    from aerotri.simulation import SimulationConfig, simulate

    sim = simulate(SimulationConfig(gnss=True, control="corners-chains", n_strips=3,
                                    photos_per_strip=6, n_check=6, seed=3))
    net = start_values(sim.block).network
    g = run_block(sim.block, AdjustOptions(engine="gtsam", gnss="shift"), initial=net).result
    s = run_block(sim.block, AdjustOptions(engine="schur", gnss="shift"), initial=net).result
    assert "adjust.engine_fallback" in codes(s.warnings)
    assert "adjust.engine_fallback" not in codes(g.warnings)
    np.testing.assert_array_equal(s.network.XYZ_m, g.network.XYZ_m)
    auto = run_block(sim.block, AdjustOptions(gnss="shift"), initial=net).result
    assert "adjust.engine_fallback" not in codes(auto.warnings)      # auto chose gtsam
    np.testing.assert_array_equal(auto.network.XYZ_m, g.network.XYZ_m)


def test_self_calibration_falls_back_to_gtsam():
    from aerotri.adjust.selfcal import Select, SelfCalOptions

    syn = make_block(n_strips=3, n_photos=5, sigma_mm=0.003, seed=2)
    # FLAG keeps the parameter (DROP would drop an insignificant k1, and the final
    # adjustment, with nothing to calibrate, is the Schur engine's)
    cal = SelfCalOptions("brown:k1", select=Select.FLAG)
    g, s = (run_block(syn.block, AdjustOptions(engine=e, calibrate=cal), initial=syn.truth)
            .result for e in ("gtsam", "schur"))
    assert "adjust.engine_fallback" in codes(s.warnings)
    np.testing.assert_array_equal(s.network.XYZ_m, g.network.XYZ_m)


def test_auto_hands_a_system_too_large_for_the_block_cholesky_to_gtsam(monkeypatch):
    # at 20,000 photos the factor needs 72 million block updates (> UPDATE_MAX): SuperLU
    # took 384 s where gtsam took 210 s; auto gives such blocks to gtsam, with a note
    blk = read_block(ROOT / "sample_blocks" / "demo")
    net = start_values(blk).network
    g = run_block(blk, AdjustOptions(engine="gtsam"), initial=net).result
    fast = run_block(blk, AdjustOptions(), initial=net).result
    assert "adjust.engine_auto_gtsam" not in codes(fast.warnings)
    monkeypatch.setattr(E, "UPDATE_MAX", 10)
    big = run_block(blk, AdjustOptions(), initial=net).result
    assert "adjust.engine_auto_gtsam" in codes(big.warnings)
    np.testing.assert_array_equal(big.network.XYZ_m, g.network.XYZ_m)   # gtsam's, bit for bit
    asked = run_block(blk, AdjustOptions(engine="schur"), initial=net).result
    assert "adjust.engine_auto_gtsam" not in codes(asked.warnings)        # SuperLU, as asked
    _compare(g, asked)


def test_engine_option_is_validated_and_recorded():
    assert AdjustOptions().engine == "auto"
    assert AdjustOptions(engine="schur").as_dict()["engine"] == "schur"
    with pytest.raises(ValueError, match="engine"):
        AdjustOptions(engine="ceres")


def test_cli_engine_option(tmp_path):
    from click.testing import CliRunner

    from aerotri.cli.main import cli as main

    out = tmp_path / "r.json"
    res = CliRunner().invoke(main, ["block", str(ROOT / "sample_blocks" / "demo"), "--engine",
                                    "gtsam", "--json", str(out)])
    assert res.exit_code == 0, res.output
    import re

    assert re.search(r'"engine":\s*"gtsam"', out.read_text())
    res = CliRunner().invoke(main, ["block", str(ROOT / "sample_blocks" / "demo"), "--engine",
                                    "ceres"])
    assert res.exit_code == 2


@pytest.mark.skipif(not BAL.exists(), reason="real BAL data not present")
def test_bal_trafalgar_reaches_ceres_minimum():
    """f, k1, k2 fixed: the README's Ceres minimum 151 703.65 (px^2, 1 px sigma)."""
    from aerotri.exchange.bal import import_bal
    from aerotri.geometry.rotations import opk_to_matrix

    imp = import_bal(BAL, pixel_size_um=10.0, sigma_mm=0.01)
    blk, img = imp.block, imp.block.image
    ex = blk.exterior
    ids = tuple(blk.photos)
    opk = np.array([ex.opk_rad[ex.get(p)] for p in ids])
    R = opk_to_matrix(opk[:, 0], opk[:, 1], opk[:, 2])
    C = np.array([ex.XYZ_m[ex.get(p)] for p in ids])
    pmap = {p: i for i, p in enumerate(ids)}
    op = np.array([pmap[p] for p in img.photo_ids])[img.photo_idx]
    qmap = {p: j for j, p in enumerate(imp.point_ids)}
    oq = np.array([qmap[p] for p in img.point_ids])[img.point_idx]
    f = np.array([blk.camera_of(p).f_mm for p in ids])
    eng = E.SchurEngine(op, oq, blk.image_xy_reduced(np.arange(len(op))), f,
                        np.full(len(f), 0.01), len(imp.point_ids))
    eng.set_problem(np.ones(len(op), bool), [])
    run = eng.adjust(R, C, np.asarray(imp.XYZ_m, float), max_iter=100,
                     rel_tol=B.REL_ERROR_TOL)
    assert run.initial_error == pytest.approx(4413239.46, rel=1e-8)
    assert run.final_error == pytest.approx(151703.65, rel=1e-7)
