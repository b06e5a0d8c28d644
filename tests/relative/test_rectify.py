"""Formulas (4), the Soviet rotation convention and the conversion between the systems."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerotri.geometry.rotations import rot_x, rot_y, rot_z
from aerotri.relative import (
    convert,
    dependent_to_independent,
    independent_to_dependent,
    matrix_to_soviet,
    rectify,
    soviet_matrix,
)
from aerotri.relative.elements import base_frame

angles = st.floats(-0.5, 0.5)


@given(angles, angles, angles, st.floats(-80, 80), st.floats(-80, 80))
@settings(max_examples=60, deadline=None)
def test_formula_4_is_projection_of_rotated_ray(a, w, k, x, y):
    f = 150.0
    rec = rectify(np.array([x]), np.array([y]), f, a, w, k)
    U = soviet_matrix(a, w, k) @ np.array([x, y, -f])
    assert rec.x_t[0] == pytest.approx(-f * U[0] / U[2], rel=1e-10, abs=1e-10)
    assert rec.y_t[0] == pytest.approx(-f * U[1] / U[2], rel=1e-10, abs=1e-10)


def test_alpha_sign_is_minus_phi():
    """(4') with alpha alone equals an active Ry(-alpha): the Soviet alpha is -phi."""
    a, f, x, y = 0.1, 100.0, 20.0, -30.0
    rec = rectify(np.array([x]), np.array([y]), f, a, 0.0, 0.0)
    U = rot_y(-a) @ np.array([x, y, -f])
    assert rec.x_t[0] == pytest.approx(-f * U[0] / U[2], rel=1e-12)
    # by hand from (4'): f_alpha = f cos a - x sin a, x_t = f (x cos a + f sin a) / f_alpha
    fa = f * np.cos(a) - x * np.sin(a)
    assert rec.x_t[0] == pytest.approx(f * (x * np.cos(a) + f * np.sin(a)) / fa, rel=1e-12)
    np.testing.assert_allclose(soviet_matrix(a, 0.2, 0.3),
                               rot_y(-a) @ rot_x(0.2) @ rot_z(0.3), atol=1e-15)


@given(angles, angles, st.floats(-3.1, 3.1))
@settings(max_examples=60, deadline=None)
def test_matrix_to_soviet_round_trip(a, w, k):
    np.testing.assert_allclose(matrix_to_soviet(soviet_matrix(a, w, k)), [a, w, k], atol=1e-12)


@given(st.lists(st.floats(-0.4, 0.4), min_size=5, max_size=5))
@settings(max_examples=60, deadline=None)
def test_system_conversion_round_trip(t):
    t1 = np.array(t)
    t2 = independent_to_dependent(t1)
    np.testing.assert_allclose(dependent_to_independent(t2), t1, atol=1e-12)
    np.testing.assert_allclose(convert(convert(t2, "dependent", "independent"),
                                       "independent", "dependent"), t2, atol=1e-12)


def test_base_frame_takes_base_to_x():
    T = base_frame(0.3, -0.2)
    v = T @ np.array([1.0, 0.3, -0.2])
    np.testing.assert_allclose(v[1:], 0.0, atol=1e-15)
    assert v[0] > 0


def test_conversion_describes_the_same_model():
    """Both systems put the rays in the same relative position: the right ray in the
    frame of the left photo is the same."""
    t1 = np.array([0.05, 0.4, -0.03, 0.02, 0.3])
    t2 = independent_to_dependent(t1)
    R_l1 = soviet_matrix(t1[0], 0.0, t1[1])
    R_r1 = soviet_matrix(t1[2], t1[3], t1[4])
    np.testing.assert_allclose(R_l1.T @ R_r1, soviet_matrix(*t2[:3]), atol=1e-14)
    b = R_l1.T @ np.array([1.0, 0, 0])
    np.testing.assert_allclose(b / b[0], [1.0, t2[3], t2[4]], atol=1e-14)
    with pytest.raises(ValueError):
        independent_to_dependent(np.array([0.0, np.pi / 2, 0, 0, 0]))
