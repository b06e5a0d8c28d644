"""The block reader's fast path for plain CSV files against the csv module."""

import numpy as np
import pytest

from aerotri.io import reader
from aerotri.io import text as csv_text
from aerotri.io.writer import write_block
from aerotri.simulation import SimulationConfig, simulate


@pytest.fixture(scope="module")
def sim():
    cfg = SimulationConfig(seed=3, n_strips=3, photos_per_strip=6, tie_points=16,
                           control="block", n_check=8, sigma_mm=0.005)
    return simulate(cfg)


@pytest.mark.parametrize("crlf", [False, True])
def test_plain_csv_fast_path_equals_csv_module(sim, tmp_path, monkeypatch, crlf):
    d = write_block(sim.block, tmp_path / "b")
    csv_path = tmp_path / "b" / "image_points.csv"
    text = csv_path.read_text()
    # a blank line and a line of empty cells in the middle: skipped, line numbers kept
    lines = text.split("\n")
    lines.insert(5, "")
    lines.insert(9, ",,,")
    text = "\n".join(lines)
    csv_path.write_bytes((text.replace("\n", "\r\n") if crlf else text).encode())
    raw = csv_path.read_bytes().decode()
    assert csv_text._read_plain_csv(raw, ("photo", "point", "x", "y")) is not None
    fast = reader.read_block(d)
    monkeypatch.setattr(csv_text, "_read_plain_csv", lambda *a, **k: None)
    slow = reader.read_block(d)
    assert fast.equals(slow)
    np.testing.assert_array_equal(fast.image.line, slow.image.line)
    assert fast.warnings == slow.warnings


def test_plain_csv_fast_path_declines_quotes_and_ragged_rows():
    req = ("photo", "point", "x", "y")
    assert csv_text._read_plain_csv('photo,point,x,y\n"1",a,1,2\n', req) is None
    assert csv_text._read_plain_csv("photo,point,x,y\n1,a,1\n", req) is None
    assert csv_text._read_plain_csv("photo,point,x,y\n1, a,1,2\n", req) is None
    cols, lines = csv_text._read_plain_csv("photo,point,x,y\n1,a,1,2\n\n2,b,3,4\n", req)
    assert cols["point"] == ["a", "b"] and lines.tolist() == [2, 4]
