import math

import numpy as np
import pytest

from aerotri.accuracy import PointDifferences, concat, point_differences, summarize
from aerotri.block import GroundPoints

NAN = float("nan")


def _ground():
    ids = ["c1", "h1", "v1", "k1", "k2"]
    roles = ["control", "horizontal", "vertical", "check", "check"]
    XYZ = [[0, 0, 0], [10, 20, NAN], [NAN, NAN, 5], [100, 200, 30], [-1, -2, -3]]
    return GroundPoints(ids, roles, XYZ, np.full((5, 3), 0.05))


def test_check_differences_order_and_values():
    g = _ground()
    ids = ["k2", "t9", "c1", "k1"]          # t9 is a tie point, c1 is control
    XYZ = np.array([[-1.1, -2.0, -2.7], [5, 5, 5], [0.2, 0, 0], [100.3, 199.6, 30.0]])
    d = point_differences(ids, XYZ, g)
    assert d.ids == ("k2", "k1")
    assert d.roles == ("check", "check")
    np.testing.assert_allclose(d.dXYZ_m, [[-0.1, 0.0, 0.3], [0.3, -0.4, 0.0]], atol=1e-12)
    np.testing.assert_allclose(d.known_m, [[-1, -2, -3], [100, 200, 30]])
    s = summarize(d)
    assert s["n"] == 2
    assert s["m_x"] == pytest.approx(math.sqrt((0.01 + 0.09) / 2))
    assert s["m_y"] == pytest.approx(math.sqrt(0.16 / 2))
    assert s["m_z"] == pytest.approx(math.sqrt(0.09 / 2))
    assert s["mean_x"] == pytest.approx(0.1)
    assert s["max_xy"] == pytest.approx(0.5)
    assert s["max_z"] == pytest.approx(0.3)


def test_partial_roles_give_nan_and_are_left_out():
    g = _ground()
    ids = ["c1", "h1", "v1"]
    XYZ = np.array([[0.1, 0.0, -0.2], [10.0, 20.3, 99.0], [7.0, 7.0, 5.4]])
    d = point_differences(ids, XYZ, g, roles=("control", "horizontal", "vertical"))
    assert d.roles == ("control", "horizontal", "vertical")
    assert np.isnan(d.dXYZ_m[1, 2]) and np.all(np.isnan(d.dXYZ_m[2, :2]))
    s = summarize(d)
    assert (s["n"], s["n_x"], s["n_y"], s["n_z"]) == (3, 2, 2, 2)
    assert s["m_x"] == pytest.approx(math.sqrt(0.01 / 2))
    assert s["m_y"] == pytest.approx(math.sqrt(0.09 / 2))
    assert s["m_z"] == pytest.approx(math.sqrt((0.04 + 0.16) / 2))
    # the vertical point has no horizontal difference
    assert s["max_xy"] == pytest.approx(0.3)
    assert s["max_z"] == pytest.approx(0.4)


def test_empty_and_no_ground():
    d = point_differences(["a"], [[1, 2, 3]], None)
    assert len(d) == 0
    s = summarize(d)
    assert s["n"] == 0 and math.isnan(s["m_x"]) and math.isnan(s["max_z"])


def test_concat_counts_once_per_part():
    g = _ground()
    a = point_differences(["k1"], [[100.1, 200, 30]], g)
    b = point_differences(["k1", "k2"], [[99.9, 200, 30], [-1, -2, -3]], g)
    c = concat([a, b])
    assert c.ids == ("k1", "k1", "k2")
    assert summarize(c)["n"] == 3
    assert summarize(c)["m_x"] == pytest.approx(math.sqrt(0.02 / 3))
    assert len(concat([])) == 0


def test_select_and_shape_validation():
    g = _ground()
    d = point_differences(["k1", "c1"], [[100, 200, 30], [0, 0, 0]], g,
                          roles=("check", "control"))
    assert d.select(["control"]).ids == ("c1",)
    with pytest.raises(ValueError):
        PointDifferences(("a",), ("check",), np.zeros((2, 3)), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError):
        point_differences(["a", "b"], [[0, 0, 0]], g)


def _diffs(d):
    d = np.asarray(d, float)
    ids = [f"p{i}" for i in range(len(d))]
    return PointDifferences(ids, ["check"] * len(d), d, np.zeros_like(d), d)


def test_far_check_points_names_the_point_off_the_others():
    from aerotri.accuracy import FAR_CHECK_FACTOR, far_check_points

    rng = np.random.default_rng(3)
    d = rng.normal(0.0, [0.05, 0.05, 0.10], (60, 3))
    d[7, 2] = 2.5                     # a height 25 sigma off
    d[11, :2] = np.nan                # a vertical point
    far = far_check_points(_diffs(d))
    assert far.index.tolist() == [7]
    # the spread is the points' own: MAD of 60 normal values is within ~20 % of sigma
    assert np.allclose(far.spread_m, [0.05, 0.05, 0.10], rtol=0.25)
    assert far.ratio[0, 2] > FAR_CHECK_FACTOR and np.all(far.ratio[0, :2] < 4)
    # a block-wide widening (systematic errors) names nobody: the scale follows it
    assert far_check_points(_diffs(rng.normal(0, 1.0, d.shape))).index.size == 0


def test_far_check_points_needs_enough_points():
    from aerotri.accuracy import FAR_CHECK_MIN_POINTS, far_check_points

    d = np.zeros((FAR_CHECK_MIN_POINTS - 1, 3)) + np.arange(FAR_CHECK_MIN_POINTS - 1)[:, None]
    d[0] = 100.0
    assert far_check_points(_diffs(d)).index.size == 0


def test_block_names_a_two_ray_check_point_with_a_blunder():
    # 5 % of the image coordinates 0.2 mm off: check point 01012 has two rays, one with a
    # blunder along the base: its height moves 2.3 m with nothing for a test to see, and
    # it alone makes the check RMS ten times the rest's
    from aerotri.diagnostics import with_code
    from aerotri.pipeline.block import run_block
    from aerotri.simulation import SimulationConfig, simulate

    sim = simulate(SimulationConfig(sigma_mm=0.005, seed=1, n_strips=3, photos_per_strip=8,
                                    blunder_rate=0.05, blunder_mm=0.2))
    assert "01012" in {b.point for b in sim.truth.blunders}
    run = run_block(sim.block)
    (far,) = with_code(run.initial_warnings, "accuracy.far_check_points")
    assert "01012" in far.points and "01012 (2 rays:" in far.message
    assert far.figure("m_z_m_without") < 0.2 * run.accuracy.m_z


def test_a_bundle_far_from_any_solution_is_refused_not_reported():
    # corners and height chains at 10 % x 1 mm blunders (seed 1): strip chaining fails,
    # block growing starts far off, and LM stalls; that was exit 0 with check errors of
    # kilometres and a self-calibration hint.  Before the loop put back the observations
    # that fit (issue 23), LM stalled at image residuals of 2.6 mm and the run was refused
    # as implausible (solution.implausible, above 1 % of the format); it now stalls at
    # 1.2 mm, below that share, and the verdict refuses it: not converged, naming the
    # chaining failure as the likely cause, and sigma0 absurd.
    from aerotri.pipeline.block import run_block
    from aerotri.simulation import preset, simulate

    sim = simulate(preset("area5", control="corners-chains", blunder_rate=0.1,
                          blunder_mm=1.0, seed=1))
    run = run_block(sim.block)
    assert not run.verdict.ok
    assert {"verdict.not_converged", "verdict.sigma0_absurd"} <= set(run.verdict.codes)
    (nc,) = [f for f in run.verdict.failures if f.code == "verdict.not_converged"]
    assert "strip chaining failed at strip(s) 1, and block growing" in nc.message
    assert nc.strips == ("1",)
    assert run.accuracy.m_y > 100.0         # what an accepted result would have reported
