"""Degenerate inputs come back as failed results (or a clear error), never silently."""

import numpy as np
import pytest

from aerotri.diagnostics import codes
from aerotri.relative import ROOptions, solve_batch, solve_pair
from aerotri.relative.weights import antipov_central

from .synth import make_pair, random_theta1

F = 100.0


def _pair(n=12, seed=0):
    rng = np.random.default_rng(seed)
    return make_pair(random_theta1(rng, 3, 10), n=n, rng=rng)[:2]


def test_four_points_fail():
    xl, xr = _pair()
    r = solve_pair(xl[:4], xr[:4], F)
    assert not r.ok and "at least 5" in r.reason
    assert np.all(np.isnan(list(r.elements.values())))


def test_five_points_warn():
    xl, xr = _pair()
    r = solve_pair(xl[[0, 3, 4, 8, 11]], xr[[0, 3, 4, 8, 11]], F, ROOptions(reject="none"))
    assert r.ok and r.redundancy == 0
    assert codes(r.warnings) == ("ro.no_redundancy",) and r.warnings[0].figure("n_points") == 5


def test_collinear_points_fail():
    xl = np.column_stack([np.linspace(0, 70, 8), np.full(8, 5.0)])
    xr = xl - [72.0, 0.0]
    r = solve_pair(xl, xr, F)
    assert not r.ok and "degenerate" in r.reason


def test_near_collinear_points_warn():
    xl, xr = _pair(seed=1)
    sel = np.abs(xl[:, 1]) < 20
    xl2 = np.vstack([xl[sel], xl[~sel][:1] * [1, 0.05]])
    xr2 = np.vstack([xr[sel], xr[~sel][:1] * [1, 0.05]])
    r = solve_pair(xl2, xr2, F, ROOptions(reject="none"))
    assert (not r.ok) or {"ro.points_near_line", "ro.ill_conditioned",
                          "ro.weak_redundancy"} & set(codes(r.warnings))


def test_nan_input_fails_with_point_name():
    xl, xr = _pair()
    xl = xl.copy()
    xl[3, 1] = np.nan
    r = solve_pair(xl, xr, F, point_ids=[f"p{i}" for i in range(12)])
    assert not r.ok and "NaN" in r.reason and "p3" in r.reason


def test_one_bad_model_does_not_stop_the_batch():
    xl, xr = _pair()
    L = np.stack([xl, xl])
    R = np.stack([xr, xr])
    L[1, 0, 0] = np.nan
    res = solve_batch(L, R, F)
    assert res[0].ok and not res[1].ok


def test_bad_arguments_raise():
    xl, xr = _pair()
    with pytest.raises(ValueError):
        solve_pair(xl, xr[:5], F)
    with pytest.raises(ValueError):
        solve_pair(xl, xr, -1.0)
    with pytest.raises(ValueError, match="valid"):
        ROOptions(method="bogus")


def test_divergence_or_nonconvergence_is_reported():
    rng = np.random.default_rng(2)
    r = solve_pair(rng.uniform(-90, 90, (12, 2)), rng.uniform(-90, 90, (12, 2)), F,
                   ROOptions(reject="none", init="zero", max_iter=5))
    assert (not r.ok and r.reason) or r.sigma0_mm > 1.0


def test_antipov_central_definition():
    X = np.zeros((1, 6, 4))
    X[0, :, 1] = X[0, :, 3] = [-90, -31, -29, 0, 29, 90]
    c = antipov_central(X, np.ones((1, 6), bool))[0]
    assert c.tolist() == [False, False, True, True, True, False]
