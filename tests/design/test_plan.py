"""``aerotri plan``: predicted image points, sigmas against the bundle on simulated
measurements of the same design, redundancy numbers, blunders, the CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.design.plan import DELTA0, R_UNCONTROLLED, _dense_reliability, format_plan, plan_block
from aerotri.design.planned import read_planned_block
from aerotri.diagnostics import with_code
from aerotri.errors import BlockFormatError
from aerotri.io.reader import read_block
from aerotri.io.truth import load_truth, write_simulation
from aerotri.pipeline import ro_options_for
from aerotri.pipeline.block import run_block
from aerotri.simulation import SimulationConfig, simulate

SAMPLES = Path(__file__).resolve().parents[2] / "sample_blocks"


def _design_of(sample: str, dest: Path, ties: bool = True) -> Path:
    """The design of a sample block: its block.toml and ground points, its true exterior
    orientation as the plan, its true points as the planned tie points."""
    src = SAMPLES / sample
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy(src / "block.toml", dest)
    shutil.copy(src / "ground_points.csv", dest)
    shutil.copy(src / "truth" / "exterior.csv", dest / "exterior.csv")
    if ties:
        shutil.copy(src / "truth" / "points.csv", dest / "tie_points.csv")
    return dest


@pytest.fixture(scope="module")
def area5_plan(tmp_path_factory):
    d = _design_of("area5", tmp_path_factory.mktemp("plan") / "area5")
    pb = read_planned_block(d)
    return pb, plan_block(pb)


def test_plan_predicts_the_measured_observations(area5_plan):
    pb, _ = area5_plan
    measured = read_block(SAMPLES / "area5")
    pairs = set(zip((measured.image.photo_ids[i] for i in measured.image.photo_idx),
                    (measured.image.point_ids[j] for j in measured.image.point_idx)))
    planned = set(zip((pb.block.image.photo_ids[i] for i in pb.block.image.photo_idx),
                      (pb.block.image.point_ids[j] for j in pb.block.image.point_idx)))
    # the simulator measures the points inside the frame (after its small systematic
    # image errors): the same pairs up to a few at the frame edges
    assert len(planned ^ pairs) <= 0.01 * len(pairs)


def test_plan_sigmas_match_the_bundle_on_simulated_measurements(area5_plan):
    """The same design measured (the sample block) and adjusted by ``aerotri block``
    (rejection off, so both use the same observations): the a-priori check sigmas differ
    only by the linearisation point (the adjusted values against the planned ones)."""
    pb, res = area5_plan
    b = read_block(SAMPLES / "area5")
    # the plan predicts least-squares precision: compare with the least-squares bundle
    run = run_block(b, ro=ro_options_for(b), robust="none", reject_threshold=None)
    pos = {p: k for k, p in enumerate(res.point_ids)}
    ids = run.result.predicted_ids
    assert len(ids) == 55
    ratio = np.array([res.sigma_m[pos[p]] for p in ids]) / run.result.predicted_sigma_m
    assert np.all(np.abs(ratio - 1) < 0.03), ratio
    rep = res.report()
    for ax in "XYZ":
        assert rep["predicted"]["check"][f"sigma_{ax}_m"] == pytest.approx(
            run.result.predicted()[f"sigma_{ax}"], rel=0.01)


def test_dense_inverse_equals_the_gtsam_marginals(area5_plan):
    pb, res = area5_plan
    net = pb.planned
    d = _dense_reliability(pb, {p: j for j, p in enumerate(net.point_ids)},
                           {p: i for i, p in enumerate(net.photo_ids)})
    chk = res.select("check")
    np.testing.assert_allclose(d["sigma"][chk], res.sigma_m[chk], rtol=1e-6)


def test_redundancy_numbers_sum_to_the_redundancy(area5_plan):
    pb, res = area5_plan
    net = pb.planned
    d = _dense_reliability(pb, {p: j for j, p in enumerate(net.point_ids)},
                           {p: i for i, p in enumerate(net.photo_ids)})
    total = d["r"].sum() + d["ctrl_r"].sum()
    assert total == pytest.approx(res.redundancy, abs=1e-6)
    assert res.redundancy == 2 * len(pb.block.image) + len(d["ctrl"]) - res.n_unknowns
    assert np.all(d["r"] > -1e-9) and np.all(d["r"] < 1 + 1e-9)
    # Baarda's MDB of an image coordinate
    sig = pb.block.camera_of(pb.block.photos[0]).sigma_mm
    ok = d["r"] >= R_UNCONTROLLED
    np.testing.assert_allclose(d["mdb"][ok], DELTA0 * sig / np.sqrt(d["r"][ok]))
    # below R_UNCONTROLLED an observation is uncontrolled: no MDB (null and flagged)
    assert np.all(np.isinf(d["mdb"][~ok])) and (~ok).any()
    rep = res.report()
    unc = [o for o in rep["observations"] if o["uncontrolled_x"]]
    assert unc and all(o["mdb_x_mm"] is None for o in unc)
    assert all(p["mdb_mm"] is None and p["effect_z_m"] is None
               for p in rep["points"] if p["uncontrolled"])
    # a point on two photos without control has no check on its x-parallax; 4 rays and
    # more are well checked
    roles = np.array(res.roles, dtype=object)
    two = (res.rays == 2) & np.isin(roles, ("tie", "check"))
    assert np.all(res.r_min[two] < 0.01)
    assert np.median(res.r_min[res.rays >= 4]) > 0.2
    assert np.all(res.effect_xy_m[res.rays >= 4] < 0.5)


def test_generated_tie_points(tmp_path):
    d = _design_of("demo", tmp_path / "demo", ties=False)
    pb = read_planned_block(d, terrain_Z_m=100.0)
    assert pb.generated_ties > 0 and pb.terrain_Z_m == 100.0
    res = plan_block(pb)
    ties = res.select("tie")
    assert 0 < len(ties) <= pb.generated_ties
    assert np.all(np.isfinite(res.sigma_m[res.select("check")]))
    # the standard positions: every tie point on at least two photos; those at the nadir
    # points of inner photos (triple overlap) on three, six in the side overlap
    assert res.rays[ties].min() >= 2
    assert np.mean(res.rays[ties] >= 3) > 0.3 and res.rays[ties].max() == 6


def test_missing_exterior_is_a_format_error(tmp_path):
    d = _design_of("demo", tmp_path / "demo")
    (d / "exterior.csv").unlink()
    with pytest.raises(BlockFormatError, match="exterior.csv"):
        read_planned_block(d)


def test_image_points_give_the_observation_pattern_unless_geometry_only(tmp_path):
    d = _design_of("demo", tmp_path / "demo")
    shutil.copy(SAMPLES / "demo" / "image_points.csv", d)
    pb = read_planned_block(d)
    n_measured = len(read_block(SAMPLES / "demo").image)
    assert len(pb.block.image) <= n_measured
    assert len(read_planned_block(d, geometry_only=True).block.image) > 0


def _plan_dir_of(block_dir: Path, dest: Path) -> Path:
    """The design of a written simulation (as ``_design_of`` for a sample block)."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("block.toml", "ground_points.csv"):
        shutil.copy(block_dir / name, dest)
    shutil.copy(block_dir / "truth" / "exterior.csv", dest / "exterior.csv")
    shutil.copy(block_dir / "truth" / "points.csv", dest / "tie_points.csv")
    return dest


def test_crs_design_matches_the_bundle_in_the_same_local_frame(tmp_path):
    """A design in UTM (EPSG:32634, 8 km across) is planned in the local topocentric frame
    that ``aerotri block`` adjusts its measurements in: the same origin, the same image
    points (the error-free ones the simulator measured before noise), and check sigmas
    within 3 % of the least-squares bundle's; coordinates are reported in the CRS."""
    cfg = SimulationConfig(name="utm", seed=3, n_strips=3, photos_per_strip=8, n_check=8,
                           relief_m=40.0, crs="EPSG:32634", origin_lonlat_h=(21.0, 55.0, 100.0))
    sim_dir = write_simulation(simulate(cfg), tmp_path / "sim")
    pb = read_planned_block(_plan_dir_of(sim_dir, tmp_path / "plan"))
    b = read_block(sim_dir)
    assert b.crs == pb.crs == "EPSG:32634" and pb.block.crs is None
    run = run_block(b, ro=ro_options_for(b), robust="none", reject_threshold=None)
    np.testing.assert_allclose(pb.frame.origin_crs, run.frame.origin_crs, atol=1e-9)
    res = plan_block(pb)
    pos = {p: k for k, p in enumerate(res.point_ids)}
    ids = run.result.predicted_ids
    assert len(ids) == cfg.n_check
    ratio = np.array([res.sigma_m[pos[p]] for p in ids]) / run.result.predicted_sigma_m
    assert np.all(np.abs(ratio - 1) < 0.03), ratio
    # the planned points are the truth: reported back in UTM to the conversion's 1e-6 m
    t = load_truth(sim_dir)
    truth = dict(zip(t.point_ids, t.XYZ_m))
    rep = {p["point"]: p for p in res.report()["points"]}
    for p in ids:
        np.testing.assert_allclose([rep[p][f"{c}_m"] for c in "XYZ"], truth[p], atol=1e-5)
    assert "east, north, up" in res.report()["predicted"]["note"]


def _sloped_dem(path: Path, x0, y0, n, step, z0, gx, gy, gxy=0.0) -> Path:
    """An ESRI ASCII grid of z0 + gx (X - x0) + gy (Y - y0) + gxy (X - x0)(Y - y0) at the
    cell centres (x0, y0 the centre of the lower-left cell)."""
    X = x0 + step * np.arange(n)
    Y = y0 + step * np.arange(n)
    dX, dY = np.meshgrid(X - x0, Y - y0)
    Z = z0 + gx * dX + gy * dY + gxy * dX * dY
    rows = "\n".join(" ".join(repr(float(v)) for v in r) for r in Z[::-1])
    path.write_text(f"ncols {n}\nnrows {n}\nxllcenter {x0}\nyllcenter {y0}\ncellsize {step}\n"
                    f"NODATA_value -9999\n{rows}\n")
    return path


def test_sloped_dem_gives_the_generated_points_their_bilinear_heights(tmp_path):
    d = _design_of("demo", tmp_path / "demo", ties=False)
    flat = read_planned_block(d, terrain_Z_m=100.0)
    g = read_block(SAMPLES / "demo").ground
    lo = np.nanmin(g.XYZ_m[:, :2], axis=0) - 3000.0
    # 2 % east, -1 % north and a twist: bilinear reproduces it exactly inside every cell
    _sloped_dem(d / "dem.asc", lo[0], lo[1], 40, 250.0, 100.0, 0.02, -0.01, 1e-6)
    pb = read_planned_block(d)
    assert pb.dem is not None and pb.dem.source == "dem.asc"
    net = pb.planned
    gen = [k for k, p in enumerate(net.point_ids) if p.startswith("T")]
    XY = net.XYZ_m[gen, :2]
    dX, dY = XY[:, 0] - lo[0], XY[:, 1] - lo[1]
    expect = 100.0 + 0.02 * dX - 0.01 * dY + 1e-6 * dX * dY
    np.testing.assert_allclose(net.XYZ_m[gen, 2], expect, rtol=0, atol=1e-9)
    assert np.ptp(net.XYZ_m[gen, 2]) > 20.0      # the slope really moved them
    # same X, Y as on flat terrain (the layout does not depend on the heights)
    fl = {p: X for p, X in zip(flat.planned.point_ids, flat.planned.XYZ_m)}
    np.testing.assert_allclose([fl[net.point_ids[k]][:2] for k in gen], XY, atol=1e-9)
    # the image points are those of the sloped terrain: collinearity of the new heights
    res = plan_block(pb)
    assert np.all(np.isfinite(res.sigma_m[res.select("check")]))
    rep = res.report()
    assert rep["design"]["dem"] == "dem.asc"
    # --dem overrides the directory's file; a DEM the block is off keeps the terrain height
    far = _sloped_dem(tmp_path / "far.asc", 1e6, 1e6, 3, 10.0, 500.0, 0.0, 0.0)
    off = read_planned_block(d, dem=far, terrain_Z_m=100.0)
    (d,) = with_code(off.warnings, "plan.off_dem")
    assert "far.asc" in d.message and d.figure("terrain_Z_m") == 100.0
    ids_off = [k for k, p in enumerate(off.planned.point_ids) if p.startswith("T")]
    np.testing.assert_allclose(off.planned.XYZ_m[ids_off, 2], 100.0)


def test_cli_plan_with_dem(tmp_path):
    d = _design_of("demo", tmp_path / "demo", ties=False)
    g = read_block(SAMPLES / "demo").ground
    lo = np.nanmin(g.XYZ_m[:, :2], axis=0) - 3000.0
    dem = _sloped_dem(tmp_path / "slope.asc", lo[0], lo[1], 40, 250.0, 100.0, 0.02, 0.0)
    r = CliRunner().invoke(cli, ["plan", str(d), "--dem", str(dem), "--json",
                                 str(tmp_path / "p.json")])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "p.json").read_text())
    assert rep["design"]["dem"] == "slope.asc"
    ties = [p for p in rep["points"] if p["role"] == "tie"]
    np.testing.assert_allclose([p["Z_m"] for p in ties],
                               [100.0 + 0.02 * (p["X_m"] - lo[0]) for p in ties], atol=1e-9)


def test_cli_plan(tmp_path):
    d = _design_of("demo", tmp_path / "demo")
    out = tmp_path / "o"
    out.mkdir()   # an output's parent must exist (checked before any work)
    r = CliRunner().invoke(cli, ["plan", str(d), "--json", str(out / "p.json"), "--csv",
                                 str(out / "p.csv"), "--plot", str(out / "p.png")])
    assert r.exit_code == 0, r.output
    assert "predicted sigmas (a priori, RMS of 8 check points, cm)" in r.output
    rep = json.loads((out / "p.json").read_text())
    assert rep["test"]["delta0"] == DELTA0 and rep["reliability"]["computed"]
    assert len((out / "p.csv").read_text().splitlines()) == 1 + len(rep["points"])
    assert (out / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = CliRunner().invoke(cli, ["plan", str(tmp_path)])
    assert r.exit_code == 1 and "block.toml" in r.output


def test_without_the_dense_inverse_only_check_sigmas(tmp_path):
    from aerotri.design.plan import format_plan

    pb = read_planned_block(_design_of("demo", tmp_path / "demo"))
    full, light = plan_block(pb), plan_block(pb, dense=False)
    chk = full.select("check")
    np.testing.assert_array_equal(light.sigma_m[chk], full.sigma_m[chk])
    assert np.all(np.isnan(light.r_min)) and np.all(np.isnan(light.sigma_m[full.select("tie")]))
    assert light.report()["reliability"] == {"computed": False}
    assert light.redundancy == full.redundancy
    assert "not computed" in format_plan(light)


def test_standard_tie_points_rebuild_the_simulated_layout(tmp_path, area5_plan):
    """Without tie_points.csv the standard positions at the terrain height give the
    simulator's layout (which jitters each point by up to 2 mm in the image and puts it on
    the relief): as many points and image points, and about the same check sigmas."""
    _, truth_plan = area5_plan
    pb = read_planned_block(_design_of("area5", tmp_path / "a5", ties=False))
    res = plan_block(pb)
    assert len(res.point_ids) == len(truth_plan.point_ids)
    assert abs(len(pb.block.image) - len(truth_plan.planned.block.image)) <= 10
    a, b = res.report()["predicted"]["check"], truth_plan.report()["predicted"]["check"]
    for ax in "XYZ":
        assert a[f"sigma_{ax}_m"] == pytest.approx(b[f"sigma_{ax}_m"], rel=0.05)


def test_plan_of_a_measured_block_intersects_its_tie_points(tmp_path):
    """The demo block with its true exterior orientation and its measured image points:
    the tie points have no planned coordinates, so they are intersected from their
    measurements (before: 'the planned normal equations are singular'); the plan then
    predicts the check-point sigmas of the bundle on the same block."""
    demo = Path(__file__).resolve().parents[2] / "sample_blocks" / "demo"
    d = tmp_path / "demo"
    shutil.copytree(demo, d)
    shutil.copy(d / "truth" / "exterior.csv", d / "exterior.csv")
    pb = read_planned_block(d)
    assert with_code(pb.warnings, "plan.ties_intersected")[0].figures[0][1] == 38
    res = plan_block(pb)
    assert len(res.point_ids) == 55 and len(res.obs_photo) == 156
    run = run_block(read_block(demo), covariance="check")
    pred = run.result.predicted()
    rep = res.report()
    for ax in "XYZ":
        assert rep["predicted"]["check"][f"sigma_{ax}_m"] == pytest.approx(
            pred[f"sigma_{ax}"], rel=0.02)
    # two-ray points: their x coordinates are uncontrolled, shown so (no 10^4 um MDB)
    two = [p for p in rep["points"] if p["rays"] == 2 and p["role"] == "tie"]
    assert two and all(p["uncontrolled"] and p["mdb_mm"] is None for p in two)
    assert "uncontr." in format_plan(res)
    assert rep["reliability"]["mdb_max_mm"] < 1.0
