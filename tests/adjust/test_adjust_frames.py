"""The photo-frame <-> gtsam camera-frame conversion against an independent projection."""

import gtsam
import numpy as np
import pytest

from aerotri.adjust import frames
from aerotri.geometry.collinearity import project_mm
from aerotri.geometry.rotations import opk_to_matrix


@pytest.mark.parametrize("seed", range(5))
def test_gtsam_projection_equals_collinearity(seed):
    rng = np.random.default_rng(seed)
    omega, phi, kappa = rng.normal(0, 0.1, 3) + np.array([0, 0, rng.uniform(-np.pi, np.pi)])
    R = opk_to_matrix(omega, phi, kappa)
    C = np.array([100.0, -50.0, 800.0])
    f = 153.0
    X = np.column_stack([rng.uniform(-300, 300, 10) + 100, rng.uniform(-300, 300, 10) - 50,
                         rng.uniform(-20, 20, 10)])
    # independent collinearity of the Wolf/ASPRS form with M = R^T
    M = R.T
    d = (X - C) @ M.T
    xy_wolf = np.column_stack([-f * d[:, 0] / d[:, 2], -f * d[:, 1] / d[:, 2]])
    cam = gtsam.PinholeCameraCal3_S2(frames.pose3(R, C), gtsam.Cal3_S2(f, f, 0, 0, 0))
    uv = np.array([cam.project(x) for x in X])
    np.testing.assert_allclose(frames.gtsam_uv_to_mm(uv), xy_wolf, atol=1e-10)
    np.testing.assert_allclose(project_mm(np.repeat(R[None], 10, 0),
                                                 np.repeat(C[None], 10, 0), X, f),
                               xy_wolf, atol=1e-10)
    np.testing.assert_allclose(frames.mm_to_calibrated(xy_wolf, f), uv / f, atol=1e-12)


def test_pose_round_trip():
    R = opk_to_matrix(0.1, -0.2, 2.5)
    C = np.array([1.0, 2.0, 3.0])
    R2, C2 = frames.from_pose3(frames.pose3(R, C))
    np.testing.assert_allclose(R2, R, atol=1e-14)
    np.testing.assert_allclose(C2, C)
    # a vertical photo looks down: gtsam's optical axis (camera z) is ground -Z
    Rc = frames.photo_to_cam_rotation(np.eye(3))
    np.testing.assert_allclose(Rc @ [0, 0, 1], [0, 0, -1])
