"""Rotation conventions: orthonormality, round trips, the Wolf M matrix."""

from __future__ import annotations

import numpy as np
import pytest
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


# -- every parameterisation: closed forms (scipy) and round trips between every pair --

from scipy.linalg import polar  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from aerotri.geometry.rotations import (  # noqa: E402
    matrix_to_quat,
    matrix_to_rotvec,
    matrix_to_rph,
    matrix_to_soviet,
    nearest_rotation,
    quat_to_matrix,
    rotvec_to_matrix,
    rph_to_matrix,
    skew,
    soviet_matrix,
)

_N = 300
_rng = np.random.default_rng(20)
# principal ranges; the middle angle of each Euler triple kept off +-pi/2 (gimbal lock)
_OPK = np.column_stack([_rng.uniform(-3.1, 3.1, _N), _rng.uniform(-1.3, 1.3, _N),
                        _rng.uniform(-3.1, 3.1, _N)])
_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_B = np.diag([1.0, -1.0, -1.0])

PARAMETERISATIONS = {
    # name: (to matrix, from matrix)
    "opk": (lambda a: opk_to_matrix(a[:, 0], a[:, 1], a[:, 2]), matrix_to_opk),
    "soviet": (lambda a: soviet_matrix(a[:, 0], a[:, 1], a[:, 2]), matrix_to_soviet),
    "rph": (lambda a: rph_to_matrix(a[:, 0], a[:, 1], a[:, 2]), matrix_to_rph),
    "rotvec": (rotvec_to_matrix, matrix_to_rotvec),
    "quat": (quat_to_matrix, matrix_to_quat),
}


def _params(name):
    """The test rotations in one parameterisation, within its principal range."""
    R = opk_to_matrix(*_OPK.T)
    p = PARAMETERISATIONS[name][1](R)
    if name in ("opk", "soviet", "rph"):
        mid = p[:, 1]
        keep = np.abs(mid) < 1.3
        return p[keep]
    if name == "rotvec":
        return p[np.linalg.norm(p, axis=1) < np.pi - 1e-3]
    return p[p[:, 0] > 1e-3]


def _same_angles(a, b, name):
    if name in ("opk", "soviet", "rph"):
        return np.abs(wrap_angle(a - b)).max()
    return np.abs(a - b).max()


@pytest.mark.parametrize("a", sorted(PARAMETERISATIONS))
@pytest.mark.parametrize("b", sorted(PARAMETERISATIONS))
def test_round_trip_between_every_pair(a, b):
    to_a, from_a = PARAMETERISATIONS[a]
    to_b, from_b = PARAMETERISATIONS[b]
    pa = _params(a)
    assert len(pa) > 100
    R = to_a(pa)
    pb = from_b(R)
    np.testing.assert_allclose(to_b(pb), R, atol=1e-12)
    assert _same_angles(from_a(to_b(pb)), pa, a) < 1e-12


def test_opk_is_intrinsic_xyz():
    np.testing.assert_allclose(opk_to_matrix(*_OPK.T),
                               Rotation.from_euler("XYZ", _OPK).as_matrix(), atol=1e-14)


def test_soviet_is_intrinsic_yxz_with_minus_alpha():
    """The method's formulas (4): kappa, then omega, then alpha about y by minus alpha."""
    awk = _OPK
    ref = Rotation.from_euler("YXZ", np.column_stack([-awk[:, 0], awk[:, 1], awk[:, 2]]))
    np.testing.assert_allclose(soviet_matrix(*awk.T), ref.as_matrix(), atol=1e-14)


def test_rph_is_ned_zyx_with_the_body_axes():
    rph = _OPK
    ref = _NED @ Rotation.from_euler("ZYX", rph[:, ::-1]).as_matrix() @ _B
    np.testing.assert_allclose(rph_to_matrix(*rph.T), ref, atol=1e-14)


def test_rotvec_and_quaternion_match_scipy():
    rot = Rotation.from_euler("XYZ", _OPK)
    R = rot.as_matrix()
    np.testing.assert_allclose(rotvec_to_matrix(rot.as_rotvec()), R, atol=1e-14)
    np.testing.assert_allclose(matrix_to_rotvec(R), rot.as_rotvec(), atol=1e-12)
    q = rot.as_quat()[:, [3, 0, 1, 2]]                 # scipy is scalar-last
    q = np.where(q[:, :1] < 0, -q, q)
    np.testing.assert_allclose(matrix_to_quat(R), q, atol=1e-14)
    np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-14)
    # tiny angles: no division by the angle, the first-order term kept (I + [w]x)
    w = np.array([1e-20, -2e-20, 3e-20])
    np.testing.assert_allclose(rotvec_to_matrix(w), np.eye(3) + skew(w), rtol=0, atol=1e-35)
    np.testing.assert_allclose(matrix_to_rotvec(np.eye(3) + skew(w)), w, rtol=1e-12)


def test_nearest_rotation_is_the_polar_factor():
    rng = np.random.default_rng(3)
    R = opk_to_matrix(*_OPK[:50].T)
    A = R + rng.normal(0, 0.05, R.shape)
    N = nearest_rotation(A)
    np.testing.assert_allclose(N, [polar(a)[0] for a in A], atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(N), 1.0, atol=1e-13)
    np.testing.assert_allclose(nearest_rotation(R), R, atol=1e-14)


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 7, 3))
    np.testing.assert_allclose(skew(a) @ b[..., None], np.cross(a, b)[..., None], atol=1e-15)
    assert skew(a[0]).shape == (3, 3)
