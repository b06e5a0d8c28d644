"""Real blocks with their published solutions, adjusted from aerotri's own start values.

* ``lps_addis_rmk_strip``: a Zeiss RMK strip solved by ERDAS LPS (PROVENANCE.md); its
  ground control is poorly measured (y-parallaxes 38-105 um against an image sigma of
  8.25 um), so the RO rejection must not take the datum away;
* ``whu_strip_method_4photo``: 4 photos, 4 control points, 5 surveyed check points
  (expected.json: check RMS of an independent bundle).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from aerotri.diagnostics import codes, with_code
from aerotri.io.reader import read_block
from aerotri.pipeline.block import run_block, start_values
from aerotri.relative.block import orient_block
from aerotri.report.build import exterior_rows

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
LPS = REALDATA / "lps_addis_rmk_strip"
WHU = REALDATA / "whu_strip_method_4photo"


def _lps_expected():
    return json.loads((LPS / "expected.json").read_text())


def _eo_minus_lps(run, block):
    pub = _lps_expected()["published"]["exterior"]
    rows = {r["photo"]: r for r in exterior_rows(run, block)}
    dxyz, dang = [], []
    for p, e in pub.items():
        r = rows[p]
        dxyz.append([r[k + "_m"] - e[k] for k in ("X", "Y", "Z")])
        dang.append([3600 * (r[k + "_deg"] - e[k + "_deg"]) for k in ("omega", "phi", "kappa")])
    return np.abs(dxyz), np.abs(dang)


@pytest.mark.skipif(not LPS.is_dir(), reason="real data not present")
def test_lps_ro_keeps_the_control_of_each_model():
    b = read_block(LPS / "block")
    ro = orient_block(b)
    ctrl = {p for p, r in zip(b.ground.ids, b.ground.roles) if r == "control"}
    for m in ro:
        used = {p for p, u in zip(m.point_ids, m.result.used) if u}
        assert len(used & ctrl) >= 3, m
    kept = with_code(ro.warnings, "ro.control_kept")
    assert len(kept) == 2 and all(set(d.points) <= ctrl and d.models for d in kept)
    # the tie points' y-parallaxes fit the a-priori sigma: no data-driven tolerance here
    assert not with_code(ro.warnings, "ro.sigma_optimistic")


@pytest.mark.skipif(not LPS.is_dir(), reason="real data not present")
def test_lps_from_own_start_values_reproduces_lps_without_rejection():
    b = read_block(LPS / "block")
    net = start_values(b).network
    assert len(net.photo_ids) == 3 and len(net.point_ids) == 138
    run = run_block(b, initial=net, robust="none", reject_threshold=None)  # as LPS: plain LS
    tol = _lps_expected()["tolerances_suggested"]
    dxyz, dang = _eo_minus_lps(run, b)
    # PROVENANCE.md: 0.4 / 6.2 / 2.4 mm and 1.03" from LPS (LPS's own 6 mm / 1" tilt)
    assert dxyz.max() < tol["exterior_xyz_m"]
    assert dang.max() < tol["exterior_angles_arcsec"]
    a = run.accuracy
    assert max(a.m_x, a.m_y, a.m_z) < tol["tie_points_m"]
    assert 1.43 < run.result.sigma0 * 0.00825 / 0.025 < 1.45       # px


@pytest.mark.skipif(not LPS.is_dir(), reason="real data not present")
def test_lps_default_options_land_within_lps_precision():
    """Default options (Huber first round, snooping against a robust sigma0 per group of
    rays, the control kept): photo centres within decimetres and angles within tens of
    arc seconds of LPS's stored solution, its tie points within centimetres -- far inside
    the a-posteriori precision of this strip (tie points 25 / 32 / 59 cm: its control is
    measured to 0.1 mm on the film)."""
    b = read_block(LPS / "block")
    run = run_block(b)
    dxyz, dang = _eo_minus_lps(run, b)
    assert dxyz.max() < 0.3            # decimetres (measured 0.15 m)
    assert dang.max() < 30.0           # tens of arc seconds (measured 28")
    a = run.accuracy
    assert max(a.m_x, a.m_y, a.m_z) < 0.05     # centimetres (measured 1.1 / 1.5 / 3.1 cm)
    sig = np.asarray(run.result.predicted_sigma_m, float) * run.result.sigma0
    rms_sigma = np.sqrt(np.nanmean(sig ** 2, axis=0))
    assert np.all(np.array([a.m_x, a.m_y, a.m_z]) < 0.2 * rms_sigma)
    # no control point lost all its rays
    assert not any(r.point in {p for p, ro in zip(b.ground.ids, b.ground.roles)
                               if ro == "control"} for r in run.result.rejected)


@pytest.mark.skipif(not WHU.is_dir(), reason="real data not present")
def test_whu_strip_default_options_reproduce_the_reference_bundle():
    exp = json.loads((WHU / "expected.json").read_text())
    run = run_block(read_block(WHU / "block"))
    want = np.array(exp["tolerances_suggested"]["bundle_check_rms_m"])
    a = run.accuracy
    np.testing.assert_allclose([a.m_x, a.m_y, a.m_z], want,
                               atol=exp["tolerances_suggested"]["check_rms_tolerance_m"])
    assert not run.result.rejected


@pytest.mark.skipif(not LPS.is_dir(), reason="real data not present")
def test_lps_independent_models_keep_the_control_and_land_within_their_precision():
    """Independent models with default options: the model points of the (poorly measured)
    control are tested against their own variance component, as the bundle's control rays,
    and never all rejected.  Before, snooping against the tie points' sigma0 removed six
    control model points and the heights landed 1.37 m off (3 m at worst); now 0.39 m,
    inside the adjustment's own a-posteriori precision (0.74 m RMS in Z)."""
    b = read_block(LPS / "block")
    with warnings.catch_warnings():
        # no numpy warning on the way (the issue saw one with NaN predicted sigmas)
        warnings.simplefilter("error", RuntimeWarning)
        run = run_block(b, method="independent-models")
    assert run.result.converged
    assert np.all(np.isfinite(run.result.predicted_sigma_m))
    # the control is tested as in the bundle: every control point, none suspect here
    assert len(run.result.control_tests) == 6
    assert not any(t.suspect for t in run.result.control_tests)
    control = {p for p, ro in zip(b.ground.ids, b.ground.roles) if ro == "control"}
    assert not any(r.point in control for r in run.result.rejected)
    a = run.accuracy
    sig = np.asarray(run.result.predicted_sigma_m, float) * run.result.sigma0
    rms_sigma = np.sqrt(np.nanmean(sig ** 2, axis=0))
    assert np.all(np.array([a.m_x, a.m_y, a.m_z]) < rms_sigma)
    assert a.m_z < 0.6                   # measured 0.39 m; 1.37 m before


@pytest.mark.skipif(not (LPS.is_dir() and WHU.is_dir()), reason="real data not present")
def test_the_sigma0_advice_follows_the_evidence():
    """A bundle whose sigma0 is far above 1 (the LPS strip: 4.4, LPS's optimistic a-priori
    sigma) is tested: its residuals show no lens pattern and no affinity of each photo
    (Brown's parameters take up 8 %, none significant), so it is told that its a-priori
    sigma is optimistic, not to self-calibrate; one at sigma0 0.9 (the WHU strip) gets no
    advice."""
    lps = run_block(read_block(LPS / "block"))
    whu = run_block(read_block(WHU / "block"))
    assert lps.result.sigma0 > 3 and whu.result.sigma0 < 1.1
    lps_codes = codes(lps.initial_warnings)
    assert "bundle.sigma0_no_systematic_pattern" in lps_codes
    assert "bundle.sigma0_systematic_hint" not in lps_codes
    assert not any(c.startswith("bundle.sigma0_") for c in codes(whu.initial_warnings))
