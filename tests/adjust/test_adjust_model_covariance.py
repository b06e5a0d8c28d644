"""Joint model covariances propagated through the relative orientation, and the
whole-model factor that uses them."""

from dataclasses import replace

import gtsam
import numpy as np

from aerotri.adjust.independent import model_factor, similarity_point_error
from aerotri.diagnostics import with_code
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.model import intersect, propagated_model_covariance
from aerotri.pipeline import ro_options_for
from aerotri.pipeline.block import run_block
from aerotri.relative import solve_batch
from aerotri.simulation import SimulationConfig, simulate


def test_propagated_covariance_matches_monte_carlo():
    sim = simulate(SimulationConfig(seed=2, n_strips=1, photos_per_strip=2, sigma_mm=0.0,
                                    n_check=2))
    b = sim.block
    mdl = b.models[0]
    _, xl, xr = b.pair(mdl.left, mdl.right)
    opts = replace(ro_options_for(b), reject="none")
    sigma, f = 0.005, 100.0
    F = propagated_model_covariance(xl, xr, f, opts, sigma)
    n = len(xl)
    assert F.shape == (3 * (n + 2), 3 * (n + 2))
    # the projection centres define the model's datum: exact
    np.testing.assert_allclose(F[3 * n:, :], 0.0, atol=1e-18)
    # independent computation: noisy realisations, each oriented and intersected
    rng = np.random.default_rng(0)
    N = 1500
    L = xl[None] + rng.normal(0, sigma, (N, n, 2))
    R = xr[None] + rng.normal(0, sigma, (N, n, 2))
    sol = solve_batch(L, R, f, opts)
    assert all(r.ok for r in sol)
    ff = np.full((N, n, 1), -f)
    Ul = np.concatenate([L, ff], -1) @ np.swapaxes([r.R_left for r in sol], -1, -2)
    Ur = np.concatenate([R, ff], -1) @ np.swapaxes([r.R_right for r in sol], -1, -2)
    base = np.array([r.base_dir for r in sol])
    base = base / np.linalg.norm(base, axis=1, keepdims=True)
    X = intersect(Ul, Ur, base)[0].reshape(N, -1)
    C = np.cov(X.T)
    s_mc, s_pr = np.sqrt(np.diag(C)), np.sqrt(np.diag(F)[:3 * n])
    assert np.max(np.abs(s_mc / s_pr - 1)) < 0.08
    corr_mc = C / np.outer(s_mc, s_mc)
    corr_pr = F[:3 * n, :3 * n] / np.outer(s_pr, s_pr)
    assert np.max(np.abs(corr_mc - corr_pr)) < 0.12


def test_model_factor_stacks_the_point_factor():
    rng = np.random.default_rng(1)
    R, t, s = opk_to_matrix(0.1, -0.2, 1.3), np.array([1.0, 2.0, 3.0]), 0.002
    X = rng.normal(0, 300, (4, 3))
    m = rng.normal(0, 1, (4, 3))
    f = model_factor(1, [2, 3, 4, 5], m, np.eye(12))
    v = gtsam.Values()
    v.insert(1, gtsam.Similarity3(gtsam.Rot3(R), t, s))
    for i in range(4):
        v.insertPoint3(2 + i, X[i])
    A, b = f.linearize(v).jacobian()
    parts = [similarity_point_error(R, t, s, X[i], m[i]) for i in range(4)]
    np.testing.assert_allclose(b, -np.concatenate([p[0] for p in parts]), atol=1e-12)
    np.testing.assert_allclose(A[:, :7], np.vstack([p[1] for p in parts]), atol=1e-12)
    for i in range(4):
        blk = A[:, 7 + 3 * i:10 + 3 * i]
        np.testing.assert_allclose(blk[3 * i:3 * i + 3], parts[i][2], atol=1e-12)
        assert np.count_nonzero(np.delete(blk, np.s_[3 * i:3 * i + 3], axis=0)) == 0


def test_noise_free_block_recovered_with_joint_model_covariances():
    sim = simulate(SimulationConfig(seed=3, n_strips=3, photos_per_strip=6, sigma_mm=0.0,
                                    n_check=20, control_sigma_xy_m=0.01, control_sigma_z_m=0.01))
    run = run_block(sim.block, method="independent-models", ro=ro_options_for(sim.block),
                    covariance="none", reject_threshold=None, model_covariance="propagated")
    net = run.result.network
    assert not with_code(run.result.warnings, "adjust.joint_covariance_unused")
    assert np.abs(net.XYZ_m - sim.truth.point_xyz(net.point_ids)).max() < 1e-3
