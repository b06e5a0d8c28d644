"""Ground CRSs and the local topocentric frame (aerotri.crs).

Independent references: PROJ's own topocentric conversion (``+proj=topocentric``), PROJ's
analytic projection factors (``Proj.get_factors``), geodesics (``pyproj.Geod``), direct
pyproj transformations between CRSs, finite differences, and closed forms of the earth's
curvature (normal-section radius of the ellipsoid).
"""

from __future__ import annotations

import struct
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import CRS, Geod, Proj, Transformer
from pyproj.transformer import TransformerGroup
from reference import similarity_fit

from aerotri.block import Block, Camera, Exterior, GroundPoints, ImageObservations, Strip
from aerotri.crs import (
    CRSError,
    LocalFrame,
    curvature_drop_m,
    describe_crs,
    georeference_truth,
    resolve_crs,
)
from aerotri.diagnostics import codes
from aerotri.errors import AerotriError
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.pipeline.frame import block_origin, localize

# origins (lon, lat, ellipsoidal height) inside each CRS's area
ORIGINS = {
    "EPSG:28404": (23.5, 55.0, 150.0),   # Pulkovo 1942 / Gauss-Krueger zone 4 (CM 21 E)
    "EPSG:32637": (40.2, 45.0, 150.0),   # WGS 84 / UTM 37N (CM 39 E)
    "EPSG:4326": (40.2, 45.0, 150.0),    # WGS 84 geographic
    "EPSG:4284": (23.5, 55.0, 150.0),    # Pulkovo 1942 geographic
}


def ellipsoid(crs):
    e = CRS(crs).ellipsoid
    a, b = e.semi_major_metre, e.semi_minor_metre
    return a, 1.0 - (b / a) ** 2


def radii(crs, lat_deg):
    """Meridian (M) and prime-vertical (N) radii of curvature at a latitude, metres."""
    a, e2 = ellipsoid(crs)
    s2 = np.sin(np.radians(lat_deg)) ** 2
    N = a / np.sqrt(1 - e2 * s2)
    return a * (1 - e2) / (1 - e2 * s2) ** 1.5, N


def random_enu(rng, n, half_m=15_000.0):
    enu = rng.uniform(-half_m, half_m, (n, 3))
    enu[:, 2] = rng.uniform(-200.0, 2500.0, n)
    return enu


# -- resolving ---------------------------------------------------------------------------

@pytest.mark.parametrize("text", ["EPSG:99999", "foo", "+proj=blah", "EPSG:", "WGS 85 / UTM"])
def test_unknown_or_malformed_crs_names_the_string(text):
    with pytest.raises(CRSError) as ei:
        resolve_crs(text)
    msg = str(ei.value)
    assert repr(text) in msg and "EPSG code" in msg
    assert isinstance(ei.value, AerotriError) and isinstance(ei.value, ValueError)


@pytest.mark.parametrize("text, word", [("EPSG:4978", "geocentric"), ("EPSG:5705", "vertical"),
                                        ('LOCAL_CS["site"]', "not tied to the earth")])
def test_crs_without_easting_northing_rejected(text, word):
    with pytest.raises(CRSError, match=word):
        resolve_crs(text)


def test_no_crs_is_identity():
    assert resolve_crs(None) is None and resolve_crs("  ") is None
    f = LocalFrame.at(None, [1, 2, 3])
    assert f.is_identity
    p = np.array([[1.0, 2.0, 3.0], [np.nan, np.nan, 4.0]])
    np.testing.assert_array_equal(f.to_local(p), p)
    np.testing.assert_array_equal(f.to_crs(p), p)
    np.testing.assert_array_equal(f.differences(p + 0.5, p), [[0.5] * 3, [np.nan, np.nan, 0.5]])
    np.testing.assert_array_equal(f.rotation_crs_to_local(p), np.broadcast_to(np.eye(3),
                                                                              (2, 3, 3)))
    blk = small_block(None, np.zeros((4, 3)) + [0, 0, 100], np.zeros((2, 3)) + [0, 0, 900])
    out, frame = localize(blk)
    assert out is blk and frame.is_identity


def test_describe_crs_gives_easting_first_and_units():
    d = describe_crs("EPSG:28404")
    assert d["datum"] == "Pulkovo 1942" and d["ellipsoid"]["name"].startswith("Krass")
    assert d["axes"][:2] == ["Easting", "Northing"] and d["units"] == ["metre"] * 3
    g = describe_crs("EPSG:4326")
    assert g["axes"][0] == "Geodetic longitude" and g["units"][:2] == ["degree", "degree"]
    assert describe_crs("EPSG:2263")["units"][0] == "US survey foot"
    assert describe_crs(None)["name"] is None


# -- exactness --------------------------------------------------------------------------

@pytest.mark.parametrize("crs", list(ORIGINS))
def test_round_trips_exact(crs):
    rng = np.random.default_rng(6)
    f = LocalFrame.from_geodetic(crs, ORIGINS[crs])
    enu = random_enu(rng, 200)
    xyz = f.to_crs(enu)
    np.testing.assert_allclose(f.to_local(xyz), enu, rtol=0, atol=1e-6)
    back = f.to_crs(f.to_local(xyz))
    tol_xy = 1e-10 if f.is_geographic else 1e-6
    np.testing.assert_allclose(back[:, :2], xyz[:, :2], rtol=0, atol=tol_xy)
    np.testing.assert_allclose(back[:, 2], xyz[:, 2], rtol=0, atol=1e-6)
    # the origin maps to zero
    np.testing.assert_allclose(f.to_local(f.origin_crs), 0.0, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(e=st.floats(-30_000, 30_000), n=st.floats(-30_000, 30_000), u=st.floats(-500, 9000))
def test_round_trip_property_gauss_krueger(e, n, u):
    f = _gk_frame()
    p = np.array([[e, n, u]])
    np.testing.assert_allclose(f.to_local(f.to_crs(p)), p, rtol=0, atol=1e-6)


_GK = {}


def _gk_frame():
    if "f" not in _GK:
        _GK["f"] = LocalFrame.from_geodetic("EPSG:28404", ORIGINS["EPSG:28404"])
    return _GK["f"]


@pytest.mark.parametrize("crs", ["EPSG:28404", "EPSG:4326"])
def test_local_frame_equals_proj_topocentric(crs):
    """ENU against PROJ's own geocentric-to-topocentric conversion."""
    rng = np.random.default_rng(2)
    f = LocalFrame.from_geodetic(crs, ORIGINS[crs])
    enu = random_enu(rng, 50)
    xyz = f.to_crs(enu)
    c = CRS(crs)
    to_geo = Transformer.from_crs(c.to_3d(), c.geodetic_crs.to_3d(), always_xy=True)
    lon, lat, h = to_geo.transform(*xyz.T)
    e = c.ellipsoid
    lon0, lat0, h0 = ORIGINS[crs]
    topo = Transformer.from_pipeline(
        f"+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        f"+step +proj=cart +a={e.semi_major_metre} +rf={e.inverse_flattening} "
        f"+step +proj=topocentric +a={e.semi_major_metre} +rf={e.inverse_flattening} "
        f"+lon_0={lon0} +lat_0={lat0} +h_0={h0}")
    ref = np.column_stack(topo.transform(lon, lat, h))
    np.testing.assert_allclose(f.to_local(xyz), ref, rtol=0, atol=1e-6)


def test_same_points_via_utm_and_geographic_agree():
    """The same local points written in UTM and in geographic WGS 84 are the same points
    (to 1 mm after a direct pyproj transformation), and their localized blocks are the same
    rigid geometry."""
    rng = np.random.default_rng(3)
    enu = random_enu(rng, 100, half_m=11_000.0)
    o = ORIGINS["EPSG:32637"]
    utm = georeference_truth(enu, "EPSG:32637", o)
    geo = georeference_truth(enu, "EPSG:4326", o)
    lon, lat, h = Transformer.from_crs("EPSG:32637", "EPSG:4326",
                                       always_xy=True).transform(*utm.T)
    geod = Geod(ellps="WGS84")
    _, _, dist = geod.inv(lon, lat, geo[:, 0], geo[:, 1])
    assert np.max(dist) < 1e-3 and np.max(np.abs(h - geo[:, 2])) < 1e-3
    # localized at their own block centres (different origins): same shape
    lu = LocalFrame.at("EPSG:32637", block_centre(utm))
    lg = LocalFrame.at("EPSG:4326", block_centre(geo))
    a, b = lu.to_local(utm), lg.to_local(geo)
    assert not np.allclose(a, b, atol=1.0)        # different frames ...
    np.testing.assert_allclose(pairwise(a), pairwise(b), rtol=0, atol=1e-3)  # ... same block
    # the same error of an adjusted point is reported alike: grid metres are k R / (R + h)
    # true metres at height h
    delta = np.array([0.12, -0.07, 0.05])
    du = lu.differences(lu.to_local(georeference_truth(enu + delta, "EPSG:32637", o)), utm)
    dg = lg.differences(lg.to_local(georeference_truth(enu + delta, "EPSG:4326", o)), geo)
    M, N = radii("EPSG:4326", geo[:, 1])
    k = lu.scale_factor(utm) * np.sqrt(M * N) / (np.sqrt(M * N) + geo[:, 2])
    np.testing.assert_allclose(np.hypot(du[:, 0], du[:, 1]) / k, np.hypot(dg[:, 0], dg[:, 1]),
                               rtol=0, atol=1e-6)
    np.testing.assert_allclose(du[:, 2], dg[:, 2], rtol=0, atol=1e-6)
    gamma = lu.convergence(utm)  # grid axes = true axes turned by gamma
    c, s = np.cos(gamma), np.sin(gamma)
    np.testing.assert_allclose(du[:, 0] / k, c * dg[:, 0] - s * dg[:, 1], atol=1e-6)
    np.testing.assert_allclose(du[:, 1] / k, s * dg[:, 0] + c * dg[:, 1], atol=1e-6)


def block_centre(xyz):
    return np.r_[0.5 * (xyz[:, :2].min(0) + xyz[:, :2].max(0)), xyz[:, 2].mean()]


def pairwise(p):
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


# -- curvature and scale ----------------------------------------------------------------

def test_curvature_drop_at_11_km():
    """Points 11 km from the origin at the origin's ellipsoidal height lie about
    d^2 / 2R = 9.5 m below the local horizontal plane."""
    crs = "EPSG:28404"
    lon0, lat0, _ = ORIGINS[crs]
    f = LocalFrame.from_geodetic(crs, (lon0, lat0, 0.0))
    az = np.arange(0.0, 360.0, 30.0)
    geod = Geod(ellps="krass")
    lon, lat, _ = geod.fwd(np.full_like(az, lon0), np.full_like(az, lat0), az,
                           np.full_like(az, 11_000.0))
    to_map = Transformer.from_crs(CRS(crs).geodetic_crs, crs, always_xy=True)
    x, y = to_map.transform(lon, lat)
    xyz = np.column_stack([x, y, np.zeros_like(x)])
    enu = f.to_local(xyz)
    d = np.hypot(enu[:, 0], enu[:, 1])
    M, N = radii(crs, lat0)
    a = np.radians(az)
    R_az = 1.0 / (np.cos(a) ** 2 / M + np.sin(a) ** 2 / N)   # normal-section radius (Euler)
    closed = -(R_az - np.sqrt(R_az ** 2 - d ** 2))
    np.testing.assert_allclose(enu[:, 2], closed, rtol=0, atol=2e-3)
    assert np.all((enu[:, 2] < -9.4) & (enu[:, 2] > -9.6))
    np.testing.assert_allclose(enu[:, 2], -d ** 2 / (2 * R_az), rtol=1e-3)


def test_curvature_table_of_the_docs():
    """The d^2/2R table of docs/crs.md (R = 6371 km) and the real drop at 55 N."""
    d = np.array([1e3, 5e3, 11e3, 20e3])
    np.testing.assert_allclose(curvature_drop_m(d), [0.0785, 1.962, 9.496, 31.392], atol=1e-3)
    np.testing.assert_allclose(curvature_drop_m(d), d ** 2 / (2 * 6_371_000.0), rtol=1e-4)
    f = LocalFrame.from_geodetic("EPSG:4284", (23.5, 55.0, 0.0))
    geod = Geod(ellps="krass")
    lon, lat, _ = geod.fwd(np.full(4, 23.5), np.full(4, 55.0), np.full(4, 45.0), d)
    up = f.to_local(np.column_stack([lon, lat, np.zeros(4)]))[:, 2]
    np.testing.assert_allclose(-up, curvature_drop_m(d), rtol=3e-3)


def test_map_coordinates_as_cartesian_show_curvature_and_scale_errors():
    """A 20 km x 20 km grid of points on the ellipsoid, in Gauss-Krueger zone 4 at 2.5
    degrees from the central meridian.  Read as Cartesian, the map coordinates put the
    edges d^2/2R too high and stretch distances by the grid scale factor k; no similarity
    transformation removes the height error."""
    crs = "EPSG:28404"
    lon0, lat0, _ = ORIGINS[crs]
    f = LocalFrame.from_geodetic(crs, (lon0, lat0, 0.0))
    g = np.linspace(-10_000.0, 10_000.0, 21)
    E, N = np.meshgrid(g, g)
    xyz = np.column_stack([f.origin_crs[0] + E.ravel(), f.origin_crs[1] + N.ravel(),
                           np.zeros(E.size)])
    true = f.to_local(xyz)
    naive = xyz - f.origin_crs
    # height error: naive Z - true Up = curvature drop at the true distance
    d = np.hypot(true[:, 0], true[:, 1])
    M, Nr = radii(crs, lat0)
    R = np.sqrt(M * Nr)
    dz = naive[:, 2] - true[:, 2]
    np.testing.assert_allclose(dz, d ** 2 / (2 * R), rtol=0.005, atol=1e-3)
    assert 15.0 < dz.max() < 16.0          # the corners, 14.1 km away
    # scale error: naive distances over true chord distances = the grid scale factor
    k = Proj(crs).get_factors(lon0, lat0).parallel_scale
    i, j = 210, 230                         # west and east ends of the middle row
    ratio = np.linalg.norm(naive[i] - naive[j]) / np.linalg.norm(true[i] - true[j])
    assert abs(ratio - k) < 2e-5 and (k - 1) * 20_000 > 5.0   # 5+ m over 20 km
    # the best 7-parameter similarity of the naive block onto the true one keeps a height
    # residual of the paraboloid: RMS 0.42 L^2 / 2R for a square of half-side L
    res = similarity_residuals(naive, true)
    rms_z = np.sqrt(np.mean(res[:, 2] ** 2))
    L = 10_000.0
    expected = L ** 2 / (2 * R) * np.sqrt(np.var(E.ravel() ** 2 + N.ravel() ** 2)) / L ** 2
    assert abs(rms_z - expected) < 0.05 * expected and rms_z > 3.0
    np.testing.assert_allclose(similarity_residuals(true, true), 0.0, atol=1e-6)


def similarity_residuals(src, dst):
    """Residuals of the least-squares similarity src -> dst (Umeyama's closed form)."""
    return dst - similarity_fit(src, dst)(src)


@pytest.mark.parametrize("crs", ["EPSG:28404", "EPSG:32637"])
def test_convergence_and_scale_factor_against_proj_factors(crs):
    f = LocalFrame.from_geodetic(crs, ORIGINS[crs])
    xyz = f.to_crs(random_enu(np.random.default_rng(4), 20, 30_000.0))
    ll = f.geodetic(xyz)
    fac = Proj(crs).get_factors(ll[:, 0], ll[:, 1])
    np.testing.assert_allclose(f.convergence(xyz), np.radians(fac.meridian_convergence),
                               rtol=0, atol=2e-9)
    np.testing.assert_allclose(f.scale_factor(xyz), fac.parallel_scale, rtol=0, atol=2e-9)


def test_scale_factor_in_feet_crs_and_geographic():
    f = LocalFrame.at("EPSG:2263", [1_000_000.0, 200_000.0, 10.0])
    ll = f.geodetic(f.origin_crs)
    k = Proj("EPSG:2263").get_factors(ll[:, 0], ll[:, 1]).parallel_scale
    np.testing.assert_allclose(f.scale_factor(f.origin_crs), k, atol=2e-9)
    with pytest.raises(CRSError, match="geographic"):
        LocalFrame.from_geodetic("EPSG:4326", ORIGINS["EPSG:4326"]).scale_factor([[40, 45, 0]])


@pytest.mark.parametrize("crs", ["EPSG:28404", "EPSG:4284"])
def test_rotation_crs_to_local_against_finite_differences(crs):
    """Columns of the Jacobian d(local)/d(CRS), normalised, are the CRS's axes at P."""
    f = LocalFrame.from_geodetic(crs, ORIGINS[crs])
    xyz = f.to_crs(random_enu(np.random.default_rng(5), 6, 12_000.0))
    R = f.rotation_crs_to_local(xyz)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-14)
    step = np.array([1e-5, 1e-5, 1.0]) if f.is_geographic else np.array([1.0, 1.0, 1.0])
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = step[k]
        col = (f.to_local(xyz + dp) - f.to_local(xyz - dp)) / 2
        col /= np.linalg.norm(col, axis=1, keepdims=True)
        # the map is conformal on the ellipsoid only: at a height h grid north turns by
        # ~ gamma h (N - M) / (M N), 3e-8 rad at 2.5 km; aerotri takes the ellipsoid's axes
        np.testing.assert_allclose(col, R[:, :, k], rtol=0, atol=1e-7)


def test_opk_round_trip_and_vertical_photo_far_from_origin():
    f = _gk_frame()
    rng = np.random.default_rng(7)
    C = f.to_crs(random_enu(rng, 10, 12_000.0) + [0, 0, 3000])
    opk = rng.uniform(-0.05, 0.05, (10, 3))
    opk[:, 2] = rng.uniform(-3, 3, 10)
    loc = f.opk_to_local(opk, C)
    # the convergence is a central difference (~1e-10 rad): far below 1e-8 rad
    np.testing.assert_allclose(f.opk_to_crs(loc, f.to_local(C)), opk, rtol=0, atol=1e-9)
    # a photo level in the CRS's axes at C looks along the ellipsoid normal at C
    R = opk_to_matrix(*f.opk_to_local(np.zeros((10, 3)), C).T)
    axis = R @ np.array([0.0, 0.0, 1.0])
    normal = f.to_local(C + [0, 0, 1.0]) - f.to_local(C)
    np.testing.assert_allclose(axis, normal, atol=1e-8)


# -- partial control --------------------------------------------------------------------

def test_nan_rules_for_partial_control():
    f = LocalFrame.from_geodetic("EPSG:28404", (23.5, 55.0, 100.0))
    far = f.to_crs([[9_000.0, 6_000.0, 40.0]])[0]     # 10.8 km from the origin
    d = np.hypot(9_000.0, 6_000.0)
    true = f.to_local(far)[0]
    v_only = np.array([[np.nan, np.nan, far[2]]])
    h_only = np.array([[far[0], far[1], np.nan]])
    # vertical-only: NaN E, N; Up exact with its position, off by the drop without it
    out = f.to_local(v_only, fill=far)
    assert np.all(np.isnan(out[0, :2])) and abs(out[0, 2] - true[2]) < 1e-6
    out0 = f.to_local(v_only)[0]
    M, N = radii("EPSG:28404", 55.0)
    np.testing.assert_allclose(out0[2] - true[2], d ** 2 / (2 * np.sqrt(M * N)), rtol=0.01)
    # horizontal-only: NaN Up; E, N exact with its height, off by |h - h0| d / R without
    out = f.to_local(h_only, fill=far)[0]
    assert np.isnan(out[2]) and np.allclose(out[:2], true[:2], atol=1e-6)
    out0 = f.to_local(h_only)[0]            # converted at the origin's height instead
    err = np.hypot(*(out0[:2] - true[:2]))
    dh = far[2] - f.origin_crs[2]
    assert dh > 40.0
    np.testing.assert_allclose(err, dh * d / np.sqrt(M * N), rtol=0.02)
    # all missing: all NaN; to_crs follows the same rule
    assert np.all(np.isnan(f.to_local([[np.nan] * 3])))
    back = f.to_crs([[np.nan, np.nan, true[2]]], fill=true)
    assert np.all(np.isnan(back[0, :2])) and abs(back[0, 2] - far[2]) < 1e-6


# -- blocks -----------------------------------------------------------------------------

def small_block(crs, ground_xyz, centres, opk=None, roles=None):
    cam = Camera("c", 100.0)
    photos = ("p1", "p2")
    obs = ImageObservations(photos, ("a",), [0, 1], [0, 0], [[1.0, 2.0], [-3.0, 2.0]])
    n = len(ground_xyz)
    ids = tuple(f"g{i}" for i in range(n))
    roles = roles or ("control",) * n
    gp = GroundPoints(ids, roles, ground_xyz, np.full((n, 3), 0.05))
    ex = Exterior(photos, centres, np.zeros((2, 3)) if opk is None else opk)
    return Block("t", {"c": cam}, {p: "c" for p in photos}, (Strip("1", photos),), obs,
                 ground=gp, exterior=ex, crs=crs)


def collinearity(R, C, X, f_mm=100.0):
    d = (X - C) @ R       # ground vector in the photo frame: R.T @ (X - C)
    return -f_mm * d[:, :2] / d[:, 2:3]


def test_localize_block_rigid_and_images_preserved():
    """A block simulated in ENU, written in Gauss-Krueger with georeference_truth, then
    localized: the ground geometry is the truth up to a rigid motion, and every ground
    point projects into the photos exactly as in the simulation."""
    crs, o = "EPSG:28404", (23.5, 55.0, 120.0)
    rng = np.random.default_rng(8)
    G = rng.uniform(-11_000, 11_000, (12, 3))
    G[:, 2] = rng.uniform(-20, 60, 12)
    C_sim = np.array([[-8_000.0, 5_000.0, 900.0], [8_500.0, -4_000.0, 950.0]])
    opk_sim = np.array([[0.01, -0.02, 0.3], [-0.015, 0.01, 3.0]])
    sim = LocalFrame.from_geodetic(crs, o)
    blk = small_block(crs, georeference_truth(G, crs, o), georeference_truth(C_sim, crs, o),
                      opk=sim.opk_to_crs(opk_sim, C_sim))
    loc, frame = localize(blk)
    assert loc.crs is None and blk.crs == crs
    np.testing.assert_allclose(frame.origin_crs, block_origin(blk), atol=0)
    Gl, Cl = loc.ground.XYZ_m, loc.exterior.XYZ_m
    np.testing.assert_allclose(pairwise(np.r_[Gl, Cl]), pairwise(np.r_[G, C_sim]), atol=1e-6)
    for i in range(2):
        xy_sim = collinearity(opk_to_matrix(*opk_sim[i]), C_sim[i], G)
        xy_loc = collinearity(opk_to_matrix(*loc.exterior.opk_rad[i]), Cl[i], Gl)
        np.testing.assert_allclose(xy_loc, xy_sim, atol=1e-9)
    # results back in the CRS: exact
    np.testing.assert_allclose(frame.to_crs(Gl), blk.ground.XYZ_m, atol=1e-6)
    np.testing.assert_allclose(frame.differences(Gl, blk.ground.XYZ_m), 0.0, atol=1e-6)
    # a --crs override wins over block.toml
    _, frame2 = localize(dataclass_replace(blk, crs="EPSG:32637"), crs_override=crs)
    assert frame2.crs == frame.crs


def dataclass_replace(obj, **kw):
    from dataclasses import replace

    return replace(obj, **kw)


def test_localize_partial_control_and_approx():
    crs, o = "EPSG:28404", (23.5, 55.0, 100.0)
    G = np.array([[-10_000.0, -10_000.0, 50.0], [10_000.0, 10_000.0, 150.0],
                  [9_000.0, -6_000.0, 30.0], [-9_000.0, 7_000.0, 170.0]])
    xyz = georeference_truth(G, crs, o)
    file_xyz = xyz.copy()
    file_xyz[2, :2] = np.nan      # vertical-only, no X, Y in the file
    file_xyz[3, 2] = np.nan       # horizontal-only, no Z in the file
    roles = ("control", "control", "vertical", "horizontal")
    blk = small_block(crs, file_xyz, np.array([[0, 0, 1000.0], [1, 0, 1000.0]]), roles=roles)
    loc, frame = localize(blk)
    truth_local = frame.to_local(xyz)
    gl = loc.ground.XYZ_m
    np.testing.assert_allclose(gl[:2], truth_local[:2], atol=1e-6)
    assert np.all(np.isnan(gl[2, :2])) and np.isnan(gl[3, 2])
    assert abs(gl[2, 2] - truth_local[2, 2]) > 5.0            # drop at 10.8 km, documented
    assert {"frame.vertical_only_control", "frame.horizontal_only_control"} <= set(
        codes(loc.warnings))
    # second pass with a first adjustment's positions: exact
    approx = {"g2": truth_local[2] + [0.5, -0.5, 0.0], "g3": truth_local[3] + [0, 0, 0.3]}
    loc2, _ = localize(blk, approx=approx)
    g2 = loc2.ground.XYZ_m
    assert abs(g2[2, 2] - truth_local[2, 2]) < 2e-3            # 0.7 m off: d e / R
    np.testing.assert_allclose(g2[3, :2], truth_local[3, :2], atol=1e-3)
    assert "frame.vertical_only_control" not in codes(loc2.warnings)
    # an ignored value present in the file is used as the approximation
    file2 = xyz.copy()
    blk2 = small_block(crs, file2, np.array([[0, 0, 1000.0], [1, 0, 1000.0]]), roles=roles)
    g3 = localize(blk2)[0].ground.XYZ_m
    assert abs(g3[2, 2] - truth_local[2, 2]) < 1e-6 and np.isnan(g3[2, 0])
    # differences on a partial point: NaN where unknown
    dd = frame.differences(truth_local + 0.1, file_xyz)
    assert np.all(np.isnan(dd[2, :2])) and np.isnan(dd[3, 2])


def test_differences_in_crs_axes_and_metres():
    # projected in US survey feet: one foot east is 0.3048006 m east
    f = LocalFrame.at("EPSG:2263", [1_000_000.0, 200_000.0, 10.0])
    known = np.array([[1_001_000.0, 201_000.0, 12.0]])
    adj = f.to_local(known + [1.0, 0.0, 0.0])
    np.testing.assert_allclose(f.differences(adj, known), [[1200 / 3937, 0, 0]], atol=1e-7)
    # geographic: metres east and north at the point; 1e-6 deg of latitude = M * 1e-6 rad
    g = LocalFrame.from_geodetic("EPSG:4284", (23.5, 55.0, 0.0))
    known = np.array([[23.6, 55.05, 80.0]])
    adj = g.to_local(known + [2e-6, 1e-6, 0.02])
    M, N = radii("EPSG:4284", 55.05)
    east = (N + 80.0) * np.cos(np.radians(55.05)) * np.radians(2e-6)
    np.testing.assert_allclose(g.differences(adj, known),
                               [[east, (M + 80.0) * np.radians(1e-6), 0.02]], atol=1e-6)


# -- vertical datums and grids ------------------------------------------------------------

def _grid_available(src):
    c = CRS(src)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return TransformerGroup(c, c.geodetic_crs.to_3d(), always_xy=True).best_available


@pytest.mark.parametrize("crs, horiz", [("EPSG:4326+3855", "EPSG:4326"),
                                        ("EPSG:32632+5773", "EPSG:32632")])
def test_missing_geoid_grid_gives_clear_message(crs, horiz):
    if _grid_available(crs):
        pytest.skip("this PROJ installation has the geoid grid")
    with pytest.raises(CRSError) as ei:
        LocalFrame.at(crs, [9.0, 45.0, 0.0] if horiz == "EPSG:4326" else [500e3, 5e6, 0.0])
    msg = str(ei.value)
    assert "needs the grid" in msg and "egm" in msg.lower() and f"'{horiz}'" in msg


def test_vertical_datum_without_transformation_gives_clear_message():
    with pytest.raises(CRSError) as ei:
        LocalFrame.at("EPSG:28404+5705", [4_600_000.0, 6_100_000.0, 0.0])
    msg = str(ei.value)
    assert "Baltic 1977" in msg and "'EPSG:28404'" in msg and "no transformation" in msg


def test_compound_crs_with_a_grid_is_honoured(tmp_path):
    """A geoid grid (here a constant 30 m undulation, GTX format) converts heights above
    the vertical datum to ellipsoidal heights: H + 30 m."""
    path = tmp_path / "const30.gtx"
    rows = cols = 11
    path.write_bytes(struct.pack(">ddddii", 40.0, 34.0, 1.0, 1.0, rows, cols)
                     + np.full(rows * cols, 30.0, ">f4").tobytes())
    compound = f"+proj=utm +zone=37 +datum=WGS84 +geoidgrids={path} +vunits=m +type=crs"
    fc = LocalFrame.from_geodetic(compound, ORIGINS["EPSG:32637"])
    fe = LocalFrame.from_geodetic("EPSG:32637", ORIGINS["EPSG:32637"])
    assert abs(fc.origin_crs[2] - (ORIGINS["EPSG:32637"][2] - 30.0)) < 1e-6
    enu = random_enu(np.random.default_rng(9), 20, 11_000.0)
    a, b = fc.to_crs(enu), fe.to_crs(enu)
    np.testing.assert_allclose(a[:, :2], b[:, :2], atol=1e-6)
    np.testing.assert_allclose(a[:, 2] + 30.0, b[:, 2], atol=1e-6)
    np.testing.assert_allclose(fc.to_local(a), enu, atol=1e-6)
    # outside the grid (it covers 34-44 E, 40-50 N): a clear error, not a silent height
    with pytest.raises(CRSError, match="outside"):
        fc.to_local(Transformer.from_crs("EPSG:4326", "EPSG:32637", always_xy=True)
                    .transform(30.0, 45.0) + (100.0,))


def test_local_at_height_drapes_on_the_ellipsoid():
    f = _gk_frame()
    en = np.array([[0.0, 0.0], [11_000.0, 0.0], [-7_000.0, 8_000.0]])
    h = np.array([150.0, 150.0, 300.0])
    enu = f.local_at_height(en, h)
    np.testing.assert_allclose(enu[:, :2], en, atol=0)
    np.testing.assert_allclose(f.to_crs(enu)[:, 2], h, atol=1e-8)
    assert abs(enu[1, 2] + 9.5) < 0.1 and abs(enu[0, 2]) < 1e-8
    ident = LocalFrame.identity().local_at_height(en, h)
    np.testing.assert_array_equal(ident, np.column_stack([en, h]))


def test_20_km_block_oriented_on_control_local_vs_map_as_cartesian():
    """A rigid 20 km x 20 km block (the model of an ideal triangulation, noise 5 cm)
    oriented on perimeter control by a 7-parameter similarity.  In the local frame the
    check points come out at the noise level, in Gauss-Krueger coordinates (CRS axes);
    read as Cartesian, the map coordinates leave metres in height (curvature) and
    decimetres in plan (variation of the grid scale factor)."""
    crs, o = "EPSG:28404", (23.5, 55.0, 100.0)
    sim = LocalFrame.from_geodetic(crs, o)
    rng = np.random.default_rng(11)
    g = np.linspace(-10_000.0, 10_000.0, 11)
    E, N = (a.ravel() for a in np.meshgrid(g, g))
    h = 100.0 + 40.0 * np.sin(E / 3000.0) * np.cos(N / 4000.0)
    truth = sim.local_at_height(np.column_stack([E, N]), h)       # ground on the earth
    XYZ_crs = sim.to_crs(truth)
    perimeter = (np.abs(E) == 10_000.0) | (np.abs(N) == 10_000.0)
    control, check = np.flatnonzero(perimeter), np.flatnonzero(~perimeter)
    sigma = 0.05
    # the block's own (model) frame: arbitrary rotation, scale, shift, plus noise
    Rm = opk_to_matrix(0.3, -0.2, 1.1)
    model = 1e-3 * (truth + rng.normal(0.0, sigma, truth.shape)) @ Rm.T + [5.0, -3.0, 1.0]

    def orient(model_pts, target):
        p = similarity_fit(model_pts[control], target[control])
        return p(model_pts)

    # correct: in the local frame of the block, differences back in the CRS's axes
    frame = LocalFrame.at(crs, block_centre(XYZ_crs))
    local_ctrl = frame.to_local(XYZ_crs)
    adjusted_local = orient(model, local_ctrl)
    d_ok = frame.differences(adjusted_local[check], XYZ_crs[check])
    rms_ok = np.sqrt(np.mean(d_ok ** 2, axis=0))
    assert np.all(rms_ok < 1.5 * sigma) and np.all(rms_ok > 0.5 * sigma)
    # wrong: map coordinates as Cartesian
    d_bad = orient(model, XYZ_crs)[check] - XYZ_crs[check]
    rms_bad = np.sqrt(np.mean(d_bad ** 2, axis=0))
    assert rms_bad[2] > 2.0 > 40 * rms_ok[2]              # curvature: metres in height
    assert np.max(np.abs(d_bad[:, 2])) > 5.0
    assert np.hypot(rms_bad[0], rms_bad[1]) > 0.1         # scale variation: decimetres


def test_crs_point_differences_restates_accuracy_rows():
    from aerotri.accuracy import point_differences, summarize

    crs, o = "EPSG:32637", ORIGINS["EPSG:32637"]
    rng = np.random.default_rng(12)
    G = rng.uniform(-9_000, 9_000, (6, 3))
    G[:, 2] = 50.0
    roles = ("control", "check", "check", "vertical", "check", "horizontal")
    xyz = georeference_truth(G, crs, o)
    blk = small_block(crs, xyz, georeference_truth([[0, 0, 900.0], [500, 0, 900.0]], crs, o),
                      roles=roles)
    loc, frame = localize(blk)
    err = np.array([0.03, -0.02, 0.04])
    adjusted = frame.to_local(xyz) + err          # every point off by 3, -2, 4 cm in ENU
    d_loc = point_differences(loc.ground.ids, adjusted, loc.ground, roles=("check",))
    d = frame.crs_point_differences(d_loc, blk.ground)
    assert d.ids == ("g1", "g2", "g4")
    np.testing.assert_allclose(d.known_m, xyz[[1, 2, 4]], atol=0)
    np.testing.assert_allclose(d.XYZ_m, frame.to_crs(adjusted[[1, 2, 4]]), atol=0)
    # the ENU error seen in the CRS's axes at each point (tilted by d/R from the origin's,
    # turned by the convergence), horizontal in grid metres: times k R / (R + h)
    Rp = frame.rotation_crs_to_local(xyz[[1, 2, 4]])
    in_axes = np.einsum("nji,j->ni", Rp, err)
    k = frame.scale_factor(xyz[[1, 2, 4]])
    llh = frame.geodetic(xyz[[1, 2, 4]])
    M, N = radii(crs, llh[:, 1])
    k = k * np.sqrt(M * N) / (np.sqrt(M * N) + llh[:, 2])
    np.testing.assert_allclose(d.dXYZ_m[:, :2], in_axes[:, :2] * k[:, None], atol=1e-7)
    np.testing.assert_allclose(d.dXYZ_m[:, 2], in_axes[:, 2], atol=1e-7)
    assert np.max(np.abs(in_axes[:, 0] - err[0])) > 1e-4   # the turn is visible
    assert summarize(d)["n"] == 3
    ctrl = frame.crs_point_differences(
        point_differences(loc.ground.ids, adjusted, loc.ground, roles=("vertical",
                                                                       "horizontal")),
        blk.ground)
    assert np.all(np.isnan(ctrl.dXYZ_m[0, :2])) and np.isnan(ctrl.dXYZ_m[1, 2])
    ident = LocalFrame.identity()
    assert ident.crs_point_differences(d_loc, blk.ground) is d_loc


# -- end to end through the strip pipeline --------------------------------------------------

def _simulated_in_crs(crs, origin):
    """A 21.6 km strip (21 photos, f 100 mm, H 1500 m, noise 5 um) simulated in a local
    frame, and the same block with its ground points written in ``crs``: the simulated
    local coordinates are the true ENU geometry at ``origin`` (lon, lat, h)."""
    from dataclasses import replace

    from aerotri.simulation import SimulationConfig, simulate

    blk = simulate(SimulationConfig(seed=5, n_strips=1, photos_per_strip=21, H_m=1500.0,
                                    n_check=20, control="strip")).block
    g = blk.ground
    centre = np.r_[0.5 * (g.XYZ_m[:, :2].min(0) + g.XYZ_m[:, :2].max(0)), 0.0]
    known = np.isfinite(g.XYZ_m)
    xyz = georeference_truth(np.where(known, g.XYZ_m, 0.0) - centre, crs, origin)
    xyz[~known] = np.nan
    return blk, replace(blk, ground=GroundPoints(g.ids, g.roles, xyz, g.sigma_m), crs=crs)


def test_strip_of_21_km_in_gauss_krueger_adjusts_as_in_the_local_frame():
    """Same check-point accuracy in EPSG:28404 as in the local frame; the map coordinates
    read as Cartesian fail in height (curvature)."""
    from dataclasses import replace

    from aerotri.accuracy import summarize
    from aerotri.pipeline import run_strips

    local, in_crs = _simulated_in_crs("EPSG:28404", (23.5, 55.0, 0.0))
    assert np.ptp(local.ground.XYZ_m[:, 0]) > 20_000.0
    s_loc = summarize(run_strips(local).runs[0].check)
    s_crs = summarize(run_strips(in_crs).runs[0].check)
    s_cart = summarize(run_strips(replace(in_crs, crs=None)).runs[0].check)
    assert s_loc["n"] == s_crs["n"] == s_cart["n"] == 20
    # the CRS run is the local run seen in grid axes (turned by ~1.6 degrees)
    assert abs(s_crs["m_z"] - s_loc["m_z"]) < 2e-3
    assert abs(s_crs["max_xy"] - s_loc["max_xy"]) < 2e-3
    assert abs(np.hypot(s_crs["m_x"], s_crs["m_y"]) - np.hypot(s_loc["m_x"], s_loc["m_y"])) \
        < 2e-3
    # Cartesian map coordinates: the curvature (d^2/2R = 9 m at the strip ends) shows
    assert s_cart["m_z"] > 3.0 * s_loc["m_z"] and s_cart["m_z"] > 2.0
    assert s_cart["mean_z"] - s_loc["mean_z"] > 2.0


def test_strip_in_utm_and_in_geographic_gives_the_same_points():
    from aerotri.pipeline import run_strips

    o = (40.2, 45.0, 100.0)
    _, utm = _simulated_in_crs("EPSG:32637", o)
    _, geo = _simulated_in_crs("EPSG:4326", o)
    cu = run_strips(utm).runs[0].check
    cg = run_strips(geo).runs[0].check
    assert cu.ids == cg.ids and len(cu) == 20
    lon, lat, h = Transformer.from_crs("EPSG:32637", "EPSG:4326",
                                       always_xy=True).transform(*cu.XYZ_m.T)
    _, _, dist = Geod(ellps="WGS84").inv(lon, lat, cg.XYZ_m[:, 0], cg.XYZ_m[:, 1])
    assert np.max(dist) < 1e-3 and np.max(np.abs(h - cg.XYZ_m[:, 2])) < 1e-3
    # differences: UTM grid metres, geographic metres on the ground: same size
    np.testing.assert_allclose(np.linalg.norm(cu.dXYZ_m, axis=1),
                               np.linalg.norm(cg.dXYZ_m, axis=1), rtol=1e-3, atol=1e-3)
