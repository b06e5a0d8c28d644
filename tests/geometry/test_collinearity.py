"""The collinearity projection and its Jacobians: against Wolf's element-by-element form,
against central finite differences, and broadcasting (a single case is a batch of one)."""

from __future__ import annotations

import numpy as np
import pytest

from aerotri.geometry.collinearity import (
    jacobian_point,
    jacobian_pose,
    photo_ray,
    project_mm,
)
from aerotri.geometry.rotations import opk_to_matrix, rotvec_to_matrix


def _photos(n=6, seed=4):
    rng = np.random.default_rng(seed)
    opk = rng.normal(0, 0.05, (n, 3)) + [0, 0, 2.9]
    R = opk_to_matrix(*opk.T)
    C = np.column_stack([rng.uniform(0, 100, (n, 2)), np.full(n, 900.0)])
    X = np.column_stack([rng.uniform(-300, 300, (n, 2)), rng.uniform(0, 50, n)])
    f = rng.uniform(80.0, 160.0, n)
    return opk, R, C, X, f


def test_projection_against_wolf_m_matrix():
    """x = -f (m1 . d) / (m3 . d) with M = R^T written out from the angles (Wolf)."""
    opk, R, C, X, f = _photos()
    xy = project_mm(R, C, X, f)
    for i, (o, p, k) in enumerate(opk):
        so, co, sp, cp, sk, ck = np.sin(o), np.cos(o), np.sin(p), np.cos(p), np.sin(k), np.cos(k)
        m1 = [cp * ck, so * sp * ck + co * sk, -co * sp * ck + so * sk]
        m2 = [-cp * sk, -so * sp * sk + co * ck, co * sp * sk + so * ck]
        m3 = [sp, -so * cp, co * cp]
        d = X[i] - C[i]
        assert xy[i, 0] == pytest.approx(-f[i] * np.dot(m1, d) / np.dot(m3, d), abs=1e-10)
        assert xy[i, 1] == pytest.approx(-f[i] * np.dot(m2, d) / np.dot(m3, d), abs=1e-10)


def test_ray_is_in_front_and_projects_back():
    _, R, C, X, f = _photos()
    xy, v = project_mm(R, C, X, f, return_ray=True)
    assert np.all(v[:, 2] < 0)
    np.testing.assert_array_equal(v, photo_ray(R, C, X))
    # the image ray (x, y, -f) is parallel to v
    ray = np.column_stack([xy, -f])
    np.testing.assert_allclose(np.cross(ray, v), 0.0, atol=1e-9)


def test_single_case_is_a_batch_of_one_and_broadcasts():
    _, R, C, X, f = _photos()
    xy = project_mm(R, C, X, f)
    for i in range(len(R)):
        np.testing.assert_allclose(project_mm(R[i], C[i], X[i], f[i]), xy[i], rtol=1e-15)
        np.testing.assert_allclose(jacobian_point(R[i], C[i], X[i], f[i]),
                                   jacobian_point(R, C, X, f)[i], rtol=1e-14)
    # one photo, many points: (3, 3) and (3,) against (n, 3)
    np.testing.assert_allclose(project_mm(R[0], C[0], X, f[0]),
                               project_mm(np.repeat(R[:1], len(X), 0),
                                          np.repeat(C[:1], len(X), 0), X, f[0]), rtol=1e-15)
    # m photos, k points each: (m, 1, 3, 3) against (m, k, 3)
    Xk = X[None, :, :] + np.zeros((len(R), 1, 3))
    out = project_mm(R[:, None], C[:, None], Xk, 100.0)
    assert out.shape == (len(R), len(X), 2)
    np.testing.assert_allclose(out[2], project_mm(R[2], C[2], X, 100.0), rtol=1e-15)


def _central(fun, x0, h):
    cols = []
    for k in range(len(x0)):
        e = np.zeros(len(x0))
        e[k] = h
        cols.append((fun(x0 + e) - fun(x0 - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def test_point_jacobian_against_central_differences():
    _, R, C, X, f = _photos()
    J = jacobian_point(R, C, X, f)
    for i in range(len(R)):
        num = _central(lambda x, i=i: project_mm(R[i], C[i], x, f[i]), X[i], 1e-3)
        np.testing.assert_allclose(J[i], num, rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize("rotation", ["ground", "photo"])
def test_pose_jacobian_against_central_differences(rotation):
    """Finite rotations by rotation vectors (not the linearised I + [w]x), on the side the
    parameterisation says: ground axes R' = Exp(w) R, photo axes R' = R Exp(w)."""
    _, R, C, X, f = _photos()
    J = jacobian_pose(R, C, X, f, rotation=rotation)
    assert J.shape == (len(R), 2, 6)
    for i in range(len(R)):
        def at(q, i=i):
            dR = rotvec_to_matrix(q[:3])
            Rq = dR @ R[i] if rotation == "ground" else R[i] @ dR
            return project_mm(Rq, C[i] + q[3:], X[i], f[i])

        num = _central(at, np.zeros(6), 1e-6)
        np.testing.assert_allclose(J[i], num, rtol=1e-6, atol=1e-6)
    # the centre columns are minus the point Jacobian
    np.testing.assert_array_equal(J[..., 3:], -jacobian_point(R, C, X, f))


def test_pose_jacobians_differ_by_the_rotation():
    """A photo-axes rotation w is the ground-axes rotation R w: J_photo = J_ground R."""
    _, R, C, X, f = _photos()
    Jg = jacobian_pose(R, C, X, f, rotation="ground")[..., :3]
    Jp = jacobian_pose(R, C, X, f, rotation="photo")[..., :3]
    np.testing.assert_allclose(Jp, Jg @ R, rtol=1e-12, atol=1e-9)
    with pytest.raises(ValueError, match="rotation"):
        jacobian_pose(R, C, X, f, rotation="body")
