"""fast.ray_parameters with the base e_x (C_r = None) against the general form and the
closest points of two rays found independently (least squares on lambda, mu)."""

from __future__ import annotations

import numpy as np

from aerotri.relative import fast


def test_base_ex_matches_general_form_and_least_squares():
    rng = np.random.default_rng(4)
    m, n = 7, 5
    U_l = [rng.normal(size=(m, n)) for _ in range(3)]
    U_r = [rng.normal(size=(m, n)) for _ in range(3)]
    ex = np.zeros((3, m, 1))
    ex[0] = 1.0
    lam0, mu0 = fast.ray_parameters(U_l, U_r, ex)
    lam, mu = fast.ray_parameters(U_l, U_r)
    np.testing.assert_array_equal(lam, lam0)
    np.testing.assert_array_equal(mu, mu0)
    # lambda U_l - mu U_r = C_r (= e_x) in the least-squares sense
    for i in range(m):
        for j in range(n):
            A = np.array([[U_l[k][i, j], -U_r[k][i, j]] for k in range(3)])
            sol = np.linalg.lstsq(A, np.array([1.0, 0.0, 0.0]), rcond=None)[0]
            np.testing.assert_allclose([lam[i, j], mu[i, j]], sol, rtol=1e-9, atol=1e-12)
