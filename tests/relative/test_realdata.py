"""Real test sets with published answers (../shared/realdata, see each PROVENANCE.md).

All are dependent (2nd-system) relative orientations solved by unweighted coplanarity:
``lobanov`` + ``equal`` weights in the dependent system must give the published digits.
The right image's rotation is compared through the matrix: the ENGO and DeWitt answers
are omega-phi-kappa of ``Rx Ry Rz`` (:func:`aerotri.geometry.rotations.matrix_to_opk`); the WHU
answer's (phi, omega, kappa) are ``Ry(-phi) Rx(omega) Rz(kappa)``, i.e. exactly the
Soviet (alpha_r, omega_r, kappa_r), with u, v = b_y, b_z.
"""

from pathlib import Path

import numpy as np
import pytest
from conftest import REALDATA

from aerotri.geometry.rotations import matrix_to_opk
from aerotri.relative import ROOptions, solve_pair

REAL = REALDATA
DEP = ROOptions(method="lobanov", system="dependent", weights="equal", reject="none",
                init="zero")
pytestmark = pytest.mark.skipif(not REAL.exists(), reason="real data not available")


def _block_pair(path):
    from aerotri.io.reader import read_block
    b = read_block(path)
    ids, xl, xr = b.pair("L", "R")
    return ids, xl, xr, b.camera_of("L").f_mm


def _dep(res, bx):
    opk = np.rad2deg(matrix_to_opk(res.R_right))
    return (res.elements["b_y"] * bx, res.elements["b_z"] * bx, *opk)


def test_engo431():
    ids, xl, xr, f = _block_pair(REAL / "engo431_ro_testdata" / "block")
    r = solve_pair(xl, xr, f, DEP, point_ids=ids)
    assert r.ok
    by, bz, om, ph, ka = _dep(r, 92.0)
    # published: by 5.0455 bz 2.1725 mm, omega 0.4392, phi 1.508, kappa 3.1575 deg
    assert round(by, 4) == 5.0455 and round(bz, 4) == 2.1725
    assert round(om, 4) == 0.4392 and round(ph, 3) == 1.508 and round(ka, 4) == 3.1575
    lp = solve_pair(xl, xr, f, ROOptions(method="lpi", system="dependent", weights="equal",
                                         reject="none"), point_ids=ids)
    d = np.abs(np.array(_dep(lp, 92.0)) - [by, bz, om, ph, ka])
    assert np.all(d[:2] < 0.002) and np.all(d[2:] < 0.001)   # lpi: another scaling


@pytest.mark.parametrize("name, bx, coplanarity, dewitt, tol_mm, tol_deg", [
    ("block_relor_sample", 91.9825, (-1.7192, -3.8105, 2.4078, 0.5550, -0.2053),
     (-1.7187, 148.3025 - 152.113, 2.4077, 0.5550, -0.2053), 0.001, 0.0002),
    ("block_relor_variantB", 91.9740, None,
     (-1.7346, 148.3015 - 152.113, 2.4099, 0.5516, -0.2067), 0.002, 0.0005),
])
def test_dewitt_relor(name, bx, coplanarity, dewitt, tol_mm, tol_deg):
    ids, xl, xr, f = _block_pair(REAL / "wolf_dewitt_samples" / name)
    r = solve_pair(xl, xr, f, DEP, point_ids=ids)
    assert r.ok
    got = np.array(_dep(r, bx))
    if coplanarity is not None:        # the unweighted-coplanarity digits of PROVENANCE
        np.testing.assert_allclose(np.round(got, 4), coplanarity, atol=1e-9)
    d = np.abs(got - dewitt)           # DeWitt's collinearity RO (another estimator)
    assert np.all(d[:2] < tol_mm) and np.all(d[2:] < tol_deg), d


def _whu(path_l, path_r):
    def load(p):
        lines = Path(p).read_text().split("\n")
        f, x0, y0 = map(float, lines[0].split()[:3])
        pts = {}
        for line in lines[1:]:
            if line.strip():
                i, x, y = line.split()
                pts[i] = (float(x) - x0, float(y) - y0)
        return f, pts
    f, left = load(path_l)
    _, right = load(path_r)
    ids = [k for k in left if k in right]
    return ids, np.array([left[k] for k in ids]), np.array([right[k] for k in ids]), f


def test_whu_319_320():
    d = REAL / "whu_2strip_6photo_block" / "pair_319_320"
    ids, xl, xr, f = _whu(d / "ro_0320.txt", d / "ro_0319.txt")      # left = 320
    r = solve_pair(xl, xr, f, DEP, point_ids=ids)
    got = np.array(list(r.elements.values()))      # alpha_r, omega_r, kappa_r, b_y, b_z
    np.testing.assert_allclose(got, [0.000574, -0.003455, 0.000674, 0.005503, -0.013208],
                               atol=2e-6)
    np.testing.assert_allclose(np.round(got, 4), [0.0006, -0.0035, 0.0007, 0.0055, -0.0132],
                               atol=1e-12)


def test_whu_second_measurement():
    p = REAL / "whu_2strip_6photo_block" / "pair_320_319_second_measurement"
    rows = [line.split() for line in (p / "RelativeOrientation.txt").read_text().split("\n")[3:]
            if line.strip()]
    f = 153.84
    xl = np.array([[float(r[1]) - 0.011, float(r[2]) - 0.002] for r in rows])
    xr = np.array([[float(r[3]) - 0.011, float(r[4]) - 0.002] for r in rows])
    r = solve_pair(xl, xr, f, DEP, point_ids=[r[0] for r in rows])
    got = np.array(list(r.elements.values()))
    np.testing.assert_allclose(
        got, [0.000515573, -0.00329459, 0.000466548, 0.0050186, -0.0131513], atol=2e-6)


@pytest.mark.parametrize("method", ["lpi", "lobanov"])
def test_propagated_weights_give_the_rigorous_solutions(method):
    """With propagated weights both conditions reproduce the rigorous (collinearity /
    Gauss-Helmert) answers quoted in PROVENANCE.md, and sigma0 / sqrt(2) is the published
    sigma0 of an image coordinate."""
    o = ROOptions(method=method, system="dependent", weights="propagated", reject="none")
    ids, xl, xr, f = _block_pair(REAL / "engo431_ro_testdata" / "block")
    r = solve_pair(xl, xr, f, o, point_ids=ids)
    np.testing.assert_allclose(np.round(_dep(r, 92.0), 4),
                               [5.0450, 2.1724, 0.4394, 1.5080, 3.1576], atol=1e-9)
    assert round(r.sigma0_mm / np.sqrt(2), 4) == 0.0085
    for name, bx, dewitt, s0 in (
            ("block_relor_sample", 91.9825, [-1.7187, -3.8105, 2.4077, 0.5550, -0.2053],
             0.0045),
            ("block_relor_variantB", 91.9740, [-1.7346, -3.8115, 2.4099, 0.5516, -0.2067],
             0.0118)):
        ids, xl, xr, f = _block_pair(REAL / "wolf_dewitt_samples" / name)
        r = solve_pair(xl, xr, f, o, point_ids=ids)
        np.testing.assert_allclose(np.round(_dep(r, bx), 4), dewitt, atol=1e-9)
        assert round(r.sigma0_mm / np.sqrt(2), 4) == s0
