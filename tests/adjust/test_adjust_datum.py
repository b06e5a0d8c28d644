"""Datum checks by geometry (aerotri.adjust.datum) and through adjust_bundle."""

from dataclasses import replace

import numpy as np
import pytest

from aerotri.adjust.bundle import adjust_bundle
from aerotri.adjust.datum import check_control_geometry
from aerotri.block import GroundPoints
from aerotri.diagnostics import with_code
from aerotri.errors import DegenerateGeometryError
from aerotri.network import Network
from aerotri.simulation import SimulationConfig, simulate

S = np.full(3, 0.05)


def _grid(n=20, extent=1000.0):
    g = np.linspace(0, extent, n)
    X, Y = np.meshgrid(g, g)
    return np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])


def _rows(xyz, role="control"):
    return [(j, role, np.asarray(x, float), S) for j, x in enumerate(xyz)]


def _ids(n):
    return [f"p{j}" for j in range(n)]


def test_good_control_passes_quietly():
    pts = _grid()
    ctrl = np.array([[0, 0, 0], [1000, 0, 0], [0, 1000, 0], [1000, 1000, 0.0]])
    X = np.vstack([ctrl, pts])
    assert check_control_geometry(_ids(len(X)), _rows(ctrl), X) == []


def test_collinear_height_control_refused_naming_points():
    pts = _grid()
    ctrl = np.array([[0, 500, 0], [300, 500, 0], [700, 500.0, 0], [1000, 500.2, 0]])
    X = np.vstack([ctrl, pts])
    with pytest.raises(DegenerateGeometryError, match=r"p0, p1, p2, p3 lies on one line") as e:
        check_control_geometry(_ids(len(X)), _rows(ctrl), X)
    assert e.value.code == "datum.control_collinear"
    assert e.value.points == ("p0", "p1", "p2", "p3") and e.value.figures["across_m"] < 1


def test_collinear_height_control_carried_by_centre_priors():
    pts = _grid()
    ctrl = np.array([[0, 500, 0], [300, 500, 0], [700, 500.0, 0]])
    C = np.array([[0, 0, 800], [1000, 0, 800], [500, 1000, 800.0]])
    X = np.vstack([ctrl, pts])
    check_control_geometry(_ids(len(X)), _rows(ctrl), X, centre_xyz_m=C)


def test_nearly_collinear_height_control_warns():
    pts = _grid()
    ctrl = np.array([[0, 500, 0], [500, 550, 0], [1000, 500.0, 0]])
    X = np.vstack([ctrl, pts])
    w = check_control_geometry(_ids(len(X)), _rows(ctrl), X)
    assert [d.code for d in w] == ["datum.control_nearly_collinear"]
    assert w[0].points == ("p0", "p1", "p2") and 0 < w[0].figure("across_m") < 100


def test_plan_control_too_close_refused_and_weak_warned():
    pts = _grid()
    ctrl = np.array([[500, 500, 0], [503, 501, 0]])
    X = np.vstack([ctrl, pts])
    with pytest.raises(DegenerateGeometryError, match="spans only 3.16 m") as e:
        check_control_geometry(_ids(len(X)), _rows(ctrl, "horizontal"), X)
    assert e.value.code == "datum.plan_control_too_close"
    assert e.value.figures["span_m"] == pytest.approx(np.hypot(3, 1))
    ctrl = np.array([[500, 500, 0], [550, 500, 0]])
    X = np.vstack([ctrl, pts])
    w = check_control_geometry(_ids(len(X)), _rows(ctrl, "horizontal"), X)
    assert [d.code for d in w] == ["datum.plan_control_close"]
    assert w[0].points == ("p0", "p1") and w[0].figure("span_m") == pytest.approx(50)


def test_absurd_and_far_control():
    pts = _grid()
    ctrl = np.array([[0, 0, 0], [1000, 0, 0], [0, 1000, 0], [1e30, 1000, 0.0]])
    X = np.vstack([ctrl, pts])
    with pytest.raises(DegenerateGeometryError, match="p3 lie .* m from the block") as e:
        check_control_geometry(_ids(len(X)), _rows(ctrl), X)
    assert e.value.code == "datum.control_absurd" and e.value.points == ("p3",)
    ctrl[3, 0] = np.nan
    with pytest.raises(DegenerateGeometryError, match="not a finite number") as e:
        check_control_geometry(_ids(len(X)), _rows(ctrl), X)
    assert e.value.code == "datum.control_not_finite" and e.value.points == ("p3",)
    ctrl[3] = [5000, 5000, 0]
    w = check_control_geometry(_ids(len(X)), _rows(ctrl), X)
    assert [d.code for d in w] == ["datum.control_far"] and w[0].points == ("p3",)


def _truth_network(sim):
    t = sim.truth
    return Network(t.photo_ids, t.R_photo_to_ground, t.C_m, t.point_ids, t.XYZ_m,
                   frame="ground")


def test_bundle_refuses_control_on_one_line():
    # the full control at the start of every strip (a line across the strips) only: the
    # block could roll about that line
    sim = simulate(SimulationConfig(seed=5, n_strips=3, photos_per_strip=6, n_check=10))
    b = sim.block
    g = b.ground
    x0 = np.nanmin(g.XYZ_m[:, 0][np.array(g.roles) == "control"])
    line = {p for p, r, x in zip(g.ids, g.roles, g.XYZ_m) if r == "control" and x[0] < x0 + 50}
    assert len(line) == 4
    roles = tuple(r if r != "control" or p in line else "check" for p, r in zip(g.ids, g.roles))
    b2 = replace(b, ground=GroundPoints(g.ids, roles, g.XYZ_m, g.sigma_m))
    with pytest.raises(DegenerateGeometryError, match="lies on one line"):
        adjust_bundle(b2, _truth_network(sim), covariance="none", robust="none",
                      reject_threshold=None)
    # the good control adjusts without a datum warning
    res = adjust_bundle(b, _truth_network(sim), covariance="none", robust="none",
                        reject_threshold=None)
    assert not with_code(res.warnings, "datum")


def test_bundle_refuses_a_control_coordinate_of_1e30():
    # the reader refuses such a value; the adjustment must too (blocks built in code)
    sim = simulate(SimulationConfig(seed=5, n_strips=3, photos_per_strip=6, n_check=10))
    g = sim.block.ground
    k = g.roles.index("control")
    xyz = np.array(g.XYZ_m, float)
    xyz[k, 0] = 1e30
    b2 = replace(sim.block, ground=GroundPoints(g.ids, g.roles, xyz, g.sigma_m))
    with pytest.raises(DegenerateGeometryError, match=f"{g.ids[k]} lie .* from the block"):
        adjust_bundle(b2, _truth_network(sim), covariance="none", robust="none",
                      reject_threshold=None)


def _strip_centres(n=8, base=600.0, wiggle=5.0, H=800.0):
    """Projection centres of one strip: along X, a few metres off the line."""
    rng = np.random.default_rng(0)
    return np.column_stack([np.arange(n) * base, rng.normal(0, wiggle, n),
                            H + rng.normal(0, wiggle, n)])


def test_centre_priors_on_one_line_refused_unless_attitudes_or_height_control_fix_the_roll():
    pts = _grid(extent=4200.0)
    C = _strip_centres()
    with pytest.raises(DegenerateGeometryError, match=r"8 projection-centre priors, all "
                                                      r"within .* can roll about that line") as e:
        check_control_geometry(_ids(len(pts)), [], pts, centre_xyz_m=C)
    assert e.value.code == "datum.centres_collinear" and e.value.figures["centres"] == 8
    # observed attitudes (IMU) fix the tilts
    assert check_control_geometry(_ids(len(pts)), [], pts, centre_xyz_m=C,
                                  attitude_priors=True) == []
    # one height control point well off the flight line fixes the roll
    off = [(0, "vertical", np.array([np.nan, np.nan, 0.0]), S)]
    pts_off = pts.copy()
    pts_off[0] = [2100.0, 1500.0, 0.0]
    assert check_control_geometry(_ids(len(pts)), off, pts_off, centre_xyz_m=C) == []
    # two strips of centres: off one line by half the strip spacing (weak below 10 %)
    C2 = np.vstack([C, C + [0, 1000.0, 0]])
    assert check_control_geometry(_ids(len(pts)), [], pts, centre_xyz_m=C2) == []


def test_bundle_refuses_a_single_strip_on_projection_centres_alone():
    # one strip, no ground control, exterior.csv centres as priors: the adjustment had
    # check errors of 5.9 m in Y and 3.3 m in Z and no word about the roll
    from aerotri.block import Exterior
    from aerotri.geometry.rotations import matrix_to_opk

    sim = simulate(SimulationConfig(n_strips=1, photos_per_strip=8, sigma_mm=0.005, seed=1,
                                    n_check=10))
    g, t = sim.block.ground, sim.truth
    ext = Exterior(t.photo_ids, t.C_m, np.array([matrix_to_opk(R)
                                                 for R in t.R_photo_to_ground]))
    b2 = replace(sim.block, ground=GroundPoints(g.ids, ("check",) * len(g.ids), g.XYZ_m,
                                                g.sigma_m), exterior=ext)
    with pytest.raises(DegenerateGeometryError, match="can roll about that line"):
        adjust_bundle(b2, _truth_network(sim), covariance="none", centre_sigma_m=0.05,
                      robust="none", reject_threshold=None)


def test_plan_control_under_the_flight_line_fixes_the_roll():
    # a full control point a flying height below the centres' line: a roll about that
    # line moves it sideways by H x angle, against its known plan position
    pts = _grid(extent=4200.0)
    C = _strip_centres()
    ctrl = np.array([[1500.0, 0.0, 0.0], [2700.0, 0.0, 0.0]])
    X = np.vstack([ctrl, pts])
    assert check_control_geometry(_ids(len(X)), _rows(ctrl), X, centre_xyz_m=C) == []


def test_height_control_on_the_flight_line_with_centre_priors():
    # four points on the ground under the centres' line (a single strip on its axis)
    pts = _grid(extent=4200.0)
    C = _strip_centres()
    line = np.array([[600.0, 1.0, 0.0], [1800.0, -2.0, 0.0], [3000.0, 2.0, 0.0],
                     [3900.0, 0.0, 0.0]])
    X = np.vstack([line, pts])
    # full control: a roll about the centres' line moves them sideways, a roll about
    # their own line moves the centres: fixed (this was refused before session 6)
    assert check_control_geometry(_ids(len(X)), _rows(line), X, centre_xyz_m=C) == []
    # vertical control under the centres: the roll about the flight line is free
    vert = [(j, "vertical", np.array([np.nan, np.nan, x[2]]), S) for j, x in enumerate(line)]
    with pytest.raises(DegenerateGeometryError, match="centre priors and the height control "
                                                      "p0, p1, p2, p3, all within") as e:
        check_control_geometry(_ids(len(X)), vert, X, centre_xyz_m=C)
    assert e.value.code == "datum.centres_collinear"
    assert e.value.points == ("p0", "p1", "p2", "p3")
    # vertical control on a line 1.5 km beside the flight line: fixed
    X2 = X.copy()
    X2[:4, 1] += 1500.0
    assert check_control_geometry(_ids(len(X2)), vert, X2, centre_xyz_m=C) == []
