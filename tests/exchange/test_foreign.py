"""Foreign files are data: names never become paths; bad input is a BlockFormatError naming
file, line and field, and exit code 1 from the CLI, never a traceback."""

from __future__ import annotations

import shutil

import pytest
from click.testing import CliRunner
from conftest import REALDATA
from exchange_blocks import demo_with_truth

from aerotri.cli.main import cli
from aerotri.io import read_block

EVIL = ["../x", "../../etc/passwd", "/abs/name", "a,b\"c", "<script>", "C:\\win",
        "semi;colon", "n\u00e9e", "x=cmd|x", "[x]", "-12"]
"""Names that stay data (a name a spreadsheet would run, ``=cmd|x``, is refused:
tests/exchange/test_hostile.py)."""


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def tree(path):
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


def _colmap_with_names(root, photo_names, point_names):
    root.mkdir()
    (root / "cameras.txt").write_text("1 SIMPLE_PINHOLE 1000 1000 500.0 500.0 500.0\n")
    lines = []
    for k, n in enumerate(photo_names):
        lines.append(f"{k + 1} 1 0 0 0 {k * 1.0} 0 10 1 {n}")
        lines.append(" ".join(f"{500 + 10 * j - k * 50} {500 + 5 * j} {j + 1}"
                              for j in range(len(point_names))))
    (root / "images.txt").write_text("\n".join(lines) + "\n")
    (root / "points3D.txt").write_text("".join(f"{j + 1} 0 0 0 0 0 0 0\n"
                                               for j in range(len(point_names))))
    (root / "aerotri_ids.csv").write_text(
        "kind,key,id\n" + "".join(f"point,{j + 1},\"{n.replace(chr(34), chr(34) * 2)}\"\n"
                                  for j, n in enumerate(point_names)))


def test_colmap_names_stay_data(tmp_path):
    photos = [n for n in EVIL if not any(c.isspace() for c in n)]
    _colmap_with_names(tmp_path / "m", photos, EVIL)
    work = tmp_path / "work"
    work.mkdir()
    res = invoke("import", "colmap", tmp_path / "m", work / "out")
    assert res.exit_code == 0, res.output
    # only the block's fixed files, and nothing outside the output directory
    assert tree(work) == ["out", "out/block.toml", "out/exterior.csv", "out/image_points.csv",
                          "out/points.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m", "work"]
    blk = read_block(work / "out")
    assert set(blk.photos) == set(photos)
    assert set(blk.image.point_ids) == set(EVIL)


def test_bal_and_patb_names_stay_data(tmp_path):
    src = demo_with_truth(tmp_path)
    res = invoke("export", "bal", src, tmp_path / "x.bal")
    assert res.exit_code == 0, res.output
    ids = tmp_path / "x.bal.aerotri_ids.csv"
    text = ids.read_text().replace("photo,0,1001,", "photo,0,../../evil,").replace(
        "point,0,01001,", "point,0,/etc/passwd,")
    ids.write_text(text)
    work = tmp_path / "w"
    work.mkdir()
    res = invoke("import", "bal", tmp_path / "x.bal", work / "b")
    assert res.exit_code == 0, res.output
    assert tree(work) == ["b", "b/block.toml", "b/exterior.csv", "b/image_points.csv",
                          "b/points.csv"]
    blk = read_block(work / "b")
    assert "../../evil" in blk.photos and "/etc/passwd" in blk.image.point_ids

    res = invoke("export", "patb", src, tmp_path / "p")
    im = tmp_path / "p" / "image.im"
    im.write_text(im.read_text().replace("           01001", "     ../../01001"))
    res = invoke("import", "patb", tmp_path / "p", work / "q")
    assert res.exit_code == 0, res.output
    assert "../../01001" in read_block(work / "q").image.point_ids
    assert sorted(p.name for p in work.iterdir()) == ["b", "q"]


def test_export_refuses_names_that_split(tmp_path):
    src = demo_with_truth(tmp_path)
    for f in ("image_points.csv", "exterior.csv"):
        p = src / f
        p.write_text(p.read_text().replace("\n1001,", "\n10 01,"))
    p = src / "block.toml"
    p.write_text(p.read_text().replace('"1001"', '"10 01"'))
    (src / "ground_points.csv").unlink()
    res = invoke("export", "colmap", src, tmp_path / "c")
    assert res.exit_code == 1
    assert "photo id '10 01' cannot be written" in res.output
    assert not (tmp_path / "c").exists()  # names are checked before anything is written
    assert "Traceback" not in res.output


# -- bad input: (format, how to break a good export, expected file, line, field) -------------

def _bal(tmp_path):
    src = demo_with_truth(tmp_path)
    invoke("export", "bal", src, tmp_path / "x.bal")
    return tmp_path / "x.bal"


def _colmap(tmp_path):
    src = demo_with_truth(tmp_path)
    invoke("export", "colmap", src, tmp_path / "m")
    return tmp_path / "m"


def _patb(tmp_path):
    src = demo_with_truth(tmp_path)
    invoke("export", "patb", src, tmp_path / "p")
    return tmp_path / "p"


def _replace_line(path, line, new):
    lines = path.read_text().split("\n")
    lines[line - 1] = new
    path.write_text("\n".join(lines))


def _truncate(path, keep_lines):
    path.write_text("\n".join(path.read_text().split("\n")[:keep_lines]) + "\n")


CASES = {
    "bal-truncated": (_bal, lambda p: _truncate(p, 100), "x.bal", 101, "observation 99: "
                      "camera_index"),
    "bal-non-number": (_bal, lambda p: _replace_line(p, 5, "0 3 1.5 abc"), "x.bal", 5,
                       "observation 3: y"),
    "bal-index": (_bal, lambda p: _replace_line(p, 3, "12 1 1.5 2.5"), "x.bal", 3,
                  "observation 1: camera_index"),
    "bal-header": (_bal, lambda p: _replace_line(p, 1, "12 55 x"), "x.bal", 1, "header"),
    "colmap-camera": (_colmap, lambda p: _replace_line(p / "cameras.txt", 4,
                                                       "1 SIMPLE_PINHOLE 18000 x 1 2 3"),
                      "cameras.txt", 4, "HEIGHT"),
    "colmap-model": (_colmap, lambda p: _replace_line(p / "cameras.txt", 4,
                                                      "1 FISHEYE 18000 18000 1 2 3"),
                     "cameras.txt", 4, "MODEL"),
    "colmap-points2d": (_colmap, lambda p: _replace_line(p / "images.txt", 6, "1.0 2.0 x"),
                        "images.txt", 6, "POINTS2D[0].POINT3D_ID"),
    "colmap-truncated": (_colmap, lambda p: _truncate(p / "images.txt", 7), "images.txt", 8,
                         "POINTS2D"),
    "colmap-quaternion": (_colmap, lambda p: _replace_line(p / "images.txt", 5,
                                                           "1 nan 0 0 0 0 0 0 1 1001"),
                          "images.txt", 5, "QW"),
    "colmap-quaternion-zero": (_colmap, lambda p: _replace_line(p / "images.txt", 5,
                                                                "1 0 0 0 0 0 0 0 1 1001"),
                               "images.txt", 5, "QW"),
    "colmap-duplicate-point": (_colmap, lambda p: _replace_line(
        p / "points3D.txt", 5, (p / "points3D.txt").read_text().split("\n")[3]),
        "points3D.txt", 5, "POINT3D_ID"),
    "patb-truncated": (_patb, lambda p: _truncate(p / "image.im", 10), "image.im", 11, "-99"),
    "patb-non-number": (_patb, lambda p: _replace_line(p / "image.im", 3,
                                                       "           01002    3x.7   1.0"),
                        "image.im", 3, "x"),
    "patb-ori": (_patb, lambda p: _truncate(p / "exterior.ori", 5), "exterior.ori", 6, "a11"),
    "patb-con": (_patb, lambda p: _replace_line(p / "control.con", 2, "  01005  1.0  2.0"),
                 "control.con", 2, "Z"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_is_a_clear_error(case, tmp_path):
    make, breaks, fname, line, field = CASES[case]
    path = make(tmp_path)
    breaks(path)
    res = invoke("import", case.split("-")[0], path, tmp_path / "out")
    assert res.exit_code == 1, res.output
    assert isinstance(res.exception, SystemExit)
    assert "Traceback" not in res.output
    assert f"{fname}:{line}, field '{field}'" in res.output, res.output
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(not (REALDATA / "gtsam_bal_dubrovnik").is_dir(), reason="no BAL data")
def test_bal_cut_anywhere_never_tracebacks(tmp_path):
    text = (REALDATA / "gtsam_bal_dubrovnik" / "dubrovnik-3-7-pre.txt").read_text()
    for cut in range(0, len(text), 37):
        (tmp_path / "c.txt").write_text(text[:cut])
        res = invoke("import", "bal", tmp_path / "c.txt", tmp_path / "o")
        assert res.exit_code in (0, 1) and isinstance(res.exception, SystemExit | None), cut
        if res.exit_code == 1:
            assert "c.txt:" in res.output
    shutil.rmtree(tmp_path / "o", ignore_errors=True)


@pytest.mark.parametrize("make,fname", [(_colmap, "images.txt"), (_colmap, "cameras.txt"),
                                        (_colmap, "points3D.txt"), (_patb, "image.im"),
                                        (_patb, "exterior.ori"), (_patb, "control.con")])
def test_cut_anywhere_never_tracebacks(make, fname, tmp_path):
    path = make(tmp_path)
    text = (path / fname).read_text()
    fmt = "colmap" if make is _colmap else "patb"
    for cut in range(0, len(text), max(1, len(text) // 30)):
        (path / fname).write_text(text[:cut])
        res = invoke("import", fmt, path, tmp_path / "o")
        assert res.exit_code in (0, 1), (cut, res.output)
        assert isinstance(res.exception, SystemExit | None), (cut, res.exception)
