"""GNSS/IMU-aided bundle: recovery of shifts, drifts and boresight, datum defects, weak
corrections, start values, factor derivatives (aerotri/adjust/gnss.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aerotri.adjust import gnss as G
from aerotri.diagnostics import codes, with_code
from aerotri.errors import DegenerateGeometryError
from aerotri.pipeline.block import run_block, start_values
from aerotri.simulation import SimulationConfig, simulate

DRIFTING = dict(gnss=True, gnss_shift_m=0.3, gnss_drift_m_per_s=0.01,
                gnss_lever_arm_m=(0.1, 0.2, 1.5), n_strips=4, photos_per_strip=10,
                n_check=20, seed=3)


@pytest.fixture(scope="module")
def chains_imu():
    cfg = SimulationConfig(control="corners-chains", imu=True,
                           imu_boresight_deg=(0.05, -0.03, 0.1), **DRIFTING)
    sim = simulate(cfg)
    return sim, run_block(sim.block, gnss="shift-drift")


@pytest.fixture(scope="module")
def chains():
    sim = simulate(SimulationConfig(control="corners-chains", **DRIFTING))
    return sim, {m: run_block(sim.block, gnss=m) for m in ("shift", "shift-drift")}


def _z(est, sd, truth):
    return np.abs(np.asarray(est) - np.asarray(truth)) / np.asarray(sd)


def test_shift_drift_boresight_recovered_within_3_sigma(chains_imu):
    sim, run = chains_imu
    t, g = sim.navigation_truth, run.result.gnss
    assert g.mode == "shift-drift" and g.time_unit == "s"
    assert np.all(_z(g.shift_m, g.shift_sigma_m, t.shift_m) < 3)
    assert np.all(_z(g.drift_m, g.drift_sigma_m, t.drift_m_per_s) < 3)
    assert np.all(_z(g.boresight_rad, g.boresight_sigma_rad, t.boresight_rad) < 3)
    # the estimates say something: sigmas well below the simulated sizes
    assert np.all(g.drift_sigma_m < 0.005) and np.all(g.boresight_sigma_rad < np.radians(0.01))
    # sigma0 near 1: the GNSS/IMU noise models match the simulation
    assert 0.8 < run.result.sigma0 < 1.2
    assert g.correlation.shape == (4 * 6 + 3, 4 * 6 + 3)
    assert np.allclose(np.diagonal(g.correlation), 1.0)


def test_shift_only_on_drifting_data_is_worse(chains):
    _, runs = chains
    a_sd, a_s = runs["shift-drift"].accuracy, runs["shift"].accuracy
    m = {k: np.sqrt(a.m_x ** 2 + a.m_y ** 2 + a.m_z ** 2) for k, a in (("sd", a_sd),
                                                                      ("s", a_s))}
    assert m["s"] > 1.5 * m["sd"]
    assert runs["shift"].result.sigma0 > runs["shift-drift"].result.sigma0 + 0.1


def test_corners_alone_warn_weak_corrections_and_name_the_fix():
    sim = simulate(SimulationConfig(control="corners", **DRIFTING))
    run = run_block(sim.block, gnss="shift-drift")   # chaining alone refuses this block
    w = with_code(run.result.warnings, "gnss.weak_correction")
    assert w and w[0].strips and w[0].figure("sigma_end_max_m") > 0
    assert "both ends of every strip" in w[0].message and "cross strips" in w[0].message
    assert with_code(run.initial_warnings, "start.gnss", "start.gnss_imu")


def test_corners_with_chains_do_not_warn(chains_imu):
    assert not with_code(chains_imu[1].result.warnings, "gnss.weak_correction")


def test_no_control_reports_what_the_datum_lacks():
    sim = simulate(SimulationConfig(control="none", **DRIFTING))
    start = start_values(sim.block)       # no control: pieces on the GNSS
    init, notes = start.network, start.warnings
    assert with_code(notes, "start.gnss")
    with pytest.raises(DegenerateGeometryError, match="translation undetermined") as e:
        run_block(sim.block, gnss="shift", initial=init)
    assert e.value.code == "gnss.shift_needs_control"
    with pytest.raises(DegenerateGeometryError, match="control alone") as e:
        run_block(sim.block, gnss="shift-drift", initial=init)
    assert e.value.code == "gnss.drift_needs_control"
    run = run_block(sim.block, initial=init)       # auto without control: none
    assert run.result.gnss.mode == "none"
    assert with_code(run.result.warnings, "gnss.datum_without_control")
    # the shifts of 0.3 m per strip go into the block undetected: decimetres
    assert 0.05 < run.accuracy.m_z < 2.0


def test_auto_is_shift_with_control_when_the_data_do_not_drift():
    sim = simulate(SimulationConfig(control="corners-chains",
                                    **{**DRIFTING, "gnss_drift_m_per_s": 0.0}))
    run = run_block(sim.block)
    assert run.result.gnss.mode == "shift"
    assert {"gnss.mode_chosen", "gnss.drift_not_significant"} <= set(codes(run.initial_warnings))
    (chosen,) = with_code(run.initial_warnings, "gnss.mode_chosen")
    assert chosen.figure("mode") == "shift"
    (test,) = with_code(run.initial_warnings, "gnss.drift_not_significant")
    assert test.figure("p_value") > 0.01


def test_auto_chooses_shift_drift_when_the_data_drift(chains):
    sim, runs = chains
    test = G.drift_test(runs["shift"].result, runs["shift-drift"].result)
    assert test.q == 12 and test.significant and test.F > 10
    run = run_block(sim.block)
    assert run.result.gnss.mode == "shift-drift"
    (chosen,) = with_code(run.initial_warnings, "gnss.drift_chosen")
    assert chosen.figure("F") == pytest.approx(test.F)
    np.testing.assert_allclose(run.result.network.XYZ_m,
                               runs["shift-drift"].result.network.XYZ_m, atol=1e-6)


def test_drift_test_is_fishers_f():
    from types import SimpleNamespace as NS

    from scipy.stats import f as fisher

    drift = NS(sigma0=1.0, redundancy=400, gnss=NS(drift_m=np.zeros((4, 3))))
    shift = NS(sigma0=np.sqrt((400 + 12 * 2.0) / 412), redundancy=412)
    t = G.drift_test(shift, drift)
    # chi2 424 against 400: F = (24 / 12) / (400 / 400) = 2
    assert t.q == 12 and t.redundancy == 400
    assert t.F == pytest.approx(2.0, rel=1e-12)
    assert t.p_value == pytest.approx(fisher.sf(2.0, 12, 400), rel=1e-12)
    assert not t.significant and G.drift_test(
        NS(sigma0=1.2, redundancy=412), drift).significant


def test_drift_test_on_different_rejections_is_the_drift_solutions_own():
    # the shift solution's snooping took out what the drift did to the images: its chi2
    # fell, and the chi2 difference said "no drift" (F 0.0) on a block drifting 0.3 m per
    # strip; on different observations the test is d^T Sigma^-1 d / q of the drifts
    from types import SimpleNamespace as NS

    from scipy.stats import f as fisher

    rng = np.random.default_rng(5)
    d = rng.normal(0, 1, (2, 3))
    A = rng.normal(0, 1, (6, 6))
    cov = A @ A.T + 6 * np.eye(6)
    s = np.sqrt(np.diag(cov))
    names = [f"{c}_{a}[{k}]" for k in "12" for c in ("shift", "drift") for a in "XYZ"]
    corr = np.eye(len(names))
    at = [names.index(f"drift_{a}[{k}]") for k in "12" for a in "XYZ"]
    corr[np.ix_(at, at)] = cov / np.outer(s, s)
    g = NS(strip_ids=("1", "2"), parameter_names=tuple(names), correlation=corr,
           drift_m=d, drift_sigma_m=s.reshape(2, 3))
    rej = [NS(photo="a", point=str(k)) for k in range(30)]
    drift = NS(sigma0=1.0, redundancy=500, gnss=g, rejected=rej[:5])
    shift = NS(sigma0=0.99, redundancy=480, rejected=rej)
    t = G.drift_test(shift, drift)
    expect = d.reshape(-1) @ np.linalg.solve(cov, d.reshape(-1)) / 6
    assert t.kind == "wald" and t.q == 6
    assert t.F == pytest.approx(expect, rel=1e-10)
    assert t.p_value == pytest.approx(fisher.sf(expect, 6, 500), rel=1e-10)
    same = G.drift_test(NS(sigma0=0.99, redundancy=480, rejected=rej[:5]), drift)
    assert same.kind == "lr"


def test_auto_says_the_data_drift_where_the_shift_model_rejected_the_drift():
    from aerotri.simulation import preset

    sim = simulate(preset("area5", control="corners", gnss=True, gnss_sigma_xy_m=0.05,
                          gnss_sigma_z_m=0.08, gnss_shift_m=0.3, gnss_drift_m_per_s=0.005,
                          gnss_lever_arm_m=(0.0, 0.0, 1.5)))
    run = run_block(sim.block)
    (w,) = with_code(run.initial_warnings, "gnss.drift_undetermined")
    assert w.figure("p_value") < 1e-3                # was F 0.0, p 1.0: "not significant"
    assert not run.verdict.ok                         # the shift solution carries the drift


def test_noise_free_recovery():
    cfg = SimulationConfig(control="corners-chains", imu=True, sigma_mm=0.0,
                           imu_sigma_deg=0.0, imu_boresight_deg=(0.05, -0.03, 0.1),
                           **DRIFTING)
    sim = simulate(cfg)
    nav, t = sim.block.navigation, sim.navigation_truth
    # exact antenna positions: truth + lever arm + shift + drift (the simulator's noise off)
    tr = sim.truth
    A = tr.C_m + np.einsum("nij,j->ni", tr.R_photo_to_ground, t.lever_arm_m)
    times = nav.gnss.time_s
    for k, st in enumerate(sim.block.strips):
        rows = [tr.photo_ids.index(p) for p in st.photos]
        A[rows] += t.shift_m[k] + (times[rows] - times[rows].mean())[:, None] * t.drift_m_per_s[k]
    block = dataclasses.replace(sim.block, navigation=dataclasses.replace(
        nav, gnss=dataclasses.replace(nav.gnss, XYZ_m=A)))
    run = run_block(block, gnss="shift-drift", robust="none", reject_threshold=None)
    g = run.result.gnss
    # ~1e-6 m: LM stops when the cost drops by less than 1e-12 (absolute), which in the
    # weakest direction (the common Y shift of the strips, sigma 0.12 m) leaves ~2e-6 m
    assert np.max(np.abs(g.shift_m - t.shift_m)) < 5e-6
    assert np.max(np.abs(g.drift_m - t.drift_m_per_s)) < 1e-7
    assert np.max(np.abs(g.boresight_rad - t.boresight_rad)) < 1e-8
    assert np.max(np.abs(run.check.dXYZ_m)) < 5e-6


def test_factor_jacobians_match_finite_differences():
    import gtsam

    rng = np.random.default_rng(1)
    pose = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0, 0.3, 3)), rng.normal(0, 100, 3))
    B = gtsam.Rot3.Expmap(rng.normal(0, 0.01, 3))
    corr = rng.normal(0, 0.3, 6)
    lever, A, t = np.array([0.1, -0.2, 1.5]), rng.normal(0, 100, 3), 7.5
    Rm = gtsam.Rot3.Expmap(rng.normal(0, 0.3, 3)).matrix()
    for keys, fn, vals in (((1, 2), G._gnss_error(lever, A, t, 6), (pose, corr)),
                           ((1, 3), G._imu_error(Rm), (pose, B))):
        v = gtsam.Values()
        v.insert(keys[0], vals[0])
        v.insert(keys[1], vals[1])
        f = gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(3), list(keys), fn)
        J = f.linearize(v).jacobian()[0]
        num = np.zeros_like(J)
        col = 0
        for k, val in zip(keys, vals):
            dim = 6 if k == 1 else (len(val) if isinstance(val, np.ndarray) else 3)
            for a in range(dim):
                d = np.zeros(dim)
                d[a] = 1e-6
                e = []
                for sgn in (1, -1):
                    w = gtsam.Values(v)
                    w.update(k, _retract(v, k, sgn * d))
                    e.append(f.unwhitenedError(w))
                num[:, col] = (e[0] - e[1]) / 2e-6
                col += 1
        assert np.allclose(J, num, atol=1e-5), (J, num)


def _retract(values, key, delta):
    try:
        return values.atPose3(key).retract(delta)
    except RuntimeError:
        pass
    try:
        return values.atRot3(key).retract(delta)
    except RuntimeError:
        return values.atVector(key) + delta


def test_block_in_a_crs_recovers_the_shifts():
    # gnss.csv in the CRS goes through the same localization as the control
    cfg = SimulationConfig(control="corners-chains", crs="EPSG:28404",
                           origin_lonlat_h=(21.0, 55.0), **{**DRIFTING, "n_strips": 3,
                                                            "photos_per_strip": 8,
                                                            "n_check": 10})
    sim = simulate(cfg)
    run = run_block(sim.block, gnss="shift-drift")
    t, g = sim.navigation_truth, run.result.gnss
    assert np.all(_z(g.shift_m, g.shift_sigma_m, t.shift_m) < 3)
    assert np.all(_z(g.drift_m, g.drift_sigma_m, t.drift_m_per_s) < 3)
    assert run.accuracy.m_z < 0.2


def test_photos_without_gnss_are_resected_and_adjusted():
    sim = simulate(SimulationConfig(control="corners-chains", imu=True,
                                    **{**DRIFTING, "n_strips": 3, "photos_per_strip": 8}))
    nav = sim.block.navigation
    keep = [i for i, p in enumerate(nav.gnss.photo_ids) if p not in ("1003", "2005")]
    g = nav.gnss
    gnss = type(g)(tuple(g.photo_ids[i] for i in keep), g.XYZ_m[keep], g.sigma_m[keep],
                   g.time_s[keep])
    block = dataclasses.replace(sim.block, navigation=dataclasses.replace(nav, gnss=gnss))
    run = run_block(block, gnss="shift-drift")
    assert len(run.result.network.photo_ids) == 24
    assert len(run.result.gnss.photo_ids) == 22
    assert run.accuracy.m_z < 0.2


def test_a_gnss_blunder_is_named():
    sim = simulate(SimulationConfig(control="corners-chains",
                                    **{**DRIFTING, "n_strips": 3, "photos_per_strip": 8}))
    nav = sim.block.navigation
    A = np.array(nav.gnss.XYZ_m)
    A[nav.gnss.get("2004"), 2] += 2.0          # a 2 m height blunder (a cycle slip)
    block = dataclasses.replace(sim.block, navigation=dataclasses.replace(
        nav, gnss=dataclasses.replace(nav.gnss, XYZ_m=A)))
    w = with_code(run_block(block, gnss="shift-drift").result.warnings, "gnss.suspect_position")
    assert w and "2004" in w[0].photos and w[0].figure("max_residual_m") > 1
    assert not with_code(run_block(sim.block, gnss="shift-drift").result.warnings,
                         "gnss.suspect_position")


def test_a_strip_with_one_gnss_photo_cannot_drift(chains):
    sim, _ = chains
    nav = sim.block.navigation
    keep = [i for i, p in enumerate(nav.gnss.photo_ids) if not p.startswith("3")
            or p == "3001"]
    g = nav.gnss
    gnss = type(g)(tuple(g.photo_ids[i] for i in keep), g.XYZ_m[keep], g.sigma_m[keep],
                   g.time_s[keep])
    block = dataclasses.replace(sim.block, navigation=dataclasses.replace(nav, gnss=gnss))
    with pytest.raises(DegenerateGeometryError, match=r"strip\(s\) 3 have fewer than two") as e:
        run_block(block, gnss="shift-drift")
    assert e.value.code == "gnss.drift_strip_too_short" and e.value.strips == ("3",)


def test_gnss_imu_with_self_calibration():
    # the self-calibration's factors find the points among GNSS/IMU variables too
    from aerotri.adjust.selfcal import SelfCalOptions

    sim = simulate(SimulationConfig(control="corners-chains", imu=True, **DRIFTING))
    plain = run_block(sim.block, gnss="shift-drift")
    run = run_block(sim.block, gnss="shift-drift",
                    calibrate=SelfCalOptions("brown:k1", select="flag"))
    assert run.result.gnss.mode == "shift-drift" and len(run.result.calibration) == 1
    # no lens error simulated: k1 insignificant, the block as without it
    assert abs(run.result.calibration[0].t[0]) < 3
    assert abs(run.accuracy.m_z - plain.accuracy.m_z) < 0.2 * plain.accuracy.m_z
