"""Bundle adjustment: noise-free recovery, control roles, datum errors, robustness,
predicted against empirical precision."""

import numpy as np
import pytest
from adjust_synth import make_block, perturb, without_control

from aerotri.adjust import adjust_bundle, strip_bundle
from aerotri.adjust import noise as adj_noise
from aerotri.block import Block, ImageObservations
from aerotri.errors import DegenerateGeometryError


def _truth_xyz(syn, ids):
    return np.array([syn.truth.XYZ_m[syn.truth.point_index(p)] for p in ids])


def test_noise_free_block_recovered_to_1mm():
    syn = make_block(n_strips=3, n_photos=5, west_east=True)
    res = adjust_bundle(syn.block, perturb(syn.truth), covariance="none", robust="none",
                        reject_threshold=None)
    assert res.converged and res.iterations <= 10
    net = res.network
    assert np.abs(net.XYZ_m - _truth_xyz(syn, net.point_ids)).max() < 1e-3
    C = np.array([syn.truth.C_m[syn.truth.photo_index(p)] for p in net.photo_ids])
    R = np.array([syn.truth.R_photo_to_frame[syn.truth.photo_index(p)] for p in net.photo_ids])
    assert np.abs(net.C_m - C).max() < 1e-3
    assert np.abs(net.R_photo_to_frame - R).max() < 1e-8
    assert res.final_error < 1e-12 < res.initial_error
    assert res.sigma0 < 1e-6
    # every image observation, two coordinates; 6 per photo, 3 per point; control priors
    n_prior = 3 * syn.block.ground.roles.count("control")
    assert res.redundancy == (2 * res.n_observations + n_prior - 6 * len(net.photo_ids)
                              - 3 * len(net.point_ids))


def test_horizontal_and_vertical_control_roles():
    syn0 = make_block(n_strips=2, n_photos=4)
    ctrl = [j for j, r in enumerate(syn0.block.ground.roles) if r == "control"]
    gid = syn0.block.ground.ids
    extra = []
    # turn half the full control into horizontal, some into vertical
    for k, g in enumerate(ctrl):
        j = syn0.truth.point_index(gid[g])
        extra.append((j, "horizontal" if k % 3 == 0 else "vertical" if k % 3 == 1 else "control"))
    syn = make_block(n_strips=2, n_photos=4, roles_extra=extra)
    roles = syn.block.ground.roles
    assert "horizontal" in roles and "vertical" in roles
    res = adjust_bundle(syn.block, perturb(syn.truth), covariance="none", robust="none",
                        reject_threshold=None)
    net = res.network
    assert np.abs(net.XYZ_m - _truth_xyz(syn, net.point_ids)).max() < 1e-3


def test_partial_prior_error_and_jacobian():
    import gtsam

    f = adj_noise.partial_point_prior(7, (0, 1), [1.0, 2.0], [0.1, 0.2])
    v = gtsam.Values()
    v.insertPoint3(7, np.array([1.5, 1.0, 99.0]))
    # error 0.5 * ((0.5 / 0.1)^2 + (-1 / 0.2)^2), Z has no influence
    assert f.error(v) == pytest.approx(0.5 * (25.0 + 25.0))
    lin = f.linearize(v)
    A, _ = lin.jacobian()
    np.testing.assert_allclose(A, np.diag([10.0, 5.0]) @ np.eye(3)[:2])


def test_strip_without_tie_named():
    syn = make_block(n_strips=3, n_photos=4, tie_between=False)
    with pytest.raises(DegenerateGeometryError, match="strip 3 has no tie point"):
        # strip 3's control alone could fix it, so strip the control off it
        b = syn.block
        keep = [i for i, p in enumerate(b.ground.ids)
                if not any(b.image.point_ids[q] == p and b.image.photo_ids[ph].startswith("3")
                           for q, ph in zip(b.image.point_idx, b.image.photo_idx))]
        from aerotri.block import GroundPoints
        g = GroundPoints(tuple(b.ground.ids[i] for i in keep),
                         tuple(b.ground.roles[i] for i in keep),
                         b.ground.XYZ_m[keep], b.ground.sigma_m[keep])
        adjust_bundle(Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, g),
                      perturb(syn.truth), robust="none", reject_threshold=None)


def test_untied_strip_with_own_control_is_adjusted():
    syn = make_block(n_strips=2, n_photos=4, tie_between=False)
    res = adjust_bundle(syn.block, perturb(syn.truth), covariance="none", robust="none",
                        reject_threshold=None)
    assert np.abs(res.network.XYZ_m - _truth_xyz(syn, res.network.point_ids)).max() < 1e-3


def test_strip_bundle_no_control_named():
    syn = make_block(n_strips=2, n_photos=4)
    b = syn.block
    from aerotri.block import GroundPoints
    g = GroundPoints((), (), np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(DegenerateGeometryError, match="strip 2 has no control"):
        strip_bundle(Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, g), "2",
                     syn.truth, robust="none")


def test_strip_bundle_adjusts_one_strip():
    syn = make_block(n_strips=2, n_photos=5)
    res = strip_bundle(syn.block, "1", perturb(syn.truth), covariance="none", robust="none")
    assert set(res.network.photo_ids) == {p for p in syn.block.strip("1").photos}
    assert np.abs(res.network.XYZ_m - _truth_xyz(syn, res.network.point_ids)).max() < 1e-3


def _with_blunder(block, row, dx_mm):
    img = block.image
    xy = img.xy_mm.copy()
    xy[row] += dx_mm
    im2 = ImageObservations(img.photo_ids, img.point_ids, img.photo_idx, img.point_idx, xy)
    return Block(block.name, block.cameras, block.photo_camera, block.strips, im2, block.ground)


@pytest.mark.parametrize("robust", ["none", "huber", "cauchy"])
def test_blunder_rejected_and_reported(robust):
    syn = make_block(n_strips=2, n_photos=5, sigma_mm=0.005, seed=3)
    img = syn.block.image
    rays = img.rays_per_point()
    # a point on 5 or more photos: with 3 rays in a strip the x-parallax part of a blunder
    # has one redundancy and cannot be told from the other rays
    row = int(np.flatnonzero(rays[img.point_idx] >= 5)[3])
    b = _with_blunder(syn.block, row, 0.07)     # 14 sigma in x and y
    res = adjust_bundle(b, perturb(syn.truth), robust=robust, reject_threshold=4.0,
                        covariance="none")
    bad = (img.photo_ids[img.photo_idx[row]], img.point_ids[img.point_idx[row]])
    assert [(r.photo, r.point) for r in res.rejected] == [bad]
    assert res.sigma0 == pytest.approx(1.0, abs=0.25)


def test_huber_reduces_blunder_effect_without_rejection():
    syn = make_block(n_strips=2, n_photos=5, sigma_mm=0.005, seed=3)
    img = syn.block.image
    rays = img.rays_per_point()
    row = int(np.flatnonzero(rays[img.point_idx] >= 3)[5])
    b = _with_blunder(syn.block, row, 0.2)
    j = img.point_ids[img.point_idx[row]]
    errs = {}
    for kern in ("none", "huber"):
        res = adjust_bundle(b, syn.truth, robust=kern, covariance="none", reject_threshold=None)
        k = res.network.point_index(j)
        truth = syn.truth.XYZ_m[syn.truth.point_index(j)]
        errs[kern] = np.linalg.norm(res.network.XYZ_m[k] - truth)
    assert errs["huber"] < 0.5 * errs["none"]


def _empirical_vs_predicted(seeds, n_strips, n_photos):
    d2, s2 = [], []
    for seed in seeds:
        syn = make_block(n_strips=n_strips, n_photos=n_photos, sigma_mm=0.005, seed=seed,
                         sigma_ctrl_m=0.001)
        res = adjust_bundle(syn.block, perturb(syn.truth, seed=seed + 100), robust="none",
                            reject_threshold=None)
        ids = res.predicted_ids
        d = res.network.XYZ_m[[res.network.point_index(p) for p in ids]] - _truth_xyz(syn, ids)
        d2.append(d ** 2)
        s2.append(res.predicted_sigma_m ** 2)
    m = np.sqrt(np.mean(np.vstack(d2), 0))
    s = np.sqrt(np.mean(np.vstack(s2), 0))
    return m, s


def test_predicted_sigmas_match_empirical_rms_small():
    m, s = _empirical_vs_predicted(range(3), 2, 5)
    assert np.all(np.abs(m / s - 1) < 0.35), (m, s)


@pytest.mark.slow
def test_predicted_sigmas_match_empirical_rms_within_25_percent():
    m, s = _empirical_vs_predicted(range(8), 3, 6)
    assert np.all(np.abs(m / s - 1) < 0.25), (m, s)


def test_projection_centre_priors_fix_the_datum_without_control():
    syn = make_block(n_strips=2, n_photos=5)
    t = syn.truth
    b2 = without_control(syn)  # check points only: no control at all
    with pytest.raises(DegenerateGeometryError):
        adjust_bundle(b2, perturb(t), covariance="none", robust="none", reject_threshold=None,
                      datum="control")
    # the default (datum auto) without control, centre priors or CRS: a free network, said
    free = adjust_bundle(b2, perturb(t), covariance="none", robust="none",
                         reject_threshold=None)
    assert [w for w in free.warnings if w.code == "datum.auto_free"]
    res = adjust_bundle(b2, perturb(t), covariance="none", centre_sigma_m=0.05, robust="none",
                        reject_threshold=None)
    assert np.abs(res.network.XYZ_m - _truth_xyz(syn, res.network.point_ids)).max() < 1e-3
    n_prior = 3 * len(t.photo_ids)
    assert res.redundancy == (2 * res.n_observations + n_prior - 6 * len(t.photo_ids)
                              - 3 * len(res.network.point_ids))
