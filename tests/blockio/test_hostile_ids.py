"""Ids the reader refuses (issue 23): control characters that break the CSV rows and TOML
strings aerotri writes, first characters a spreadsheet runs as a formula (CSV injection),
and a photo listed in two strips; each named by file, line and field."""

from __future__ import annotations

import time

import numpy as np
import pytest
from test_reader import TOML, _image_rows, expect_error, make_block

from aerotri.io import read_block, write_block
from aerotri.io.text import bad_ids, id_problem


@pytest.mark.parametrize("name", ["a\rb", "a\nb", "a\tb", "a\x7fb", "a\x00b", "a\x85b",
                                  "a\u2028b", "=1+2", "+1", "@SUM(A1)", "-1+2", "-A1", "-"])
def test_id_problem_refuses(name):
    assert id_problem(name)


@pytest.mark.parametrize("name", ["p1", "-12", "-3.5", "12", "1e5", "a=b", "a-b", "a+b",
                                  "Ω-7", "img 01.jpg", "x@y"])
def test_id_problem_accepts(name):
    assert id_problem(name) is None


def test_bad_ids_matches_id_problem_and_is_fast():
    rng = np.random.default_rng(3)
    names = [f"p{i}" for i in range(200_000)]
    t0 = time.perf_counter()
    assert len(bad_ids(names)) == 0
    assert time.perf_counter() - t0 < 0.5
    for k in rng.choice(len(names), 5, replace=False):
        names[k] = "=x" if k % 2 else "a\rb"
    assert sorted(bad_ids(names).tolist()) == [i for i, n in enumerate(names) if id_problem(n)]


def test_cr_in_a_quoted_point_id_is_refused(tmp_path):
    rows = _image_rows()
    rows[3] = rows[3].replace(",p3,", ',"p3\rX",')
    d = make_block(tmp_path, image=rows)
    expect_error(d, "U+000D", file="image_points.csv", line=5, field="point")


@pytest.mark.parametrize("lead", ["=", "+", "@"])
def test_formula_lead_in_a_point_id_is_refused(tmp_path, lead):
    rows = [r.replace(",p2,", f",{lead}HYPERLINK(1),") for r in _image_rows()]
    d = make_block(tmp_path, image=rows)
    expect_error(d, "spreadsheet", file="image_points.csv", field="point")


def test_negative_number_ids_still_read(tmp_path):
    rows = [r.replace(",p2,", ",-2,") for r in _image_rows()]
    ground = "point,role,X,Y,Z\n-2,control,0.0,0.0,10.0\np1,horizontal,100.0,0.0,\n"
    blk = read_block(make_block(tmp_path, image=rows, ground=ground))
    assert "-2" in blk.image.point_ids and "-2" in blk.ground.ids


def test_formula_lead_in_a_ground_point_is_refused(tmp_path):
    ground = "point,role,X,Y,Z\n=cmd|' /C calc'!A0,control,0.0,0.0,10.0\n"
    d = make_block(tmp_path, ground=ground)
    expect_error(d, "spreadsheet", file="ground_points.csv", line=2, field="point")


def test_control_character_in_a_strip_photo_is_refused(tmp_path):
    toml = TOML.replace('photos = ["a", "b", "c"]', 'photos = ["a", "b\\u007f", "c"]')
    d = make_block(tmp_path, toml=toml)
    expect_error(d, "U+007F", file="block.toml", line=11, field="strips[0].photos")


def test_formula_lead_in_a_strip_id_is_refused(tmp_path):
    d = make_block(tmp_path, toml=TOML.replace('id = "1"', 'id = "=1"'))
    expect_error(d, "spreadsheet", file="block.toml", line=10, field="strips[0].id")


def test_formula_lead_in_a_camera_id_is_refused(tmp_path):
    toml = TOML.replace("[camera]", '[cameras."@c"]')
    d = make_block(tmp_path, toml=toml)
    expect_error(d, "spreadsheet", file="block.toml", field="cameras.@c")


def test_a_photo_in_two_strips_is_refused(tmp_path):
    toml = TOML + '[[strips]]\nid = "2"\nphotos = ["c", "d"]\n'
    rows = _image_rows() + [r.replace("c,", "d,", 1) for r in _image_rows() if r[0] == "c"]
    d = make_block(tmp_path, toml=toml, image=rows)
    expect_error(d, "photo(s) c already in strip 1", file="block.toml", line=14,
                 field="strips[1].photos")


def test_del_in_a_description_is_written_as_valid_toml(tmp_path):
    blk = read_block(make_block(tmp_path))
    from dataclasses import replace
    out = write_block(replace(blk, description="a\x7fb \x85 c"), tmp_path / "w")
    assert read_block(out).description == "a\x7fb \x85 c"


def test_spreadsheet_safe_prefixes_formula_cells_only():
    from aerotri.io.text import spreadsheet_safe
    text = 'photo,X\n=1+2,-3.5\n-,-12\n+a,@b\n"x,=y",-a\n-1-2,0\n"=q",1\n\tz,2\n'
    assert spreadsheet_safe(text) == ("photo,X\n'=1+2,-3.5\n-,-12\n'+a,'@b\n\"x,'=y\",'-a\n"
                                      "'-1-2,0\n\"'=q\",1\n'\tz,2\n")
    plain = "point,dX_m\np1,-0.0123\n-7,0.5\n"
    assert spreadsheet_safe(plain) is plain or spreadsheet_safe(plain) == plain


def test_report_csv_of_a_python_built_block_is_spreadsheet_safe():
    from aerotri.report.build import rows_csv_text
    text = rows_csv_text([{"photo": "=HYPERLINK(\"x\")", "X_m": -1.5}], ["photo", "X_m"])
    assert text.splitlines()[1].startswith("\"'=HYPERLINK") and text.endswith(",-1.5000\n")
