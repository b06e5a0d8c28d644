"""Robust scale, Huber's weight and sigma0 against their definitions and known samples."""

from __future__ import annotations

import numpy as np
import pytest

from aerotri.geometry.robust import (
    HUBER_K_EFFICIENT,
    HUBER_K_START,
    MAD_TO_SIGMA,
    huber_weight,
    robust_scale,
    sigma0,
)


def test_mad_constant_is_the_normal_quartile():
    from scipy.stats import norm

    assert MAD_TO_SIGMA == pytest.approx(1 / norm.ppf(0.75), rel=1e-4)


def test_robust_scale_of_a_normal_sample_with_outliers():
    """sigma 0.3 about 5.0; 10 % gross outliers barely move the scale (the standard error
    of the MAD of n = 10,000 normal values is about 0.5 % of sigma)."""
    rng = np.random.default_rng(11)
    x = 5.0 + 0.3 * rng.standard_normal(10_000)
    assert 0.294 < robust_scale(x) < 0.306
    x[:1000] = 1e3
    assert 0.3 < robust_scale(x) < 0.36
    assert np.std(x) > 100


def test_robust_scale_centred_or_about_zero():
    x = np.array([1.0, 2.0, 3.0, 4.0, 100.0])
    assert robust_scale(x) == pytest.approx(MAD_TO_SIGMA * 1.0)      # median |x - 3|
    assert robust_scale(x, center=False) == pytest.approx(MAD_TO_SIGMA * 3.0)
    assert robust_scale(-x, center=False) == robust_scale(x, center=False)
    rows = np.vstack([x, 2 * x])
    np.testing.assert_allclose(robust_scale(rows, axis=1), [MAD_TO_SIGMA, 2 * MAD_TO_SIGMA])


def test_huber_weight():
    t = np.array([0.0, 1.0, -2.0, 2.0, 4.0, -8.0])
    np.testing.assert_array_equal(huber_weight(t, 2.0), [1, 1, 1, 1, 0.5, 0.25])
    # weight times residual squared is Huber's rho times 2: linear beyond k
    k = HUBER_K_EFFICIENT
    big = np.array([3.0, 30.0])
    np.testing.assert_allclose(huber_weight(big, k) * big ** 2, k * big)
    assert HUBER_K_START > HUBER_K_EFFICIENT


def test_sigma0():
    assert sigma0(18.0, 2) == pytest.approx(3.0)
    assert np.isnan(sigma0(1.0, 0))
    out = sigma0(np.array([8.0, 1.0, 3.0]), np.array([2, 0, -1]))
    assert out[0] == pytest.approx(2.0) and np.isnan(out[1:]).all()
    # chi-square of r standard normal residuals: sigma0 near 1
    rng = np.random.default_rng(2)
    v = rng.standard_normal(4000)
    assert 0.96 < sigma0(np.sum(v * v), 4000) < 1.04
