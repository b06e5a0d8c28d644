"""Free networks (``datum="free"``, ``"free-centres"``): the shape equals a minimal-control
solution's, the covariances are those of the minimum-trace datum, checked against an
explicit S-transformation of an independently built normal matrix."""

from __future__ import annotations

import numpy as np
import pytest
from adjust_synth import make_block, perturb, without_control

from aerotri.adjust.bundle import adjust_bundle
from aerotri.adjust.datum import (
    choose_datum,
    gauge_points,
    gauge_poses,
    inner_similarity,
    s_transform,
)
from aerotri.block import Block, GroundPoints
from aerotri.diagnostics import with_code
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.collinearity import project_mm
from aerotri.geometry.rotations import rot_x, rot_y, rot_z
from aerotri.geometry.similarity import umeyama
from aerotri.network import Network
from aerotri.pipeline.block import run_block

LS = dict(robust="none", reject_threshold=0)


def _minimal_control(syn):
    """The synthetic block with exactly 7 control coordinates (two full points far apart,
    one height off their line) and every other ground point a check point: a minimal
    datum, which fixes the gauge and leaves the shape to the images."""
    b, t = syn.block, syn.truth
    X = t.XYZ_m
    a = int(np.argmin(X[:, 0] + X[:, 1]))
    c = int(np.argmax(X[:, 0] + X[:, 1]))
    d = int(np.argmax(X[:, 0] - X[:, 1]))
    ids = [t.point_ids[k] for k in (a, c, d)]
    known = X[[a, c, d]].copy()
    known[2, :2] = np.nan
    ground = GroundPoints(tuple(ids), ("control", "control", "vertical"), known,
                          np.full((3, 3), 0.01))
    return Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, ground)


def _without_ground(syn):
    b = syn.block
    return Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, None)


@pytest.fixture(scope="module")
def noisy():
    syn = make_block(n_strips=2, n_photos=4, sigma_mm=0.005, seed=3)
    return syn, perturb(syn.truth, seed=4, angle_rad=0.005, centre_m=2.0, point_m=1.0)


def test_free_network_equals_minimal_control_after_a_similarity(noisy):
    syn, start = noisy
    ctrl = adjust_bundle(_minimal_control(syn), start, datum="control", covariance="none",
                         **LS)
    free = adjust_bundle(_without_ground(syn), start, datum="free", covariance="none", **LS)
    assert not with_code(free.warnings, "datum.auto_free")      # asked for, not chosen
    (said,) = with_code(free.warnings, "datum.free")              # which datum, said
    assert "minimum-trace datum over all points" in said.message
    a, b = free.network, ctrl.network
    pts = [p for p in a.point_ids if p in set(b.point_ids)]
    xa = a.XYZ_m[[a.point_index(p) for p in pts]]
    xb = b.XYZ_m[[b.point_index(p) for p in pts]]
    src = np.vstack([xa, a.C_m])
    dst = np.vstack([xb, b.C_m[[b.photo_index(p) for p in a.photo_ids]]])
    s, R, T = umeyama(src, dst)
    err = np.abs(T + s * src @ R.T - dst).max()
    assert err < 1e-6, err
    # the same residuals, the same redundancy (7 gauge parameters against 7 control rows)
    assert free.redundancy == ctrl.redundancy
    np.testing.assert_allclose(free.sigma0, ctrl.sigma0, rtol=1e-6)
    # the minimum-norm datum: no similarity left between the adjusted points and the start
    X0 = start.XYZ_m[[start.point_index(p) for p in a.point_ids]]
    s1, R1, T1 = inner_similarity(a.XYZ_m, X0)
    assert abs(s1 - 1) < 1e-9 and np.abs(R1 - np.eye(3)).max() < 1e-9
    assert np.abs(T1).max() < 1e-6


def _normal_matrix(res, block):
    """Normal matrix of the image observations at the result, built here by central
    differences in an independent parameterisation: per photo a world-frame rotation
    increment (R' = Rx Ry Rz R) and the centre, per point its coordinates."""
    net = res.network
    ok = np.isfinite(res.residuals[:, 0])
    pi = np.array([net.photo_index(p) for p in res.residual_photo])[ok]
    qi = np.array([net.point_index(p) for p in res.residual_point])[ok]
    n_ph, n_pt = len(net.photo_ids), len(net.point_ids)
    f = np.array([block.camera_of(p).f_mm for p in net.photo_ids])[pi]
    sigma = np.array([block.camera_of(p).sigma_mm for p in net.photo_ids])[pi]
    n = 6 * n_ph + 3 * n_pt
    A = np.zeros((2 * len(pi), n))
    h = 1e-6
    for k in range(n):
        vals = []
        for sgn in (1.0, -1.0):
            R, C, X = net.R_photo_to_frame.copy(), net.C_m.copy(), net.XYZ_m.copy()
            if k < 6 * n_ph:
                i, a = divmod(k, 6)
                if a < 3:
                    e = np.zeros(3)
                    e[a] = sgn * h
                    R[i] = rot_x(e[0]) @ rot_y(e[1]) @ rot_z(e[2]) @ R[i]
                else:
                    C[i, a - 3] += sgn * h
            else:
                j, a = divmod(k - 6 * n_ph, 3)
                X[j, a] += sgn * h
            vals.append(project_mm(R[pi], C[pi], X[qi], f))
        A[:, k] = ((vals[0] - vals[1]) / (2 * h) / sigma[:, None]).ravel()
    return A.T @ A, net


def _gauge(net):
    """The 7 gauge vectors in the test's parameterisation (rotation, centre per photo)."""
    n_ph = len(net.photo_ids)
    G = np.zeros((6 * n_ph + 3 * len(net.point_ids), 7))
    for i in range(n_ph):
        G[6 * i:6 * i + 3, 3:6] = np.eye(3)
    G[:6 * n_ph].reshape(n_ph, 6, 7)[:, 3:] = gauge_points(net.C_m)
    G[6 * n_ph:] = gauge_points(net.XYZ_m).reshape(-1, 7)
    return G


@pytest.mark.parametrize("datum", ["free", "free-centres"])
def test_free_covariances_are_the_minimum_trace_datum(noisy, datum):
    syn, start = noisy
    blk = _without_ground(syn)
    res = adjust_bundle(blk, start, datum=datum, covariance="all", **LS)
    N, net = _normal_matrix(res, blk)
    G = _gauge(net)
    n_ph = len(net.photo_ids)
    # the 7 gauge vectors are the null space of the normal matrix
    ev = np.linalg.eigvalsh(N)
    assert np.all(np.abs(ev[:7]) < 1e-15 * ev[-1]) and ev[7] > 1e-12 * ev[-1]
    assert np.abs(N @ G).max() < 1e-6 * np.abs(N).max() * np.abs(G).max()
    w = np.zeros(len(G))
    if datum == "free":
        w[6 * n_ph:] = 1.0
    else:
        w[:6 * n_ph].reshape(n_ph, 6)[:, 3:] = 1.0
    # another datum's covariance: minimal constraints (photo 0 fixed, one centre
    # coordinate of photo 1: B G regular), a generalised inverse of N
    B = np.zeros((7, len(G)))
    B[np.arange(6), np.arange(6)] = 1.0
    B[6, 6 + 3 + int(np.argmax(np.abs(net.C_m[1] - net.C_m[0])))] = 1.0
    assert abs(np.linalg.det(B @ G)) > 0
    Qany = np.linalg.inv(N + B.T @ B * np.abs(N).max())
    np.testing.assert_allclose(N @ Qany @ N, N, atol=1e-6 * np.abs(N).max())
    Q = s_transform(Qany, G, w)
    sig = np.sqrt(np.diagonal(Q)[6 * n_ph:].reshape(-1, 3))
    order = [net.point_index(p) for p in res.predicted_ids]
    np.testing.assert_allclose(res.predicted_sigma_m, sig[order], rtol=1e-4)
    # the minimum over datums: other inner-constraint weights give a larger trace over
    # the datum's unknowns
    tr = float(np.sum(w * np.diagonal(Q)))
    rng = np.random.default_rng(0)
    for _ in range(5):
        other = s_transform(Qany, G, w * rng.uniform(0.1, 10.0, len(w)))
        assert float(np.sum(w * np.diagonal(other))) >= tr * (1 - 1e-9)
    # the pseudo-inverse is the W = I case
    np.testing.assert_allclose(s_transform(Qany, G), np.linalg.pinv(N), atol=1e-6 * np.abs(
        np.linalg.pinv(N)).max())
    assert np.all(np.isfinite(res.photo_sigma))


def test_gauge_poses_follow_a_similarity_of_the_frame():
    """gtsam's Pose3 tangent (R' = R Exp(w), t' = t + R v) of a small similarity of the
    frame is G @ p (first order)."""
    rng = np.random.default_rng(1)
    Rc = rot_x(0.3) @ rot_y(-0.2) @ rot_z(1.0)
    C = np.array([10.0, -4.0, 7.0])
    p = rng.normal(0, 1e-6, 7)
    dR = rot_x(p[3]) @ rot_y(p[4]) @ rot_z(p[5])
    R2 = dR @ Rc
    C2 = C + p[:3] + np.cross(p[3:6], C) + p[6] * C
    w = Rc.T @ R2
    w_vec = np.array([w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]]) / 2
    v = Rc.T @ (C2 - C)
    np.testing.assert_allclose(np.r_[w_vec, v], gauge_poses(Rc[None], C[None])[0] @ p,
                               atol=1e-11)


def test_auto_datum_is_said(noisy):
    syn, start = noisy
    assert choose_datum(syn.block, "auto") == ("control", None)
    d, why = choose_datum(_without_ground(syn), "auto")
    assert d == "free" and why.code == "datum.auto_free"
    res = adjust_bundle(_without_ground(syn), start, covariance="none", **LS)
    assert with_code(res.warnings, "datum.auto_free")
    # with the control: the free network adjusts the control points as tie points, said
    res = adjust_bundle(syn.block, start, datum="free", covariance="none", **LS)
    assert with_code(res.warnings, "datum.control_not_used")


def test_free_network_in_two_parts_refused():
    syn = make_block(n_strips=3, n_photos=4, tie_between=False)
    with pytest.raises(DegenerateGeometryError) as e:
        adjust_bundle(_without_ground(syn), perturb(syn.truth), datum="free", **LS)
    assert e.value.code == "datum.free_parts"


def test_behind_camera_in_given_start_values_left_out_and_named(noisy):
    syn, _ = noisy
    blk = without_control(syn)                 # exterior.csv for every photo
    start = perturb(syn.truth, seed=5, angle_rad=0.002, centre_m=0.5, point_m=0.5)
    j = len(start.point_ids) // 2
    X = start.XYZ_m.copy()
    X[j, 2] = 3000.0                           # above every camera: behind each photo
    start = Network(start.photo_ids, start.R_photo_to_frame, start.C_m, start.point_ids, X)
    res = adjust_bundle(blk, start, datum="free", covariance="none", **LS)
    (w,) = with_code(res.warnings, "adjust.behind_camera_start")
    assert w.points == (start.point_ids[j],) and w.figure("n_behind") >= 2
    assert start.point_ids[j] not in res.network.point_ids
    assert res.converged and res.sigma0 < 1.5


def test_run_block_without_control_is_a_free_network(noisy):
    """No control, no centre priors, no CRS: ``auto`` adjusts a free network and says so;
    the check points are compared in the frame of the start values (here the truth)."""
    syn, _ = noisy
    run = run_block(without_control(syn), robust="none", reject_threshold=0,
                    covariance="none")
    assert with_code(run.initial_warnings, "datum.auto_free")
    assert run.options.datum == "free" and run.verdict.ok
    a = run.accuracy
    assert a.n > 10 and max(a.m_x, a.m_y, a.m_z) < 0.5


def test_a_relative_orientation_project_starts_in_a_models_frame():
    """No control, GNSS or exterior.csv at all (a block measured for relative orientation):
    the free network starts in the frame of its strongest model (its base the unit), grows
    the other photos from it, and its shape is the truth's: noise-free, the adjusted points
    equal the true ones after a 7-parameter similarity to 1e-6 of the block."""
    syn = make_block(n_strips=2, n_photos=5, sigma_mm=0.0, seed=3)
    b = syn.block
    blk = Block(b.name, b.cameras, b.photo_camera, b.strips, b.image, None, None)
    run = run_block(blk, robust="none", reject_threshold=0, covariance="none")
    assert run.options.datum == "free" and run.verdict.ok
    (seed,) = with_code(run.initial_warnings, "start.model_frame")
    assert len(seed.photos) == 2
    net, t = run.result.network, syn.truth
    assert set(net.photo_ids) == set(t.photo_ids)
    ids = [p for p in t.point_ids if p in set(net.point_ids)]
    assert len(ids) > 0.9 * len(t.point_ids)
    X = net.XYZ_m[[net.point_ids.index(p) for p in ids]]
    T = t.XYZ_m[[t.point_ids.index(p) for p in ids]]
    sc, R, tr = umeyama(X, T)
    fit = tr + sc * X @ np.asarray(R).T
    ext = np.ptp(T, axis=0).max()
    assert np.abs(fit - T).max() < 1e-6 * ext
    assert np.ptp(X, axis=0).max() < 50          # model units (base 1), not metres


def test_convergent_block_is_not_a_strip():
    """One "strip" of convergent photos (close range) gets no single-strip calibration
    warning; an aerial strip does."""
    from aerotri.adjust.selfcal import SelfCalOptions
    from aerotri.adjust.verdict import is_convergent, single_strip_calibration
    from aerotri.geometry.rotations import opk_to_matrix

    syn = make_block(n_strips=1, n_photos=5)
    cal = SelfCalOptions("brown:k1")
    assert not is_convergent(syn.truth)
    assert single_strip_calibration(syn.block, cal, syn.truth)
    # eight photos on a ring, each turned 45 degrees towards the centre
    R = np.array([opk_to_matrix(0.0, 0.0, a) @ opk_to_matrix(0.0, np.radians(45), 0.0)
                  for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)])
    ring = Network(tuple(str(i) for i in range(8)), R, np.zeros((8, 3)), (), np.zeros((0, 3)))
    assert is_convergent(ring)
    assert single_strip_calibration(syn.block, cal, ring) == ()


def test_calibrate_bal_is_brown_normalised_by_f():
    """``--calibrate bal``: dc, k1, k2 with r0 = f, so that the radial terms are BAL's
    ``x (1 + k1 |x/f|^2 + k2 |x/f|^4)``."""
    from aerotri.adjust.calibration import corrections, model_for_camera, parse_calibrate

    assert parse_calibrate("bal")[1] == ("dc", "k1", "k2")
    m = model_for_camera("bal", 4.0, (10.0, 8.0), r0_mm=7.0)
    assert m.r0_mm == 4.0 and m.names == ("dc", "k1", "k2")
    xy = np.array([[1.0, -2.0], [3.0, 0.5]])
    k1, k2 = -0.12, 0.03
    p2 = np.sum((xy / 4.0) ** 2, axis=1, keepdims=True)
    np.testing.assert_allclose(corrections([0.0, k1, k2], xy, m), xy * (k1 * p2 + k2 * p2 ** 2))


def test_weak_points_do_not_stop_the_calibration_covariances(monkeypatch):
    """A point seen only from one centre (two photos of a rig at one position) leaves its
    depth undetermined: gtsam's marginals find the normal equations singular.  The
    calibration's sigmas are computed without it, and it is named (issue 26: BAL's Ladybug
    rig)."""
    from aerotri.adjust.selfcal import SelfCalOptions, adjust_selfcal
    from aerotri.block import ImageObservations, Strip

    syn = make_block(n_strips=2, n_photos=4, sigma_mm=0.005, seed=3)
    b, t = syn.block, syn.truth
    rng = np.random.default_rng(7)
    i0 = 0
    R0, C0 = t.R_photo_to_frame[i0], t.C_m[i0]
    Rd = R0 @ rot_z(0.05)                                    # the rig's second camera
    f = b.camera_of(t.photo_ids[i0]).f_mm
    img = b.image
    on0 = np.flatnonzero(img.photo_idx == img.photo_ids.index(t.photo_ids[i0]))
    Xw = C0 + R0 @ np.array([10.0, 5.0, -800.0])             # the weak point
    X = np.vstack([t.XYZ_m[[t.point_index(img.point_ids[q]) for q in img.point_idx[on0]]],
                   [Xw]])
    xy_d = project_mm(np.repeat(Rd[None], len(X), 0), np.repeat(C0[None], len(X), 0), X, f)
    xy_w0 = project_mm(R0[None], C0[None], Xw[None], f)
    photo_ids = img.photo_ids + ("dup",)
    point_ids = img.point_ids + ("w",)
    pidx = np.r_[img.photo_idx, np.full(len(X), len(photo_ids) - 1), img.photo_ids.index(
        t.photo_ids[i0])]
    qidx = np.r_[img.point_idx, img.point_idx[on0], len(point_ids) - 1, len(point_ids) - 1]
    xy = np.vstack([img.xy_mm, xy_d + rng.normal(0, 0.005, xy_d.shape), xy_w0])
    image = ImageObservations(photo_ids, point_ids, pidx, qidx, xy)
    strips = (Strip(b.strips[0].id, b.strips[0].photos + ("dup",)),) + b.strips[1:]
    blk = Block(b.name, b.cameras, {**b.photo_camera, "dup": "c"}, strips, image, b.ground)
    start = Network(t.photo_ids + ("dup",), np.vstack([t.R_photo_to_frame, Rd[None]]),
                    np.vstack([t.C_m, C0[None]]), t.point_ids + ("w",),
                    np.vstack([t.XYZ_m, Xw[None] + [0.0, 0.0, 5.0]]))

    import gtsam

    # gtsam factors this tiny block despite the rank-2 point (rounding leaves a positive
    # pivot); on Ladybug it does not: the refusal is simulated for graphs holding point w
    real = gtsam.Marginals
    w_key = len(start.point_ids) - 1       # the adjustment's key of w (its last point)

    def marginals(graph, values):
        keys = {k for i in range(graph.size()) for k in graph.at(i).keys()}
        if w_key in keys:
            raise RuntimeError("IndeterminateSystemException (simulated)")
        return real(graph, values)

    monkeypatch.setattr(gtsam, "Marginals", marginals)
    res = adjust_selfcal(blk, start, calibrate=SelfCalOptions("brown:k1", select="flag"),
                         covariance="none", **LS)
    assert res.network.point_ids[-1] == "w"
    (w,) = with_code(res.warnings, "selfcal.weak_points_left_out")
    assert w.figure("n_points") == 1
    (cc,) = res.calibration
    assert np.all(np.isfinite(cc.sigma)) and cc.sigma[0] > 0


def test_a_far_weak_point_does_not_move_the_free_datum(noisy):
    """A point seen from two neighbouring photos with rays 0.3 degree apart (115 km below
    them) has a barely determined depth: started 50 km off, it ends far from where it
    began.  The free datum's inner constraints leave it out (named): the other points and
    photos are where they are without it, to the little its rays add.  (A similarity
    fitted over every point moved the block by 554 m; on Ladybug with the cameras
    calibrated it shrank it 10^5 times.)"""
    from aerotri.block import ImageObservations

    syn, start = noisy
    blk = _without_ground(syn)
    t, img = syn.truth, blk.image
    i0, i1 = img.photo_ids.index(t.photo_ids[0]), img.photo_ids.index(t.photo_ids[1])
    C = t.C_m[[i0, i1]]
    Xw = C.mean(axis=0) - [0.0, 0.0, 200 * np.linalg.norm(C[1] - C[0])]
    f = blk.camera_of(t.photo_ids[0]).f_mm
    xy = project_mm(t.R_photo_to_frame[[i0, i1]], C, np.repeat(Xw[None], 2, 0), f)
    xy += np.random.default_rng(11).normal(0, 0.005, xy.shape)
    image = ImageObservations(img.photo_ids, img.point_ids + ("w",),
                              np.r_[img.photo_idx, i0, i1],
                              np.r_[img.point_idx, len(img.point_ids), len(img.point_ids)],
                              np.vstack([img.xy_mm, xy]))
    weak = Block(blk.name, blk.cameras, blk.photo_camera, blk.strips, image, None)
    s_w = Network(start.photo_ids, start.R_photo_to_frame, start.C_m,
                  start.point_ids + ("w",), np.vstack([start.XYZ_m, Xw + [0, 0, -5e4]]))
    with_w = adjust_bundle(weak, s_w, datum="free", covariance="none", **LS)
    without = adjust_bundle(blk, start, datum="free", covariance="none", **LS)
    (said,) = with_code(with_w.warnings, "datum.free_weak_points")
    assert said.points == ("w",) and said.figure("n_weak") == 1
    assert not with_code(without.warnings, "datum.free_weak_points")
    a, b = with_w.network, without.network
    moved = np.linalg.norm(a.XYZ_m[a.point_index("w")] - s_w.XYZ_m[-1])
    assert moved > 1000.0                      # it went far: a fit over it would follow
    pts = list(b.point_ids)
    d = a.XYZ_m[[a.point_index(p) for p in pts]] - b.XYZ_m
    assert np.abs(d).max() < 0.05, np.abs(d).max()
    assert np.abs(a.C_m - b.C_m).max() < 0.05
