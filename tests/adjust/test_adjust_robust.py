"""Redundancy numbers and the rejection rule."""

import numpy as np

from aerotri.adjust.robust import (
    _sum_per_point,
    local_redundancy,
    normalised_residuals,
    worst_per_point,
)


def test_local_redundancy_of_repeated_direct_observations():
    # k direct observations of a 3-D point: hat matrix 1/k on every component
    k = 4
    A = np.repeat(np.eye(3)[None], k, 0)
    r = local_redundancy(A, np.zeros(k, int), 1, redundancy=3 * k - 3)
    np.testing.assert_allclose(r, 1 - 1 / k)
    # the scaling to a smaller global redundancy (other unknowns use some)
    r2 = local_redundancy(A, np.zeros(k, int), 1, redundancy=(3 * k - 3) // 3)
    np.testing.assert_allclose(r2.sum(), (3 * k - 3) // 3)


def test_local_redundancy_with_prior_information():
    A = np.eye(3)[None]
    # one observation and a prior of the same weight: h = 1/2
    r = local_redundancy(A, np.zeros(1, int), 1, redundancy=3, prior_information=np.eye(3)[None])
    np.testing.assert_allclose(r, 0.5)


def test_rejection_one_per_point_and_group():
    w = np.array([10.0, 9.0, 8.0, 2.0, 7.0])
    point = np.array([0, 0, 1, 2, 3])
    group = np.array([0, 1, 0, 1, 2])
    rows = worst_per_point(w, point, np.ones(5, bool), 4.0, group)
    # row 1 shares point 0 with row 0, row 2 shares group 0 with row 0
    assert rows.tolist() == [0, 4]
    w2 = normalised_residuals(np.array([[1.0, -2.0]]), np.array([[1.0, 0.25]]))
    assert w2[0] == 4.0


def test_sum_per_point_is_add_at_bit_for_bit():
    # local_redundancy's normals: bincount in array order, the start first, gives the
    # very sums of np.add.at's sequential updates (the redundancy numbers stay identical)
    rng = np.random.default_rng(1)
    start = rng.standard_normal((50, 3, 3)) * 1e3
    idx = rng.integers(0, 50, 4000)
    terms = rng.standard_normal((4000, 3, 3)) * 10.0 ** rng.integers(-8, 8, (4000, 1, 1))
    ref = start.copy()
    np.add.at(ref, idx, terms)
    assert np.array_equal(_sum_per_point(start, idx, terms), ref)
