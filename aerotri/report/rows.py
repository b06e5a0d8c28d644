"""Column-wise text of long lists of flat rows (the observations and points of a block
report): the same JSON and CSV text as encoding row by row and cell by cell, in a few
C-level passes per column.

A 20,000-photo block report holds ~570,000 observation and ~180,000 point rows; encoding
them one ``json.dumps`` per row and one Python call per CSV cell took most of the report's
34 s (docs/performance.md).  Here the rows are checked and taken apart with ``map`` over
the rows (no Python frame per row), a column of numbers is encoded by one ``json.dumps``
of the column (its tokens never contain the ``", "`` it is split on), strings by the C
string encoder, and each JSON row is put together by one ``%`` of a row template.  Any
row or value the fast path does not cover returns None, and the caller encodes row by row.
"""

from __future__ import annotations

import json
import math
from json.encoder import encode_basestring_ascii
from operator import itemgetter

_NUMBER_TYPES = {float, int, bool, type(None)}


def _columns(rows):
    """The rows' keys and value columns when every row is a dict with the same keys in
    the same order and scalar values; else None."""
    if not rows or set(map(type, rows)) != {dict}:
        return None
    keys = tuple(rows[0])
    if not keys or not all(map(keys.__eq__, map(tuple, rows))):
        return None
    # one pass per column (zip(*rows) would make an iterator per row)
    return keys, [list(map(itemgetter(k), rows)) for k in keys]


def _json_column(col):
    """JSON tokens of one column (list of str), or None."""
    types = set(map(type, col))
    if types <= _NUMBER_TYPES:
        # float repr, int, true/false, null: none contains ", " (NaN raises ValueError,
        # as json.dumps of the row would)
        return json.dumps(col, allow_nan=False)[1:-1].split(", ")
    if types == {str}:
        return list(map(encode_basestring_ascii, col))
    if types <= _NUMBER_TYPES | {str}:
        return [encode_basestring_ascii(x) if type(x) is str else json.dumps(x, allow_nan=False)
                for x in col]
    return None


def flat_rows_json(rows) -> list[str] | None:
    """``[json.dumps(row, allow_nan=False) for row in rows]``, column by column.

    Parameters
    ----------
    rows : list of dict
        Same keys in the same order in every row; values str, float, int, bool or None.

    Returns
    -------
    list of str or None
        One JSON object per row; None when the rows do not fit the fast path.

    Raises
    ------
    ValueError
        A NaN or infinite float (as ``json.dumps(..., allow_nan=False)``).
    """
    cols = _columns(rows)
    if cols is None:
        return None
    keys, columns = cols
    tokens = []
    for col in columns:
        tok = _json_column(col)
        if tok is None:
            return None
        tokens.append(tok)
    # one row: '{"k1": %s, "k2": %s}' % (token1, token2)
    template = "{" + ", ".join(json.dumps(k).replace("%", "%%") + ": %s" for k in keys) + "}"
    return list(map(template.__mod__, zip(*tokens)))


def _csv_column(col, digits: int):
    """CSV cells of one column as :func:`aerotri.report.build._csv_cell` writes them."""
    types = set(map(type, col))
    spec = f".{digits}f"
    if types <= {float, type(None)}:
        return ["" if x is None or not math.isfinite(x) else format(x, spec) for x in col]
    if types == {str}:
        return list(col)
    if types <= {int, type(None)}:
        return ["" if x is None else str(x) for x in col]
    if types <= {bool, type(None)}:
        return ["" if x is None else ("1" if x else "0") for x in col]
    return None


def flat_rows_csv(rows, columns, col_digits) -> list[list[str]] | None:
    """Cells of ``rows`` by column (``None`` and non-finite floats empty, floats with
    ``col_digits`` decimals, bool 1/0), transposed to rows for ``csv.writer.writerows``;
    None when a column mixes types the fast path does not cover (or a row lacks a key).

    Parameters
    ----------
    rows : list of dict
    columns : sequence of str
    col_digits : sequence of int
        Decimals of each column's floats.
    """
    if not rows or not all(type(r) is dict for r in rows):
        return None
    out = []
    for c, d in zip(columns, col_digits):
        try:
            col = [r[c] for r in rows]
        except KeyError:
            col = [r.get(c) for r in rows]
        cells = _csv_column(col, d)
        if cells is None:
            return None
        out.append(cells)
    return list(zip(*out))
