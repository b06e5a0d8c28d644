"""FORMAT v2: the camera's interior model, pixel measurements, fiducials.csv.

Real data: the RC-30 pair and the LPS strip written as v2 blocks in pixels (from their
source files, :mod:`realdata_v2`) read to the mm coordinates of their v1 blocks.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REALDATA, requires_realdata
from realdata_v2 import write_lps_v2, write_rc30_v2
from test_reader import make_block, run_info  # the v1 block of the reader tests

from aerotri.block import Block, Camera, ImageObservations, MeasuredImage, Strip
from aerotri.camera import CameraModel, LensDistortion, PixelAxes, undistort
from aerotri.cli.main import cli
from aerotri.diagnostics import with_code
from aerotri.errors import BlockFormatError
from aerotri.io.reader import read_block
from aerotri.io.writer import write_block

FIDS = {"1": (110.0, 110.0), "2": (-110.0, 110.0), "3": (-110.0, -110.0),
        "4": (110.0, -110.0), "5": (110.0, 0.0), "6": (0.0, 110.0), "7": (-110.0, 0.0),
        "8": (0.0, -110.0)}
PX = 0.02  # mm


def _scan(xy_mm, shift=(5750.0, 5760.0), scale=1 / PX):
    """Film mm -> pixels, rows down (a scanner with a shift)."""
    xy = np.asarray(xy_mm, float)
    return np.column_stack([shift[0] + scale * xy[:, 0], shift[1] - scale * xy[:, 1]])


def _v2_toml(extra="", distortion=""):
    fid = "\n".join(f'"{k}" = [{x}, {y}]' for k, (x, y) in FIDS.items())
    return f"""format_version = 2
name = "v2"

[camera]
f = 150.0
x0 = 0.01
y0 = -0.02
format = [230.0, 230.0]
sigma = 0.005
pixel_size_mm = {PX}
{extra}

[camera.fiducials]
{fid}
{distortion}

[[strips]]
id = "1"
photos = ["a", "b"]
"""


POINTS_MM = np.array([[float(x), float(y)] for x in (-80, 0, 80) for y in (-80, 0, 80)])


def make_v2(tmp_path, toml=None, fiducials=None, image=None, name="v2"):
    d = tmp_path / name
    d.mkdir()
    (d / "block.toml").write_text(toml or _v2_toml())
    if image is None:
        px = _scan(POINTS_MM)
        image = "photo,point,col,row\n" + "".join(
            f"{p},{i},{c!r},{r!r}\n" for p in "ab" for i, (c, r) in enumerate(px.tolist()))
    (d / "image_points.csv").write_text(image)
    if fiducials is None:
        fpx = _scan(list(FIDS.values()))
        fiducials = "photo,fiducial,col,row\n" + "".join(
            f"{p},{k},{c!r},{r!r}\n" for p in "ab" for k, (c, r) in zip(FIDS, fpx.tolist()))
    if fiducials is not False:
        (d / "fiducials.csv").write_text(fiducials)
    return d


def expect_error(path, *fragments, file=None, line=None, field=None):
    with pytest.raises(BlockFormatError) as ei:
        read_block(path)
    errs = ei.value.problems or [ei.value]
    hit = [e for e in errs if all(f in str(e) for f in fragments)]
    assert hit, "\n".join(map(str, errs))
    e = hit[0]
    if file is not None:
        assert e.file.endswith(file)
    if line is not None:
        assert e.line == line
    if field is not None:
        assert e.field == field


def test_pixels_and_fiducials_give_photo_mm(tmp_path):
    blk = read_block(make_v2(tmp_path))
    assert blk.format_version == 2
    cam = blk.cameras["camera"]
    assert cam.model.pixel_size_mm == PX and cam.model.pixel_axes is PixelAxes.ROW_DOWN
    rows = blk.image.rows_of_photo("a")
    np.testing.assert_allclose(blk.image.xy_mm[rows], POINTS_MM, atol=1e-9)
    # the principal point is reduced where it always was
    np.testing.assert_allclose(blk.image_xy_reduced(rows), POINTS_MM - [0.01, -0.02],
                               atol=1e-9)
    assert set(blk.interior) == {"a", "b"}
    io = blk.interior["a"]
    assert io.rms_um < 1e-6 and io.ok and io.tolerance_um == pytest.approx(30.0)
    assert blk.flagged_photos == ()
    marks = blk.measured.fiducials_by_photo()
    assert marks["b"]["3"] == pytest.approx(tuple(_scan([FIDS["3"]])[0]))


def test_v2_round_trip_is_byte_identical(tmp_path):
    dist = "\n[camera.distortion]\nr0 = 100.0\nk1 = 2e-05\np1 = 1e-06\n"
    src = make_v2(tmp_path, _v2_toml('transformation = "projective"\ntolerance_um = 12.5',
                                     dist))
    a = read_block(src)
    out = write_block(a, tmp_path / "copy")
    b = read_block(out)
    assert a.equals(b) and a.cameras == b.cameras
    out2 = write_block(b, tmp_path / "copy2")
    for name in ("block.toml", "image_points.csv", "fiducials.csv"):
        assert (out / name).read_bytes() == (out2 / name).read_bytes()
    assert (out / "image_points.csv").read_text().startswith("photo,point,col,row\n")
    assert "format_version = 2" in (out / "block.toml").read_text()


def test_certificate_table_round_trips(tmp_path):
    dist = ("\n[camera.distortion]\nr0 = 100.0\nradius_mm = [0, 20, 40, 60, 80, 100, 120]\n"
            "distortion_um = [0, 1, 2, 2, 1, 0, -2]\n")
    a = read_block(make_v2(tmp_path, _v2_toml(distortion=dist)))
    lens = a.cameras["camera"].model.distortion
    assert lens.table_radius_mm[-1] == 120.0 and lens.k0 != 0.0
    b = read_block(write_block(a, tmp_path / "copy"))
    assert b.cameras["camera"].model.distortion == lens


def test_distortion_is_corrected_once(tmp_path):
    """The coordinates in the block are pp + undistort(fiducial mm - pp)."""
    dist = "\n[camera.distortion]\nr0 = 100.0\nk1 = 5e-05\n"
    blk = read_block(make_v2(tmp_path, _v2_toml(distortion=dist)))
    lens = LensDistortion(100.0, k1=5e-05)
    pp = np.array([0.01, -0.02])
    rows = blk.image.rows_of_photo("a")
    np.testing.assert_allclose(blk.image.xy_mm[rows], pp + undistort(lens, POINTS_MM - pp),
                               atol=1e-9)
    assert np.max(np.abs(blk.image.xy_mm[rows] - POINTS_MM)) > 1e-3


def test_flagged_fiducial_warns_naming_photo_and_mark(tmp_path):
    fpx = _scan(list(FIDS.values()))
    text = "photo,fiducial,col,row\n"
    for p in "ab":
        for k, (c, r) in zip(FIDS, fpx.tolist()):
            if p == "b" and k == "2":
                c += 4.0  # 80 um off on one of eight marks (redundancy 10)
            text += f"{p},{k},{c!r},{r!r}\n"
    blk = read_block(make_v2(tmp_path, _v2_toml('tolerance_um = 10.0'), fiducials=text))
    assert blk.flagged_photos == ("b",)
    assert blk.interior["b"].flagged
    warn = with_code(blk.warnings, "read.fiducial_flagged")
    assert warn and {w.photos for w in warn} == {("b",)} and warn[0].figure("tolerance_um") == 10.0
    assert "fiducials.csv:" in warn[0].message


def test_digital_camera_from_pixel_size(tmp_path):
    toml = """format_version = 2
name = "digital"
[camera]
f = 35.0
x0 = 0.05
y0 = 0.0
pixel_size_mm = 0.005
image_size = [6000, 4000]
[[strips]]
id = "1"
photos = ["a", "b"]
"""
    image = "photo,point,col,row\n" + "".join(
        f"{p},{i},{c},{r}\n" for p in "ab" for i, (c, r) in enumerate(
            [(3000, 2000), (0, 0), (6000, 4000), (1000, 3000), (5000, 1000), (200, 3900)]))
    blk = read_block(make_v2(tmp_path, toml, fiducials=False, image=image))
    rows = blk.image.rows_of_photo("a")
    np.testing.assert_allclose(blk.image.xy_mm[rows[:3]],
                               [[0.0, 0.0], [-15.0, 10.0], [15.0, -10.0]], atol=1e-12)
    assert dict(blk.interior) == {}
    b = read_block(write_block(blk, tmp_path / "copy"))
    assert b.equals(blk) and not (tmp_path / "copy" / "fiducials.csv").exists()


def test_v1_round_trip_bytes_unchanged(tmp_path):
    d = make_block(tmp_path)
    a = read_block(d)
    assert a.format_version == 1 and a.measured is None and dict(a.interior) == {}
    out = write_block(a, tmp_path / "copy")
    assert "format_version" not in (out / "block.toml").read_text()
    assert (out / "image_points.csv").read_text().startswith("photo,point,x,y\n")


# -- errors name file, line and field -----------------------------------------------------

def test_bad_format_version(tmp_path):
    d = make_v2(tmp_path, _v2_toml().replace("format_version = 2", "format_version = 3"))
    expect_error(d, "format_version must be 1 or 2", file="block.toml", line=1,
                 field="format_version")


def test_unknown_fiducial_names_line(tmp_path):
    text = "photo,fiducial,col,row\n" + "".join(
        f"{p},{k},{c!r},{r!r}\n" for p in "ab"
        for k, (c, r) in zip(("1", "2", "3", "9"), _scan(list(FIDS.values())).tolist()))
    expect_error(make_v2(tmp_path, fiducials=text), "fiducial 9 is not calibrated",
                 file="fiducials.csv", line=5, field="fiducial")


def test_missing_fiducials_file(tmp_path):
    expect_error(make_v2(tmp_path, fiducials=False), "missing file fiducials.csv")


def test_photo_without_fiducials(tmp_path):
    text = "photo,fiducial,col,row\n" + "".join(
        f"a,{k},{c!r},{r!r}\n" for k, (c, r) in zip(FIDS, _scan(list(FIDS.values())).tolist()))
    expect_error(make_v2(tmp_path, fiducials=text), "photo(s) b of camera camera have no "
                 "fiducial measurements")


def test_collinear_fiducials_name_the_photo(tmp_path):
    text = "photo,fiducial,col,row\n" + "".join(
        f"{p},{k},{100.0 * i!r},{100.0 * i!r}\n" for p in "ab" for i, k in enumerate(FIDS))
    expect_error(make_v2(tmp_path, fiducials=text), "photo a", "do not determine",
                 file="fiducials.csv")


def test_bad_camera_keys(tmp_path):
    d = make_v2(tmp_path, _v2_toml('pixel_axes = "sideways"\ntransformation = "conformal"'))
    expect_error(d, "unknown value 'sideways'; valid: row_down, row_up", file="block.toml",
                 field="camera.pixel_axes")
    expect_error(d, "valid: similarity, affine, projective", field="camera.transformation")


def test_bad_distortion_table(tmp_path):
    dist = "\n[camera.distortion]\nr0 = 100.0\nradius_mm = [0, 50, 100]\n"
    expect_error(make_v2(tmp_path, _v2_toml(distortion=dist)), "needs both radius_mm and "
                 "distortion_um", field="camera.distortion.distortion_um")


def test_pixels_need_format_v2(tmp_path):
    toml = _v2_toml().replace("format_version = 2\n", "")
    with pytest.raises(BlockFormatError) as ei:
        read_block(make_v2(tmp_path, toml))
    assert any("missing column 'x'" in str(e) for e in ei.value.problems)


def test_v2_keys_in_a_v1_block_warn(tmp_path):
    d = make_block(tmp_path)
    toml = (d / "block.toml").read_text().replace("[camera]\n", "[camera]\npixel_size_mm = "
                                                  "0.02\n")
    (d / "block.toml").write_text(toml)
    blk = read_block(d)
    assert any("pixel_size_mm" in w.message for w in with_code(blk.warnings, "read.unknown_key"))


def test_unknown_distortion_key_warns(tmp_path):
    dist = "\n[camera.distortion]\nr0 = 100.0\nk11 = 1e-5\n"
    blk = read_block(make_v2(tmp_path, _v2_toml(distortion=dist)))
    assert any("camera.distortion.k11" in w.message and "did you mean 'k1'" in w.message
               for w in with_code(blk.warnings, "read.unknown_key"))


def test_block_model_is_validated():
    model = CameraModel("c", 150.0, fiducials_mm=FIDS)
    with pytest.raises(ValueError, match="disagrees"):
        Camera("c", 151.0, model=model)
    obs = ImageObservations(("a",), ("1",), [0], [0], [[0.0, 0.0]])
    with pytest.raises(ValueError, match="one row per observation"):
        Block("b", {"c": Camera("c", 150.0, model=model)}, {"a": "c"}, (Strip("1", ("a",)),),
              obs, measured=MeasuredImage(np.zeros((2, 2))))


# -- real data --------------------------------------------------------------------------

def _by_key(blk):
    obs = blk.image
    return {(obs.photo_ids[i], obs.point_ids[j]): xy
            for i, j, xy in zip(obs.photo_idx, obs.point_idx, obs.xy_mm)}


@requires_realdata
def test_rc30_v2_block_reads_to_the_mm_block(tmp_path):
    """The pixels and fiducials of the RC-30 pair, as a v2 block, give the mm coordinates of
    block_6tp within half a unit of both printed precisions (0.5 um in mm, 0.05 px =
    0.75 um)."""
    v2 = read_block(write_rc30_v2(tmp_path / "rc30"))
    v1 = read_block(REALDATA / "thai_rc30_62_63" / "block_6tp")
    a, b = _by_key(v2), _by_key(v1)
    assert set(a) == set(b) and len(a) == 24
    d = np.array([a[k] - b[k] for k in a])
    assert np.max(np.abs(d)) <= 0.5e-3 + 0.05 * 0.015 + 1e-12
    assert v2.interior["p62_15"].rms_um == pytest.approx(2.149, abs=5e-4)
    assert v2.flagged_photos == ()
    # written and read again: the same bytes, the same block
    out = write_block(v2, tmp_path / "copy")
    assert read_block(out).equals(v2)


@requires_realdata
def test_lps_v2_block_reads_to_the_film_coordinates(tmp_path):
    """The LPS strip's pixel observations and fiducials, as a v2 block, give the film
    coordinates of block/image_points.csv (6 decimals)."""
    v2 = read_block(write_lps_v2(tmp_path / "lps"))
    with open(REALDATA / "lps_addis_rmk_strip" / "block" / "image_points.csv") as fh:
        rows = list(csv.DictReader(fh))
    a = _by_key(v2)
    assert len(rows) == len(a) == 315
    d = np.array([a[r["photo"], r["point"]] - [float(r["x"]), float(r["y"])] for r in rows])
    assert np.max(np.abs(d)) <= 0.5e-6 + 1e-12
    np.testing.assert_allclose([v2.interior[p].rms_um for p in ("4092", "4093", "4094")],
                               [7.468, 8.028, 7.146], atol=5e-4)


# -- aerotri info ---------------------------------------------------------------------------

def test_info_shows_camera_model_and_interior_orientation(tmp_path):
    fpx = _scan(list(FIDS.values()))
    text = "photo,fiducial,col,row\n" + "".join(
        f"{p},{k},{c + (4.0 if (p, k) == ('b', '2') else 0.0)!r},{r!r}\n"
        for p in "ab" for k, (c, r) in zip(FIDS, fpx.tolist()))
    dist = "\n[camera.distortion]\nr0 = 100.0\nk1 = 2e-05\n"
    d = make_v2(tmp_path, _v2_toml("tolerance_um = 30.0", dist), fiducials=text)
    res = run_info(d)
    assert res.exit_code == 0, res.output
    assert "film: 8 fiducials, affine (pixel_to_photo), pixel 20 um, axes row_down" in res.output
    assert "distortion r0 100 mm: k1 2e-05" in res.output
    assert "interior orientation (fiducial residuals, um)" in res.output
    # 80 um on mark 2 of photo b: 43 um left there after the affine, 15 um elsewhere
    row = next(ln for ln in res.output.splitlines() if ln.startswith("b "))
    assert row.split()[-1] == "2" and "43.34 (2)" in row  # flagged, and the worst mark
    assert next(ln for ln in res.output.splitlines() if ln.startswith("a ")).split()[-1] == "-"
    out = CliRunner().invoke(cli, ["-q", "info", str(d), "--json", "-"])  # warnings hidden
    s = json.loads(out.stdout)
    assert s["format_version"] == 2 and s["measured_in"] == "pixels"
    assert s["flagged_photos"] == ["b"]
    io_b = next(io for io in s["interior"] if io["photo"] == "b")
    assert io_b["worst_fiducial"] == "2" and io_b["flagged"] == ["2"]
    assert len(io_b["params"]) == 6 and set(io_b["residuals_um"]) == set(FIDS)
    assert s["cameras"][0]["model"]["distortion"]["k1"] == 2e-05


def test_info_of_a_v1_block_has_no_interior(tmp_path):
    res = run_info(make_block(tmp_path))
    assert res.exit_code == 0 and "interior orientation" not in res.output


def test_v2_camera_with_mm_coordinates_round_trips(tmp_path):
    """A block whose camera has a model but whose coordinates are photo mm (no measurements
    kept) is written as v2 with x,y and reads back equal, without a second correction."""
    dist = "\n[camera.distortion]\nr0 = 100.0\nk1 = 5e-05\n"
    a = read_block(make_v2(tmp_path, _v2_toml(distortion=dist)))
    mm = Block(a.name, a.cameras, a.photo_camera, a.strips, a.image)
    out = write_block(mm, tmp_path / "mm")
    assert (out / "image_points.csv").read_text().startswith("photo,point,x,y\n")
    assert not (out / "fiducials.csv").exists()
    b = read_block(out)
    assert b.format_version == 2 and b.measured is None and b.equals(mm)


def test_the_example_of_docs_camera_md_reads(tmp_path):
    """The complete v2 block.toml of docs/camera.md, with the RC-30 measurements."""
    text = (Path(__file__).resolve().parents[2] / "docs" / "camera.md").read_text()
    toml = re.search(r"```toml\n(format_version = 2\n.*?)```", text, re.S).group(1)
    if not REALDATA.is_dir():
        pytest.skip("real data not found")
    d = write_rc30_v2(tmp_path / "rc30")
    (d / "block.toml").write_text(toml)
    blk = read_block(d)
    assert not with_code(blk.warnings, "read.fiducial_flagged", "read.fiducials_unchecked")
    cam = blk.cameras["rc30"]
    assert cam.model.symmetry_point_mm == (0.0, 0.0) and len(cam.model.fiducials_mm) == 8
    assert cam.model.distortion.table_residuals_um.size == 16


def test_two_cameras_film_and_digital_in_one_block(tmp_path):
    fid = "\n".join(f'"{k}" = [{x}, {y}]' for k, (x, y) in FIDS.items())
    toml = f"""format_version = 2
name = "two"

[cameras.film]
f = 150.0
format = [230.0, 230.0]
pixel_size_mm = {PX}

[cameras.film.fiducials]
{fid}

[cameras.dig]
f = 150.0
x0 = 0.1
pixel_size_mm = 0.01
image_size = [23000, 23000]
pixel_axes = "row_down"

[photos]
a = "film"
b = "dig"

[[strips]]
id = "1"
photos = ["a", "b"]
"""
    film_px = _scan(POINTS_MM).tolist()
    dig_px = [(x / 0.01 + 11500.0, 11500.0 - y / 0.01) for x, y in POINTS_MM.tolist()]
    image = "photo,point,col,row\n" + "".join(
        f"a,{i},{c!r},{r!r}\n" for i, (c, r) in enumerate(film_px)) + "".join(
        f"b,{i},{c!r},{r!r}\n" for i, (c, r) in enumerate(dig_px))
    fiducials = "photo,fiducial,col,row\n" + "".join(
        f"a,{k},{c!r},{r!r}\n" for k, (c, r) in zip(FIDS, _scan(list(FIDS.values())).tolist()))
    blk = read_block(make_v2(tmp_path, toml, fiducials=fiducials, image=image))
    assert list(blk.interior) == ["a"]
    for p in "ab":
        np.testing.assert_allclose(blk.image.xy_mm[blk.image.rows_of_photo(p)], POINTS_MM,
                                   atol=1e-9)
    reduced = blk.image_xy_reduced(blk.image.rows_of_photo("b"))
    np.testing.assert_allclose(reduced, POINTS_MM - [0.1, 0.0], atol=1e-9)
    out = write_block(blk, tmp_path / "copy")
    assert read_block(out).equals(blk)
    assert "[cameras.dig]" in (out / "block.toml").read_text()


def test_fiducials_without_redundancy_warn(tmp_path):
    fpx = _scan(list(FIDS.values())).tolist()
    text = "photo,fiducial,col,row\n" + "".join(
        f"{p},{k},{c!r},{r!r}\n" for p in "ab" for k, (c, r) in list(zip(FIDS, fpx))[:3])
    blk = read_block(make_v2(tmp_path, fiducials=text))
    assert blk.interior["a"].redundancy == 0
    (w,) = with_code(blk.warnings, "read.fiducials_unchecked")
    assert w.photos == ("a", "b") and "3 fiducials determine the affine" in w.message
