"""The solver on synthetic pairs: recovery, method agreement, sigmas, initial values."""

import numpy as np
import pytest

from aerotri.diagnostics import codes
from aerotri.relative import ROOptions, convert, solve_batch, solve_pair

from .synth import make_pair, random_theta1, stack_pairs

ARCSEC = np.pi / 180 / 3600
F = 100.0


def _stack(thetas, n=12, seed=0, noise=0.0):
    return stack_pairs(thetas, n, np.random.default_rng(seed), noise or None)


def _large_kappa(rng, m):
    t = np.deg2rad(2.0)
    out = []
    for _ in range(m):
        k = np.deg2rad(rng.uniform(20, 25, 2)) * rng.choice([-1, 1], 2)
        out.append([rng.uniform(-t, t), k[0], rng.uniform(-t, t), rng.uniform(-t, t), k[1]])
    return np.array(out)


@pytest.mark.parametrize("system", ["independent", "dependent"])
@pytest.mark.parametrize("method", ["lpi", "lobanov", "small-angle"])
@pytest.mark.parametrize("init", ["zero", "dorozhinsky", "closed-form"])
def test_noise_free_recovery(method, system, init):
    """Tilts up to 10 deg, kappa up to 30 deg, recovered to 1e-8 rad."""
    rng = np.random.default_rng(42)
    TH = np.array([random_theta1(rng, 10.0, 30.0) for _ in range(25)])
    L, R = _stack(TH, seed=1)
    res = solve_batch(L, R, F, ROOptions(method=method, system=system, init=init,
                                         reject="none"))
    truth = convert(TH, "independent", system)
    assert all(r.ok and r.converged for r in res)
    err = np.abs(np.array([r.theta for r in res]) - truth)
    assert err.max() < 1e-8
    assert max(np.abs(r.residuals_mm).max() for r in res) < 1e-6     # 1e-8 rad x f


def test_pair_equals_batch_and_padding():
    rng = np.random.default_rng(3)
    TH = np.array([random_theta1(rng, 3, 10) for _ in range(4)])
    L, R = _stack(TH, seed=3, noise=0.005)
    batch = solve_batch(L, R, F, ROOptions())
    for i in range(4):
        one = solve_pair(L[i], R[i], F, ROOptions())
        np.testing.assert_allclose(one.theta, batch[i].theta, atol=1e-13)
    # padding with NaN rows behind a mask changes nothing
    Lp = np.concatenate([L, np.full((4, 3, 2), np.nan)], 1)
    Rp = np.concatenate([R, np.full((4, 3, 2), np.nan)], 1)
    mask = np.concatenate([np.ones((4, 12), bool), np.zeros((4, 3), bool)], 1)
    padded = solve_batch(Lp, Rp, F, ROOptions(), mask=mask)
    for a, b in zip(batch, padded):
        np.testing.assert_allclose(a.theta, b.theta, atol=1e-13)
        assert np.all(np.isnan(b.residuals_mm[12:]))


def test_point_order_invariance():
    rng = np.random.default_rng(4)
    th = random_theta1(rng, 3, 10)
    L, R = _stack([th], seed=4, noise=0.005)
    perm = rng.permutation(12)
    a = solve_pair(L[0], R[0], F, ROOptions(reject="none"))
    b = solve_pair(L[0][perm], R[0][perm], F, ROOptions(reject="none"))
    np.testing.assert_allclose(a.theta, b.theta, atol=1e-12)
    np.testing.assert_allclose(a.residuals_mm[perm], b.residuals_mm, atol=1e-12)


@pytest.fixture(scope="module")
def noisy100():
    rng = np.random.default_rng(5)
    TH = np.array([random_theta1(rng, 2.0, 5.0) for _ in range(100)])
    return TH, _stack(TH, seed=5, noise=0.005)


@pytest.mark.parametrize("weights", ["equal", "propagated"])
def test_lpi_and_lobanov_agree(noisy100, weights):
    """5 um noise, 12 points, near-vertical: <= 5 arc seconds RMS over 100 pairs."""
    _, (L, R) = noisy100
    T = {}
    for method in ("lpi", "lobanov", "small-angle"):
        res = solve_batch(L, R, F, ROOptions(method=method, weights=weights, reject="none"))
        assert all(r.ok for r in res)
        T[method] = np.array([r.theta for r in res])
    rms = np.sqrt(np.mean((T["lpi"] - T["lobanov"]) ** 2, 0)) / ARCSEC
    assert np.all(rms <= 5.0)
    assert np.all(rms > 0)                       # different scaling, different solution
    rms_sa = np.sqrt(np.mean((T["lpi"] - T["small-angle"]) ** 2, 0)) / ARCSEC
    assert np.all(rms_sa <= 0.05)


@pytest.mark.parametrize("method", ["lpi", "lobanov"])
@pytest.mark.parametrize("system", ["independent", "dependent"])
def test_sigmas_match_empirical_scatter(method, system):
    """Reported sigmas within 20 % of the scatter over repeated noise draws."""
    rng = np.random.default_rng(6)
    th = random_theta1(rng, 2.0, 10.0)
    xl, xr, _ = make_pair(th, n=12, rng=rng)
    K = 400
    L = xl[None] + rng.normal(0, 0.005, (K, 12, 2))
    R = xr[None] + rng.normal(0, 0.005, (K, 12, 2))
    res = solve_batch(L, R, F, ROOptions(method=method, system=system, reject="none"))
    T = np.array([r.theta for r in res])
    S = np.array([list(r.sigmas.values()) for r in res])
    ratio = T.std(0) / np.sqrt(np.mean(S ** 2, 0))
    assert np.all(np.abs(ratio - 1) < 0.2), ratio
    truth = convert(th[None], "independent", system)[0]
    assert np.all(np.abs(T.mean(0) - truth) < 4 * T.std(0) / np.sqrt(K))
    s0 = np.array([r.sigma0_mm for r in res])
    assert 0.9 < np.mean(s0 ** 2) / (2 * 0.005 ** 2) < 1.1     # y-parallax sigma ~ sqrt 2 sigma


@pytest.mark.parametrize("system", ["independent", "dependent"])
def test_large_kappa_all_inits_agree(system):
    """kappa 20-25 deg, tilts <= 2 deg: zero, dorozhinsky and closed-form reach the same
    solution (0.01"); closed-form needs <= 3 iterations on average with 12 points."""
    rng = np.random.default_rng(7)
    TH = _large_kappa(rng, 60)
    L, R = _stack(TH, seed=7, noise=0.005)
    T, its = {}, {}
    for init in ("zero", "dorozhinsky", "closed-form"):
        res = solve_batch(L, R, F, ROOptions(system=system, init=init, reject="none"))
        assert all(r.ok for r in res)
        T[init] = np.array([r.theta for r in res])
        its[init] = np.array([r.iterations for r in res])
        if init == "dorozhinsky":
            assert all(r.reset for r in res)      # swings > 5 deg after iteration 1
    scale = np.where(np.arange(5) < (5 if system == "independent" else 3), ARCSEC, 1e-7)
    for init in ("dorozhinsky", "closed-form"):
        assert np.all(np.abs(T[init] - T["zero"]) < 0.01 * scale)
    assert its["closed-form"].mean() <= 3.0
    assert its["closed-form"].mean() < its["zero"].mean()


def test_closed_form_nine_points():
    rng = np.random.default_rng(8)
    TH = np.array([random_theta1(rng, 5.0, 30.0) for _ in range(60)])
    L, R = _stack(TH, n=9, seed=8, noise=0.005)
    res = solve_batch(L, R, F, ROOptions(init="closed-form", reject="none"))
    assert all(r.ok for r in res)
    assert np.mean([r.iterations for r in res]) <= 3.5


def test_first_iteration_leaks_kappa_into_tilts():
    """The paper's effect: from zero, one iteration gives tilts far from the truth when
    only the swing is large (six points, kappa_r = 30 deg, b ~ f)."""
    th = np.array([0.0, 0.0, 0.0, 0.0, np.deg2rad(30.0)])
    L, R = _stack([th], n=6, seed=9)
    r = solve_pair(L[0], R[0], F, ROOptions(init="zero", reject="none"))
    first = np.array(list(r.first_iteration.values()))
    assert np.max(np.abs(first[[0, 2, 3]])) > np.deg2rad(2.0)
    assert r.ok and np.abs(r.theta - th).max() < 1e-8


def test_dorozhinsky_reset_that_diverges_is_restarted():
    """With tilts of 10 deg a first-iteration tilt can be the largest element: keeping
    only it diverges; the model is then solved again from the other starts (and says
    so)."""
    from aerotri.relative import solve_batch_arrays
    rng = np.random.default_rng(1)
    TH = np.array([random_theta1(rng, 10.0, 30.0) for _ in range(200)])
    rng2 = np.random.default_rng(2)
    L, R = [], []
    for th in TH:
        xl, xr, _ = make_pair(th, n=12, rng=rng2)
        L.append(xl)
        R.append(xr)
    sol = solve_batch_arrays(np.array(L), np.array(R), F,
                             ROOptions(init="dorozhinsky", reject="none"))
    assert sol.ok.all() and sol.restarted.any()
    assert np.abs(sol.theta - TH).max() < 1e-8
    i = int(np.flatnonzero(sol.restarted)[0])
    assert "ro.restarted" in codes(sol.result(i).warnings)


def test_invariant_to_image_scale():
    """(x, y, f) -> (s x, s y, s f) leaves the angles unchanged."""
    rng = np.random.default_rng(31)
    th = random_theta1(rng, 5, 20)
    L, R = _stack([th], seed=31, noise=0.005)
    a = solve_pair(L[0], R[0], F, ROOptions(weights="equal", reject="none"))
    b = solve_pair(1.5 * L[0], 1.5 * R[0], 1.5 * F, ROOptions(weights="equal", reject="none"))
    np.testing.assert_allclose(a.theta, b.theta, atol=1e-11)
    assert b.sigma0_mm == pytest.approx(1.5 * a.sigma0_mm, rel=1e-9)


def test_swapping_the_images_inverts_the_dependent_model():
    """Lobanov, equal weights, 2nd system: the pair (right, left) gives R^T and the base
    -R^T b (its misclosures are those of (left, right) times 1 / b'_x, which varies only
    to second order: the minimisers agree to ~1e-8 at 5 um noise)."""
    from aerotri.relative import soviet_matrix
    rng = np.random.default_rng(32)
    th = random_theta1(rng, 5, 20)
    L, R = _stack([th], seed=32, noise=0.005)
    o = ROOptions(method="lobanov", system="dependent", weights="equal", reject="none")
    a = solve_pair(L[0], R[0], F, o)
    b = solve_pair(R[0], L[0], F, o)
    Ra = soviet_matrix(*a.theta[:3])
    np.testing.assert_allclose(soviet_matrix(*b.theta[:3]), Ra.T, atol=1e-7)
    base = -Ra.T @ np.array([1.0, a.theta[3], a.theta[4]])
    np.testing.assert_allclose(b.theta[3:], base[1:] / base[0], atol=1e-7)


def test_small_and_large_batches_agree():
    """Below 64 models the normal equations go through LAPACK, above through the batched
    Cholesky: the same model gives the same answer either way."""
    rng = np.random.default_rng(33)
    TH = np.array([random_theta1(rng, 5, 20) for _ in range(80)])
    L, R = _stack(TH, seed=33, noise=0.005)
    for opts in (ROOptions(), ROOptions(method="lobanov", system="dependent",
                                        reject="snooping", init="closed-form")):
        big = solve_batch(L, R, F, opts)
        for i in (0, 41, 79):
            one = solve_pair(L[i], R[i], F, opts)
            np.testing.assert_allclose(one.theta, big[i].theta, atol=1e-12)
            np.testing.assert_allclose(one.sigmas["kappa_r"], big[i].sigmas["kappa_r"],
                                       rtol=1e-9)
            assert one.rejected == big[i].rejected


@pytest.mark.parametrize("weights", ["equal", "antipov", "propagated"])
@pytest.mark.parametrize("reject", ["none", "tolerance", "snooping"])
def test_every_weighting_and_rejection_recovers_noise_free(weights, reject):
    rng = np.random.default_rng(34)
    TH = np.array([random_theta1(rng, 10.0, 30.0) for _ in range(10)])
    L, R = _stack(TH, n=9, seed=34)
    for system in ("independent", "dependent"):
        res = solve_batch(L, R, F, ROOptions(system=system, weights=weights, reject=reject))
        assert all(r.ok and not r.rejected for r in res)
        err = np.abs(np.array([r.theta for r in res]) - convert(TH, "independent", system))
        assert err.max() < 1e-8


def test_weights_change_little_at_noise():
    """The paper's finding: weights barely change the elements (<= 15" in kappa).

    50 pairs, 12 points, 5 um noise (fixed seed): every weighting recovers the truth
    within the noise (RMS error per element 0.7-1.4 times its a-posteriori sigma), the
    Antipov and propagated weights move the elements by at most 15" in kappa and by well
    under their sigma (below 0.3 sigma for Antipov's 2:1 weights, 0.1 sigma for the
    propagated ones, which are nearly equal near the vertical), and they do move them
    (an RMS change above 0.1": weights that were ignored would change nothing)."""
    rng = np.random.default_rng(35)
    TH = np.array([random_theta1(rng, 2.0, 5.0) for _ in range(50)])
    L, R = _stack(TH, seed=35, noise=0.005)
    res = {w: solve_batch(L, R, F, ROOptions(weights=w, reject="none"))
           for w in ("equal", "antipov", "propagated")}
    T = {w: np.array([r.theta for r in v]) for w, v in res.items()}
    for w, v in res.items():
        assert all(r.ok for r in v)
        sigma = np.median([list(r.sigmas.values()) for r in v], 0)
        rms_err = np.sqrt(((T[w] - TH) ** 2).mean(0))
        assert np.all((rms_err > 0.7 * sigma) & (rms_err < 1.4 * sigma)), w
    sigma = np.array([list(r.sigmas.values()) for r in res["equal"]])
    for w, limit in (("antipov", 0.3), ("propagated", 0.1)):
        d = np.abs(T[w] - T["equal"])
        assert d[:, [1, 4]].max() / ARCSEC <= 15.0, w            # kappa_l, kappa_r
        assert (d / sigma).max() < limit, w
        assert np.sqrt((d ** 2).mean()) / ARCSEC > 0.1, w


def test_mirror_solution_is_flagged():
    """The twisted pair (right photo turned by 180 deg about the base) has the same
    y-parallaxes and coplanarity misclosures, but its rays meet behind the photos."""
    from aerotri.geometry.rotations import rot_x
    from aerotri.relative import matrix_to_soviet, soviet_matrix
    from aerotri.relative.engine import _plausibility
    rng = np.random.default_rng(36)
    th = random_theta1(rng, 5, 20)
    L, R = _stack([th], seed=36)
    X = np.concatenate([L, R], -1)
    tw = th.copy()
    tw[2:] = matrix_to_soviet(rot_x(np.pi) @ soviet_matrix(*th[2:]))
    o = ROOptions(reject="none")
    used = np.ones((1, 12), bool)
    f = np.array([[F]])
    from aerotri.relative import lpi
    assert np.abs(lpi.residual(tw[None], X, f, "independent")).max() < 1e-9
    _, sus_true = _plausibility(th[None], X, f, used, o)
    _, sus_twist = _plausibility(tw[None], X, f, used, o)
    assert not sus_true[0] and sus_twist[0]


def test_wrong_local_minimum_is_replaced():
    """Six points, tilts of 10-30 deg: small-angle with the Dorozhinsky reset converges to
    a wrong solution (points behind, residuals of mm) for two of these pairs; the
    safeguard solves them again and says so."""
    rng = np.random.default_rng(106)
    TH = np.array([random_theta1(rng, 10.0, 30.0) for _ in range(1000)])
    L, R = _stack(TH, n=6, seed=6)
    idx = [455, 474]
    res = solve_batch(L[idx], R[idx], F, ROOptions(method="small-angle", system="dependent"))
    truth = convert(TH[idx], "independent", "dependent")
    for r, t in zip(res, truth):
        assert r.ok and np.abs(r.theta - t).max() < 1e-8
        assert "ro.restarted" in codes(r.warnings)


def test_result_is_frozen_complete_and_trims():
    """ROResult: every field set (the results are built without the dataclass __init__),
    frozen, a short repr, and ``trimmed(n)`` drops padding rows without touching the
    original."""
    import dataclasses

    from aerotri.relative import Reason, ROResult
    rng = np.random.default_rng(40)
    L, R = _stack([random_theta1(rng, 2.0, 5.0)], seed=40, noise=0.005)
    for res in (solve_pair(L[0], R[0], F),
                solve_batch(L, R, F, ROOptions(method="lobanov"))[0]):
        assert set(res.__dict__) == {f.name for f in dataclasses.fields(ROResult)}
        assert res.reason_code is Reason.OK and res.ok
        with pytest.raises(dataclasses.FrozenInstanceError):
            res.ok = False
        assert len(repr(res)) < 120 and "12 points used" in repr(res)
        cut = res.trimmed(10)
        assert cut.point_ids == res.point_ids[:10] and len(res.point_ids) == 12
        for name in ("used", "residuals_mm", "redundancy_numbers", "w_statistics", "mdb_mm"):
            np.testing.assert_array_equal(getattr(cut, name), getattr(res, name)[:10])
        assert cut.theta is res.theta
