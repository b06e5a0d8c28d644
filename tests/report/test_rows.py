"""The column-wise JSON and CSV of flat rows give the text of the row-by-row encoders."""

import csv
import io
import json

import pytest

from aerotri.report.build import _csv_cell, rows_csv_text
from aerotri.report.rows import flat_rows_csv, flat_rows_json


def _rows():
    return [{"photo": "p,1", "point": 'q"2', "vx_um": 1.25, "r": None, "n": 3, "rejected": False,
             "w": 0.1 + 0.2},
            {"photo": "ü", "point": "x", "vx_um": -0.0, "r": 0.5, "n": 0, "rejected": True,
             "w": 1e-17},
            {"photo": "3", "point": "<b>", "vx_um": 123456789.123456789, "r": 1.0, "n": -7,
             "rejected": False, "w": None}]


def test_json_matches_json_dumps_per_row():
    rows = _rows()
    assert flat_rows_json(rows) == [json.dumps(r, allow_nan=False) for r in rows]


def test_json_nan_raises_and_other_rows_fall_back():
    with pytest.raises(ValueError):
        flat_rows_json([{"a": float("nan")}])
    assert flat_rows_json([{"a": 1}, {"b": 1}]) is None            # keys differ
    assert flat_rows_json([{"a": 1, "b": 2}, {"b": 2, "a": 1}]) is None  # order differs
    assert flat_rows_json([{"a": {"x": 1}}]) is None                # nested
    assert flat_rows_json([]) is None


def test_csv_matches_cell_by_cell():
    rows = _rows() + [{"photo": "z", "point": "y", "vx_um": float("inf"), "r": float("nan"),
                       "n": None, "rejected": None, "w": 2.0}]
    cols = ("photo", "point", "vx_um", "r", "n", "rejected", "w")
    digits = (4, 4, 2, 4, 4, 4, 4)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_cell(r.get(c), d) for c, d in zip(cols, digits)])
    assert flat_rows_csv(rows, cols, digits) is not None
    assert rows_csv_text(rows, cols, {"_um": 2}) == buf.getvalue()
    # a column mixing int and float goes cell by cell, same text
    mixed = [{"a": 1}, {"a": 2.5}]
    assert flat_rows_csv(mixed, ("a",), (4,)) is None
    assert rows_csv_text(mixed, ("a",)) == "a\n1\n2.5000\n"


def test_json_template_edge_cases():
    # keys with % and quotes (the row template), ids with commas, quotes, braces and
    # non-ASCII, negative zero, the extreme floats, ints beside None
    rows = [{"100%": -0.0, 'k"q': "a, b", "n": None, "v": 5e-324, "s": '}, {"100%": 1'},
            {"100%": 1.7976931348623157e308, 'k"q': 'x"y\\', "n": 10 ** 20, "v": 1e16,
             "s": "é\n"},
            {"100%": 1e-5, 'k"q': "", "n": -3, "v": 123456789.123456789, "s": "%s %d"}]
    assert flat_rows_json(rows) == [json.dumps(r, allow_nan=False) for r in rows]
    with pytest.raises(ValueError):
        flat_rows_json([{"a": 1.0}, {"a": float("inf")}])
