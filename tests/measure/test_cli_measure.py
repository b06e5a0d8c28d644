"""aerotri measure on the command line: the option checks (no matching)."""

from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.measure.options import parse_points


def test_points_specs():
    assert parse_points("gruber:12") == ("gruber", 12)
    assert parse_points("all") == ("all", 0)
    assert parse_points("25") == ("per_model", 25)


def test_a_bad_points_spec_is_one_line_and_exit_1(tmp_path):
    (tmp_path / "imgs").mkdir()
    r = CliRunner().invoke(cli, ["measure", str(tmp_path / "imgs"), str(tmp_path / "out"),
                                 "--points", "gruber:7"])
    assert r.exit_code == 1 and "--points 'gruber:7'" in r.output
    assert "Traceback" not in r.output


def test_a_folder_without_photos_is_refused(tmp_path):
    (tmp_path / "imgs").mkdir()
    r = CliRunner().invoke(cli, ["measure", str(tmp_path / "imgs"), str(tmp_path / "out")])
    assert r.exit_code == 1 and "no JPEG or TIFF photographs" in r.output
    assert not (tmp_path / "out").exists()


def test_a_camera_file_with_a_bad_f_is_refused(tmp_path):
    (tmp_path / "imgs").mkdir()
    cam = tmp_path / "cam.toml"
    cam.write_text("[camera]\nf = -3.6\npixel_size_mm = 0.0026\n")
    r = CliRunner().invoke(cli, ["measure", str(tmp_path / "imgs"), str(tmp_path / "out"),
                                 "--camera", str(cam)])
    assert r.exit_code == 1 and "field 'camera.f'" in r.output
