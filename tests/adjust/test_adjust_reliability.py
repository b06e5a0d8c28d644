"""Reliability of the bundle: exact redundancy numbers and w, photo sigmas, control
coordinates tested as observations, the robust sigma0 and its warning."""

from dataclasses import replace

import numpy as np
import pytest

from aerotri.adjust import noise
from aerotri.adjust.bundle import adjust_bundle
from aerotri.diagnostics import with_code
from aerotri.geometry.collinearity import project_mm
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.network import Network
from aerotri.simulation import SimulationConfig, preset, simulate


def _truth_network(sim):
    t = sim.truth
    return Network(t.photo_ids, t.R_photo_to_ground, t.C_m, t.point_ids, t.XYZ_m,
                   frame="ground")


@pytest.fixture(scope="module")
def small():
    sim = simulate(SimulationConfig(seed=11, n_strips=2, photos_per_strip=4, n_check=6,
                                    sigma_mm=0.005, tie_points=9))
    res = adjust_bundle(sim.block, _truth_network(sim), covariance="check",
                        reject_threshold=None, robust="none")
    return sim, res


def _dense_redundancy(sim, res):
    """Redundancy numbers by finite-difference Jacobians of the collinearity (numpy)."""
    b, net = sim.block, res.network
    ph = {p: i for i, p in enumerate(net.photo_ids)}
    pt = {p: j for j, p in enumerate(net.point_ids)}
    rows = [k for k in range(len(res.residual_point)) if np.isfinite(res.residuals[k, 0])]
    oi = np.array([ph[res.residual_photo[k]] for k in rows])
    oj = np.array([pt[res.residual_point[k]] for k in rows])
    f = np.array([b.camera_of(p).f_mm for p in net.photo_ids])
    s = np.array([b.camera_of(p).sigma_mm for p in net.photo_ids])
    n_ph, n_pt = len(net.photo_ids), len(net.point_ids)
    x0 = np.concatenate([np.zeros(6 * n_ph), net.XYZ_m.ravel()])
    ctrl = noise.control_rows(b.ground, net.point_ids)

    def model(x):
        d = x[:6 * n_ph].reshape(n_ph, 6)
        R = net.R_photo_to_frame @ opk_to_matrix(d[:, 0], d[:, 1], d[:, 2])
        C = net.C_m + d[:, 3:]
        X = x[6 * n_ph:].reshape(n_pt, 3)
        img = project_mm(R[oi], C[oi], X[oj], f[oi]) / s[oi][:, None]
        pri = noise.prior_residuals(X, ctrl)
        return np.concatenate([img.ravel(), pri])

    h = 1e-6
    J = np.empty((len(model(x0)), len(x0)))
    for c in range(len(x0)):
        e = np.zeros(len(x0))
        e[c] = h
        J[:, c] = (model(x0 + e) - model(x0 - e)) / (2 * h)
    H = J @ np.linalg.solve(J.T @ J, J.T)
    r = 1.0 - np.diag(H)
    return rows, r[:2 * len(rows)].reshape(-1, 2).sum(axis=1), r[2 * len(rows):], ctrl


def test_redundancy_numbers_exact_against_dense_numpy(small):
    sim, res = small
    rows, r_img, r_pri, ctrl = _dense_redundancy(sim, res)
    np.testing.assert_allclose(res.redundancy_numbers[rows], r_img, atol=1e-6)
    # the control coordinates' redundancy numbers (ControlTest) by the same computation
    got = np.concatenate([t.redundancy[list(noise.AXES_OF_ROLE[t.role])]
                          for t in res.control_tests])
    assert [t.point for t in res.control_tests] == [res.network.point_ids[j]
                                                   for j, *_ in ctrl]
    np.testing.assert_allclose(got, r_pri, atol=1e-6)
    # they sum to the redundancy
    assert np.nansum(res.redundancy_numbers) + got.sum() == pytest.approx(res.redundancy,
                                                                          abs=1e-6)


def test_w_is_the_normalised_residual_with_the_robust_sigma0(small):
    sim, res = small
    ok = np.isfinite(res.redundancy_numbers)
    assert ok.sum() == res.n_observations
    s = sim.block.camera_of(res.network.photo_ids[0]).sigma_mm
    assert 0.5 < res.sigma0_test < 2.0
    # w >= |v| / (sigma sqrt(r_row)) / max(1, s0) component-wise bound
    # w = max_c |v_c| / (sigma sqrt(r_c)) / max(1, s0 of the ray's group); r_c <= the
    # row's sum, and both groups' sigma0 are below 1.5 on this block
    v = np.abs(res.residuals[ok]).max(axis=1) / s
    assert np.all(res.w[ok] >= v / np.sqrt(res.redundancy_numbers[ok]) / 1.5 - 1e-9)
    assert np.all(np.isfinite(res.w[ok]))


def test_photo_sigmas_from_the_marginals(small):
    sim, res = small
    ps = res.photo_sigma
    assert ps.shape == (len(res.network.photo_ids), 6)
    assert np.all(np.isfinite(ps)) and np.all(ps > 0)
    # decimetres and below at 1:8000, angles below 1e-3 rad; none without covariances
    assert np.all(ps[:, :3] < 1.0) and np.all(ps[:, 3:] < 1e-3)
    none = adjust_bundle(sim.block, _truth_network(sim), covariance="none", robust="none",
                         reject_threshold=None)
    assert np.all(np.isnan(none.photo_sigma))


def test_control_blunder_found_named_and_its_coordinates_rejected():
    clean = simulate(preset("area5", blunder_rate=0.0, control="block"))
    sim = simulate(preset("area5", blunder_rate=0.0, control="block", control_blunders=1,
                          control_blunder_m=2.0))
    (bad,) = sim.truth.control_blunders
    kw = dict(covariance="none", robust="huber", reject_threshold=4.0)
    ref = adjust_bundle(clean.block, _truth_network(clean), **kw)
    res = adjust_bundle(sim.block, _truth_network(sim), **kw)
    tests = {t.point: t for t in res.control_tests}
    assert tests[bad.point].suspect and tests[bad.point].rejected
    assert any(w.points == (bad.point,) for w in with_code(res.warnings, "adjust.control_rejected",
                                                              "adjust.control_suspect"))
    # none of its rays rejected (it stays as a tie point where it has two or more)
    assert not any(r.point == bad.point and r.round == 1 for r in res.rejected)
    img = sim.block.image
    rays = int(np.sum(np.asarray(img.point_ids)[img.point_idx] == bad.point))
    assert (bad.point in res.network.point_ids) == (rays >= 2)
    # and the block returns to the clean block's accuracy
    rms = _check_rms(sim, res)
    assert rms < 1.2 * _check_rms(clean, ref)
    plain = adjust_bundle(sim.block, _truth_network(sim), covariance="none",
                          reject_threshold=None, robust="none")
    assert _check_rms(sim, plain) > rms


def test_control_variance_components_plan_and_height_apart():
    from aerotri.adjust.loop import GROUP_MIN_REDUNDANCY, _control_sigma0

    rng = np.random.default_rng(7)
    n = 300
    r = rng.uniform(0.1, 0.9, (n, 3))
    scale = np.array([3.0, 3.0, 0.8])        # plan scatters 3x its sigma, height 0.8x
    vw = scale * np.sqrt(r) * rng.standard_normal((n, 3))
    vw[:5] += 60.0                            # a few blunders do not move it
    vw[::7, 2] = np.nan                       # plan-only points
    s, own = _control_sigma0(vw, r, 1.2)
    # median-based sigma of 600 plan values: sd ~ 1.25 s / sqrt(n) ~ 0.15
    assert own.tolist() == [True, True, False]
    assert abs(s[0] - 3.0) < 0.35 and s[0] == s[1]
    # the heights' own 0.8 is below the image sigma0: never tested more strictly than it
    assert s[2] == 1.2
    s, own = _control_sigma0(vw, r, 0.5)
    assert own.tolist() == [True, True, True] and abs(s[2] - 0.8) < 0.15
    # too little redundancy: the image sigma0 is used
    few = np.full((2, 3), GROUP_MIN_REDUNDANCY / 8)
    s, own = _control_sigma0(vw[:2], few, 1.2)
    assert np.all(s == 1.2) and not np.any(own)


def test_good_control_not_rejected_where_the_film_deforms():
    # area1's films deform (affinity 1e-4 and 2.5e-4 per photo, not modelled): the strip
    # ends miss exact control by decimetres.  Tested against the image sigma0 four good
    # control points failed (w 4.0-4.6) and their plan coordinates were rejected; against
    # the control's own variance component none is, and the check points are better for it
    sim = simulate(preset("area1", blunder_rate=0.0))
    res = adjust_bundle(sim.block, _truth_network(sim), covariance="none", robust="huber",
                        reject_threshold=4.0)
    assert not any(t.rejected for t in res.control_tests)
    assert not with_code(res.warnings, "adjust.control_rejected", "adjust.control_suspect",
                         "adjust.control_kept")
    # the component is named (the plan residuals scatter 2.4x their 5 cm), the heights not
    (msg,) = with_code(res.warnings, "adjust.control_plan_sigma_optimistic",
                       "adjust.control_height_sigma_optimistic")
    assert msg.code == "adjust.control_plan_sigma_optimistic"
    assert 1.8 < msg.figure("sigma0") < 3.5


def test_control_plan_blunder_taken_from_its_coordinates_not_its_rays():
    # area1's film deformation inflates the control's plan variance component (about 3):
    # against it a 2 m plan error at 05001 stays under the threshold while its rays fail,
    # and the snooping took three of its four rays in turn, leaving the error in the block.
    # Rays follow their control point: when a second of its rays is to go, its coordinates
    # go instead, and its other rays stay
    sim = simulate(preset("area1", blunder_rate=0.0, control="block", control_blunders=1,
                          control_blunder_m=2.0, control_blunder_axis="xy"))
    (bad,) = sim.truth.control_blunders
    res = adjust_bundle(sim.block, _truth_network(sim), covariance="none", robust="huber",
                        reject_threshold=4.0)
    t = {c.point: c for c in res.control_tests}[bad.point]
    assert t.rejected == "XY" and t.kept
    assert sum(r.point == bad.point for r in res.rejected) <= 1
    assert np.nanmax(t.w[:2]) > 4.0                      # the warning shows why
    assert [c.point for c in res.control_tests if c.suspect] == [bad.point]


def test_image_blunders_on_control_rays_do_not_cost_the_control():
    # 5 % of the image coordinates 0.5 mm off, exact control: a blunder on a control ray
    # smears into the point's other rays; taking its coordinates for that (a rule on two
    # failing rays did) lost three good control points and 1.5x the check RMS
    sim = simulate(preset("area1", blunder_rate=0.05, blunder_mm=0.5))
    res = adjust_bundle(sim.block, _truth_network(sim), covariance="none", robust="huber",
                        reject_threshold=4.0)
    assert not any(t.rejected for t in res.control_tests)


def _check_rms(sim, res):
    from aerotri.accuracy import point_differences

    net = res.network
    d = point_differences(net.point_ids, net.XYZ_m, sim.block.ground).dXYZ_m
    return float(np.sqrt(np.nanmean(np.sum(d ** 2, axis=1))))


def test_optimistic_image_sigma_warned_with_both_numbers():
    sim = simulate(SimulationConfig(seed=4, n_strips=2, photos_per_strip=6, n_check=6,
                                    sigma_mm=0.010))
    b = sim.block
    cams = {k: replace(c, sigma_mm=0.002) for k, c in b.cameras.items()}
    b2 = replace(b, cameras=cams)
    res = adjust_bundle(b2, _truth_network(sim), covariance="none", reject_threshold=4.0,
                        robust="none")
    msg = with_code(res.warnings, "adjust.camera_sigma_optimistic")
    assert len(msg) == 1 and msg[0].figure("sigma_um") == pytest.approx(2.0)
    assert 8.0 < msg[0].figure("shown_um") < 12.0
    # the tests use the estimate: nothing like the 5x of the optimistic sigma is rejected
    assert len(res.rejected) <= 3


def test_lps_strip_defaults_keep_the_control_rays(realdata):
    # a real RMK strip: 6 control points fixed at 1 mm with hand-measured rays (1.44 px)
    # beside automatic tie points (block.toml 0.33 px).  One sigma0 for all rays made the
    # snooping strip three control points of every ray (4.6 m off); with a variance
    # component per group the default options reproduce LPS from its exterior orientation
    import json

    from aerotri.accuracy import accuracy, point_differences
    from aerotri.io.reader import read_block

    d = realdata / "lps_addis_rmk_strip"
    ex = json.loads((d / "expected.json").read_text())["published"]["exterior"]
    b = read_block(d / "block")
    ids = list(ex)
    R = np.array([opk_to_matrix(*np.radians([ex[p][k] for k in ("omega_deg", "phi_deg",
                                                                "kappa_deg")])) for p in ids])
    C = np.array([[ex[p][k] for k in "XYZ"] for p in ids])
    g = b.ground
    pts = [p for p in dict.fromkeys(b.image.point_ids)
           if g.get(p) is not None and np.all(np.isfinite(g.XYZ_m[g.get(p)]))]
    net = Network(ids, R, C, pts, np.array([g.XYZ_m[g.get(p)] for p in pts]), frame="ground")
    res = adjust_bundle(b, net, robust="huber", reject_threshold=4.0)
    control = {p for p, r in zip(g.ids, g.roles) if r == "control"}
    assert not any(r.point in control for r in res.rejected)
    assert len(res.rejected) <= 4
    assert np.abs(res.network.C_m - C).max() < 0.3
    acc = accuracy(point_differences(res.network.point_ids, res.network.XYZ_m, g))
    assert max(acc.m_x, acc.m_y) < 0.03 and acc.m_z < 0.06
    (rays,) = with_code(res.warnings, "adjust.control_ray_sigma_optimistic")
    assert round(rays.figure("sigma_um"), 1) == 8.2


def test_only_the_worse_of_plan_and_height_goes_in_one_round():
    from aerotri.adjust.loop import _worst_axes

    assert _worst_axes([4.2, 1.0, 6.5]) == (2,)          # a height error bending the plan
    assert _worst_axes([1.0, 7.0, 4.5]) == (0, 1)
    assert _worst_axes([float("nan"), float("nan"), 5.0]) == (2,)   # a vertical point
    assert _worst_axes([5.0, 0.0, float("nan")]) == (0, 1)          # a horizontal point
