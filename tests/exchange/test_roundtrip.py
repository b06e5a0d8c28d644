"""import(export(x)) reproduces x for COLMAP, BAL and PAT-B, through the CLI."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from exchange_blocks import demo_with_truth, synthetic

from aerotri.cli.main import cli
from aerotri.exchange.common import _read_points_csv
from aerotri.geometry.rotations import wrap_angle
from aerotri.io import read_block

FORMATS = ("colmap", "bal", "patb")
# PAT-B's fixed fields keep 9 decimals below 1e5 (m and mm): half a unit of the last one
TOL = {"colmap": 1e-9, "bal": 1e-9, "patb": 5e-10 + 1e-12}


def run(*args):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def roundtrip(fmt, src, tmp_path):
    out = tmp_path / ("out.bal" if fmt == "bal" else "out")
    run("export", fmt, src, out)
    back = tmp_path / "back"
    run("import", fmt, out, back)
    return read_block(src), read_block(back)


def assert_same(a, b, fmt):
    tol = TOL[fmt]
    assert a.strips == b.strips
    assert dict(a.photo_camera) == dict(b.photo_camera)
    for cid, ca in a.cameras.items():
        cb = b.cameras[cid]
        assert cb.f_mm == pytest.approx(ca.f_mm, rel=1e-12)
        assert cb.sigma_mm == ca.sigma_mm
        if fmt == "colmap":  # the only format with a principal point and a frame
            assert (cb.x0_mm, cb.y0_mm) == pytest.approx((ca.x0_mm, ca.y0_mm), abs=1e-12)
            assert cb.format_mm == pytest.approx(ca.format_mm, abs=1e-12)
    ea, eb = a.exterior, b.exterior
    assert sorted(ea.photo_ids) == sorted(eb.photo_ids)
    ia = [ea.get(p) for p in eb.photo_ids]
    np.testing.assert_allclose(eb.XYZ_m, ea.XYZ_m[ia], atol=tol, rtol=0)
    assert np.max(np.abs(wrap_angle(eb.opk_rad - ea.opk_rad[ia]))) < 1e-9
    # image coordinates by (photo, point); BAL and PAT-B hold them reduced to the
    # principal point
    reduce = fmt != "colmap"
    xa = a.image_xy_reduced() if reduce else a.image.xy_mm
    xb = b.image_xy_reduced() if reduce else b.image.xy_mm

    def table(blk, xy):
        img = blk.image
        return {(img.photo_ids[i], img.point_ids[j]): v
                for i, j, v in zip(img.photo_idx, img.point_idx, xy)}

    ta, tb = table(a, xa), table(b, xb)
    assert ta.keys() == tb.keys()
    k = list(ta)
    np.testing.assert_allclose(np.array([tb[q] for q in k]), np.array([ta[q] for q in k]),
                               atol=1e-9, rtol=0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_demo_roundtrip(fmt, tmp_path):
    a, b = roundtrip(fmt, demo_with_truth(tmp_path), tmp_path)
    assert_same(a, b, fmt)
    if fmt == "patb":  # the only format with control
        ga, gb = a.ground, b.ground
        assert sorted(ga.ids) == sorted(gb.ids)
        for p in ga.ids:
            i, j = ga.index(p), gb.index(p)
            assert ga.roles[i] == gb.roles[j]
            np.testing.assert_allclose(gb.XYZ_m[j], ga.XYZ_m[i], atol=TOL[fmt], rtol=0)
    else:
        assert b.ground is None


@pytest.mark.parametrize("fmt", FORMATS)
def test_synthetic_roundtrip(fmt, tmp_path):
    src = synthetic(tmp_path)
    a, b = roundtrip(fmt, src, tmp_path)
    assert_same(a, b, fmt)
    # the 3-D points come back as points.csv, the same ones the export was given
    if fmt != "patb" or (tmp_path / "out" / "points.at").exists():
        pa, xa = _read_points_csv(src / "points.csv")
        if fmt == "patb":
            run("import", "patb", tmp_path / "out", tmp_path / "back_at")
            pb, xb = _read_points_csv(tmp_path / "back_at" / "points.csv")
        else:
            pb, xb = _read_points_csv(tmp_path / "back" / "points.csv")
        pos = {p: i for i, p in enumerate(pa)}
        measured_twice = set(b.image.point_ids)
        assert set(pb) >= {p for p in pa if p in measured_twice}
        np.testing.assert_allclose(xb, xa[[pos[p] for p in pb]], atol=TOL[fmt], rtol=0)


def test_patb_roles_roundtrip(tmp_path):
    src = synthetic(tmp_path)
    a, b = roundtrip("patb", src, tmp_path)
    ga, gb = a.ground, b.ground
    assert set(ga.roles) == {"control", "check", "horizontal", "vertical"}
    for p in ga.ids:
        i, j = ga.index(p), gb.index(p)
        assert ga.roles[i] == gb.roles[j]
        used = ga.used_mask()[i]
        np.testing.assert_allclose(gb.XYZ_m[j][used], ga.XYZ_m[i][used], atol=TOL["patb"])


def test_ori_matrix_transposed_roundtrip(tmp_path):
    src = demo_with_truth(tmp_path)
    run("export", "patb", src, tmp_path / "o", "--ori-matrix", "ground-to-photo")
    run("import", "patb", tmp_path / "o", tmp_path / "b", "--ori-matrix", "ground-to-photo")
    assert_same(read_block(src), read_block(tmp_path / "b"), "patb")
    # read the other way, every rotation is transposed: the kappa of photo 1001 flips sign
    run("import", "patb", tmp_path / "o", tmp_path / "w")
    ea, ew = read_block(src).exterior, read_block(tmp_path / "w").exterior
    assert np.abs(ew.opk_rad[ew.get("1001")][2] + ea.opk_rad[ea.get("1001")][2]) < 0.02


def test_strip_file(tmp_path):
    src = demo_with_truth(tmp_path)
    run("export", "bal", src, tmp_path / "x.bal")
    (tmp_path / "x.bal.aerotri_ids.csv").unlink()
    run("import", "bal", tmp_path / "x.bal", tmp_path / "plain")
    plain = read_block(tmp_path / "plain")
    # without names the photos are the BAL camera indices, one strip in numeric order
    assert [s.photos for s in plain.strips] == [tuple(str(i) for i in range(12))]
    (tmp_path / "strips.csv").write_text(
        "photo,strip\n" + "".join(f"{i},{'A' if i < 6 else 'B'}\n" for i in (5, 4, 3, 2, 1, 0))
        + "".join(f"{i},B\n" for i in range(6, 12)))
    run("import", "bal", tmp_path / "x.bal", tmp_path / "striped", "--strip-file",
        tmp_path / "strips.csv")
    s = read_block(tmp_path / "striped").strips
    assert [(x.id, x.photos) for x in s] == [("A", ("5", "4", "3", "2", "1", "0")),
                                             ("B", tuple(str(i) for i in range(6, 12)))]


def test_export_from_a_report_directory(tmp_path):
    """A report (exterior.csv with unit-named and sigma columns, points.csv) and --block:
    the same export as from the block with the same orientation."""
    src = synthetic(tmp_path)
    blk = read_block(src)
    rep = tmp_path / "report"
    rep.mkdir()
    e = blk.exterior
    rows = ["photo,X_m,Y_m,Z_m,omega_rad,phi_rad,kappa_rad,sX_m,sY_m,sZ_m"]
    rows += [f"{p}," + ",".join(repr(float(v)) for v in (*e.XYZ_m[i], *e.opk_rad[i]))
             + ",0.01,0.01,0.02" for i, p in enumerate(e.photo_ids)]
    (rep / "exterior.csv").write_text("\n".join(rows) + "\n")
    (rep / "points.csv").write_text((src / "points.csv").read_text())
    res = CliRunner().invoke(cli, ["export", "colmap", str(rep), str(tmp_path / "r")])
    assert res.exit_code == 1 and "--block" in res.output
    run("export", "colmap", rep, tmp_path / "r", "--block", src)
    run("export", "colmap", src, tmp_path / "b")
    # angles went through radians instead of degrees: the numbers agree to ~1e-16
    for f in ("cameras.txt", "images.txt", "points3D.txt", "aerotri_ids.csv"):
        ta = (tmp_path / "r" / f).read_text().replace(",", " ").split()
        tb = (tmp_path / "b" / f).read_text().replace(",", " ").split()
        assert len(ta) == len(tb), f
        for x, y in zip(ta, tb):
            try:
                assert float(x) == pytest.approx(float(y), rel=1e-12, abs=1e-9), f
            except ValueError:
                assert x == y, f


def test_export_needs_an_exterior(tmp_path):
    src = demo_with_truth(tmp_path)
    (src / "exterior.csv").unlink()
    res = CliRunner().invoke(cli, ["export", "bal", str(src), str(tmp_path / "x.bal")])
    assert res.exit_code == 1 and "exterior.csv" in res.output
    assert not (tmp_path / "x.bal").exists()


def test_colmap_frame_in_pixels(tmp_path, caplog):
    """A format that is not a whole number of pixels is rounded with a warning (the image
    coordinates stay exact: the origin is W/2, H/2 both ways); without a format the
    width holds every measurement."""
    src = demo_with_truth(tmp_path)
    run("export", "colmap", src, tmp_path / "m", "--pixel-size-um", "7")
    assert "not a whole number of 7 um pixels" in caplog.text
    line = (tmp_path / "m" / "cameras.txt").read_text().splitlines()[-1].split()
    assert line[1:4] == ["SIMPLE_PINHOLE", "25714", "25714"]
    run("import", "colmap", tmp_path / "m", tmp_path / "b", "--pixel-size-um", "7")
    a, b = read_block(src), read_block(tmp_path / "b")
    assert b.cameras["camera"].format_mm == pytest.approx((179.998, 179.998))
    np.testing.assert_allclose(b.image.xy_mm, a.image.xy_mm, atol=1e-9)

    toml = src / "block.toml"
    toml.write_text(toml.read_text().replace("format = [180.0, 180.0]\n", ""))
    run("export", "colmap", src, tmp_path / "n")
    w, h = map(int, (tmp_path / "n" / "cameras.txt").read_text().splitlines()[-1].split()[2:4])
    xy = read_block(src).image.xy_mm
    assert w % 2 == 0 and w / 2 > np.abs(xy[:, 0]).max() / 0.01
    assert h % 2 == 0 and h / 2 > np.abs(xy[:, 1]).max() / 0.01
