"""Hostile foreign files (issue 23, "Importers that validate before they write"): every
import ends in a block that read_block accepts, or in an error naming file, line or record
and field, with exit code 1 and nothing written; counts are checked against the file size
before anything is allocated."""

from __future__ import annotations

import shutil
import struct
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from exchange_blocks import synthetic

from aerotri.cli.main import cli
from aerotri.diagnostics import with_code
from aerotri.errors import BlockFormatError
from aerotri.exchange import load_oriented
from aerotri.exchange.bal import export_bal, import_bal
from aerotri.exchange.colmap import (
    export_colmap,
    import_colmap,
    read_colmap_binary,
    read_colmap_text,
)
from aerotri.exchange.common import write_imported_checked
from aerotri.exchange.patb import export_patb, import_patb
from aerotri.io import read_block


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """The synthetic block exported as a COLMAP text model, the same model in COLMAP's
    binary layout, a BAL file and PAT-B files."""
    root = tmp_path_factory.mktemp("exports")
    src = synthetic(root)
    ori = load_oriented(src)
    export_colmap(ori, root / "mt")
    text_to_binary(root / "mt", root / "mb")
    export_bal(ori, root / "s.bal")
    export_patb(ori, root / "pb")
    return root


def copy(exports, name, dst):
    src = exports / name
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copy(src, dst)
        side = exports / (name + ".aerotri_ids.csv")
        if side.exists():
            shutil.copy(side, Path(str(dst) + ".aerotri_ids.csv"))
    return dst


def text_to_binary(txt: Path, out: Path):
    """COLMAP's binary layout of a text model (the struct layout of
    src/colmap/scene/reconstruction_io.cc), written independently of the reader."""
    out.mkdir()
    m = read_colmap_text(txt)
    models = {"SIMPLE_PINHOLE": 0, "PINHOLE": 1, "SIMPLE_RADIAL": 2, "RADIAL": 3}
    b = struct.pack("<Q", len(m.cameras))
    for cid, (model, w, h, prm) in m.cameras.items():
        b += struct.pack("<IiQQ", cid, models[model], w, h) + struct.pack(f"<{len(prm)}d", *prm)
    (out / "cameras.bin").write_bytes(b)
    b = struct.pack("<Q", len(m.names))
    for i, name in enumerate(m.names):
        rows = np.flatnonzero(m.obs_image == i)
        b += struct.pack("<I4d3dI", int(m.image_ids[i]), *m.q_wc[i], *m.t_wc[i],
                         int(m.camera_ids[i]))
        b += name.encode() + b"\0" + struct.pack("<Q", len(rows))
        for r in rows:
            b += struct.pack("<2dQ", *m.obs_uv_px[r], int(m.obs_point3d[r]))
    (out / "images.bin").write_bytes(b)
    b = struct.pack("<Q", len(m.point3d_ids))
    for pid, xyz in zip(m.point3d_ids.tolist(), m.XYZ.tolist()):
        track = np.flatnonzero(m.obs_point3d == pid)
        b += struct.pack("<Q3d3BdQ", pid, *xyz, 1, 2, 3, 0.5, len(track))
        b += b"".join(struct.pack("<II", int(m.image_ids[m.obs_image[t]]), 0) for t in track)
    (out / "points3D.bin").write_bytes(b)
    shutil.copy(txt / "aerotri_ids.csv", out / "aerotri_ids.csv")


def sub(path: Path, old: str, new: str):
    text = path.read_text()
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1))


def line_with(path: Path, start: str) -> int:
    return next(i for i, ln in enumerate(path.read_text().split("\n"), 1)
                if ln.startswith(start))


def refused(args, *fragments, out=None):
    """The import exits 1 with one line naming the fragments, no traceback, and (``out``)
    nothing written, no temporary directory left."""
    res = invoke("import", *args)
    assert res.exit_code == 1, res.output
    assert isinstance(res.exception, SystemExit), res.exception
    assert "Traceback" not in res.output
    for f in fragments:
        assert f in res.output, res.output
    if out is not None:
        assert not Path(out).exists()
        assert not [p for p in Path(out).parent.iterdir() if p.name.endswith(".tmp")]
    return res


# --------------------------------------------------------------------------------------
# COLMAP text: ids and names
# --------------------------------------------------------------------------------------

@pytest.mark.parametrize("file,start,old,new,field", [
    ("images.txt", "1 ", "1 ", "99999999999999999999 ", "IMAGE_ID"),
    ("cameras.txt", "1 ", "1 SIMPLE", "18446744073709551616 SIMPLE", "CAMERA_ID"),
    ("points3D.txt", "1 ", "\n1 ", "\n99999999999999999999 ", "POINT3D_ID"),
    ("points3D.txt", "1 ", "\n1 ", "\n1e20 ", "POINT3D_ID"),
])
def test_colmap_ids_beyond_their_type_are_refused(exports, tmp_path, file, start, old, new,
                                                  field):
    m = copy(exports, "mt", tmp_path / "m")
    line = line_with(m / file, start)
    sub(m / file, old, new)
    with pytest.raises(BlockFormatError) as e:
        import_colmap(m)
    assert (e.value.line, e.value.field) == (line, field)
    refused(("colmap", m, tmp_path / "o"), f"{file}:{line}",
            out=tmp_path / "o")


def _points2d_line(m: Path) -> int:
    return line_with(m / "images.txt", "1 ") + 1


def test_a_point3d_id_of_1e20_is_refused_not_wrapped(exports, tmp_path):
    m = copy(exports, "mt", tmp_path / "m")
    line = _points2d_line(m)
    lines = (m / "images.txt").read_text().split("\n")
    x, y, _, rest = lines[line - 1].split(" ", 3)
    lines[line - 1] = f"{x} {y} 1e20 {rest}"
    (m / "images.txt").write_text("\n".join(lines))
    with pytest.raises(BlockFormatError, match="POINT3D_ID '1e20' is not an integer") as e:
        import_colmap(m)
    assert (e.value.line, e.value.field, e.value.code) == (
        line, "POINTS2D[0].POINT3D_ID", "import.out_of_range")


def test_point3d_ids_beyond_2_to_53_stay_exact(exports, tmp_path):
    """A float would round 2^53 + 1 to 2^53 and join two points."""
    m = copy(exports, "mt", tmp_path / "m")
    (m / "aerotri_ids.csv").write_text("\n".join(
        ln for ln in (m / "aerotri_ids.csv").read_text().split("\n")
        if not ln.startswith("point,")))
    big = 2 ** 53 + 1
    p3 = m / "points3D.txt"
    sub(p3, "\n1 ", f"\n{big} ")
    sub(p3, "\n2 ", f"\n{big - 1} ")
    im = m / "images.txt"
    lines = im.read_text().split("\n")
    for k, ln in enumerate(lines):
        if ln and not ln.startswith("#") and k % 2 == 1 and len(ln.split()) % 3 == 0:
            tok = ln.split()
            tok[2::3] = [str(big) if t == "1" else str(big - 1) if t == "2" else t
                         for t in tok[2::3]]
            lines[k] = " ".join(tok)
    im.write_text("\n".join(lines))
    imp = import_colmap(m)
    assert str(big) in imp.block.image.point_ids and str(big - 1) in imp.block.image.point_ids


@pytest.mark.parametrize("bad,what", [("s1\x7f1", "U+007F"), ("=1+2", "formula"),
                                      ("+SUM(A1)", "formula"), ("s1\x1b1", "U+001B"),
                                      ("s1\u00851", "U+0085")])
def test_colmap_image_names_a_block_cannot_hold_are_refused(exports, tmp_path, bad, what):
    m = copy(exports, "mt", tmp_path / "m")
    line = line_with(m / "images.txt", "1 ")
    sub(m / "images.txt", " s1_1\n", f" {bad}\n")
    # a control character is refused wherever it is in the file, a formula lead as a name
    where = f"images.txt:{line}" + ("" if what.startswith("U+") else ", field 'NAME'")
    refused(("colmap", m, tmp_path / "o"), where, what, out=tmp_path / "o")


def test_binary_image_names_a_block_cannot_hold_are_refused(exports, tmp_path):
    m = copy(exports, "mb", tmp_path / "m")
    for bad, what in ((b"s1\x7f1", "U+007F"), (b"=s1_", "formula")):
        data = (exports / "mb" / "images.bin").read_bytes().replace(b"s1_1\0", bad + b"\0", 1)
        (m / "images.bin").write_bytes(data)
        with pytest.raises(BlockFormatError, match=what.replace("+", "\\+")) as e:
            import_colmap(m)
        assert e.value.code == "import.bad_name"
        assert e.value.field == "image record 1 (IMAGE_ID 1): NAME"


def test_a_colmap_image_name_used_twice_names_both_lines(exports, tmp_path):
    m = copy(exports, "mt", tmp_path / "m")
    first = line_with(m / "images.txt", "1 ")
    second = line_with(m / "images.txt", "2 ")
    sub(m / "images.txt", " s1_2\n", " s1_1\n")
    refused(("colmap", m, tmp_path / "o"), f"images.txt:{second}, field 'NAME'",
            f"first on line {first}", out=tmp_path / "o")


def test_a_form_feed_in_a_patb_record_is_refused_not_split(exports, tmp_path):
    """str.split takes a form feed for a blank: 'pt\\f0000 x y' would be point 'pt' at
    x = 0000."""
    p = copy(exports, "pb", tmp_path / "p")
    sub(p / "image.im", "pt-0000", "pt\x0c0000")
    refused(("patb", p, tmp_path / "o"), "image.im:2", "U+000C in column 12",
            out=tmp_path / "o")


def test_a_repeated_sidecar_row_is_refused(exports, tmp_path):
    m = copy(exports, "mt", tmp_path / "m")
    rows = (m / "aerotri_ids.csv").read_text().split("\n")
    rows.insert(4, rows[3])
    (m / "aerotri_ids.csv").write_text("\n".join(rows))
    with pytest.raises(BlockFormatError) as e:
        import_colmap(m)
    assert (e.value.line, e.value.field, e.value.code) == (5, "key", "import.duplicate")
    refused(("colmap", m, tmp_path / "o"), "aerotri_ids.csv:5",
            "listed twice (first on line 4)", out=tmp_path / "o")


def test_a_sidecar_name_with_a_control_character_is_refused(exports, tmp_path):
    m = copy(exports, "mt", tmp_path / "m")
    sub(m / "aerotri_ids.csv", "point,1,pt-0000", 'point,1,"pt\r0000"')
    refused(("colmap", m, tmp_path / "o"), "aerotri_ids.csv:",
            "U+000D", out=tmp_path / "o")


def test_an_empty_colmap_model_is_refused(exports, tmp_path):
    m = copy(exports, "mt", tmp_path / "m")
    for f in ("cameras.txt", "images.txt", "points3D.txt"):
        (m / f).write_text("# nothing\n")
    refused(("colmap", m, tmp_path / "o"), "no camera", out=tmp_path / "o")


def test_a_model_without_observations_is_refused(exports, tmp_path):
    m = copy(exports, "mt", tmp_path / "m")
    im = m / "images.txt"
    lines = im.read_text().split("\n")
    head = [k for k, ln in enumerate(lines) if ln and not ln.startswith("#")][::2]
    for k in head:
        lines[k + 1] = ""
    im.write_text("\n".join(lines))
    (m / "points3D.txt").write_text("")
    with pytest.raises(BlockFormatError) as e:
        import_colmap(m)
    assert e.value.code in ("import.empty", "format.invalid")


def test_f_of_1e308_is_refused_before_writing(exports, tmp_path):
    m = copy(exports, "mt", tmp_path / "m")
    sub(m / "cameras.txt", "SIMPLE_PINHOLE 23000 23000 15240.0", "SIMPLE_PINHOLE 23000 23000 1e308")
    with pytest.raises(BlockFormatError) as e:
        write_imported_checked(import_colmap(m), tmp_path / "o")
    assert e.value.code == "import.unreadable" and "implausibly long" in str(e.value)
    assert "block.toml:" in str(e.value) and str(m) in str(e.value)
    refused(("colmap", m, tmp_path / "o"), "cameras.rc30.f",
            out=tmp_path / "o")


def test_a_centre_of_1e300_is_refused(exports, tmp_path):
    m = copy(exports, "mt", tmp_path / "m")
    lines = (m / "images.txt").read_text().split("\n")
    k = line_with(m / "images.txt", "1 ") - 1
    tok = lines[k].split(" ")
    tok[5] = "1e300"
    lines[k] = " ".join(tok)
    (m / "images.txt").write_text("\n".join(lines))
    refused(("colmap", m, tmp_path / "o"), "image s1_1: TX TY TZ",
            out=tmp_path / "o")


def test_not_utf8_names_the_line(exports, tmp_path):
    m = copy(exports, "mt", tmp_path / "m")
    line = line_with(m / "images.txt", "1 ")
    data = (m / "images.txt").read_bytes().replace(b" s1_1\n", b" s1\xe91\n", 1)
    (m / "images.txt").write_bytes(data)
    refused(("colmap", m, tmp_path / "o"), f"images.txt:{line}",
            "not UTF-8", out=tmp_path / "o")


# --------------------------------------------------------------------------------------
# COLMAP binary
# --------------------------------------------------------------------------------------

def test_the_binary_model_reads_as_the_text_one(exports):
    a, b = read_colmap_text(exports / "mt"), read_colmap_binary(exports / "mb")
    assert a.names == b.names and a.cameras.keys() == b.cameras.keys()
    for k in ("image_ids", "camera_ids", "q_wc", "t_wc", "obs_image", "obs_uv_px",
              "obs_point3d", "point3d_ids", "XYZ"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def test_the_binary_reader_agrees_with_pycolmap(exports, tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    rec = pycolmap.Reconstruction(str(exports / "mt"))
    for kind in ("text", "binary"):
        (tmp_path / kind).mkdir()
        getattr(rec, f"write_{kind}")(str(tmp_path / kind))
    a, b = read_colmap_text(tmp_path / "text"), read_colmap_binary(tmp_path / "binary")
    assert a.names == b.names
    for k in ("image_ids", "q_wc", "t_wc", "obs_uv_px", "obs_point3d", "point3d_ids", "XYZ"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=1e-15, err_msg=k)


@pytest.mark.parametrize("file,cut,record", [
    ("cameras.bin", 1, "count"), ("points3D.bin", 3, "TRACK"), ("images.bin", 5, "POINTS2D"),
    ("images.bin", 200, "image record"), ("points3D.bin", 60, "point record"),
])
def test_a_truncated_binary_file_is_refused(exports, tmp_path, file, cut, record):
    m = copy(exports, "mb", tmp_path / "m")
    (m / file).write_bytes((m / file).read_bytes()[:-cut])
    with pytest.raises(BlockFormatError) as e:
        import_colmap(m)
    assert e.value.code == "import.truncated" and e.value.file.endswith(file)
    assert record in e.value.field
    refused(("colmap", m, tmp_path / "o"), file, out=tmp_path / "o")


def test_trailing_bytes_are_refused(exports, tmp_path):
    m = copy(exports, "mb", tmp_path / "m")
    (m / "points3D.bin").write_bytes((m / "points3D.bin").read_bytes() + b"garbage")
    refused(("colmap", m, tmp_path / "o"), "7 bytes after the last record",
            out=tmp_path / "o")


@pytest.mark.parametrize("file,offset", [("points3D.bin", 0), ("images.bin", 0),
                                         ("cameras.bin", 0), ("images.bin", "n2d"),
                                         ("points3D.bin", "track")])
def test_an_absurd_count_is_refused_before_allocating(exports, tmp_path, file, offset):
    m = copy(exports, "mb", tmp_path / "m")
    data = bytearray((m / file).read_bytes())
    if offset == "n2d":   # the POINTS2D count of the first image
        offset = 8 + 64 + data[8 + 64:].index(b"\0") + 1
    elif offset == "track":  # the track length of the first point
        offset = 8 + 43
    data[offset:offset + 8] = struct.pack("<Q", 2 ** 40)
    (m / file).write_bytes(bytes(data))
    tracemalloc.start()
    with pytest.raises(BlockFormatError) as e:
        read_colmap_binary(m)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert e.value.code == "import.truncated"
    assert peak < 5e6, peak      # bytes: the files themselves, nothing of 2^40 records


def test_a_binary_id_beyond_2_to_63_is_refused(exports, tmp_path):
    m = copy(exports, "mb", tmp_path / "m")
    data = bytearray((m / "points3D.bin").read_bytes())
    data[8:16] = struct.pack("<Q", 2 ** 63 + 5)
    (m / "points3D.bin").write_bytes(bytes(data))
    with pytest.raises(BlockFormatError, match="beyond 2") as e:
        read_colmap_binary(m)
    assert e.value.code == "import.out_of_range" and "point record 1" in e.value.field


def test_an_empty_binary_model_is_refused(tmp_path):
    m = tmp_path / "m"
    m.mkdir()
    for f in ("cameras.bin", "images.bin", "points3D.bin"):
        (m / f).write_bytes(struct.pack("<Q", 0))
    refused(("colmap", m, tmp_path / "o"), "no camera", out=tmp_path / "o")


# --------------------------------------------------------------------------------------
# BAL
# --------------------------------------------------------------------------------------

@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_bal_from_dev_zero_is_refused_at_once(tmp_path):
    refused(("bal", "/dev/zero", tmp_path / "o"), "not a regular file",
            out=tmp_path / "o")


@pytest.mark.parametrize("text,fragment", [
    ("", "expected the header"), ("0 0 0\n", "nothing to import"),
    ("6 99 0\n", "nothing to import"), ("6 99 100000000000\n1 2 3\n", "cannot hold them"),
    ("-1 2 3\n", "negative count"),
])
def test_bal_headers_that_cannot_be_imported(tmp_path, text, fragment):
    (tmp_path / "b.bal").write_text(text)
    refused(("bal", tmp_path / "b.bal", tmp_path / "o"), "b.bal:1", fragment,
            out=tmp_path / "o")


def test_bal_far_larger_than_its_header_is_refused_before_reading(exports, tmp_path):
    text = (exports / "s.bal").read_text()
    (tmp_path / "b.bal").write_text(text + " " * 2_000_000)
    refused(("bal", tmp_path / "b.bal", tmp_path / "o"),
            "far more than", out=tmp_path / "o")


def _bal_with(exports, tmp_path, index, value):
    """The BAL export with the number after the header at ``index`` (0-based) replaced."""
    lines = (exports / "s.bal").read_text().split("\n")
    n_obs = int(lines[0].split()[2])
    # the export writes one observation a line, then one number a line
    k = 1 + n_obs + (index - 4 * n_obs)
    lines[k] = value
    (tmp_path / "b.bal").write_text("\n".join(lines))
    return tmp_path / "b.bal", k + 1, n_obs


def test_bal_f_of_1e308_is_refused(exports, tmp_path):
    n_obs = int((exports / "s.bal").read_text().split()[2])
    path, _, _ = _bal_with(exports, tmp_path, 4 * n_obs + 6, "1e308")
    with pytest.raises(BlockFormatError) as e:
        write_imported_checked(import_bal(path), tmp_path / "o")
    assert e.value.code == "import.unreadable" and e.value.file == str(path)
    assert not (tmp_path / "o").exists()


def test_bal_point_of_1e300_is_refused_with_its_line(exports, tmp_path):
    n_obs = int((exports / "s.bal").read_text().split()[2])
    n_cam = int((exports / "s.bal").read_text().split()[0])
    path, line, _ = _bal_with(exports, tmp_path, 4 * n_obs + 9 * n_cam + 1, "1e300")
    with pytest.raises(BlockFormatError) as e:
        import_bal(path)
    assert (e.value.line, e.value.field, e.value.code) == (line, "point 0: Y",
                                                           "import.out_of_range")


def test_bal_camera_translation_of_1e300_is_refused(exports, tmp_path):
    n_obs = int((exports / "s.bal").read_text().split()[2])
    path, _, _ = _bal_with(exports, tmp_path, 4 * n_obs + 9 + 3, "1e300")
    with pytest.raises(BlockFormatError) as e:
        import_bal(path)
    assert e.value.code == "import.out_of_range" and e.value.field.startswith("camera 1: t")


def test_bal_without_sidecar_warns_what_it_assumed(exports, tmp_path):
    shutil.copy(exports / "s.bal", tmp_path / "b.bal")
    imp = import_bal(tmp_path / "b.bal")
    (w,) = with_code(imp.warnings, "import.no_sidecar")
    assert "one strip" in str(w) and "5 um" in str(w)
    assert not import_bal(copy(exports, "s.bal", tmp_path / "c.bal")).warnings


# --------------------------------------------------------------------------------------
# PAT-B
# --------------------------------------------------------------------------------------

def test_patb_without_sidecar_warns(exports, tmp_path):
    p = copy(exports, "pb", tmp_path / "p")
    (p / "aerotri_ids.csv").unlink()
    imp = import_patb(p)
    (w,) = with_code(imp.warnings, "import.no_sidecar")
    assert "one strip '1'" in str(w) and "--strip-file" in str(w)
    res = invoke("import", "patb", p, tmp_path / "o")
    assert res.exit_code == 0 and "import.no_sidecar" not in res.output
    assert "no aerotri_ids.csv beside it" in res.output
    assert not with_code(import_patb(copy(exports, "pb", tmp_path / "q")).warnings,
                         "import.no_sidecar")


def test_patb_units_um_on_mm_data_is_refused_with_a_hint(exports, tmp_path):
    p = copy(exports, "pb", tmp_path / "p")
    refused(("patb", "--units", "um", p, tmp_path / "o"),
            "image.im", "leave --units out", out=tmp_path / "o")


def test_patb_ori_centre_of_1e12_is_refused(exports, tmp_path):
    p = copy(exports, "pb", tmp_path / "p")
    sub(p / "exterior.ori", "1197.328224484", "1e12")
    refused(("patb", p, tmp_path / "o"), "exterior.ori:1, field 'Z0'",
            out=tmp_path / "o")


def test_patb_control_of_1e300_is_refused(exports, tmp_path):
    p = copy(exports, "pb", tmp_path / "p")
    rows = (p / "control.con").read_text().split("\n")
    tok = rows[0].split()
    rows[0] = f"{tok[0]} 1e300 {tok[2]} {tok[3]}"
    (p / "control.con").write_text("\n".join(rows))
    refused(("patb", p, tmp_path / "o"),
            "control.con:1, field 'X'", out=tmp_path / "o")


def test_patb_point_name_with_formula_lead_is_refused(exports, tmp_path):
    p = copy(exports, "pb", tmp_path / "p")
    sub(p / "image.im", "         pt-0000", "   @SUM(A1:A9)")
    refused(("patb", p, tmp_path / "o"), "image.im:2, field 'point'",
            out=tmp_path / "o")


# --------------------------------------------------------------------------------------
# the written block
# --------------------------------------------------------------------------------------

def test_every_import_reads_back_and_keeps_other_files(exports, tmp_path):
    out = tmp_path / "o"
    res = invoke("import", "colmap", exports / "mb", out)
    assert res.exit_code == 0, res.output
    read_block(out)
    (out / "truth").mkdir()
    (out / "truth" / "exterior.csv").write_text("kept")
    res = invoke("import", "bal", exports / "s.bal", out)
    assert res.exit_code == 0, res.output
    assert (out / "truth" / "exterior.csv").read_text() == "kept"
    assert len(read_block(out).photos) == 6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_a_refused_import_leaves_an_existing_block_as_it_was(exports, tmp_path):
    out = tmp_path / "o"
    assert invoke("import", "colmap", exports / "mt", out).exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    m = copy(exports, "mt", tmp_path / "m")
    sub(m / "cameras.txt", "SIMPLE_PINHOLE 23000 23000 15240.0", "SIMPLE_PINHOLE 23000 23000 1e308")
    refused(("colmap", m, out))
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero")
def test_photomodeler_from_dev_zero_is_refused(tmp_path):
    refused(("photomodeler", "/dev/zero", tmp_path / "o"), "not a regular file",
            out=tmp_path / "o")


def test_an_import_onto_a_file_is_refused(exports, tmp_path):
    from aerotri.errors import OutputPathError
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputPathError):
        write_imported_checked(import_bal(exports / "s.bal"), tmp_path / "f")
    assert (tmp_path / "f").read_text() == "x"
