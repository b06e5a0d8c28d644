"""The paper's Table 4: check-point RMS errors of single strips and of the block, with and
without parallax weights (orchestration and layout; no file access).

"With weights" is the RO with propagated parallax weights (the method's Lysenko formula
done rigorously), "without" equal weights.  The weights act on the relative orientations,
so they reach the block through the models: with ``--block-method independent-models``
(the paper's kind of block adjustment) directly, with ``bundle`` only through the initial
values (the bundle's observations are the image coordinates themselves, so its result
hardly depends on them).

So the table shows only the columns that mean something for the block method
(:func:`columns_for`): with ``independent-models`` the block with and without weights; with
``bundle`` one block column (:data:`BUNDLE_COLUMN`, propagated weights for the initial
values), since with and without would agree by construction (to the convergence
tolerance); the single strips always both (their models are the relative orientations).

With a self-calibration (``calibrate``) a further column is the block with propagated weights
adjusted by the self-calibrating bundle (:mod:`aerotri.adjust.selfcal`); every block
column's sigma0 is kept in ``Table4Row.sigma0``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

from aerotri.accuracy import Accuracy, accuracy, concat
from aerotri.adjust.options import AdjustOptions
from aerotri.adjust.selfcal import SelfCalOptions
from aerotri.errors import AerotriError
from aerotri.pipeline.block import run_block
from aerotri.pipeline.ro import ro_options_for
from aerotri.pipeline.strip import run_strips

PAPER_TABLE4 = {
    # (m_x, m_y, m_z) cm: single with weights, single without, block with, block without;
    # check points; strips (the method description METHOD.md, "The experiments", Table 4)
    "area1": ((35, 31, 18), (36, 31, 18), (29, 22, 12), (29, 22, 12), 102, 8),
    "area2": ((50, 55, 19), (51, 54, 20), (48, 50, 14), (49, 51, 14), 100, 8),
    "area3": ((43, 40, 22), (44, 40, 23), (37, 28, 16), (38, 28, 16), 116, 8),
    "area4": ((67, 72, 25), (67, 72, 25), (67, 70, 19), (67, 70, 20), 110, 8),
    "area5": ((15, 15, 8), (16, 16, 9), (11, 12, 6), (12, 12, 6.5), 55, 6),
    "area6": ((33, 30, 9), (35, 31, 9), (24, 21, 6.5), (25, 22, 7), 50, 6),
}
COLUMNS = ("single, with weights", "single, without", "block, with weights", "block, without")
WEIGHTS = {"with": "propagated", "without": "equal"}
SELFCAL_COLUMN = "block, self-calibrated"
"""The column of the self-calibrating bundle (propagated weights)."""


BUNDLE_COLUMN = "block"
"""The one block column of a bundle block adjustment (propagated weights for the initial
values; the bundle's result does not depend on them)."""
UNITS = {"n": "", "n_x": "", "n_y": "", "n_z": ""}
"""Fields of :class:`aerotri.accuracy.Accuracy` without a unit; the others are metres."""


def columns_for(calibrate: SelfCalOptions | None, method: str = "bundle") -> tuple[str, ...]:
    """The table's columns for the block ``method``: the single strips with and without
    weights; the block with and without (independent models) or :data:`BUNDLE_COLUMN`
    alone (bundle); and :data:`SELFCAL_COLUMN` with a self-calibration."""
    blocks = (BUNDLE_COLUMN,) if method == "bundle" else COLUMNS[2:]
    return COLUMNS[:2] + blocks + ((SELFCAL_COLUMN,) if calibrate is not None else ())


def columns_note(method: str) -> str:
    """Which columns the table shows for the block ``method``, and why (its title)."""
    if method == "bundle":
        return ("single strips with (propagated) and without (equal) parallax weights; one "
                "bundle block column: its observations are the image coordinates, the weights "
                "reach it only through the initial values (the paper's value shown is its "
                "block with weights)")
    return ("with = propagated parallax weights, without = equal, for the single strips and "
            "the block (independent models: the weights act on its models)")


def paper_for(columns) -> dict:
    """The paper's Table 4 with its (m_x, m_y, m_z) triples in the order of ``columns``
    (for :func:`aerotri.report.tables.format_table4`): the bundle column beside the
    paper's block with weights, no value for a self-calibrated column."""
    where = {c: i for i, c in enumerate(COLUMNS)} | {BUNDLE_COLUMN: 2}
    out = {}
    for area, p in PAPER_TABLE4.items():
        cells = [p[where[c]] if c in where else () for c in columns][:4]
        cells += [()] * (4 - len(cells))
        out[area] = (*cells, p[4], p[5])
    return out


def row_json(row: Table4Row) -> dict:
    """A row as JSON (keys with units: the check-point statistics ``m_x_m`` ..., metres;
    ``seconds_s``), a failed cell as ``{"error": message}``."""
    def cell(a):
        if isinstance(a, str):
            return {"error": a}
        return {f"{k}{UNITS.get(k, '_m')}": v for k, v in asdict(a).items()}

    return {"block": row.block, "strips": row.strips, "n_check": row.n_check,
            "cells": {c: cell(a) for c, a in row.cells.items()},
            "seconds_s": dict(row.seconds), "notes": list(row.notes),
            "sigma0": dict(row.sigma0)}


@dataclass
class Table4Row:
    """One block of the table.  ``cells`` maps a column of :data:`COLUMNS` to the
    check-point :class:`aerotri.accuracy.Accuracy` (or an error string); ``seconds`` to the
    time it took."""

    block: str
    strips: int
    n_check: int
    cells: dict[str, Accuracy | str] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    sigma0: dict[str, float] = field(default_factory=dict)


def table4_row(block, options: AdjustOptions | None = None, *,
               strip_method: str = "polynomial2") -> Table4Row:
    """Run single strips and the block with and without parallax weights (and, with
    ``options.calibrate``, the self-calibrating bundle with propagated weights).

    ``options``: the block adjustment's (its method, rejection threshold, calibration);
    covariances are not computed.  Default ``AdjustOptions()``.
    """
    o = AdjustOptions.of(options, covariance="none")
    plain = replace(o, calibrate=None)
    n_check = len(block.ground.with_role("check")) if block.ground is not None else 0
    row = Table4Row(block.name, len(block.strips), n_check)
    for label, weights in WEIGHTS.items():
        which = "with weights" if label == "with" else "without"
        _strips_cell(row, f"single, {which}", block, strip_method, weights)
        if o.method != "bundle":
            _block_cell(row, f"block, {which}", block, plain, weights)
    if o.method == "bundle":
        _block_cell(row, BUNDLE_COLUMN, block, plain, "propagated")
    if o.calibrate is not None:
        _block_cell(row, SELFCAL_COLUMN, block, o, "propagated")
    return row


def _strips_cell(row: Table4Row, col: str, block, strip_method: str, weights: str) -> None:
    t0 = time.perf_counter()
    try:
        sr = run_strips(block, None, strip_method, weights=weights)
        row.cells[col] = accuracy(concat([r.check for r in sr.runs if r.ok]))
        for r in sr.failed:
            row.notes.append(f"{col}: strip {r.strip} failed: {r.error}")
    except AerotriError as e:
        row.cells[col] = str(e)
    row.seconds[col] = time.perf_counter() - t0


def _block_cell(row: Table4Row, col: str, block, options: AdjustOptions, weights: str) -> None:
    t0 = time.perf_counter()
    try:
        run = run_block(block, options, ro=ro_options_for(block, weights=weights)).accepted()
        row.cells[col] = run.accuracy
        row.sigma0[col] = run.result.sigma0
        for rj in run.result.rejected:
            where = (f"in model {rj.photo}" if options.method == "independent-models"
                     else f"on {rj.photo}")
            row.notes.append(f"{col}: rejected {rj.point} {where}")
        for cc in run.result.calibration:
            est = ", ".join(f"{n} {v:.3g} (t {t:.1f})"
                            for n, v, t in zip(cc.model.names, cc.value, cc.t))
            row.notes.append(f"{col}: {options.calibrate.spec} camera {cc.camera}: "
                             f"{est or 'none'}; dropped {len(cc.dropped)}")
    except AerotriError as e:
        row.cells[col] = str(e)
    row.seconds[col] = time.perf_counter() - t0
