"""Block reader: round trips and one test per validation error class (FORMAT v1)."""

from __future__ import annotations

import glob
import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import REALDATA

from aerotri.cli.main import cli
from aerotri.diagnostics import with_code
from aerotri.errors import BlockFormatError
from aerotri.io import read_block, write_block

TOML = """name = "t"
[camera]
f = 100.0
format = [180.0, 180.0]
sigma = 0.005
[ground]
sigma_xy = 0.05
sigma_z = 0.1
[[strips]]
id = "1"
photos = ["a", "b", "c"]
"""


def _image_rows():
    rng = np.random.default_rng(0)
    rows = []
    for photo in ("a", "b", "c"):
        for k in range(8):
            x, y = rng.uniform(-80, 80, 2).tolist()
            rows.append(f"{photo},p{k},{x!r},{y!r}")
    return rows


GROUND = """point,role,X,Y,Z
p0,control,0.0,0.0,10.0
p1,horizontal,100.0,0.0,
p2,vertical,,,12.5
p3,check,50.0,50.0,11.0
"""


def make_block(tmp_path, toml=TOML, image=None, ground=GROUND, name="blk"):
    d = tmp_path / name
    d.mkdir()
    (d / "block.toml").write_text(toml)
    rows = _image_rows() if image is None else image
    (d / "image_points.csv").write_text("photo,point,x,y\n" + "\n".join(rows) + "\n")
    if ground is not None:
        (d / "ground_points.csv").write_text(ground)
    return d


def run_info(path):
    return CliRunner().invoke(cli, ["info", str(path)])


def expect_error(path, *fragments, file=None, line=None, field=None):
    with pytest.raises(BlockFormatError) as ei:
        read_block(path)
    problems = getattr(ei.value, "problems", [ei.value])
    text = "\n".join(map(str, problems))
    for frag in fragments:
        assert frag in text, text
    if file is not None:
        assert any(str(p.file).endswith(file) for p in problems), text
    if line is not None:
        assert any(p.line == line for p in problems), text
    if field is not None:
        assert any(p.field == field for p in problems), text
    res = run_info(path)
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    assert fragments[0] in res.output
    return problems


def test_valid_block_reads(tmp_path):
    b = read_block(make_block(tmp_path))
    assert [m.left + m.right for m in b.models] == ["ab", "bc"]
    assert b.camera_of("a").f_mm == 100.0
    g = b.ground
    assert g.roles == ("control", "horizontal", "vertical", "check")
    assert np.isnan(g.XYZ_m[1, 2]) and np.isnan(g.XYZ_m[2, 0])
    assert g.sigma_m[0].tolist() == [0.05, 0.05, 0.1]
    assert b.warnings == ()
    ids, xl, _ = b.pair("a", "b")
    assert len(ids) == 8 and xl.shape == (8, 2)


def test_round_trip_exact(tmp_path):
    b = read_block(make_block(tmp_path))
    out = tmp_path / "copy"
    write_block(b, out)
    assert read_block(out).equals(b)


@pytest.mark.parametrize("d", sorted(glob.glob(str(REALDATA / "*" / "block*"))))
def test_round_trip_realdata(tmp_path, d):
    b = read_block(d)
    write_block(b, tmp_path / "copy")
    assert read_block(tmp_path / "copy").equals(b)


def test_principal_point_reduction(tmp_path):
    d = make_block(tmp_path, toml=TOML.replace("f = 100.0", "f = 100.0\nx0 = 0.01\ny0 = -0.02"))
    b = read_block(d)
    raw = b.image.xy_mm[b.image.rows_of_photo("a")]
    red = b.image_xy_reduced(b.image.rows_of_photo("a"))
    np.testing.assert_allclose(red - raw, [[-0.01, 0.02]] * len(raw), atol=1e-12)


def test_multiple_cameras(tmp_path):
    toml = TOML.replace('[camera]\nf = 100.0',
                        '[cameras.wide]\nf = 88.0\n[cameras.normal]\nf = 100.0')
    toml += '[photos]\na = "wide"\nb = "normal"\nc = "normal"\n'
    b = read_block(make_block(tmp_path, toml=toml))
    assert b.camera_of("a").f_mm == 88.0 and b.camera_of("c").f_mm == 100.0
    write_block(b, tmp_path / "copy")
    assert read_block(tmp_path / "copy").equals(b)


# ---- one test per error class ------------------------------------------------------

def test_missing_toml(tmp_path):
    d = make_block(tmp_path)
    (d / "block.toml").unlink()
    expect_error(d, "missing required file block.toml", file="block.toml")


def test_missing_image_file(tmp_path):
    d = make_block(tmp_path)
    (d / "image_points.csv").unlink()
    expect_error(d, "missing file image_points.csv", file="image_points.csv")


def test_missing_column(tmp_path):
    d = make_block(tmp_path)
    text = (d / "image_points.csv").read_text().replace("photo,point,x,y", "photo,point,x,yy")
    (d / "image_points.csv").write_text(text)
    expect_error(d, "missing column 'y'", file="image_points.csv", line=1, field="y")


def test_missing_ground_column(tmp_path):
    d = make_block(tmp_path, ground=GROUND.replace("point,role,X,Y,Z", "point,role,X,Y"))
    expect_error(d, "missing column 'Z'", file="ground_points.csv", line=1, field="Z")


def test_non_numeric(tmp_path):
    rows = _image_rows()
    rows[4] = "a,p4,12.x,3.0"
    d = make_block(tmp_path, image=rows)
    expect_error(d, "expected a number, got '12.x'", file="image_points.csv", line=6, field="x")


def test_non_finite(tmp_path):
    rows = _image_rows()
    rows[2] = "a,p2,1.0,nan"
    d = make_block(tmp_path, image=rows)
    expect_error(d, "expected a finite number, got 'nan'", line=4, field="y")


def test_non_finite_ground(tmp_path):
    d = make_block(tmp_path, ground=GROUND.replace("50.0,50.0,11.0", "50.0,inf,11.0"))
    expect_error(d, "expected a finite number", file="ground_points.csv", line=5, field="Y")


def test_decimal_comma_row_refused(tmp_path):
    # a row with more fields than the header would have been read by position: a decimal
    # comma ("12,5") shifts every field after it
    rows = _image_rows()
    rows[5] = "a,p5,12,5,-3,25"
    d = make_block(tmp_path, image=rows)
    expect_error(d, "6 fields, the header has 4 (likely cause: a decimal comma",
                 file="image_points.csv", line=7)


def test_trailing_empty_field_accepted(tmp_path):
    rows = [r + "," for r in _image_rows()]
    assert len(read_block(make_block(tmp_path, image=rows)).image.point_idx) == 24


def test_legacy_code_page_named_with_its_line(tmp_path):
    d = make_block(tmp_path)
    f = d / "image_points.csv"
    lines = f.read_bytes().split(b"\n")
    lines[9] = lines[9].replace(b"p", "\u00e9".encode("latin-1"), 1)   # line 10: Latin-1
    f.write_bytes(b"\n".join(lines))
    expect_error(d, "not UTF-8 text: byte 0xe9", file="image_points.csv", line=10)


def test_absurd_coordinate_refused_without_numeric_warnings(tmp_path, recwarn):
    rows = _image_rows()
    rows[2] = "a,p2,1.0,1e300"
    d = make_block(tmp_path, image=rows)
    expect_error(d, "y = 1e+300 mm is no image coordinate", line=4, field="y")
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_missing_value_for_role(tmp_path):
    d = make_block(tmp_path,
                   ground=GROUND.replace("p0,control,0.0,0.0,10.0", "p0,control,0.0,0.0,"))
    expect_error(d, "missing Z for a control point", line=2, field="Z")


def test_duplicate_row(tmp_path):
    rows = _image_rows()
    rows.append(rows[3])
    d = make_block(tmp_path, image=rows)
    expect_error(d, "duplicate measurement of point p3 on photo a", line=26, field="point")


def test_photo_in_no_strip(tmp_path):
    rows = _image_rows() + ["z,p1,1.0,2.0", "z,p2,3.0,4.0"]
    d = make_block(tmp_path, image=rows)
    expect_error(d, "photo z is measured but in no strip", line=26, field="photo")


def test_strip_photo_without_measurements(tmp_path):
    d = make_block(tmp_path, toml=TOML.replace('"c"]', '"c", "d"]'))
    expect_error(d, "photo d of strip 1 has no measurements", file="block.toml")


def test_unknown_role(tmp_path):
    d = make_block(tmp_path, ground=GROUND.replace("p3,check", "p3,chek"))
    probs = expect_error(d, "unknown role 'chek'", line=5, field="role")
    assert "check" in str(probs[0])  # lists the valid roles


@pytest.mark.parametrize("f", ["0.0", "-100.0"])
def test_f_not_positive(tmp_path, f):
    d = make_block(tmp_path, toml=TOML.replace("f = 100.0", f"f = {f}"))
    expect_error(d, "must be > 0", file="block.toml", field="camera.f")


def test_missing_f(tmp_path):
    d = make_block(tmp_path, toml=TOML.replace("f = 100.0\n", ""))
    expect_error(d, "missing camera constant f", field="camera.f")


def test_bad_toml(tmp_path):
    d = make_block(tmp_path, toml=TOML.replace('id = "1"', 'id = "1'))
    probs = expect_error(d, "not valid TOML", file="block.toml")
    assert probs[0].line is not None


def test_all_problems_reported(tmp_path):
    rows = _image_rows()
    rows[0] = "a,p0,x,1.0"
    rows[1] = "a,p1,1.0,y"
    d = make_block(tmp_path, image=rows, ground=GROUND.replace("p3,check", "p3,bad"))
    with pytest.raises(BlockFormatError) as ei:
        read_block(d)
    assert len(ei.value.problems) == 3
    res = run_info(d)
    assert res.output.count("aerotri: error:") == 3


def test_point_measured_once_warns(tmp_path):
    rows = _image_rows() + ["a,lonely,1.0,2.0"]
    b = read_block(make_block(tmp_path, image=rows))
    assert any(w.points == ("lonely",) for w in with_code(b.warnings, "read.single_ray_points"))
    res = run_info(tmp_path / "blk")
    assert res.exit_code == 0 and "lonely" in res.output
    # the JSON carries the record whole, the terminal its message
    res = CliRunner().invoke(cli, ["-q", "info", str(tmp_path / "blk"), "--json", "-"])
    (rec,) = [w for w in json.loads(res.stdout)["warnings"]
              if w["code"] == "read.single_ray_points"]
    assert rec["points"] == ["lonely"] and rec["severity"] == "warning"
    assert rec["message"] == str(with_code(b.warnings, "read.single_ray_points")[0])


def test_weak_model_warns(tmp_path):
    rows = [r for r in _image_rows() if not (r.startswith("c,") and r.split(",")[1] in
                                             ("p0", "p1", "p2", "p3"))]
    b = read_block(make_block(tmp_path, image=rows))
    (w,) = with_code(b.warnings, "read.model_few_points")
    assert w.models == ("1:1",) and w.photos == ("b", "c") and w.figure("common_points") == 4


def test_not_a_directory(tmp_path):
    with pytest.raises(BlockFormatError, match="not a block directory"):
        read_block(tmp_path / "nope")


def test_bad_crs_names_it(tmp_path):
    d = make_block(tmp_path, toml=TOML.replace("[ground]", '[ground]\ncrs = "EPSG:99999"'))
    expect_error(d, "unknown or malformed CRS 'EPSG:99999'", file="block.toml", line=7,
                 field="ground.crs")


def test_crs_shown_by_info(tmp_path):
    d = make_block(tmp_path, toml=TOML.replace("[ground]", '[ground]\ncrs = "EPSG:32637"'))
    assert read_block(d).crs == "EPSG:32637"
    res = run_info(d)
    assert res.exit_code == 0 and "UTM zone 37N" in res.output and "WGS 84" in res.output


def test_ignored_coordinates_kept_as_approximations(tmp_path):
    ground = GROUND.replace("p1,horizontal,100.0,0.0,", "p1,horizontal,100.0,0.0,7.5")
    ground = ground.replace("p2,vertical,,,12.5", "p2,vertical,30.0,40.0,12.5")
    b = read_block(make_block(tmp_path, ground=ground))
    g = b.ground
    assert np.isnan(g.XYZ_m[1, 2]) and np.isnan(g.XYZ_m[2, :2]).all()   # never control
    assert g.approx_m[1, 2] == 7.5 and g.approx_m[2, :2].tolist() == [30.0, 40.0]
    assert np.isnan(g.approx_m[0]).all()
    write_block(b, tmp_path / "copy")
    assert read_block(tmp_path / "copy").equals(b)


def test_writer_removes_stale_optional_files(tmp_path):
    d = make_block(tmp_path)
    (d / "exterior.csv").write_text("photo,X,Y,Z,omega,phi,kappa\na,0,0,800,0,0,0\n")
    b = read_block(d)
    assert b.exterior is not None
    from dataclasses import replace
    write_block(replace(b, exterior=None, ground=None), d)
    assert not (d / "exterior.csv").exists() and not (d / "ground_points.csv").exists()
    back = read_block(d)
    assert back.exterior is None and back.ground is None


# ---- encodings and unknown keys --------------------------------------------------------

def test_bom_accepted_in_toml_and_csv(tmp_path):
    d = make_block(tmp_path)
    plain = read_block(d)
    for name in ("block.toml", "image_points.csv", "ground_points.csv"):
        p = d / name
        p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    b = read_block(d)
    assert b.equals(plain) and b.warnings == ()


@pytest.mark.parametrize("typo, where, near", [
    ("sigma = 0.005", "sigmma = 0.005",
     "'camera.sigmma' in [camera], ignored; did you mean 'sigma'"),
    ("[ground]", "[grund]", "'[grund]' in the top level, ignored; did you mean 'ground'"),
    ('id = "1"', 'id = "1"\nphotoss = ["a"]', "'strips[0].photoss' in [[strips]], ignored; "
                                             "did you mean 'photos'"),
    ('name = "t"', 'name = "t"\nsigma_xy = 0.05', "'sigma_xy' belongs in [ground]"),
])
def test_unknown_key_warns_with_line_and_nearest(tmp_path, typo, where, near):
    toml = TOML.replace(typo, where)
    line = toml.splitlines().index(where.splitlines()[-1]) + 1
    b = read_block(make_block(tmp_path, toml=toml))
    hits = [w for w in with_code(b.warnings, "read.unknown_key") if near in w.message]
    assert len(hits) == 1, b.warnings
    assert hits[0].figure("line") == line
    assert f"block.toml:{line}: unknown " in hits[0].message
    res = run_info(tmp_path / "blk")
    assert res.exit_code == 0 and near in res.output
