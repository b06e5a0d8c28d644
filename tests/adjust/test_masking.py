"""Blunder handling without masking (issue 23, item 2): points whose failing ray cannot be
told apart go whole, rejected observations that fit the final solution are put back."""

from dataclasses import replace

import numpy as np
import pytest

from aerotri.accuracy import CHECK_ROLES, point_differences
from aerotri.adjust import loop
from aerotri.adjust.bundle import adjust_bundle
from aerotri.adjust.loop import Residuals, adjust_test_reject, restorable
from aerotri.adjust.result import Rejection
from aerotri.adjust.robust import second_largest_per_point, unlocalisable
from aerotri.network import Network
from aerotri.pipeline.block import run_block
from aerotri.simulation import SimulationConfig, preset, simulate


def _truth(sim) -> Network:
    t = sim.truth
    return Network(t.photo_ids, t.R_photo_to_ground, t.C_m, t.point_ids, t.XYZ_m,
                   frame="ground")


def _sized(sim, seed, lo=0.1, hi=0.5):
    """The block with every blunder rescaled to a size uniform in [lo, hi] mm (as
    benchmarks/blunder_reliability.py does)."""
    img = sim.block.image
    rng = np.random.default_rng([seed, 23])
    pid = {p: i for i, p in enumerate(img.photo_ids)}
    qid = {q: j for j, q in enumerate(img.point_ids)}
    b = sim.truth.blunders
    rows = [int(np.flatnonzero((img.photo_idx == pid[x.photo])
                               & (img.point_idx == qid[x.point]))[0]) for x in b]
    d = np.array([[x.dx_mm, x.dy_mm] for x in b])
    xy = np.array(img.xy_mm, float)
    xy[rows] += d * (rng.uniform(lo, hi, len(b)) / np.linalg.norm(d, axis=1) - 1.0)[:, None]
    return replace(sim.block, image=replace(img, xy_mm=xy))


def _own_clean_rms(run, block, bad_points, ids=None):
    net = run.result.network
    d = point_differences(net.point_ids, net.XYZ_m, block.ground, roles=CHECK_ROLES)
    keep = [k for k, p in enumerate(d.ids) if p not in bad_points
            and (ids is None or p in ids)]
    v = np.asarray(d.dXYZ_m, float)[keep]
    return float(np.sqrt(np.nanmean(np.sum(v ** 2, axis=1)))), [d.ids[k] for k in keep]


def _cfg(rate, seed):
    return SimulationConfig(name="b3x8", n_strips=3, photos_per_strip=8, seed=seed,
                            sigma_mm=0.005, blunder_rate=rate, blunder_mm=1.0)


@pytest.mark.parametrize("seed", [1, 5])
def test_3x8_block_at_3_percent_finds_every_blunder_on_3_ray_points(seed):
    # the masking of issue 23: with the pipeline's start values, seed 5 rejected the good
    # third ray of 02005 (w 15.6, as large as the blunder's on 1002: three rays of one
    # strip have a single redundancy along the base) and the blunder stayed on two rays;
    # seed 1 lost 01013 and 07009 that way (check RMS 1.17x)
    sim = simulate(_cfg(0.03, seed))
    block = _sized(sim, seed)
    run = run_block(block, covariance="none")
    img = block.image
    rays = np.bincount(img.point_idx, minlength=len(img.point_ids))
    n_rays = dict(zip(img.point_ids, rays))
    rejected = {(r.photo, r.point) for r in run.result.rejected}
    on3 = [(b.photo, b.point) for b in sim.truth.blunders if n_rays[b.point] >= 3]
    assert len(on3) >= 5
    assert [k for k in on3 if k not in rejected] == []
    if seed == 5:
        from aerotri.diagnostics import with_code
        (said,) = with_code(run.result.warnings, "adjust.blunder_not_localised")
        assert "02005" in said.points
    clean_sim = simulate(_cfg(0.0, seed))
    clean = run_block(clean_sim.block, covariance="none")
    bad = {b.point for b in sim.truth.blunders}
    rms, ids = _own_clean_rms(run, block, bad)
    rms_clean, _ = _own_clean_rms(clean, clean_sim.block, bad, set(ids))
    assert len(ids) >= 5
    assert rms <= 1.5 * rms_clean


@pytest.mark.slow
@pytest.mark.parametrize("area", ["area1", "area5"])
def test_sample_areas_at_5_percent_stay_within_1_5x(area):
    base = preset(area)
    sim = simulate(replace(base, seed=base.seed + 1, blunder_rate=0.05, blunder_mm=1.0))
    block = _sized(sim, 1)
    run = run_block(block, initial=_truth(sim), covariance="none")
    clean_sim = simulate(replace(base, seed=base.seed + 1, blunder_rate=0.0))
    clean = run_block(clean_sim.block, initial=_truth(clean_sim), covariance="none")
    bad = {b.point for b in sim.truth.blunders}
    rms, ids = _own_clean_rms(run, block, bad)
    rms_clean, _ = _own_clean_rms(clean, clean_sim.block, bad, set(ids))
    assert rms <= 1.5 * rms_clean


def test_second_largest_per_point():
    w = np.array([3.0, 7.0, 5.0, 1.0, np.nan, 9.0])
    point = np.array([0, 0, 0, 1, 1, 2])
    active = np.array([True, True, True, True, True, False])
    first, second = second_largest_per_point(w, point, active, 4)
    assert first.tolist()[:2] == [7.0, 1.0] and second[0] == 5.0
    assert second[1] == -np.inf                 # NaN is no second value
    assert first[2] == -np.inf and first[3] == -np.inf   # inactive, no observation


def test_unlocalisable_takes_a_3_ray_point_with_equal_w_whole():
    # point 0: three rays with w 6.0, 5.9, 5.8 (one along-base redundancy: no ray can be
    # blamed); point 1: three rays, one clearly worst; point 2: four rays with a tie
    w = np.array([6.0, 5.9, 5.8, 9.0, 2.0, 1.0, 7.0, 6.9, 1.0, 1.0])
    point = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2, 2])
    active = np.ones(10, bool)
    whole = unlocalisable(np.array([0, 3, 6]), w, point, active, 3, 0.95)
    assert whole.tolist() == [0, 1, 2]
    # only the eligible (tie-point) rows; a point with a ray already out has 2 left
    assert unlocalisable(np.array([0]), w, point, active, 3, 0.95,
                         eligible=np.zeros(10, bool)).size == 0
    active[2] = False
    assert unlocalisable(np.array([0]), w, point, active, 3, 0.95).size == 0


class _Direct:
    """k direct 3-D observations of each unknown point (y = X + e, sigma 1): the point's
    normal equations are the whole adjustment, so its local h is exact."""

    def __init__(self, y, point):
        self.y, self.obs_unknown = np.asarray(y, float), np.asarray(point)
        self.n_unknowns = int(self.obs_unknown.max()) + 1
        self.obs_group = np.arange(len(self.y))
        self.active = np.ones(len(self.y), bool)
        self.X = np.zeros((self.n_unknowns, 3))

    def optimise(self, kernel):
        for j in range(self.n_unknowns):
            self.X[j] = self.y[self.active & (self.obs_unknown == j)].mean(axis=0)
        return loop.Solve(1, 0.0, 0.0)

    def residuals(self):
        v = self.y - self.X[self.obs_unknown]
        n = 3 * int(self.active.sum()) - 3 * self.n_unknowns
        return Residuals(v, float(np.sum(v[self.active] ** 2)), n)

    def point_jacobians(self):
        return np.repeat(np.eye(3)[None], len(self.y), 0)

    def prior_information(self):
        return np.zeros((self.n_unknowns, 3, 3))

    def reject(self, rows, w, round_):
        self.active[rows] = False
        return [Rejection("p", str(r), float(w[r]), round_) for r in rows]

    def restore(self, rows):
        self.active[rows] = True


def test_restorable_w_is_the_w_the_observation_has_once_put_back():
    # leave-one-out: v_out = v_in / r, r = 1 - 1/k, so |v_out| / sqrt(1 + 1/(k-1)) is the
    # normalised residual of the observation back in the adjustment
    rng = np.random.default_rng(3)
    y = rng.standard_normal((6, 3))
    prob = _Direct(y, np.zeros(6, int))
    prob.active[2] = False
    prob.optimise("none")
    res = prob.residuals()
    s0 = np.ones(6)
    assert restorable(prob, res, s0, 10.0, [2], np.zeros(6, bool)).tolist() == [2]
    h = 1.0 / 5.0
    w_out = np.max(np.abs(res.whitened[2]) / np.sqrt(1 + h))
    prob.active[2] = True
    prob.optimise("none")
    v_in = prob.residuals().whitened[2]
    w_in = np.max(np.abs(v_in) / np.sqrt(1 - 1 / 6))
    assert w_out == pytest.approx(w_in, rel=1e-12)
    prob.active[2] = False
    prob.optimise("none")
    # under the threshold it comes back, above it not; a row put back once is final
    assert restorable(prob, res, s0, 0.999 * w_out, [2], np.zeros(6, bool)).size == 0
    assert restorable(prob, res, s0, 10.0, [2], np.ones(6, bool)).size == 0


def test_loop_puts_a_good_observation_back():
    y = np.zeros((8, 3))
    y[:4] += [[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, -0.1, 0.0]]
    y[4:] = [5.0, 5.0, 5.0] + 0.1 * np.eye(3)[[0, 1, 2, 0]]
    y[7] += [30.0, 0.0, 0.0]                 # a blunder on point 1 (sigma 1)
    prob = _Direct(y, np.repeat([0, 1], 4))
    calls = []

    def forced(problem, w, act, control, thr0, thr, tie=None):
        # the first test takes a good observation (row 0) beside the blunder
        if not calls:
            calls.append(1)
            return "reject", np.array([0, 7])
        return orig(problem, w, act, control, thr0, thr, tie)

    orig = loop._decide
    loop._decide = forced
    try:
        out = adjust_test_reject(prob, "none", 4.0, 10)
    finally:
        loop._decide = orig
    assert prob.active.tolist() == [True] * 7 + [False]
    assert [r.point for r in out.rejected] == ["7"]
    np.testing.assert_allclose(prob.X[0], y[:4].mean(axis=0), atol=1e-15)


def test_bundle_restores_a_good_observation_and_ends_at_the_adjustment_without_it(
        monkeypatch):
    # the demo block (no blunders): force the rejection of one good ray in the first
    # least-squares round; the restoration puts it back and the bundle ends where least
    # squares of every observation does
    sim = simulate(preset("demo"))
    ref = adjust_bundle(sim.block, _truth(sim), covariance="none", robust="none",
                        reject_threshold=None)
    orig = loop._decide
    seen = []

    def forced(problem, w, act, control, thr0, thr, tie=None):
        if thr == thr0 and not seen:             # the first least-squares test
            seen.append(1)
            return "reject", np.array([5])
        return orig(problem, w, act, control, thr0, thr, tie)

    monkeypatch.setattr(loop, "_decide", forced)
    res = adjust_bundle(sim.block, _truth(sim), covariance="none")
    assert seen and res.rejected == ()
    (said,) = [w for w in res.warnings if w.code == "adjust.observations_restored"]
    assert "were put back" in said.message
    assert res.n_observations == ref.n_observations
    # to the convergence of Levenberg-Marquardt (relative error decrease 1e-8): 2e-8 m
    # in coordinates of 1e4 m
    np.testing.assert_allclose(res.network.XYZ_m, ref.network.XYZ_m, atol=1e-7, rtol=0)
    np.testing.assert_allclose(res.network.C_m, ref.network.C_m, atol=1e-7, rtol=0)
