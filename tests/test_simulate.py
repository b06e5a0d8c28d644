"""The simulator: determinism, collinearity against an independent projection, the
design (strip directions, standard points, control layouts, check points), noise,
systematic errors and blunders, and the ``aerotri simulate`` command."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import EXACT, same_bytes

from aerotri.cli.main import cli
from aerotri.geometry.rotations import opk_to_matrix, wrap_angle
from aerotri.io.reader import read_block
from aerotri.io.truth import load_truth, write_simulation
from aerotri.simulation import (
    PRESETS,
    TIE_PATTERNS,
    SimulationConfig,
    SimulationError,
    simulate,
)


def wolf_project(opk_deg, C, XYZ, f_mm):
    """Wolf's collinearity equations with M written out element by element (ground to
    image); independent of aerotri.geometry.rotations."""
    om, ph, ka = np.radians(opk_deg)
    so, co, sp, cp, sk, ck = (np.sin(om), np.cos(om), np.sin(ph), np.cos(ph), np.sin(ka),
                              np.cos(ka))
    M = np.array([[cp * ck, so * sp * ck + co * sk, -co * sp * ck + so * sk],
                  [-cp * sk, -so * sp * sk + co * ck, co * sp * sk + so * ck],
                  [sp, -so * cp, co * cp]])
    d = np.asarray(XYZ) - np.asarray(C)
    r, s, q = M @ d
    return np.array([-f_mm * r / q, -f_mm * s / q])


@pytest.fixture(scope="module")
def small():
    return SimulationConfig(seed=3, n_strips=3, photos_per_strip=5, n_check=6)


def test_same_seed_same_bytes_different_seed_differs(tmp_path, small):
    cfg = replace(small, blunder_rate=0.02, exterior="nominal", k1_per_mm2=3e-9)
    write_simulation(simulate(cfg), tmp_path / "a", command="aerotri simulate x")
    write_simulation(simulate(cfg), tmp_path / "b", command="aerotri simulate x")
    assert same_bytes(tmp_path / "a", tmp_path / "b")
    write_simulation(simulate(replace(cfg, seed=4)), tmp_path / "c")
    for f in ("image_points.csv", "truth/exterior.csv", "truth/points.csv"):
        assert (tmp_path / "a" / f).read_bytes() != (tmp_path / "c" / f).read_bytes()


def test_round_trip_and_load_truth(tmp_path, small):
    sim = simulate(replace(small, exterior="true", control="block", blunder_rate=0.02))
    write_simulation(sim, tmp_path)
    blk = read_block(tmp_path)
    # exterior.csv stores degrees: angles come back to ~1e-16 rad, all else bit for bit
    assert blk.equals(sim.block, atol=1e-13) and not blk.warnings
    assert replace(blk, exterior=None).equals(replace(sim.block, exterior=None))
    t = load_truth(tmp_path)
    assert t.photo_ids == sim.truth.photo_ids and t.point_ids == sim.truth.point_ids
    np.testing.assert_array_equal(t.C_m, sim.truth.C_m)
    np.testing.assert_array_equal(t.XYZ_m, sim.truth.XYZ_m)
    np.testing.assert_allclose(t.opk_rad, sim.truth.opk_rad, rtol=0, atol=1e-15)
    assert t.blunders == sim.truth.blunders and len(t.blunders) > 0


@pytest.mark.parametrize("kw", [{}, {"kappa_max_deg": 25.0, "jitter_mm": 0.0},
                                {"tilt_sigma_deg": 3.0, "relief_m": 150.0, "H_m": 1500.0,
                                     "f_mm": 152.0, "format_mm": (230.0, 230.0)}])
def test_noise_free_coordinates_reproject_onto_truth(tmp_path, small, kw):
    """Read the files back and reproject truth/ with Wolf's formula: 1e-9 mm."""
    cfg = replace(small, **EXACT, **kw)
    write_simulation(simulate(cfg), tmp_path)
    blk = read_block(tmp_path)
    t = load_truth(tmp_path)
    ext = np.loadtxt(tmp_path / "truth" / "exterior.csv", delimiter=",", skiprows=1,
                     usecols=range(1, 7), ndmin=2)
    f = blk.cameras["camera"].f_mm
    img = blk.image
    worst = 0.0
    for k in range(len(img)):
        ph, pt = img.photo_ids[img.photo_idx[k]], img.point_ids[img.point_idx[k]]
        i, j = t.photo_ids.index(ph), t.point_ids.index(pt)
        xy = wolf_project(ext[i, 3:], ext[i, :3], t.XYZ_m[j], f)
        worst = max(worst, float(np.max(np.abs(xy - img.xy_mm[k]))))
    assert worst < 1e-9
    # the Wolf matrix is the transpose of the project's photo-to-ground R
    om, ph_, ka = ext[0, 3:]
    R = opk_to_matrix(*np.radians([om, ph_, ka]))
    so, co = np.sin(np.radians(om)), np.cos(np.radians(om))
    sp, cp = np.sin(np.radians(ph_)), np.cos(np.radians(ph_))
    assert np.isclose(R.T[0, 1], so * sp * np.cos(np.radians(ka)) + co * np.sin(np.radians(ka)))
    assert np.isclose(R.T[2, 1], -so * cp)


def test_points_inside_format_and_on_two_photos(small):
    cfg = replace(small, kappa_max_deg=25.0, format_mm=(180.0, 160.0))
    b = simulate(cfg).block
    assert np.all(np.abs(b.image.xy_mm[:, 0]) <= 90.0)
    assert np.all(np.abs(b.image.xy_mm[:, 1]) <= 80.0 + 5 * cfg.sigma_mm)
    assert b.image.rays_per_point().min() >= 2


def test_strips_flown_alternately(small):
    cfg = replace(small, n_strips=4, kappa_sigma_deg=1.0)
    sim = simulate(cfg)
    t, b = sim.truth, sim.block
    kap = dict(zip(t.photo_ids, t.opk_rad[:, 2]))
    C = dict(zip(t.photo_ids, t.C_m))
    for k, s in enumerate(b.strips):
        heading = np.pi if k % 2 else 0.0
        dk = wrap_angle(np.array([kap[p] for p in s.photos]) - heading)
        assert np.all(np.abs(dk) < np.radians(5.0))
        dx = np.diff([C[p][0] for p in s.photos])       # flight order: east, then west
        assert np.all(dx < 0) if k % 2 else np.all(dx > 0)
        # the next photo lies ahead, along +x of the photo frame
        for m in s.models:
            R, c = t.photo_pose(m.left)
            _, c2 = t.photo_pose(m.right)
            v = R.T @ (c2 - c)
            assert v[0] > 0.9 * cfg.base_m and abs(v[1]) < 0.1 * cfg.base_m
    same = simulate(replace(cfg, alternate=False)).truth
    assert np.all(np.abs(wrap_angle(same.opk_rad[:, 2])) < np.radians(5.0))


@pytest.mark.parametrize("n", sorted(TIE_PATTERNS))
def test_standard_points_per_model(n):
    """With no jitter, flat terrain and small tilts every model holds exactly its n
    standard points, and the nadir columns are shared by successive models (triple
    overlap).  (With relief and tilts a 1/3-base column may also reach a third photo.)"""
    cfg = SimulationConfig(seed=5, n_strips=3, photos_per_strip=6, tie_points=n,
                           jitter_mm=0.0, n_check=4, relief_m=0.0, tilt_sigma_deg=0.3,
                           position_sigma_m=1.0, height_sigma_m=1.0)
    b = simulate(cfg).block
    for s in b.strips:
        models = s.models
        for m in models:
            assert len(b.pair(m.left, m.right)[0]) == n
        n_rows = len(TIE_PATTERNS[n][1])
        for m1, m2 in itertools.pairwise(models):
            shared = set(b.pair(m1.left, m1.right)[0]) & set(b.pair(m2.left, m2.right)[0])
            assert len(shared) == n_rows
    # the side-overlap row ties neighbouring strips: one point per column of the strip
    pts = np.array(b.image.point_ids)
    s1, s2 = ({p for ph in s.photos for p in pts[b.image.point_idx[b.image.rows_of_photo(ph)]]}
              for s in b.strips[:2])
    n_cols = (len(TIE_PATTERNS[n][0]) - 1) * (cfg.photos_per_strip - 1) + 1
    assert len(s1 & s2) == n_cols


def test_strip_control_layout(small):
    b = simulate(replace(small, n_strips=4, photos_per_strip=9)).block
    g = b.ground
    for s in b.strips:
        models = s.models
        on = {m.index: set(b.pair(m.left, m.right)[0]) for m in models}
        ctl = {p for p, r in zip(g.ids, g.roles) if r == "control"}
        assert len(ctl & on[0]) >= 2 and len(ctl & on[len(models) - 1]) >= 2
        mid = set().union(*(on[k] for k in range(2, len(models) - 2)))
        assert len(ctl & mid) >= 2
        measured = set().union(*on.values())
        assert len(ctl & measured) >= 6


def test_block_control_layout(small):
    cfg = replace(small, n_strips=4, photos_per_strip=9, control="block", block_xy_every=2,
                  block_z_every=4)
    sim = simulate(cfg)
    g, t = sim.block.ground, sim.truth
    roles = np.array(g.roles)
    assert {"control", "horizontal", "vertical", "check"} == set(roles)
    xyz = t.point_xyz(g.ids)
    X, Y = xyz[:, 0], xyz[:, 1]
    tol = 3 * cfg.jitter_mm * 1e-3 * cfg.scale
    xmin, xmax = cfg.origin_m[0], cfg.origin_m[0] + 8 * cfg.base_m
    ymin = cfg.origin_m[1] - cfg.strip_spacing_m / 2
    ymax = cfg.origin_m[1] + 3.5 * cfg.strip_spacing_m
    perim = ((np.abs(X - xmin) < tol) | (np.abs(X - xmax) < tol)
             | (np.abs(Y - ymin) < tol) | (np.abs(Y - ymax) < tol))
    assert np.all(perim[roles == "horizontal"])
    # height chains across the strips: vertical/full control in columns 0, 4 and 8 bases
    zc = np.isin(roles, ("vertical", "control"))
    col = np.round((X[zc] - xmin) / cfg.base_m)
    assert set(col) == {0.0, 4.0, 8.0}
    for c in (0.0, 4.0, 8.0):
        assert np.sum(col == c) == 5                 # every side-overlap row of the block
    assert np.all(np.isnan(g.XYZ_m[roles == "horizontal", 2]))
    assert np.all(np.isnan(g.XYZ_m[roles == "vertical", :2]))


def test_check_points_exact_count_and_truth(small):
    sim = simulate(replace(small, n_check=17, control_noise=True))
    g, t = sim.block.ground, sim.truth
    roles = np.array(g.roles)
    assert np.sum(roles == "check") == 17
    chk = roles == "check"
    np.testing.assert_array_equal(g.XYZ_m[chk], t.point_xyz(np.array(g.ids)[chk]))
    d = g.XYZ_m[~chk] - t.point_xyz(np.array(g.ids)[~chk])
    assert np.all(d != 0) and np.all(np.abs(d) < 6 * 0.05)      # noisy control
    with pytest.raises(SimulationError, match="check points requested"):
        simulate(replace(small, n_check=10_000))


def test_noise_level_and_camera_sigma(small):
    cfg = replace(small, n_strips=4, photos_per_strip=10, sigma_mm=0.01)
    sim = simulate(cfg)
    e = sim.block.image.xy_mm - sim.xy_systematic_mm
    assert 0.009 < np.sqrt(np.mean(e ** 2)) < 0.011
    assert sim.block.cameras["camera"].sigma_mm == 0.01
    assert simulate(replace(cfg, sigma_mm=0.0)).block.cameras["camera"].sigma_mm == 0.001


def test_systematic_errors(small):
    k1, a, sh = 4e-9, 2e-4, -1e-4
    sim = simulate(replace(small, **{**EXACT, "k1_per_mm2": k1, "film_affinity": a,
                                     "film_shear": sh}))
    xy = sim.xy_exact_mm
    d = xy * (1 + k1 * np.sum(xy ** 2, axis=1, keepdims=True))
    expect = np.column_stack([(1 + a) * d[:, 0] + sh * d[:, 1], d[:, 1]])
    np.testing.assert_allclose(sim.block.image.xy_mm, expect, rtol=0, atol=1e-12)
    r = np.hypot(*xy.T)
    assert np.max(np.abs(sim.block.image.xy_mm - xy)) > 1e-3      # it did something
    assert np.max(np.hypot(*(d - xy).T)) == pytest.approx(k1 * r.max() ** 3, rel=1e-9)


def test_blunders_match_difference_of_noisy_and_clean(tmp_path, small):
    cfg = replace(small, blunder_rate=0.03, blunder_mm=0.2, sigma_mm=0.005)
    write_simulation(simulate(cfg), tmp_path / "b")
    write_simulation(simulate(replace(cfg, blunder_rate=0.0)), tmp_path / "c")
    noisy, clean = read_block(tmp_path / "b"), read_block(tmp_path / "c")
    assert noisy.image.photo_idx.tolist() == clean.image.photo_idx.tolist()
    diff = noisy.image.xy_mm - clean.image.xy_mm
    readme = (tmp_path / "b" / "truth" / "README").read_text()
    listed = readme.split("Injected blunders (photo point dx_mm dy_mm):\n")[1].split("\n")
    listed = [ln.split() for ln in listed if ln.strip()]
    assert len(listed) == round(0.03 * len(noisy.image)) > 0
    rows = {}
    for k in range(len(noisy.image)):
        rows[(noisy.image.photo_ids[noisy.image.photo_idx[k]],
              noisy.image.point_ids[noisy.image.point_idx[k]])] = k
    hit = np.zeros(len(diff), bool)
    for ph, pt, dx, dy in listed:
        k = rows[(ph, pt)]
        hit[k] = True
        np.testing.assert_allclose(diff[k], [float(dx), float(dy)], rtol=0, atol=1e-12)
        assert np.hypot(float(dx), float(dy)) == pytest.approx(0.2)
    assert np.all(diff[~hit] == 0)
    # and against the noise-free projection of the truth: blunder + noise
    t = load_truth(tmp_path / "b")
    sim_exact = simulate(replace(cfg, **EXACT))
    e = noisy.image.xy_mm - sim_exact.xy_exact_mm
    assert np.all(np.abs(e[~hit]) < 6 * 0.005)
    assert np.all(np.hypot(*e[hit].T) > 0.2 - 6 * 0.005)
    assert t.blunders and len(t.blunders) == len(listed)


def test_large_kappa_range():
    sim = simulate(SimulationConfig(seed=9, kappa_max_deg=25.0, kappa_sigma_deg=0.0,
                                    n_strips=3, photos_per_strip=8, n_check=0))
    k = wrap_angle(sim.truth.opk_rad[:, 2] - np.array([0.0] * 8 + [np.pi] * 8 + [0.0] * 8))
    assert np.abs(k).max() <= np.radians(25.0 + 3.5 * 1.0) and np.abs(k).max() > np.radians(15)


@pytest.mark.parametrize("kw, msg", [({"tie_points": 7}, "tie_points"),
                                     ({"control": "ring"}, "control"),
                                     ({"forward_overlap": 0.3}, "forward_overlap"),
                                     ({"f_mm": 0.0}, "f_mm"),
                                     ({"blunder_rate": 2.0}, "blunder_rate")])
def test_bad_parameters(kw, msg):
    with pytest.raises(SimulationError, match=msg):
        SimulationConfig(**kw)


# -- the command ------------------------------------------------------------------------

def test_cli_writes_refuses_and_forces(tmp_path):
    r = CliRunner()
    out = tmp_path / "blk"
    res = r.invoke(cli, ["simulate", "--strips", "2", "--photos", "4", "--check", "3",
                         "--seed", "11", "--sigma", "0.004", str(out)])
    assert res.exit_code == 0, res.output
    assert "wrote" in res.output
    b = read_block(out)
    assert b.name == "blk" and len(b.strips) == 2 and b.cameras["camera"].sigma_mm == 0.004
    readme = (out / "truth" / "README").read_text()
    assert ("aerotri simulate --seed 11 --strips 2 --photos 4 --check 3 --sigma 0.004 blk"
            in readme)
    res = r.invoke(cli, ["simulate", "--preset", "demo", str(out)])
    assert res.exit_code == 1 and "--force" in res.output and "Traceback" not in res.output
    res = r.invoke(cli, ["simulate", "--preset", "demo", "--force", str(out)])
    assert res.exit_code == 0 and read_block(out).name == "demo"
    res = r.invoke(cli, ["simulate", "--tie-points", "7", str(tmp_path / "x")])
    assert res.exit_code == 2
    res = r.invoke(cli, ["simulate", "--check", "5000", str(tmp_path / "y")])
    assert res.exit_code == 1 and "check points" in res.output


def test_recorded_command_reproduces_block(tmp_path, monkeypatch):
    """The command written in truth/README, run again, gives the same bytes."""
    r = CliRunner()
    first = tmp_path / "one" / "blk"
    args = ["simulate", "--preset", "demo", "--seed", "12", "--kappa-max", "20",
            "--blunder-rate", "0.05", "--no-alternate", "--format", "200", "190",
            "--control", "block", str(first)]
    assert r.invoke(cli, args).exit_code == 0
    readme = (first / "truth" / "README").read_text()
    cmd = readme.split("Made by (run in the directory that holds the block):\n")[1]
    cmd = cmd.splitlines()[0].split()
    assert cmd[:2] == ["aerotri", "simulate"] and cmd[-1] == "blk"
    (tmp_path / "two").mkdir()
    monkeypatch.chdir(tmp_path / "two")
    res = r.invoke(cli, cmd[1:])
    assert res.exit_code == 0, res.output
    assert same_bytes(first, tmp_path / "two" / "blk")


def test_presets_are_valid_configs():
    assert set(PRESETS) == {"demo", *(f"area{k}" for k in range(1, 7))}
    for name, cfg in PRESETS.items():
        assert cfg.name == name


def test_shift_of_the_ground_frame_leaves_the_images_alone(small):
    """The terrain and the flight plan move with the origin: same image coordinates."""
    a = simulate(replace(small, **EXACT))
    b = simulate(replace(small, **EXACT, origin_m=(500000.0, 6000000.0)))
    np.testing.assert_allclose(b.block.image.xy_mm, a.block.image.xy_mm, rtol=0, atol=1e-7)
    shift = np.array([500000.0 - small.origin_m[0], 6000000.0 - small.origin_m[1], 0.0])
    np.testing.assert_allclose(b.truth.XYZ_m - a.truth.XYZ_m,
                               np.tile(shift, (len(a.truth.XYZ_m), 1)), rtol=0, atol=1e-6)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), n_strips=st.integers(1, 4), photos=st.integers(2, 8),
       pattern=st.sampled_from(sorted(TIE_PATTERNS)), control=st.sampled_from(["strip", "block",
                                                                              "none"]),
       kappa_max=st.floats(0.0, 25.0), n_check=st.integers(0, 6))
def test_invariants_of_random_configurations(seed, n_strips, photos, pattern, control,
                                             kappa_max, n_check):
    cfg = SimulationConfig(seed=seed, n_strips=n_strips, photos_per_strip=photos,
                           tie_points=pattern, control=control, kappa_max_deg=kappa_max,
                           n_check=n_check, blunder_rate=0.01)
    try:
        sim = simulate(cfg)
    except SimulationError as e:          # only for impossible requests, said clearly
        assert "check points requested" in str(e) or "falls outside" in str(e)
        return
    b = sim.block
    assert b.image.rays_per_point().min() >= 2
    assert np.all(np.abs(sim.xy_systematic_mm) <= 90.0)
    assert b.ground.roles.count("check") == n_check
    assert set(b.ground.ids) <= set(b.image.point_ids)
    assert len(sim.truth.blunders) == round(0.01 * len(b.image))
    again = simulate(cfg)
    assert np.array_equal(again.block.image.xy_mm, b.image.xy_mm)



WINDOW_CASES = {
    "default 3x8": {},
    "large tilts and swing": {"tilt_sigma_deg": 6.0, "kappa_max_deg": 40.0,
                              "position_sigma_m": 60.0, "height_sigma_m": 40.0},
    "high relief": {"relief_m": 390.0, "tilt_sigma_deg": 3.0, "kappa_max_deg": 25.0},
    "wide angle, systematic errors": {"f_mm": 88.0, "format_mm": (230.0, 230.0),
                                      "tilt_sigma_deg": 4.0, "k1_per_mm2": 4e-8,
                                      "film_affinity": -2e-3, "film_shear": 1e-3,
                                      "film_sigma": 1e-3},
    "negative k1": {"k1_per_mm2": -2e-8, "film_affinity": -1e-3, "film_sigma": 5e-4,
                    "tilt_sigma_deg": 3.0},
    "k1 fold reachable": {"k1_per_mm2": -1e-6},
    "in a CRS, tilted": {"crs": "EPSG:28404", "origin_lonlat_h": (21.0, 55.0, 100.0),
                         "tilt_sigma_deg": 5.0, "kappa_max_deg": 20.0, "relief_m": 200.0},
}


@pytest.mark.parametrize("name", sorted(WINDOW_CASES))
def test_windowed_projection_equals_all_pairs(tmp_path, name):
    """The windowed projection (default) and the brute-force all-pairs projection give
    the same block, byte for byte; every observation of the all-pairs block lies within
    window_radius of its photo (the bound the window relies on); and the window is a
    real one (it leaves most pairs out) unless the geometry gives no bound."""
    from aerotri.simulation.core import _STREAMS
    from aerotri.simulation.geometry import _candidate_pairs, window_radius

    cfg = SimulationConfig(seed=11, n_strips=3, photos_per_strip=8, control="none",
                           n_check=0, blunder_rate=0.01, exterior="true",
                           **WINDOW_CASES[name])
    win, full = simulate(cfg), simulate(cfg, window=False)
    write_simulation(win, tmp_path / "w")
    write_simulation(full, tmp_path / "f")
    assert same_bytes(tmp_path / "w", tmp_path / "f")
    np.testing.assert_array_equal(win.xy_exact_mm, full.xy_exact_mm)
    assert len(full.block.image) > 100
    # the bound, on the brute-force observations, in the frame the simulation ran in
    t = full.truth if full.truth_local is None else full.truth_local
    R = t.R_photo_to_ground
    seq = np.random.SeedSequence(cfg.seed).spawn(len(_STREAMS))[_STREAMS.index("film")]
    film = cfg.film_sigma * np.random.default_rng(seq).standard_normal((len(R), 3))
    radius = window_radius(cfg, R, t.C_m, t.XYZ_m, film)
    if name == "k1 fold reachable":
        assert radius == np.inf        # points far away could fold back into the frame
        return
    img = full.block.image
    pos = {p: i for i, p in enumerate(t.point_ids)}
    pj = np.array([pos[p] for p in img.point_ids])[img.point_idx]
    dist = np.hypot(*(t.C_m[img.photo_idx, :2] - t.XYZ_m[pj, :2]).T)
    assert dist.max() <= radius < 3 * dist.max()
    pi, _ = _candidate_pairs(cfg, R, t.C_m, t.XYZ_m, film)
    assert len(pi) < 0.6 * len(R) * len(t.XYZ_m)


def test_too_small_window_would_be_caught(monkeypatch):
    """The comparison above has power: a window a third too small loses observations."""
    import aerotri.simulation.geometry as S

    cfg = SimulationConfig(seed=11, n_strips=3, photos_per_strip=8, control="none",
                           n_check=0)
    full = simulate(cfg, window=False)
    real = S.window_radius
    monkeypatch.setattr(S, "window_radius", lambda *a: real(*a) / 3)
    assert len(simulate(cfg).block.image) < len(full.block.image)


# -- faults for the robust-adjustment tests: sparse control, gaps, control blunders -------

def test_corner_control_layouts():
    cfg = SimulationConfig(n_strips=3, photos_per_strip=8, control="corners", n_check=10)
    g = simulate(cfg).block.ground
    ctl = [i for i, r in enumerate(g.roles) if r != "check"]
    assert [g.roles[i] for i in ctl] == ["control"] * 4
    XY = g.XYZ_m[ctl, :2]
    allxy = simulate(replace(cfg, control="none", n_check=0)).truth.XYZ_m[:, :2]
    # one control point near each corner of the block (within a base and a strip spacing)
    for cx in (allxy[:, 0].min(), allxy[:, 0].max()):
        for cy in (allxy[:, 1].min(), allxy[:, 1].max()):
            assert np.min(np.hypot(XY[:, 0] - cx, XY[:, 1] - cy)) < 0.5 * cfg.base_m
    g2 = simulate(replace(cfg, control="corners-chains")).block.ground
    roles = [r for r in g2.roles if r != "check"]
    # 3 strips: 4 side-overlap rows at both ends = 8 points, the 4 corners full
    assert roles.count("control") == 4 and roles.count("vertical") == 4


def _triple(block, photo):
    """Points measured on a photo and on both its neighbours in the strip."""
    s = next(s for s in block.strips if photo in s.photos)
    k = s.photos.index(photo)
    ids = [set(block.image.point_ids[i] for i in block.image.point_idx[
        block.image.rows_of_photo(p)]) for p in s.photos[k - 1:k + 2]]
    return ids[0] & ids[1] & ids[2]


@pytest.mark.parametrize("keep", [0, 1])
def test_triple_overlap_gaps(tmp_path, keep):
    cfg = SimulationConfig(n_strips=2, photos_per_strip=7, triple_gaps=3, gap_keep=keep,
                           seed=5, n_check=5)
    sim = simulate(cfg)
    b = sim.block
    assert len(sim.truth.gaps) == 3 and len(set(sim.truth.gaps)) == 3
    clean = simulate(replace(cfg, triple_gaps=0))
    for s in b.strips:
        for p in s.photos[1:-1]:
            n = len(_triple(b, p))
            assert len(_triple(clean.block, p)) >= 3
            if p in sim.truth.gaps:
                assert n == keep, p
            else:
                # a gap in the neighbouring strip at the same place takes the shared
                # side-overlap point too: the connection holds with two
                assert n >= 2, p
    # the same geometry otherwise
    assert len(clean.block.image) > len(b.image)
    np.testing.assert_array_equal(clean.truth.C_m, sim.truth.C_m)
    write_simulation(sim, tmp_path / "g")
    assert load_truth(tmp_path / "g").gaps == sim.truth.gaps
    assert "Triple-overlap gaps" in (tmp_path / "g" / "truth" / "README").read_text()


@pytest.mark.parametrize("axis", ["z", "xy"])
def test_control_blunders(tmp_path, axis):
    cfg = SimulationConfig(n_strips=2, photos_per_strip=6, control="block", seed=2,
                           control_blunders=2, control_blunder_m=2.5, control_blunder_axis=axis)
    sim = simulate(cfg)
    g, t = sim.block.ground, sim.truth
    assert len(t.control_blunders) == 2
    for cb in t.control_blunders:
        i = g.index(cb.point)
        d = np.nan_to_num(g.XYZ_m[i] - t.point_xyz([cb.point])[0])
        np.testing.assert_allclose(d, [cb.dX_m, cb.dY_m, cb.dZ_m], atol=1e-9)
        assert np.hypot(np.hypot(cb.dX_m, cb.dY_m), cb.dZ_m) == pytest.approx(2.5)
        assert (cb.dZ_m != 0) == (axis == "z")
        assert g.roles[i] in (("control", "vertical") if axis == "z"
                              else ("control", "horizontal"))
    # every other control point is exact
    bad = {cb.point for cb in t.control_blunders}
    others = [i for i, (p, r) in enumerate(zip(g.ids, g.roles)) if r != "check" and p not in bad]
    d = np.nan_to_num(g.XYZ_m[others] - t.point_xyz([g.ids[i] for i in others]))
    assert np.abs(d).max() < 1e-9
    write_simulation(sim, tmp_path / "c")
    assert load_truth(tmp_path / "c").control_blunders == t.control_blunders


def test_fault_options_validated():
    for bad in ({"triple_gaps": 99}, {"gap_keep": 2}, {"control_blunders": -1},
                {"control_blunder_m": 0.0}, {"control_blunder_axis": "x"},
                {"control": "corner"}):
        with pytest.raises(SimulationError):
            SimulationConfig(**bad)


# -- fiducials and pixels (FORMAT v2) ---------------------------------------------------------

FILM = dict(seed=5, sigma_mm=0.0, k1_per_mm2=0.0, film_affinity=1.5e-4, film_shear=-1e-4,
            film_sigma=5e-4, blunder_rate=0.0)


@pytest.mark.parametrize("n_marks", [4, 8])
def test_fiducial_interior_orientation_removes_the_film_deformation(tmp_path, n_marks):
    """Read back from its pixels and fiducials, a simulated film block's photo coordinates
    differ from the error-free projection by the fiducial noise propagated through the
    affine (about sigma_f * sqrt(6 / 2n)), not by the film deformation (5e-4 * 90 mm =
    45 um at the edge)."""
    sigma_f = 0.002
    cfg = SimulationConfig(**FILM, fiducials=n_marks, fiducial_sigma_mm=sigma_f,
                           pixel_size_mm=0.015)
    sim = simulate(cfg)
    blk = read_block(write_simulation(sim, tmp_path / "b"))
    assert blk.format_version == 2 and blk.equals(sim.block)
    assert (tmp_path / "b" / "image_points.csv").read_text().startswith("photo,point,col,row")
    film_rms = np.sqrt(np.mean((sim.xy_systematic_mm - sim.xy_exact_mm) ** 2))
    after_rms = np.sqrt(np.mean((blk.image.xy_mm - sim.xy_exact_mm) ** 2))
    assert film_rms > 0.02
    assert after_rms < 2 * sigma_f
    assert len(blk.interior) == len(blk.photos) and not blk.flagged_photos
    rms = np.array([io.rms_um for io in blk.interior.values()])
    if n_marks == 8:  # redundancy 10: the residuals show the fiducial noise
        assert 0.3 * sigma_f * 1e3 < np.median(rms) < 1.5 * sigma_f * 1e3


def test_noise_free_fiducials_restore_the_exact_projection():
    cfg = SimulationConfig(**FILM, fiducials=4, fiducial_sigma_mm=0.0, pixel_size_mm=0.02)
    sim = simulate(cfg)
    np.testing.assert_allclose(sim.block.image.xy_mm, sim.xy_exact_mm, atol=1e-9)


def test_fiducials_keep_the_geometry_and_the_mm_block():
    """The scan stream is the last one: the photos, points and noise of a block are the
    same with and without fiducials."""
    base = simulate(SimulationConfig(seed=3))
    fid = simulate(SimulationConfig(seed=3, fiducials=8, pixel_size_mm=0.015))
    np.testing.assert_array_equal(base.xy_exact_mm, fid.xy_exact_mm)
    np.testing.assert_array_equal(base.truth.C_m, fid.truth.C_m)
    assert base.block.format_version == 1 and base.block.measured is None


def test_digital_camera_in_pixels(tmp_path):
    cfg = SimulationConfig(seed=4, pixel_size_mm=0.005, format_mm=(60.0, 40.0), f_mm=35.0,
                           H_m=300.0, relief_m=5.0, jitter_mm=0.5)
    sim = simulate(cfg)
    cam = sim.block.cameras["camera"]
    assert cam.model.image_size_px == (12000, 8000) and not cam.model.fiducials_mm
    blk = read_block(write_simulation(sim, tmp_path / "d"))
    assert blk.equals(sim.block) and dict(blk.interior) == {}
    # noise only: the pixel round trip is exact to rounding
    d = blk.image.xy_mm - sim.block.image.xy_mm
    assert np.max(np.abs(d)) == 0.0
    assert not (tmp_path / "d" / "fiducials.csv").exists()


@pytest.mark.parametrize("kw,fragment", [
    (dict(fiducials=8), "fiducials need pixel_size_mm"),
    (dict(fiducials=6, pixel_size_mm=0.015), "fiducials must be one of 0, 4, 8"),
    (dict(pixel_size_mm=0.007), "whole pixels"),
    (dict(pixel_size_mm=-1.0), "pixel_size_mm must be > 0"),
    (dict(fiducial_sigma_mm=-1.0), "fiducial_sigma_mm must be >= 0"),
])
def test_bad_fiducial_options(kw, fragment):
    with pytest.raises(SimulationError, match=fragment):
        SimulationConfig(**kw)


def test_simulate_cli_writes_a_pixel_block(tmp_path):
    res = CliRunner().invoke(cli, ["simulate", "--preset", "demo", "--fiducials", "8",
                                   "--pixel-size", "0.015", str(tmp_path / "px")])
    assert res.exit_code == 0, res.output
    text = (tmp_path / "px" / "truth" / "README").read_text()
    assert "--fiducials 8 --pixel-size 0.015" in text and "Fiducials: 8 marks" in text
    assert (tmp_path / "px" / "fiducials.csv").exists()


def test_ids_stay_unique_beyond_their_digits():
    """A 200 x 500-photo block has 1,500 point columns: five-digit ids (RRCCC) collided
    there (row 10's column 1234 and row 101's column 234), the rays of two points became
    one point's and the chained start values were 50 km off; photo ids SNNN collide beyond
    999 photos a strip.  The short forms stay where they are unique."""
    from aerotri.simulation import photo_id, point_id

    pts = [point_id(r, c) for r in range(1, 151) for c in range(1, 1201)]
    assert len(set(pts)) == len(pts)
    assert point_id(3, 17) == "03017" and point_id(101, 234) != point_id(10, 1234)
    photos = [photo_id(s, n) for s in range(1, 121) for n in range(1, 1101)]
    assert len(set(photos)) == len(photos)
    assert photo_id(2, 5) == "2005"
