"""Strips through the real relative orientation and model formation (aerotri.relative,
aerotri.model), on blocks of aerotri.simulation and of tests/chaining/synth.py."""

from dataclasses import replace

import numpy as np
import pytest

from aerotri.accuracy import summarize
from aerotri.block import ImageObservations
from aerotri.chaining import connect_models, strip_models
from aerotri.pipeline import ro_options_for, run_strip, run_strips
from aerotri.relative.block import orient_block
from aerotri.simulation import SimulationConfig, simulate

from .synth import make_block


@pytest.fixture(scope="module")
def noise_free_sim():
    # strip 2 is flown westward (kappa near 180 deg)
    return simulate(SimulationConfig(n_strips=2, photos_per_strip=6, sigma_mm=0.0,
                                     n_check=12, tilt_sigma_deg=1.0, kappa_sigma_deg=2.0))


@pytest.mark.parametrize("method", ["similarity", "polynomial2"])
def test_noise_free_simulated_strips_below_1_mm(noise_free_sim, method):
    sim = noise_free_sim
    kappa = np.degrees(sim.truth.opk_rad[:, 2])
    assert np.all(np.abs(np.abs(kappa[6:]) - 180) < 10)       # westward strip
    res = run_strips(sim.block, method=method)
    assert not res.failed
    for run in res.runs:
        s = summarize(run.check)
        assert s["n"] >= 3
        assert max(s["max_xy"], s["max_z"]) < 1e-3, run.strip
        assert summarize(run.control)["max_z"] < 1e-3
        # the photos of the strip are recovered too
        for p in run.network.photo_ids:
            R, C = sim.truth.photo_pose(p)
            i = run.network.photo_index(p)
            assert np.abs(run.network.C_m[i] - C).max() < 1e-3
            assert np.abs(run.network.R_photo_to_frame[i] - R).max() < 1e-8


def test_noise_free_synthetic_westward_strip():
    syn = make_block(n_photos=6, westward=(0,))
    run = run_strip(syn.block, "1")
    s = summarize(run.check)
    assert s["n"] > 20 and max(s["max_xy"], s["max_z"]) < 1e-3


def test_rejected_points_are_listed_and_not_used():
    sim = simulate(SimulationConfig(n_strips=1, photos_per_strip=6, sigma_mm=0.003,
                                    blunder_rate=0.03, blunder_mm=0.2, n_check=8, seed=5,
                                    tie_points=12))
    assert sim.truth.blunders
    run = run_strip(sim.block, "1")
    assert run.rejected, "RO should reject the 0.2 mm blunders"
    block_ro = orient_block(sim.block, ro_options_for(sim.block, "1"), strip="1")
    sn = connect_models("1", strip_models(block_ro, "1"))
    assert tuple((m + 1, p) for m, p in sn.rejected) == run.rejected
    for model_no, point in run.rejected:
        assert point not in sn.models[model_no - 1].point_ids    # not used downstream
    blundered = {(b.photo, b.point) for b in sim.truth.blunders}
    strip = sim.block.strip("1")
    caught = [(m, p) for m, p in run.rejected
              if {(strip.models[m - 1].left, p), (strip.models[m - 1].right, p)} & blundered]
    assert caught


def _with_xy(block, xy):
    img = block.image
    return replace(block, image=ImageObservations(img.photo_ids, img.point_ids, img.photo_idx,
                                                  img.point_idx, xy))


def test_check_rms_is_consistent_with_the_image_noise():
    """The band comes from the noise: first-order propagation of the image noise through
    the whole chain (RO, intersection, connection, similarity), by finite differences on a
    noise-free strip, gives the check-point errors as a linear function e = J n of the
    noise n ~ N(0, sigma^2 I).  Their sum of squares S is then distributed as
    sum_i lambda_i chi2_1 with lambda_i the eigenvalues of sigma^2 J'J: S of a noisy run
    must lie within the 0.05 % .. 99.95 % quantiles of that distribution (sampled), and
    agree with the linear prediction J n for the same noise.  As a physical floor, the
    predicted RMS of a coordinate is at least that of a point intersected from three rays,
    m_b sigma / sqrt(3)."""
    sigma = 0.010
    syn = make_block(n_photos=4, seed=11)
    blk = syn.block
    opts = ro_options_for(blk, "1", reject="none", sigma_mm=sigma)
    x0 = blk.image.xy_mm.copy()
    base = run_strip(blk, "1", ro=opts).check
    ids = base.ids
    h = 1e-4                                            # mm: deep in the linear range
    cols = []
    for k in range(x0.size):
        x = x0.copy().reshape(-1)
        x[k] += h
        d = run_strip(_with_xy(blk, x.reshape(-1, 2)), "1", ro=opts).check
        assert d.ids == ids
        cols.append((d.dXYZ_m - base.dXYZ_m).reshape(-1) / h)
    J = np.array(cols).T.reshape(len(ids), 3, -1)       # (check, axis, observation)
    rng = np.random.default_rng(2024)
    noise = rng.normal(0, sigma, x0.shape)
    noisy = run_strip(_with_xy(blk, x0 + noise), "1", ro=opts).check
    assert noisy.ids == ids
    linear = np.einsum("kao,o->ka", J, noise.reshape(-1))
    for axes in ((0, 1), (2,)):
        A = J[:, list(axes), :].reshape(-1, J.shape[2])
        lam = sigma ** 2 * np.linalg.eigvalsh(A.T @ A)
        draws = rng.normal(size=(100_000, len(lam))) ** 2 @ lam
        lo, hi = np.quantile(draws, [0.0005, 0.9995])
        S = float(np.sum(noisy.dXYZ_m[:, list(axes)] ** 2))
        assert lo < S < hi, (axes, lo, S, hi)
        assert S == pytest.approx(float(np.sum(linear[:, list(axes)] ** 2)), rel=0.05)
        rms_pred = np.sqrt(lam.sum() / A.shape[0])
        assert rms_pred > syn.scale_number * sigma / 1000 / np.sqrt(3)
    # the realized RMS in metres, for the record: ~ m_b sigma = 0.08 m at 1:8000
    s = summarize(noisy)
    assert 0.01 < s["m_x"] < 1.0


def test_ground_crs_is_handled_through_the_local_frame():
    """Control in UTM: a noise-free strip 4.6 km long still closes below 1 mm, because the
    computation runs in the local topocentric frame (the curvature drop alone is about
    0.4 m at the strip ends, far more than a similarity can absorb)."""
    from aerotri.crs import georeference_truth

    syn = make_block(n_photos=9, seed=2)
    g = syn.block.ground
    crs = "EPSG:32637"
    XYZ = georeference_truth(g.XYZ_m, crs, (39.0, 55.0, 150.0))
    blk = replace(syn.block, crs=crs, ground=type(g)(g.ids, g.roles, XYZ, g.sigma_m))
    res = run_strips(blk)
    s = summarize(res.runs[0].check)
    assert s["n"] > 30 and max(s["max_xy"], s["max_z"]) < 1e-3
    np.testing.assert_allclose(res.runs[0].check.XYZ_m, res.runs[0].check.known_m, atol=1e-3)
    assert res.runs[0].check.XYZ_m[0, 0] > 1e5                 # reported in UTM metres
    # the same data taken as Cartesian map coordinates do not close
    naive = run_strips(replace(blk, crs=None))
    assert summarize(naive.runs[0].check)["max_z"] > 0.05


def test_models_without_common_points_fail_naming_strip_and_models():
    """Drop the triple-overlap points of photo 103 from photo 104: models 2 and 3 then
    share no point (RO of model 3 still has the other common points)."""
    syn = make_block(n_photos=5)
    blk = syn.block
    img = blk.image
    def on(photo):
        return {img.point_ids[q] for q in img.point_idx[img.rows_of_photo(photo)]}

    triple = on("102") & on("103") & on("104")
    drop = np.array([img.photo_ids[a] == "104" and img.point_ids[q] in triple
                     for a, q in zip(img.photo_idx, img.point_idx)])
    keep = ~drop
    blk2 = replace(blk, image=ImageObservations(img.photo_ids, img.point_ids,
                                                img.photo_idx[keep], img.point_idx[keep],
                                                img.xy_mm[keep]))
    res = run_strips(blk2)
    err = res.runs[0].error
    assert "strip 1" in err and "model 2 (102-103)" in err and "model 3 (103-104)" in err


def test_bundle_method_uses_the_strip_adjustment(noise_free_sim):
    res = run_strips(noise_free_sim.block, ["2"], method="bundle")
    assert not res.failed
    s = summarize(res.runs[0].check)
    assert max(s["max_xy"], s["max_z"]) < 1e-3


def test_check_differences_follow_a_similarity_of_the_ground_frame():
    """Rotating (about Z) and shifting the whole ground frame rotates the check-point
    differences with it: m_xy and m_z are invariant."""
    from aerotri.geometry.rotations import rot_z

    syn = make_block(n_photos=5, sigma_mm=0.005, seed=8)
    blk = syn.block
    g = blk.ground
    R = rot_z(0.7)
    t = np.array([4.5e5, 6.2e6, 120.0])
    g2 = type(g)(g.ids, g.roles, g.XYZ_m @ R.T + t, g.sigma_m)
    a = run_strip(blk, "1").check
    b = run_strip(replace(blk, ground=g2), "1").check
    assert a.ids == b.ids
    np.testing.assert_allclose(b.dXYZ_m, a.dXYZ_m @ R.T, atol=1e-6)


def test_classical_behaviour_with_image_noise():
    """Through the real RO, image noise 0.01 mm: errors grow along a strip controlled at
    its ends only (largest in the middle), intermediate control with a 2nd/3rd degree
    polynomial reduces them (RMS over 4 seeds)."""
    def errs(control_photos, method):
        out = []
        for seed in range(4):
            syn = make_block(n_photos=13, sigma_mm=0.01, seed=seed,
                             control_photos=control_photos)
            d = run_strip(syn.block, "1", method).check
            u = d.known_m[:, 0] / (12 * syn.base_m)
            out.append((u, np.linalg.norm(d.dXYZ_m, axis=1)))
        u = np.concatenate([o[0] for o in out])
        e = np.concatenate([o[1] for o in out])
        return u, e

    u, e = errs(None, "similarity")
    def rms(m):
        return float(np.sqrt(np.mean(e[m] ** 2)))

    assert rms((u > 0.3) & (u < 0.7)) > 1.5 * rms((u < 0.15) | (u > 0.85))
    _, e2 = errs((0, 6, 12), "polynomial2")
    _, e3 = errs((0, 4, 8, 12), "polynomial3")
    base = np.sqrt(np.mean(e ** 2))
    assert np.sqrt(np.mean(e2 ** 2)) < 0.8 * base
    assert np.sqrt(np.mean(e3 ** 2)) < 0.8 * base


@pytest.mark.parametrize("ro", [{"system": "dependent"}, {"method": "lobanov"},
                                {"weights": "equal", "init": "zero"}])
def test_noise_free_strip_with_other_ro_options(ro):
    syn = make_block(n_photos=6, westward=(0,), seed=4)
    run = run_strip(syn.block, "1", ro=ro_options_for(syn.block, "1", **ro))
    s = summarize(run.check)
    assert s["n"] > 20 and max(s["max_xy"], s["max_z"]) < 1e-3
