"""CLI skeleton: version, help, exit codes of user errors and bad options."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

import aerotri
from aerotri.cli.main import cli


def test_version():
    res = CliRunner().invoke(cli, ["--version"])
    assert res.exit_code == 0 and aerotri.__version__ in res.output
    from aerotri.relative import kernel

    engine = "compiled LPI kernel" if kernel.engine() == "c" else "numpy"
    assert f"relative orientation engine: {engine}" in res.output


def test_help_lists_commands():
    res = CliRunner().invoke(cli, ["--help"])
    assert res.exit_code == 0
    for name in ("info", "simulate", "ro", "strip", "block"):
        assert name in res.output


def test_bad_option_exit_2(tmp_path):
    res = CliRunner().invoke(cli, ["info", str(tmp_path), "--no-such-option"])
    assert res.exit_code == 2


def test_missing_directory_exit_2(tmp_path):
    res = CliRunner().invoke(cli, ["info", str(tmp_path / "absent")])
    assert res.exit_code == 2


def test_user_error_one_line_no_traceback(tmp_path):
    res = CliRunner().invoke(cli, ["info", str(tmp_path)])  # empty dir: no block.toml
    assert res.exit_code == 1
    assert "Traceback" not in res.output
    assert "block.toml" in res.output


def test_debug_shows_traceback(tmp_path):
    res = CliRunner().invoke(cli, ["--debug", "info", str(tmp_path)])
    assert res.exit_code != 0 and res.exception is not None


def test_info_summary(tmp_path):
    import json
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent / "blockio"))
    from test_reader import make_block

    d = make_block(tmp_path)
    res = CliRunner().invoke(cli, ["info", str(d)])
    assert res.exit_code == 0, res.output
    assert "3 in 1 strip(s), 2 model(s)" in res.output
    assert "control 1" in res.output and "check 1" in res.output
    res = CliRunner().invoke(cli, ["info", "--json", "-", str(d)])
    s = json.loads(res.stdout)
    assert s["schema"] == "aerotri.info/1" and s["provenance"]["input"]["sha256"]
    assert s["models"] == 2 and s["strips"][0]["common_points"] == [8, 8]
    assert s["roles"]["horizontal"] == 1 and s["rays_per_point"] == {"3": 8}
    # --json PATH as every other command: the table on stdout, the same JSON in the file
    res = CliRunner().invoke(cli, ["info", "--json", str(tmp_path / "info.json"), str(d)])
    assert res.exit_code == 0 and "3 in 1 strip(s)" in res.output
    f = json.loads((tmp_path / "info.json").read_text())
    assert f.pop("provenance")["command"] != s.pop("provenance")["command"] and f == s


def test_info_prints_each_reading_problem_once(tmp_path):
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent / "blockio"))
    from test_reader import make_block

    d = make_block(tmp_path)
    with open(d / "image_points.csv", "a") as f:
        f.write("a,lonely,1.0,2.0\n")   # a point measured on one photo only
    res = CliRunner().invoke(cli, ["info", str(d)])
    assert res.exit_code == 0, res.output
    assert res.stderr.count("measured on one photo only") == 1


@pytest.mark.parametrize("command", ["block", "strip"])
def test_output_paths_checked_before_any_work(tmp_path, command):
    """A directory or a missing parent as --json/--csv, or two outputs on stdout, are bad
    options (exit 2, one line naming the option) before the adjustment runs; '--csv -'
    writes the CSV to stdout."""
    demo = str(Path(__file__).resolve().parents[1] / "sample_blocks" / "demo")
    for args, msg in ((["--json", str(tmp_path)], "is a directory"),
                      (["--csv", str(tmp_path / "no" / "x.csv")], "does not exist"),
                      (["--json", "-", "--csv", "-"], "only one output can be '-'")):
        res = CliRunner().invoke(cli, [command, demo, *args])
        assert res.exit_code == 2 and msg in res.output, res.output
        assert "initial values" not in res.output and "Traceback" not in res.output
    res = CliRunner().invoke(cli, ["-q", command, demo, "--csv", "-"])
    assert res.exit_code == 0, res.output
    assert res.stdout.splitlines()[0].startswith("point,role,")
