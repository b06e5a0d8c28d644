"""Independent-model adjustment: the custom factor's Jacobians, noise-free recovery,
agreement with the bundle within the predicted precision."""

from pathlib import Path

import gtsam
import numpy as np
import pytest
from adjust_synth import (
    make_block,
    normalised_differences,
    perturb,
    truth_models,
    without_control,
)

from aerotri.adjust import adjust_bundle, adjust_independent_models
from aerotri.adjust.independent import similarity_factor, similarity_point_error
from aerotri.diagnostics import with_code
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.io.reader import read_block
from aerotri.model import intersection_covariance
from aerotri.pipeline.block import run_block


def _central_differences(S, X, m, h=1e-6):
    """Numerical Jacobians through gtsam's own retractions (Similarity3 and Point3)."""
    JS = np.zeros((3, 7))
    for k in range(7):
        d = np.zeros(7)
        d[k] = h
        JS[:, k] = (S.retract(d).transformFrom(X) - S.retract(-d).transformFrom(X)) / (2 * h)
    JX = np.zeros((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = 1e-2   # the error is linear in X: a large step has no truncation error
        JX[:, k] = (S.transformFrom(X + d) - S.transformFrom(X - d)) / (2 * d[k])
    return JS, JX


@pytest.mark.parametrize("seed", range(6))
def test_analytic_jacobians_equal_numerical(seed):
    rng = np.random.default_rng(seed)
    R = opk_to_matrix(*rng.uniform(-np.pi, np.pi, 3))
    t = rng.normal(0, 100, 3)
    s = float(rng.uniform(1e-3, 2.0))
    X = rng.normal(0, 500, 3)
    m = rng.normal(0, 1, 3)
    S = gtsam.Similarity3(gtsam.Rot3(R), t, s)
    e, JS, JX = similarity_point_error(R, t, s, X, m)
    np.testing.assert_allclose(e, S.transformFrom(X) - m, atol=1e-9)
    nJS, nJX = _central_differences(S, X, m)
    np.testing.assert_allclose(JS, nJS, rtol=1e-6, atol=1e-6 * np.abs(nJS).max())
    np.testing.assert_allclose(JX, nJX, rtol=1e-9, atol=1e-10)


def test_custom_factor_linearises_to_the_analytic_jacobians():
    R = opk_to_matrix(0.1, 0.2, 0.3)
    t, s = np.array([1.0, -2.0, 3.0]), 0.01
    X, m = np.array([100.0, 200.0, 10.0]), np.array([0.5, 1.0, -0.2])
    f = similarity_factor(1, 2, m, gtsam.noiseModel.Unit.Create(3))
    v = gtsam.Values()
    v.insert(1, gtsam.Similarity3(gtsam.Rot3(R), t, s))
    v.insertPoint3(2, X)
    A, b = f.linearize(v).jacobian()
    e, JS, JX = similarity_point_error(R, t, s, X, m)
    np.testing.assert_allclose(A, np.hstack([JS, JX]), atol=1e-12)
    np.testing.assert_allclose(b, -e, atol=1e-12)


def test_intersection_covariance_normal_case():
    # vertical photos, base b along x: sigma_X = sigma_Y ~ (H/f) sigma / sqrt(2) at the
    # nadir of the midpoint, sigma_Z = sqrt(2) (H/f)(H/b) sigma  (normal-case formulas)
    f, sigma, H, b = 100.0, 0.005, 1.0, 0.6
    X = np.array([[b / 2, 0.0, -H]])
    cov = intersection_covariance(np.eye(3), np.eye(3), np.zeros(3), np.array([b, 0, 0]), X,
                                  f, sigma)
    sz = np.sqrt(cov[0, 2, 2])
    sy = np.sqrt(cov[0, 1, 1])
    assert sy == pytest.approx(H / f * sigma / np.sqrt(2), rel=1e-9)
    assert sz == pytest.approx(np.sqrt(2) * H / f * H / b * sigma, rel=0.01)


def test_noise_free_block_recovered_to_1mm():
    syn = make_block(n_strips=3, n_photos=5, west_east=True)
    res = adjust_independent_models(syn.block, truth_models(syn), perturb(syn.truth),
                                    covariance="none", reject_threshold=None)
    net = res.network
    X = np.array([syn.truth.XYZ_m[syn.truth.point_index(p)] for p in net.point_ids])
    assert np.abs(net.XYZ_m - X).max() < 1e-3
    C = np.array([syn.truth.C_m[syn.truth.photo_index(p)] for p in net.photo_ids])
    R = np.array([syn.truth.R_photo_to_frame[syn.truth.photo_index(p)] for p in net.photo_ids])
    assert np.abs(net.C_m - C).max() < 1e-3
    assert np.abs(net.R_photo_to_frame - R).max() < 1e-8
    assert res.sigma0 < 1e-6


def test_bundle_and_independent_models_agree_within_predicted_precision():
    syn = make_block(n_strips=3, n_photos=5, sigma_mm=0.005, seed=4, sigma_ctrl_m=0.001)
    init = perturb(syn.truth)
    rb = adjust_bundle(syn.block, init, covariance="all", robust="none", reject_threshold=None)
    ri = adjust_independent_models(syn.block, truth_models(syn, noisy=True), init,
                                   covariance="all", reject_threshold=None)
    common, z = normalised_differences(rb, ri)
    assert len(common) > 100
    # normalised differences: RMS about 1 or less (the two share the image noise, so
    # their difference is smaller than either error)
    assert np.sqrt(np.mean(z ** 2)) < 1.0
    assert np.abs(z).max() < 4.5
    assert 0.7 < ri.sigma0 < 1.3 and 0.7 < rb.sigma0 < 1.3


def test_model_blunder_rejected():
    syn = make_block(n_strips=2, n_photos=5, sigma_mm=0.005, seed=5, sigma_ctrl_m=0.001)
    models = truth_models(syn, noisy=True)
    mc = models[1]
    # a point that is in three models
    count = {}
    for m in models:
        for p in m.point_ids:
            count[p] = count.get(p, 0) + 1
    k = next(i for i, p in enumerate(mc.point_ids) if count[p] >= 3)
    XYZ = mc.XYZ.copy()
    XYZ[k, 1] += 40 * np.sqrt(mc.cov[k, 1, 1])
    from dataclasses import replace
    models[1] = replace(mc, XYZ=XYZ)
    res = adjust_independent_models(syn.block, models, perturb(syn.truth), reject_threshold=4.0,
                                    covariance="none")
    assert [(r.photo, r.point) for r in res.rejected] == [(mc.name, mc.point_ids[k])]


def test_no_control_named():
    syn = make_block(n_strips=2, n_photos=4)
    from aerotri.block import Block, GroundPoints
    b = syn.block
    g = GroundPoints((), (), np.zeros((0, 3)), np.zeros((0, 3)))
    b2 = Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, g)
    with pytest.raises(DegenerateGeometryError, match="strip 1, 2: not enough control"):
        adjust_independent_models(b2, truth_models(syn), syn.truth, reject_threshold=None)


def test_projection_centre_priors_fix_the_datum_without_control():
    syn = make_block(n_strips=2, n_photos=5)
    t = syn.truth
    b2 = without_control(syn)
    models = truth_models(syn)
    with pytest.raises(DegenerateGeometryError):
        adjust_independent_models(b2, models, perturb(t), covariance="none", reject_threshold=None)
    res = adjust_independent_models(b2, models, perturb(t), covariance="none",
                                    centre_sigma_m=0.05, reject_threshold=None)
    X = np.array([t.XYZ_m[t.point_index(p)] for p in res.network.point_ids])
    assert np.abs(res.network.XYZ_m - X).max() < 1e-3


LPS_BLOCK = (Path(__file__).resolve().parents[3] / "shared" / "realdata"
             / "lps_addis_rmk_strip" / "block")


@pytest.mark.skipif(not LPS_BLOCK.is_dir(), reason="real data not present")
def test_independent_models_converge_on_utm_coordinates():
    """LPS strip, ground in UTM (X ~ 5e5 m, Y ~ 1e6 m) without a CRS: the adjustment runs
    about a local origin and converges like the bundle (it stalled at 50 iterations)."""
    b = read_block(LPS_BLOCK)
    run = run_block(b, method="independent-models", reject_threshold=None)
    r = run.result
    assert r.converged and r.iterations <= 10
    assert np.all(np.isfinite(r.predicted_sigma_m))
    bundle = run_block(b, robust="none", reject_threshold=None).result   # least squares
    # the two methods' sigma0 differ (model vs image units); the points agree within the
    # independent-model method's own precision on this strip (decimetres)
    d = np.array([run.result.network.XYZ_m[run.result.network.point_index(p)]
                  - bundle.network.XYZ_m[i] for i, p in enumerate(bundle.network.point_ids)
                  if run.result.network.point_index(p) is not None])
    assert np.sqrt(np.mean(d ** 2, axis=0)).max() < 0.2


def _optimistic(models, factor):
    """The models with covariances ``factor`` times too small in sigma."""
    from dataclasses import replace
    return [replace(m, cov=m.cov / factor ** 2) for m in models]


def test_optimistic_model_sigmas_are_named_and_right_ones_are_not():
    syn = make_block(n_strips=3, n_photos=5, sigma_mm=0.005, seed=4, sigma_ctrl_m=0.001)
    models = truth_models(syn, noisy=True)
    init = perturb(syn.truth)
    right = adjust_independent_models(syn.block, models, init, covariance="none",
                                      reject_threshold=None)
    assert 0.7 < right.sigma0_test < 1.3
    assert not with_code(right.warnings, "adjust.model_sigma_optimistic")
    off = adjust_independent_models(syn.block, _optimistic(models, 3.0), init,
                                    covariance="none", reject_threshold=None)
    # robust sigma0 of the model residuals about 3 (the same residuals, sigmas a third)
    assert 2.4 < off.sigma0_test < 3.6
    named = with_code(off.warnings, "adjust.model_sigma_optimistic")
    assert len(named) == 1 and named[0].figure("sigma0") == pytest.approx(off.sigma0_test)
    # per-point intersection covariances: the relative orientation's errors named first
    assert named[0].figure("joint_covariance") is False
    assert "--model-covariance propagated" in named[0].message


def test_control_on_one_line_refused_like_the_bundle():
    # full control only along the southern edge of the block (one line): the block could
    # roll about it; adjust_bundle refuses that too (test_adjust_datum)
    from dataclasses import replace

    from aerotri.block import GroundPoints
    syn = make_block(n_strips=3, n_photos=6)
    g = syn.block.ground
    xyz = np.asarray(g.XYZ_m, float)
    ctrl = [k for k, r in enumerate(g.roles) if r == "control"]
    y0 = xyz[ctrl, 1].min()
    line = {k for k in ctrl if xyz[k, 1] < y0 + 50}
    assert len(line) >= 3
    roles = tuple("check" if r == "control" and k not in line else r
                  for k, r in enumerate(g.roles))
    b2 = replace(syn.block, ground=GroundPoints(g.ids, roles, g.XYZ_m, g.sigma_m))
    with pytest.raises(DegenerateGeometryError, match="lies on one line") as e:
        adjust_independent_models(b2, truth_models(syn), syn.truth, covariance="none",
                                  reject_threshold=None)
    assert e.value.code == "datum.control_collinear"
    assert set(e.value.points) == {g.ids[k] for k in line}
    # a control coordinate of 1e30 (a block built in code: the reader refuses it)
    xyz2 = xyz.copy()
    xyz2[ctrl[0], 0] = 1e30
    b3 = replace(syn.block, ground=GroundPoints(g.ids, g.roles, xyz2, g.sigma_m))
    with pytest.raises(DegenerateGeometryError, match=f"{g.ids[ctrl[0]]} lie .* from the") as e:
        adjust_independent_models(b3, truth_models(syn), syn.truth, covariance="none",
                                  reject_threshold=None)
    assert e.value.code == "datum.control_absurd" and e.value.points == (g.ids[ctrl[0]],)
    # the block's own control: no datum warning
    res = adjust_independent_models(syn.block, truth_models(syn), syn.truth,
                                    covariance="none", reject_threshold=None)
    assert not with_code(res.warnings, "datum")
