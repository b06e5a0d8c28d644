"""The text of one value in the block files aerotri writes: floats in their shortest exact
form, CSV fields quoted only where they must be."""

from __future__ import annotations

import math


def float_text(v) -> str:
    """Shortest exact text of a float (``repr``); empty for NaN."""
    v = float(v)
    if math.isnan(v):
        return ""
    return repr(v)


def csv_field(s) -> str:
    """``s`` as one CSV field: quoted (inner quotes doubled) when it holds a comma, a quote,
    a line break or surrounding blanks."""
    s = str(s)
    if any(c in s for c in ',"\n\r') or s != s.strip():
        return '"' + s.replace('"', '""') + '"'
    return s
