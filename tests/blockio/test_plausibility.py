"""Plausibility checks on reading: each fault in a simulated block is refused (or warned
about) with file, line, field and likely cause; the clean block and the real blocks pass."""

from __future__ import annotations

import glob
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import REALDATA
from test_reader import TOML, expect_error, make_block

from aerotri import plausibility as pl
from aerotri.block import Camera, Exterior, GroundPoints, ImageObservations
from aerotri.diagnostics import with_code
from aerotri.io import read_block, write_block
from aerotri.simulation import SimulationConfig, simulate

ROOT = Path(__file__).resolve().parents[2]
SIM = simulate(SimulationConfig(seed=0, n_strips=3, photos_per_strip=4, f_mm=153.0,
                                format_mm=(230.0, 230.0), H_m=1500.0, exterior="nominal",
                                n_check=5, sigma_mm=0.005)).block


@pytest.fixture
def clean(tmp_path):
    """The simulated block as read back from disk (so that lines are the file's)."""
    return read_block(write_block(SIM, tmp_path / "clean"))


def _write(tmp_path, block, name="blk"):
    return write_block(block, tmp_path / name)


def _with_image(block, xy):
    o = block.image
    return replace(block, image=ImageObservations(o.photo_ids, o.point_ids, o.photo_idx,
                                                  o.point_idx, xy, o.line))


def _with_camera(block, **kw):
    return replace(block, cameras={"camera": replace(block.cameras["camera"], **kw)})


def _with_ground(block, XYZ=None, sigma=None):
    g = block.ground
    return replace(block, ground=GroundPoints(g.ids, g.roles,
                                              g.XYZ_m if XYZ is None else XYZ,
                                              g.sigma_m if sigma is None else sigma,
                                              g.line, g.approx_m))


def _errors(block, check):
    return [f for f in pl.check_block(block) if f.check is check
            and f.severity is pl.Severity.ERROR]


# ---- no false alarms ------------------------------------------------------------------

REAL = sorted(str(Path(p).parent) for p in glob.glob(str(REALDATA / "**" / "block.toml"),
                                                     recursive=True))
SAMPLES = sorted(glob.glob(str(ROOT / "sample_blocks" / "*")))


@pytest.mark.parametrize("d", REAL + SAMPLES)
def test_real_and_sample_blocks_pass(d):
    assert pl.check_block(read_block(d, plausibility=False)) == ()


def test_clean_simulated_block_passes(clean):
    assert pl.check_block(clean) == () and clean.warnings == ()


# ---- image coordinates against the format ------------------------------------------------

def test_image_coordinates_in_metres(tmp_path, clean):
    d = _write(tmp_path, _with_image(clean, clean.image.xy_mm / 1000))
    expect_error(d, "image coordinates look like metres", "230 x 230 mm",
                 "give mm (x 1000)", file="image_points.csv", line=2, field="x")


@pytest.mark.parametrize("factor, unit", [(1000.0, "micrometres"), (1 / 0.025, "pixels")])
def test_image_coordinates_in_micrometres_or_pixels(tmp_path, clean, factor, unit):
    d = _write(tmp_path, _with_image(clean, clean.image.xy_mm * factor))
    expect_error(d, "lie far outside the 230 x 230 mm format", f"coordinates in {unit}",
                 file="image_points.csv", field="x")


def test_image_coordinates_in_metres_without_format(tmp_path, clean):
    blk = _with_camera(_with_image(clean, clean.image.xy_mm / 1000), format_mm=None)
    expect_error(_write(tmp_path, blk), "look like metres", "with f = 153 mm")


def test_point_outside_the_frame(tmp_path, clean):
    xy = clean.image.xy_mm.copy()
    xy[7, 0] = 140.0           # 25 mm outside the 230 mm frame
    probs = expect_error(_write(tmp_path, _with_image(clean, xy)), "lies outside the 230 x 230",
                         "a wrong measurement, or camera.format too small",
                         file="image_points.csv", line=int(clean.image.line[7]), field="x")
    assert len(probs) == 1


def test_point_just_outside_the_frame_is_tolerated(clean):
    xy = clean.image.xy_mm.copy()
    xy[7, 1] = 115.0 * (1 + 0.5 * pl.FRAME_TOLERANCE)
    assert _errors(_with_image(clean, xy), pl.Check.OUTSIDE_FRAME) == []


def test_origin_at_the_frame_corner(tmp_path, clean):
    d = _write(tmp_path, _with_image(clean, clean.image.xy_mm + 115.0))
    expect_error(d, "image points lie outside the 230 x 230 mm format",
                 "from a frame corner", file="image_points.csv", field="x")


def test_format_too_small(tmp_path, clean):
    d = _write(tmp_path, _with_camera(clean, format_mm=(120.0, 120.0)))
    expect_error(d, "lie outside the 120 x 120 mm format", "camera.format too small")


# ---- f -----------------------------------------------------------------------------------

def test_f_in_metres(tmp_path, clean):
    d = _write(tmp_path, _with_camera(clean, f_mm=0.15384))
    expect_error(d, "f = 0.15384 looks like metres for a 230 x 230 mm format", "give mm (153.84)",
                 file="block.toml", line=5, field="camera.f")


def test_f_in_micrometres(tmp_path, clean):
    d = _write(tmp_path, _with_camera(clean, f_mm=153000.0))
    expect_error(d, "f = 153000 looks like micrometres", field="camera.f")


def test_f_in_metres_without_format(tmp_path, clean):
    d = _write(tmp_path, _with_camera(clean, f_mm=0.153, format_mm=None))
    probs = expect_error(d, "f = 0.153 looks like metres for image coordinates up to",
                         field="camera.f")
    assert len(probs) == 1  # not also "image coordinates in micrometres"


# ---- x and y swapped ------------------------------------------------------------------------

def test_x_and_y_swapped(tmp_path, clean):
    d = _write(tmp_path, _with_image(clean, clean.image.xy_mm[:, ::-1]))
    probs = expect_error(d, "strip 1: the overlap of successive photos runs along image y",
                         "x and y swapped", file="image_points.csv", field="x")
    assert sum("runs along image y" in str(p) for p in probs) == 3     # every strip
    assert len(probs) == 3      # the reflection it makes is not also blamed on the ground


def test_flight_against_image_x_is_not_a_swap(clean):
    # a strip flown along -x (camera turned 180 degrees) keeps x along the flight
    assert _errors(_with_image(clean, -clean.image.xy_mm), pl.Check.XY_SWAPPED) == []


def test_model_parallax_matches_a_loop(clean):
    px, py, n, _ = pl.model_parallax(clean)
    for k, m in enumerate(clean.models):
        _, xl, xr = clean.pair(m.left, m.right)
        assert n[k] == len(xl)
        np.testing.assert_allclose([px[k], py[k]], np.median(xl - xr, axis=0), atol=1e-12)


# ---- mirrored ground frame --------------------------------------------------------------------

SWAP = [1, 0, 2]


def test_ground_x_and_y_swapped(tmp_path, clean):
    blk = _with_ground(replace(clean, exterior=None), XYZ=clean.ground.XYZ_m[:, SWAP],
                       sigma=clean.ground.sigma_m[:, SWAP])
    expect_error(_write(tmp_path, blk), "the ground frame looks mirrored", "X and Y swapped",
                 file="ground_points.csv")


def test_ground_axis_reversed(tmp_path, clean):
    xyz = clean.ground.XYZ_m * [1, -1, 1]          # a southing instead of a northing
    blk = _with_ground(replace(clean, exterior=None), XYZ=xyz)
    expect_error(_write(tmp_path, blk), "the ground frame looks mirrored",
                 file="ground_points.csv")


def test_exterior_x_and_y_swapped(tmp_path, clean):
    e = clean.exterior
    blk = replace(clean, exterior=Exterior(e.photo_ids, e.XYZ_m[:, SWAP], e.opk_rad, e.line))
    expect_error(_write(tmp_path, blk), "the ground frame looks mirrored",
                 "projection centres of the photo and its overlapping neighbours",
                 file="exterior.csv")


def test_exterior_mirror_needs_two_strips(clean):
    # a single strip: the centres lie on a line, a reflection cannot be told from a rotation
    one = replace(clean, strips=clean.strips[:1], ground=None)
    keep = np.isin(np.array(one.image.photo_ids)[one.image.photo_idx], one.strips[0].photos)
    o = one.image
    one = replace(one, image=ImageObservations(o.photo_ids, o.point_ids, o.photo_idx[keep],
                                               o.point_idx[keep], o.xy_mm[keep]))
    e = one.exterior
    mirrored = replace(one, exterior=Exterior(e.photo_ids, e.XYZ_m[:, SWAP], e.opk_rad))
    assert _errors(mirrored, pl.Check.MIRRORED_GROUND) == []


def test_one_mirrored_photo_warns(clean):
    o = clean.image
    xy = o.xy_mm.copy()
    rows = o.rows_of_photo(clean.strips[1].photos[1])
    xy[rows, 1] *= -1
    f = [f for f in pl.check_block(_with_image(clean, xy)) if f.check is pl.Check.MIRRORED_GROUND]
    assert f and all(x.severity is pl.Severity.WARNING for x in f)
    assert clean.strips[1].photos[1] in f[0].message


# ---- sigmas and absurd coordinates ----------------------------------------------------------

@pytest.mark.parametrize("sigma, text", [(5.0, "implausibly large"), (5e-6, "implausibly small")])
def test_absurd_image_sigma(tmp_path, clean, sigma, text):
    d = _write(tmp_path, _with_camera(clean, sigma_mm=sigma))
    expect_error(d, f"image sigma {sigma:g} mm is {text}", file="block.toml", line=9,
                 field="camera.sigma")


def test_absurd_ground_sigma(tmp_path, clean):
    d = _write(tmp_path, replace(clean, sigma_z_m=5000.0))
    expect_error(d, "ground sigma 5000 m is implausibly large", "give metres",
                 field="ground.sigma_z")


def test_absurd_ground_sigma_per_point(tmp_path, clean):
    sig = clean.ground.sigma_m.copy()
    sig[2, 0] = 2e4
    d = _write(tmp_path, _with_ground(clean, sigma=sig))
    expect_error(d, "is 20000 m, implausibly large", file="ground_points.csv",
                 line=int(clean.ground.line[2]), field="sigma_x")


def test_ground_x_1e30(tmp_path, clean):
    xyz = clean.ground.XYZ_m.copy()
    xyz[3, 0] = 1e30
    probs = expect_error(_write(tmp_path, _with_ground(clean, XYZ=xyz)), "X = 1e+30 m is no "
                         "ground coordinate", file="ground_points.csv",
                         line=int(clean.ground.line[3]), field="X")
    assert len(probs) == 1   # not also "far outside the block"


def test_image_x_1e30(tmp_path, clean):
    xy = clean.image.xy_mm.copy()
    xy[10, 0] = 1e30
    probs = expect_error(_write(tmp_path, _with_image(clean, xy)), "x = 1e+30 mm is no image "
                         "coordinate", file="image_points.csv",
                         line=int(clean.image.line[10]), field="x")
    assert len(probs) == 1


def test_exterior_z_1e30(tmp_path, clean):
    e = clean.exterior
    xyz = e.XYZ_m.copy()
    xyz[0, 2] = 1e30
    blk = replace(clean, exterior=Exterior(e.photo_ids, xyz, e.opk_rad, e.line))
    expect_error(_write(tmp_path, blk), "Z = 1e+30 m is no ground coordinate",
                 file="exterior.csv", line=2, field="Z")


# ---- ground points far outside the block -------------------------------------------------------

def test_ground_point_far_outside(tmp_path, clean):
    xyz = clean.ground.XYZ_m.copy()
    xyz[4, 1] += 1e6              # a digit too many in the northing
    expect_error(_write(tmp_path, _with_ground(clean, XYZ=xyz)), "times its diameter",
                 "a typo", file="ground_points.csv", line=int(clean.ground.line[4]), field="Y")


def test_height_far_off(tmp_path, clean):
    xyz = clean.ground.XYZ_m.copy()
    i = int(np.flatnonzero(np.isfinite(xyz[:, 2]))[0])
    xyz[i, 2] = xyz[i, 2] * 100 + 1e4
    expect_error(_write(tmp_path, _with_ground(clean, XYZ=xyz)), "from the median height",
                 line=int(clean.ground.line[i]), field="Z")


def test_unmeasured_far_point_only_warns(tmp_path, clean):
    g = clean.ground
    blk = replace(clean, ground=GroundPoints(
        g.ids + ("lost",), g.roles + ("check",), np.vstack([g.XYZ_m, g.XYZ_m[:1] + 1e6]),
        np.vstack([g.sigma_m, g.sigma_m[:1]])))
    b = read_block(_write(tmp_path, blk))
    (w,) = with_code(b.warnings, "plausibility.far_ground_point")
    assert w.points == ("lost",) and "measured on no photo" in w.message


def test_checks_can_be_skipped(tmp_path, clean):
    d = _write(tmp_path, _with_camera(clean, f_mm=0.15384))
    assert read_block(d, plausibility=False).cameras["camera"].f_mm == 0.15384


def test_camera_key_names_the_camera_table(clean):
    cams = {"wide": Camera("wide", 0.088, format_mm=(230.0, 230.0))}
    blk = replace(clean, cameras=cams, photo_camera={p: "wide" for p in clean.photo_camera})
    (f,) = _errors(blk, pl.Check.FOCAL_UNITS)
    assert f.field == "cameras.wide.f"


@pytest.mark.parametrize("fmt", [(0.23, 0.23), None])
def test_everything_in_metres(tmp_path, clean, fmt):
    blk = _with_camera(_with_image(clean, clean.image.xy_mm / 1000), f_mm=0.153, format_mm=fmt)
    expect_error(_write(tmp_path, blk), "f = 0.153 looks like metres (no camera has f below 1 mm)",
                 "f, format and image coordinates in metres", field="camera.f")


@pytest.mark.parametrize("key", ["sigma_xy", "sigma_z"])
def test_non_positive_ground_sigma(tmp_path, key):
    d = make_block(tmp_path, toml=TOML.replace(f"{key} = ", f"{key} = -"))
    expect_error(d, "must be > 0", file="block.toml", field=f"ground.{key}")


def test_cluster_of_check_points_does_not_make_control_far(clean):
    # 60 check points in a 100 m test field at one corner, the control elsewhere: the
    # control is not "far" (each point is judged against the extent of all the others)
    g = clean.ground
    rng = np.random.default_rng(0)
    field = g.XYZ_m[0] + np.c_[rng.uniform(0, 100, (60, 2)), rng.uniform(0, 5, 60)]
    ctl = g.with_role("control")
    ids = tuple(g.ids[i] for i in ctl) + tuple(f"t{k}" for k in range(60))
    blk = replace(clean, ground=GroundPoints(
        ids, ("control",) * len(ctl) + ("check",) * 60, np.vstack([g.XYZ_m[ctl], field]),
        np.full((len(ids), 3), 0.05)))
    assert pl.check_far_ground_points(blk) == []
    assert pl.check_far_ground_points(replace(blk, exterior=None)) == []
