"""Point rejection: blunder detection rates, false rejections, MDB, the 6-point floor."""

import numpy as np
import pytest

from aerotri.relative import ROOptions, solve_batch, solve_pair
from aerotri.relative.rejection import DELTA0, MIN_POINTS

from .synth import make_pair, random_theta1

F = 100.0


def _blunder_set(m, size, coord=1, seed=11):
    rng = np.random.default_rng(seed)
    L, R = [], []
    for _ in range(m):
        xl, xr, _ = make_pair(random_theta1(rng, 2.0, 5.0), n=12, rng=rng)
        L.append(xl)
        R.append(xr)
    L = np.array(L) + rng.normal(0, 0.005, (m, 12, 2))
    R = np.array(R) + rng.normal(0, 0.005, (m, 12, 2))
    pos = rng.integers(0, 12, m)
    side = rng.integers(0, 2, m)
    for i in range(m):
        (L if side[i] == 0 else R)[i, pos[i], coord] += size
    return L, R, pos


def _rates(res, pos):
    found = np.mean([str(p) in r.rejected for r, p in zip(res, pos)])
    false = np.mean([any(q != str(p) for q in r.rejected) for r, p in zip(res, pos)])
    return found, false


def _check(m, reject, seed):
    L, R, pos = _blunder_set(m, 0.08, seed=seed)
    res = solve_batch(L, R, F, ROOptions(reject=reject))
    found, false = _rates(res, pos)
    assert found >= 0.95 and false <= 0.02, (found, false)
    for r, p in zip(res, pos):
        if str(p) in r.rejected:
            assert abs(r.rejected_residuals_mm[str(p)]) > 0.02     # reported with residual
            assert not r.used[p]


@pytest.mark.parametrize("reject", ["tolerance", "snooping"])
def test_blunder_detection_small(reject):
    _check(200, reject, seed=12)


@pytest.mark.slow
@pytest.mark.parametrize("reject", ["tolerance", "snooping"])
def test_blunder_detection_1000(reject):
    _check(1000, reject, seed=11)


def test_blunder_in_x_is_invisible():
    """An error in x barely changes a y-parallax: neither scheme can see it."""
    L, R, pos = _blunder_set(200, 0.08, coord=0, seed=13)
    for reject in ("tolerance", "snooping"):
        found, _ = _rates(solve_batch(L, R, F, ROOptions(reject=reject)), pos)
        assert found < 0.05


def test_mdb_and_redundancy_numbers():
    L, R, _ = _blunder_set(50, 0.0, seed=14)
    res = solve_batch(L, R, F, ROOptions(reject="none", weights="propagated"))
    for r in res:
        assert r.redundancy == 7
        assert np.sum(r.redundancy_numbers) == pytest.approx(7.0, abs=1e-9)
        sq = 0.005 * np.sqrt(2)
        np.testing.assert_allclose(r.mdb_mm, DELTA0 * sq / np.sqrt(r.redundancy_numbers),
                                   rtol=0.05)
    mdb = np.median([r.mdb_mm for r in res], 0)
    assert 0.03 < mdb.min() and mdb.max() < 0.06          # 0.08 mm is well above the MDB


def test_tolerance_literal_rule_is_worse():
    L, R, pos = _blunder_set(200, 0.08, seed=15)
    lit = _rates(solve_batch(L, R, F, ROOptions(reject="tolerance",
                                                tolerance_pick="largest")), pos)
    dele = _rates(solve_batch(L, R, F, ROOptions(reject="tolerance")), pos)
    assert dele[0] > lit[0] and dele[1] < lit[1]


def test_never_below_six_points():
    rng = np.random.default_rng(16)
    xl, xr, _ = make_pair(random_theta1(rng, 2, 5), n=9, rng=rng)
    xl = xl + rng.normal(0, 0.05, xl.shape)        # every point looks like a blunder
    r = solve_pair(xl, xr, F, ROOptions(reject="tolerance", tolerance_mm=1e-4))
    assert r.ok and int(r.used.sum()) == MIN_POINTS and len(r.rejected) == 3
    assert set(r.rejected_residuals_mm) == set(r.rejected)
    r = solve_pair(xl[:6], xr[:6], F, ROOptions(reject="snooping"))
    assert r.used.all() and r.rejected == []


def test_tolerance_in_mm_and_k_sigma0():
    L, R, pos = _blunder_set(1, 0.08, seed=17)
    r = solve_pair(L[0], R[0], F, ROOptions(reject="tolerance", tolerance_mm=0.5))
    assert r.rejected == []
    r0 = solve_pair(L[0], R[0], F, ROOptions(reject="none"))
    k = np.nanmax(np.abs(r0.residuals_mm)) / r0.sigma0_mm
    r = solve_pair(L[0], R[0], F, ROOptions(reject="tolerance", tolerance_k=1.01 * k))
    assert r.rejected == []
    r = solve_pair(L[0], R[0], F, ROOptions(reject="tolerance", tolerance_k=0.99 * k))
    assert str(pos[0]) in r.rejected
