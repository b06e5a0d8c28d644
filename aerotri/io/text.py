"""The text of the CSV files aerotri reads and writes, in one place.

Writing: floats in their shortest exact form (:func:`float_text`), CSV fields quoted only
where they must be (:func:`csv_field`).  Reading: a CSV file as columns of stripped strings
with the line of every row (:func:`read_csv`), columns of numbers and ids
(:func:`float_column`, :func:`id_column`, :func:`duplicate_ids`) and every problem named by
file, line and field in a :class:`Problems`, raised all together.  The block directory
(:mod:`aerotri.io.reader`), gnss.csv and imu.csv (:mod:`aerotri.io.gnss`), DEM grids,
planned blocks and the exchange formats (:mod:`aerotri.exchange`) read through these.
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import numpy as np

from aerotri.errors import BlockFormatError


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


_FORMULA_CELL = re.compile(r'(?m)(^|,)("?)(?=[=+@\t\r]|-(?![0-9.]*(?:[,"\r\n]|$)))')


def spreadsheet_safe(text: str) -> str:
    """CSV text with every cell that a spreadsheet would run as a formula (CSV injection:
    a first character ``=``, ``+``, ``@``, tab, carriage return, or ``-`` not before a
    plain number) prefixed by an apostrophe, which spreadsheets show as text.  One scan in C;
    the text comes back unchanged when no cell needs it (aerotri's readers refuse such ids,
    :func:`id_problem`: only a block built in Python can hold them)."""
    return _FORMULA_CELL.sub(r"\1\2'", text)


class Problems:
    """Collects format problems; raises them all together."""

    def __init__(self):
        self.items: list[BlockFormatError] = []

    def add(self, message, file=None, line=None, field=None):
        self.items.append(BlockFormatError(message, file=file, line=line, field=field))

    def raise_if_any(self):
        if self.items:
            first = self.items[0]
            err = BlockFormatError(first.detail, first.file, first.line, first.field)
            err.problems = list(self.items)
            if len(self.items) > 1:
                err.args = (str(first) + f" (and {len(self.items) - 1} more problem"
                            + ("s" if len(self.items) > 2 else "") + ")",)
            raise err


def _read_plain_csv(text: str, required, optional=()):
    """:func:`read_csv`'s result for a plain file, or None to take the csv module's path.

    Plain: no quotes, no spaces or tabs, ``\n`` or ``\r\n`` line ends, every row as wide
    as the header, the required columns present.  Then a row is a line split at the
    commas, and the columns come out of one ``zip`` (about 10 times faster than the csv
    module cell by cell at a million rows).
    """
    if any(c in text for c in '" \t\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029'):
        return None
    if "\r" in text:
        if text.count("\r") != text.count("\r\n"):
            return None
        text = text.replace("\r\n", "\n")
    raw = text.split("\n")
    if raw and raw[-1] == "":
        raw.pop()
    if not raw:
        return None
    header = raw[0].split(",")
    if any(c not in header for c in required):
        return None
    names = list(required) + [c for c in optional if c in header]
    pos = [header.index(c) for c in names]
    lines, rows = [], []
    for ln, r in enumerate(raw[1:], 2):
        if r.replace(",", ""):
            lines.append(ln)
            rows.append(r)
    width = len(header)
    split = [r.split(",") for r in rows]
    if any(len(r) != width for r in split):
        return None
    cols_all = list(zip(*split)) if split else [()] * width
    cols = {c: list(cols_all[k]) for c, k in zip(names, pos)}
    return cols, np.array(lines, dtype=np.int64)


def read_csv(path: Path, required, problems: Problems, optional=()):
    """Rows of a CSV file as columns of stripped strings.

    Returns
    -------
    cols : dict of str to list of str, or None if the file could not be parsed
    lines : ndarray of int, the 1-based line of every row
    """
    file = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        problems.add(f"missing file {path.name}", file)
        return None, None
    except OSError as e:
        problems.add(f"cannot read: {e}", file)
        return None, None
    raw = raw[3:] if raw.startswith(b"\xef\xbb\xbf") else raw
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        problems.add(f"not UTF-8 text: byte 0x{raw[e.start]:02x} cannot be decoded (likely "
                     "cause: a file saved in a legacy code page such as Latin-1 or "
                     "Windows-1252; save it as UTF-8)", file, raw[: e.start].count(b"\n") + 1)
        return None, None
    fast = _read_plain_csv(text, required, optional)
    if fast is not None:
        return fast
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        problems.add(f"empty file; expected the header {','.join(required)}", file, 1)
        return None, None
    except (csv.Error, UnicodeDecodeError) as e:
        problems.add(f"not a CSV file: {e}", file, 1)
        return None, None
    header = [h.strip() for h in header]
    missing = [c for c in required if c not in header]
    if missing:
        for c in missing:
            problems.add(f"missing column '{c}' (header must have {','.join(required)})",
                         file, 1, c)
        return None, None
    names = list(required) + [c for c in optional if c in header]
    pos = {c: header.index(c) for c in names}
    width = max(pos.values()) + 1
    cols = {c: [] for c in names}
    lines = []
    prev = reader.line_num
    try:
        for row in reader:
            # the first line of the row (a quoted field may hold line breaks)
            ln, prev = prev + 1, reader.line_num
            if not row or all(not v.strip() for v in row):
                continue
            if len(row) < width:
                row = row + [""] * (width - len(row))
            elif len(row) > len(header) and any(v.strip() for v in row[len(header):]):
                problems.add(f"{len(row)} fields, the header has {len(header)} (likely "
                             "cause: a decimal comma, or a separator inside an unquoted "
                             "name)", file, ln)
                continue
            for c in names:
                cols[c].append(row[pos[c]].strip())
            lines.append(ln)
    except (csv.Error, UnicodeDecodeError) as e:
        problems.add(f"cannot parse CSV: {e}", file, reader.line_num)
        return None, None
    return cols, np.array(lines, dtype=np.int64)


def float_column(values, lines, problems, file, field, *, allow_empty=False, limit=20):
    """Convert a column of strings to floats, vectorised; report bad cells by line.

    Returns
    -------
    out : ndarray, shape (n,)
        NaN where the cell is empty or bad.
    empty : ndarray of bool, shape (n,)
    """
    arr = np.array(values, dtype=object)
    empty = arr == ""
    nonnum = np.zeros(len(arr), bool)
    try:
        out = np.where(empty, "nan", arr).astype(float)
    except ValueError:  # slow path only when something is wrong
        out = np.full(len(arr), np.nan)
        for i, v in enumerate(values):
            if v:
                try:
                    out[i] = float(v)
                except ValueError:
                    nonnum[i] = True
    for i in np.flatnonzero(nonnum)[:limit]:
        problems.add(f"expected a number, got {values[i]!r}", file, int(lines[i]), field)
    for i in np.flatnonzero(~np.isfinite(out) & ~empty & ~nonnum)[:limit]:
        problems.add(f"expected a finite number, got {values[i]!r}", file, int(lines[i]), field)
    if not allow_empty:
        for i in np.flatnonzero(empty)[:limit]:
            problems.add("missing value", file, int(lines[i]), field)
    out[nonnum] = np.nan
    return out, empty


_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")
_NEGATIVE_NUMBER = re.compile(r"-[0-9]+(?:\.[0-9]+)?")
_LEAD = re.compile(r"\x00[=+@-]")
FORMULA_LEADS = "=+@-"
"""First characters a spreadsheet reads as the start of a formula (CSV injection): an id
may not begin with one, except ``-`` before a plain decimal number (``-12``, ``-3.5``)."""


def id_problem(name: str) -> str | None:
    """Why ``name`` cannot be an id of a photo, point, camera, strip or fiducial (None: it
    can).

    Ids go into every CSV, TOML and JSON file aerotri writes and into the report's tables:
    control characters (C0, DEL, C1, the Unicode line and paragraph separators) would break
    a row or a TOML string, and a first character of :data:`FORMULA_LEADS` makes a
    spreadsheet run the id as a formula.
    """
    m = _CONTROL.search(name)
    if m:
        return (f"holds the control character U+{ord(m.group()):04X} (a line break, tab or "
                "other unprintable character; a corrupt or binary file?); rename it")
    if name[:1] in FORMULA_LEADS and not _NEGATIVE_NUMBER.fullmatch(name):
        return (f"begins with {name[0]!r}, which a spreadsheet opening aerotri's CSV files "
                "would run as a formula; rename it")
    return None


def bad_ids(values) -> np.ndarray:
    """Positions of the ids of ``values`` that :func:`id_problem` refuses; two joins and two
    regular-expression scans in C when every id is fine (a million ids in ~50 ms)."""
    values = list(values)
    if not values or not (_CONTROL.search("".join(values))
                          or _LEAD.search("\x00" + "\x00".join(values))):
        return np.zeros(0, np.int64)
    return np.array([i for i, v in enumerate(values) if id_problem(v)], np.int64)


def id_column(values, lines, problems, file, field, limit=20):
    """A column of ids; a problem for every empty id and every id :func:`id_problem`
    refuses (by line)."""
    arr = np.array(values, dtype=object)
    for i in np.flatnonzero(arr == "")[:limit]:
        problems.add("missing id", file, int(lines[i]), field)
    for i in bad_ids(values)[:limit]:
        problems.add(f"id {values[i]!r} {id_problem(values[i])}", file, int(lines[i]), field)
    return arr


def duplicate_ids(ids, lines, problems, file, field):
    """A problem for every id listed a second time, naming the line of the first."""
    seen = {}
    for i, p in enumerate(ids):
        if p in seen:
            problems.add(f"{field} {p} listed twice (first on line {seen[p]})", file,
                         int(lines[i]), field)
        else:
            seen[p] = int(lines[i])


def csv_header(path: Path) -> list[str]:
    """Column names of a CSV file's first line (empty when unreadable)."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return [h.strip() for h in next(csv.reader([fh.readline()]), [])]
    except (OSError, UnicodeDecodeError, csv.Error):
        return []
