"""Rotation conventions: orthonormality, round trips, the Wolf M matrix."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix, rot_x, rot_y, rot_z, wrap_angle

angle = st.floats(-3.1, 3.1)
phi_angle = st.floats(-1.5, 1.5)


@settings(max_examples=200, deadline=None)
@given(angle, phi_angle, angle)
def test_round_trip(o, p, k):
    R = opk_to_matrix(o, p, k)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(R) - 1) < 1e-14
    np.testing.assert_allclose(matrix_to_opk(R), [o, p, k], atol=1e-9)


def test_wolf_m_matrix():
    # Wolf/DeWitt: m11 = cos(phi)cos(kappa),
    # m12 = sin(omega)sin(phi)cos(kappa) + cos(omega)sin(kappa),
    # m13 = -cos(omega)sin(phi)cos(kappa) + sin(omega)sin(kappa), m33 = cos(omega)cos(phi)
    o, p, k = 0.1, -0.2, 2.5
    M = opk_to_matrix(o, p, k).T
    so, co, sp, cp, sk, ck = np.sin(o), np.cos(o), np.sin(p), np.cos(p), np.sin(k), np.cos(k)
    assert np.isclose(M[0, 0], cp * ck)
    assert np.isclose(M[0, 1], so * sp * ck + co * sk)
    assert np.isclose(M[0, 2], -co * sp * ck + so * sk)
    assert np.isclose(M[1, 0], -cp * sk)
    assert np.isclose(M[2, 2], co * cp)


def test_active_right_handed():
    e = np.eye(3)
    np.testing.assert_allclose(rot_z(np.pi / 2) @ e[0], e[1], atol=1e-15)
    np.testing.assert_allclose(rot_x(np.pi / 2) @ e[1], e[2], atol=1e-15)
    np.testing.assert_allclose(rot_y(np.pi / 2) @ e[2], e[0], atol=1e-15)


def test_stacked():
    a = np.linspace(-1, 1, 7)
    R = opk_to_matrix(a, a / 2, -a)
    assert R.shape == (7, 3, 3)
    np.testing.assert_allclose(R[3], opk_to_matrix(a[3], a[3] / 2, -a[3]))


def test_wrap():
    np.testing.assert_allclose(wrap_angle([3 * np.pi, -np.pi / 2, 2 * np.pi + 0.1]),
                               [np.pi, -np.pi / 2, 0.1], atol=1e-12)
