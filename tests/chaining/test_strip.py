"""Strip formation and orientation from model coordinates made from a truth (no RO)."""

import numpy as np
import pytest

from aerotri.accuracy import accuracy, summarize
from aerotri.block import GroundPoints
from aerotri.chaining.orient import orient_strip
from aerotri.chaining.polynomial import fit_polynomial, strip_axis
from aerotri.chaining.strip import connect_models
from aerotri.diagnostics import with_code
from aerotri.errors import AerotriError, DegenerateGeometryError
from aerotri.model import StereoModel

from .synth import make_block, truth_models


@pytest.mark.parametrize("westward", [(), (0,)])
@pytest.mark.parametrize("method,cp", [("similarity", None), ("polynomial2", (0, 3, 6)),
                                       ("polynomial3", (0, 2, 4, 6))])
def test_noise_free_strip_recovers_truth(westward, method, cp):
    syn = make_block(n_photos=7, westward=westward, control_photos=cp)
    sn = connect_models("1", truth_models(syn, "1"))
    assert len(sn.connections) == 5 and all(c.rms < 1e-12 for c in sn.connections)
    o = orient_strip(sn, syn.block.ground, method)
    s = summarize(o.check)
    assert s["n"] > 20
    assert max(s["max_xy"], s["max_z"]) < 1e-3          # metres
    # photos too: centres and rotations
    tr = syn.truth
    idx = [tr.photo_index(p) for p in o.network.photo_ids]
    np.testing.assert_allclose(o.network.C_m, tr.C_m[idx], atol=1e-6)
    np.testing.assert_allclose(o.network.R_photo_to_frame, tr.R_photo_to_frame[idx], atol=1e-9)
    if westward:
        R = o.network.R_photo_to_frame
        kappa = np.arctan2(-R[:, 0, 1], R[:, 0, 0])
        assert np.all(np.abs(np.abs(kappa) - np.pi) < 0.1)


def test_strip_frame_is_the_first_model_frame():
    syn = make_block(n_photos=4)
    ms = truth_models(syn, "1")
    sn = connect_models("1", ms)
    np.testing.assert_allclose(sn.network.C_m[0], 0, atol=1e-12)
    np.testing.assert_allclose(sn.network.C_m[1], ms[0].C_right, atol=1e-12)
    assert sn.transforms[0].scale == 1.0
    # truth base lengths vary: the scale of model k is base_k / base_0
    tr = syn.truth
    b = np.linalg.norm(np.diff(tr.C_m[:4], axis=0), axis=1)
    np.testing.assert_allclose([t.scale for t in sn.transforms], b / b[0], rtol=1e-10)


def test_connection_with_too_few_common_points_names_strip_and_models():
    syn = make_block(n_photos=5)
    ms = truth_models(syn, "1")
    m = ms[2]
    common = set(ms[1].point_ids) & set(m.point_ids)
    keep = [i for i, p in enumerate(m.point_ids) if p not in sorted(common)[1:]]
    ms[2] = StereoModel(m.strip, m.index, m.left, m.right, [m.point_ids[i] for i in keep],
                        m.XYZ[keep], m.C_left, m.C_right, m.R_left, m.R_right)
    with pytest.raises(DegenerateGeometryError) as e:
        connect_models("1", ms)
    msg = str(e.value)
    assert "strip 1" in msg and "model 2 (102-103)" in msg and "model 3 (103-104)" in msg
    assert "1 usable point" in msg
    assert isinstance(e.value, AerotriError)


def test_too_little_control_names_strip_and_models():
    syn = make_block(n_photos=5)
    sn = connect_models("1", truth_models(syn, "1"))
    g = syn.block.ground
    roles = list(g.roles)
    ctrl = [i for i, r in enumerate(roles) if r == "control"]
    for i in ctrl[2:]:
        roles[i] = "check"
    g2 = GroundPoints(g.ids, roles, g.XYZ_m, g.sigma_m)
    with pytest.raises(DegenerateGeometryError) as e:
        orient_strip(sn, g2)
    msg = str(e.value)
    assert "strip 1" in msg and "too little control" in msg and "model 1 (101-102)" in msg
    with pytest.raises(DegenerateGeometryError, match="strip 1.*polynomial3"):
        orient_strip(sn, g, "polynomial3")


def test_horizontal_and_vertical_control_enter():
    syn = make_block(n_photos=5)
    sn = connect_models("1", truth_models(syn, "1", noise_model=5e-5))
    g = syn.block.ground
    # corners of the strip vertical, the two ends of its centre line horizontal
    roles = [("horizontal" if p[1:3] == "01" else "vertical") if r == "control" else r
             for p, r in zip(g.ids, g.roles)]
    XYZ = np.array(g.XYZ_m)
    XYZ[[k for k, r in enumerate(roles) if r == "horizontal"], 2] = np.nan
    XYZ[np.ix_([k for k, r in enumerate(roles) if r == "vertical"], [0, 1])] = np.nan
    g2 = GroundPoints(g.ids, roles, XYZ, g.sigma_m)
    o = orient_strip(sn, g2)
    c = o.control
    assert set(c.roles) == {"horizontal", "vertical"}
    assert np.all(np.isnan(c.dXYZ_m[np.array(c.roles) == "horizontal", 2]))
    # the check errors are those of the model noise (5e-5 base lengths per coordinate,
    # amplified by the strip's geometry) and as good as with full control: the partial
    # control fixes the same similarity
    noise_m = 5e-5 * syn.base_m
    m = np.array([accuracy(o.check).m_x, accuracy(o.check).m_y, accuracy(o.check).m_z])
    full = accuracy(orient_strip(sn, g).check)
    assert np.all((0.7 * noise_m < m) & (m < 2.5 * noise_m)), (m, noise_m)
    np.testing.assert_allclose(m, [full.m_x, full.m_y, full.m_z], rtol=0.1)


def _mc(n_photos, control_photos, method, seeds=range(8), noise=7e-5):
    """RMS over seeds of check errors (horizontal, vertical), and per-point |error| with
    along-strip position."""
    out, pos, err = [], [], []
    for k in seeds:
        syn = make_block(n_photos=n_photos, control_photos=control_photos, seed=k)
        sn = connect_models("1", truth_models(syn, "1", noise_model=noise, seed=100 + k))
        o = orient_strip(sn, syn.block.ground, method)
        d = o.check
        out.append(np.sqrt(np.mean(d.dXYZ_m ** 2, axis=0)))
        pos.append(d.known_m[:, 0] / (syn.base_m * (n_photos - 1)))
        err.append(np.linalg.norm(d.dXYZ_m, axis=1))
    rms = np.sqrt(np.mean(np.array(out) ** 2, axis=0))
    return np.hypot(rms[0], rms[1]), rms[2], np.concatenate(pos), np.concatenate(err)


def test_errors_grow_along_the_strip_and_polynomials_reduce_them():
    """Classical behaviour of a chained strip (model noise only, no systematic error):
    the random walk of scale and azimuth transfer makes errors grow with strip length
    and peak away from the control; polynomials through intermediate control cut them."""
    short_xy, short_z, _, _ = _mc(5, None, "similarity")
    long_xy, long_z, pos, err = _mc(13, None, "similarity")
    assert long_xy > 1.8 * short_xy and long_z > 1.3 * short_z
    ends = (pos < 0.15) | (pos > 0.85)
    middle = (pos > 0.3) & (pos < 0.7)
    assert np.sqrt(np.mean(err[middle] ** 2)) > 1.5 * np.sqrt(np.mean(err[ends] ** 2))
    sim_xy, sim_z, _, _ = _mc(13, (0, 6, 12), "similarity")
    p2_xy, p2_z, _, _ = _mc(13, (0, 6, 12), "polynomial2")
    p3_xy, p3_z, _, _ = _mc(13, (0, 4, 8, 12), "polynomial3")
    assert p2_xy < 0.7 * sim_xy and p2_z < 0.9 * sim_z
    assert p3_xy < 0.7 * sim_xy and p3_z < 0.9 * sim_z
    assert sim_xy < long_xy          # intermediate control alone helps too


def test_polynomial_reproduces_its_own_form():
    """A deformation of exactly the classical form is removed to rounding."""
    rng = np.random.default_rng(4)
    XYZ = np.column_stack([rng.uniform(0, 5000, 30), rng.uniform(-600, 600, 30),
                           rng.uniform(-20, 20, 30)])
    o, ax, half = strip_axis(np.column_stack([np.linspace(0, 5000, 9), np.zeros(9)]))
    for deg in (2, 3):
        true = fit_polynomial(XYZ[:20], np.zeros((20, 3)), np.ones((20, 3)), deg, o, ax, half)
        true = type(true)(deg, true.origin, true.axis, true.half_length,
                          rng.normal(0, 0.3, deg + 1), rng.normal(0, 0.3, deg + 1),
                          rng.normal(0, 0.3, deg + 1), rng.normal(0, 0.3, deg))
        e = true.correction(XYZ)
        fit = fit_polynomial(XYZ, e, np.ones((30, 3)), deg, o, ax, half)
        np.testing.assert_allclose(fit.correction(XYZ), e, atol=1e-9)
        # the horizontal part is conformal to first order in v: d(du)/du = d(dv)/dv at v=0
        h = 1e-3
        p = np.array([[1000.0, 0.0, 0.0]])
        dU = (true.correction(p + [h, 0, 0]) - true.correction(p - [h, 0, 0])) / (2 * h)
        dV = (true.correction(p + [0, h, 0]) - true.correction(p - [0, h, 0])) / (2 * h)
        assert dU[0, 0] == pytest.approx(dV[0, 1], abs=1e-9)
        assert dU[0, 1] == pytest.approx(-dV[0, 0], abs=1e-9)


def test_a_bad_triple_overlap_point_is_warned_about():
    syn = make_block(n_photos=7, seed=2)
    ms = truth_models(syn, "1", noise_model=5e-5, seed=3)
    m = ms[3]
    common = sorted(set(ms[2].point_ids) & set(m.point_ids))
    XYZ = m.XYZ.copy()
    XYZ[m.point_ids.index(common[0])] += [0.0, 0.0, 0.01]       # 6 m at 1:8000
    ms[3] = StereoModel(m.strip, m.index, m.left, m.right, m.point_ids, XYZ, m.C_left,
                        m.C_right, m.R_left, m.R_right)
    sn = connect_models("1", ms)
    named = with_code(sn.warnings, "chaining.connection_downweighted",
                      "chaining.connection_outlier")
    assert any(w.models == ("1:3",) and w.strips == ("1",) for w in named), sn.warnings
    clean = connect_models("1", truth_models(syn, "1", noise_model=5e-5, seed=3))
    assert clean.warnings == ()
