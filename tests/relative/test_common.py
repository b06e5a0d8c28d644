"""Batched helpers: Cholesky solve, normal equations, stacking, rotation."""

import numpy as np

from aerotri.relative.common import (
    cholesky_solve,
    cross,
    normal_equations,
    rotate,
    solve_normal,
    stack_last,
)


def test_cholesky_solve_against_lapack():
    rng = np.random.default_rng(0)
    B = rng.normal(size=(50, 8, 5))
    A = np.swapaxes(B, 1, 2) @ B
    b = rng.normal(size=(50, 5))
    np.testing.assert_allclose(cholesky_solve(A, b), np.linalg.solve(A, b[..., None])[..., 0],
                               rtol=1e-10, atol=1e-12)
    A[3] = 0.0
    A[3, :4, :4] = np.eye(4)                     # singular
    x = solve_normal(A, b)
    assert np.all(np.isnan(x[3])) and np.all(np.isfinite(np.delete(x, 3, 0)))


def test_normal_equations_and_layout():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(7, 12, 5))
    p = rng.uniform(0.5, 2, (7, 12))
    phi = rng.normal(size=(7, 12))
    N, g = normal_equations(J, p, phi)
    np.testing.assert_allclose(N, np.einsum("mni,mn,mnj->mij", J, p, J), rtol=1e-12)
    np.testing.assert_allclose(g, np.einsum("mni,mn,mn->mi", J, p, phi), rtol=1e-12)
    s = stack_last([J[..., 0], J[..., 1]])
    assert s.flags.f_contiguous and np.array_equal(s, J[..., :2])
    R = np.linalg.qr(rng.normal(size=(7, 3, 3)))[0]
    v = rng.normal(size=(7, 12, 3))
    np.testing.assert_allclose(rotate(R, v), np.einsum("mij,mnj->mni", R, v), rtol=1e-12)
    np.testing.assert_allclose(cross(v, v[:, ::-1]), np.cross(v, v[:, ::-1]), atol=1e-12)
