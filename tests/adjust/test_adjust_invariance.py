"""Invariance of the bundle: to a rigid motion of the ground frame and to the order of the
observations (noisy data, so the checks are not trivially exact)."""

import numpy as np
from adjust_synth import make_block, perturb
from hypothesis import given, settings
from hypothesis import strategies as st

from aerotri.adjust import adjust_bundle
from aerotri.block import Block, GroundPoints, ImageObservations
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.network import Network

SYN = make_block(n_strips=2, n_photos=4, sigma_mm=0.005, seed=11, sigma_ctrl_m=0.02)
BASE = adjust_bundle(SYN.block, perturb(SYN.truth), covariance="all", robust="none",
                     reject_threshold=None)


def _moved_block(R, T):
    b = SYN.block
    g = b.ground
    # isotropic control sigmas: a rotation of the frame leaves the priors' weights alone
    g2 = GroundPoints(g.ids, g.roles, g.XYZ_m @ R.T + T, g.sigma_m)
    t = SYN.truth
    net = Network(t.photo_ids, R @ t.R_photo_to_frame, t.C_m @ R.T + T, t.point_ids,
                  t.XYZ_m @ R.T + T)
    return Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, g2), net


@settings(max_examples=4, deadline=None)
@given(st.floats(-3.1, 3.1), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
       st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-500, 500))
def test_rigid_motion_of_ground_frame(a, b, c, tx, ty, tz):
    R = opk_to_matrix(b, c, a)
    T = np.array([tx, ty, tz])
    blk, init = _moved_block(R, T)
    res = adjust_bundle(blk, perturb(init), covariance="all", robust="none", reject_threshold=None)
    X = BASE.network.XYZ_m @ R.T + T
    np.testing.assert_allclose(res.network.XYZ_m, X, atol=1e-5)
    np.testing.assert_allclose(res.network.R_photo_to_frame,
                               R @ BASE.network.R_photo_to_frame, atol=1e-9)
    assert abs(res.sigma0 - BASE.sigma0) < 1e-6
    # predicted sigmas of a point rotate with the frame: their trace is invariant
    np.testing.assert_allclose(np.sum(res.predicted_sigma_m ** 2, 1),
                               np.sum(BASE.predicted_sigma_m ** 2, 1), rtol=1e-5)


def test_order_of_observations():
    b = SYN.block
    img = b.image
    perm = np.random.default_rng(0).permutation(len(img))
    img2 = ImageObservations(img.photo_ids, img.point_ids, img.photo_idx[perm],
                             img.point_idx[perm], img.xy_mm[perm])
    b2 = Block(b.name, b.cameras, b.photo_camera, b.strips, img2, b.ground)
    res = adjust_bundle(b2, perturb(SYN.truth), covariance="none", robust="none",
                        reject_threshold=None)
    order = [res.network.point_index(p) for p in BASE.network.point_ids]
    np.testing.assert_allclose(res.network.XYZ_m[order], BASE.network.XYZ_m, atol=1e-6)
