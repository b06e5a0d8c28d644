"""Provenance of reports: version, command, options and an input checksum that changes
with any byte of any block file."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

from aerotri import __version__
from aerotri.report.provenance import input_checksum, provenance

DEMO = Path(__file__).resolve().parents[2] / "sample_blocks" / "demo"


def test_checksum_is_sha256_of_each_file_and_changes_with_one_byte(tmp_path):
    d = tmp_path / "demo"
    shutil.copytree(DEMO, d)
    c = input_checksum(d)
    assert sorted(c["files"]) == ["block.toml", "ground_points.csv", "image_points.csv"]
    assert c["files"]["block.toml"] == hashlib.sha256((d / "block.toml").read_bytes()).hexdigest()
    text = (d / "image_points.csv").read_text()
    (d / "image_points.csv").write_text(text.replace("1", "2", 1))
    c2 = input_checksum(d)
    assert c2["files"]["block.toml"] == c["files"]["block.toml"]
    assert c2["files"]["image_points.csv"] != c["files"]["image_points.csv"]
    assert c2["sha256"] != c["sha256"]
    # truth/ is never read by an adjustment and does not count
    (d / "truth" / "README").write_text("changed")
    assert input_checksum(d)["sha256"] == c2["sha256"]


def test_provenance_names_version_command_and_options():
    p = provenance(DEMO, {"method": "bundle", "reject_threshold": 4.0},
                   argv=["/usr/bin/aerotri", "block", "a dir", "--json", "-"])
    assert p["tool"] == "aerotri" and p["version"] == __version__
    assert p["command"] == "aerotri block 'a dir' --json -"
    assert p["options"] == {"method": "bundle", "reject_threshold": 4.0}
    assert p["input"]["sha256"] == input_checksum(DEMO)["sha256"]
    assert p["ro_engine"] in ("c", "numpy")
    assert provenance(None)["input"] is None
