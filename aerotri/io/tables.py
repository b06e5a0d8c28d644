"""Aligned plain-text tables for the terminal."""

from __future__ import annotations


def _row(cells, widths, aligns):
    return "  ".join(c.ljust(w) if a == "<" else c.rjust(w)
                     for c, w, a in zip(cells, widths, aligns)).rstrip()


def table(header, rows, aligns=None) -> str:
    """An aligned table: first column left-aligned, the others right-aligned by default.

    Parameters
    ----------
    header : sequence of str
    rows : sequence of sequences (cells are turned into str)
    aligns : sequence of "<" or ">", optional
    """
    aligns = aligns or ["<"] + [">"] * (len(header) - 1)
    rows = [[str(c) for c in r] for r in rows]
    widths = [max(len(str(r[i])) for r in [list(header)] + rows) for i in range(len(header))]
    out = [_row([str(h) for h in header], widths, aligns),
           _row(["-" * w for w in widths], widths, aligns)]
    out += [_row(r, widths, aligns) for r in rows]
    return "\n".join(out)
