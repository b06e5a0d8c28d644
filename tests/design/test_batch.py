"""``aerotri batch``: every block through the default block adjustment, failures per
block."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from aerotri.cli.main import cli
from aerotri.design.batch import run_batch, unique_names

SAMPLES = Path(__file__).resolve().parents[2] / "sample_blocks"


def test_unique_names():
    assert unique_names(["a/x", "b/x", "c/y", "d/x"]) == ["x", "x-2", "y", "x-3"]


def test_batch_reports_as_aerotri_block(tmp_path):
    r = CliRunner().invoke(cli, ["block", str(SAMPLES / "demo"), "--json",
                                 str(tmp_path / "single.json")])
    assert r.exit_code == 0, r.output
    items = run_batch([str(SAMPLES / "demo")])
    assert items[0].ok
    single = json.loads((tmp_path / "single.json").read_text())
    for key in ("check_points", "control_points", "points", "predicted"):
        assert items[0].report[key] == single[key], key


def test_batch_cli_goes_on_after_a_failure(tmp_path):
    bad = tmp_path / "broken"
    bad.mkdir()
    out = tmp_path / "out"
    r = CliRunner().invoke(cli, ["-q", "batch", str(SAMPLES / "demo"), str(bad),
                                 str(SAMPLES / "demo"), "--out", str(out), "--csv",
                                 str(tmp_path / "s.csv")])
    assert r.exit_code == 1, r.output
    assert "2 of 3 block(s) adjusted" in r.output
    assert "broken: BlockFormatError" in r.output and "block.toml" in r.output
    assert sorted(p.name for p in out.iterdir()) == ["demo-2.json", "demo.json",
                                                     "summary.csv", "summary.json"]
    s = json.loads((out / "summary.json").read_text())
    assert s["failed"] == ["broken"]
    assert [b["ok"] for b in s["blocks"]] == [True, False, True]
    assert s["blocks"][0]["m_z_m"] == s["blocks"][2]["m_z_m"] > 0
    lines = (tmp_path / "s.csv").read_text().splitlines()
    assert lines[0].startswith("block,path,ok") and len(lines) == 4


def test_batch_all_good_exits_0(tmp_path):
    r = CliRunner().invoke(cli, ["-q", "batch", str(SAMPLES / "demo"), "--json", "-"])
    assert r.exit_code == 0, r.output
