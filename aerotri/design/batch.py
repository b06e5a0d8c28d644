"""Batches of real blocks: every block through the default block adjustment (what
``aerotri block`` does with its defaults), one report each and a summary.

A task is one block directory, read by the worker that adjusts it (so with a remote Dask
cluster the paths must be visible to the workers).  A block that fails (a format error, a
degenerate geometry, a numerical failure) gives a result with its error; the others carry
on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aerotri.adjust.options import AdjustOptions
from aerotri.design.runner import run_tasks
from aerotri.errors import AerotriError
from aerotri.io.reader import read_block
from aerotri.pipeline.block import run_block
from aerotri.report.provenance import provenance

_ERRORS = (AerotriError, RuntimeError, ValueError, np.linalg.LinAlgError, OSError)


@dataclass(frozen=True)
class BatchItem:
    """One block of a batch: its report (``aerotri block --json``) or its error."""

    name: str
    path: str
    report: dict | None
    error: str = ""
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.error


def adjust_one(task: tuple[str, str, AdjustOptions]) -> BatchItem:
    """Read and adjust one block (Dask task): ``(name, path, options)``."""
    name, path, options = task
    t0 = time.perf_counter()
    try:
        block = read_block(path)
        run = run_block(block, options).accepted()
        rep = run.report(block, provenance=provenance(path, options.as_dict()))
        return BatchItem(name, path, rep, seconds=time.perf_counter() - t0)
    except _ERRORS as e:
        return BatchItem(name, path, None, f"{type(e).__name__}: {e}",
                         time.perf_counter() - t0)


def unique_names(paths: Sequence[str]) -> list[str]:
    """Report names: the directory names, made unique with ``-2``, ``-3``..."""
    out, seen = [], {}
    for p in paths:
        base = Path(p).resolve().name or "block"
        k = seen.get(base, 0) + 1
        seen[base] = k
        out.append(base if k == 1 else f"{base}-{k}")
    return out


def run_batch(paths: Sequence[str], options: AdjustOptions | None = None, *,
              workers: int | None = 0,
              scheduler: str | None = None,
              on_item: Callable[[BatchItem], None] | None = None) -> list[BatchItem]:
    """Adjust every block; results in the order of ``paths``.

    Parameters
    ----------
    paths : sequence of str
        Block directories.
    options : AdjustOptions, optional
        The adjustment of every block (default ``AdjustOptions()``: what ``aerotri block``
        does with its defaults; covariances of the check points).
    workers, scheduler
        See :func:`aerotri.design.runner.run_tasks` (default: serial).
    on_item : callable, optional
        Called with each :class:`BatchItem` as it is done (e.g. to write its report).
    """
    options = AdjustOptions.of(options)
    names = unique_names(paths)
    items: dict[int, BatchItem] = {}

    def done(i, item):
        items[i] = item
        if on_item is not None:
            on_item(item)

    run_tasks(adjust_one, [(i, (n, str(p), options)) for i, (n, p) in
                           enumerate(zip(names, paths))],
              workers=workers, scheduler=scheduler, on_result=done, key_prefix="aerotri-batch")
    return [items[i] for i in range(len(paths))]


def summary_rows(items: Sequence[BatchItem]) -> list[dict]:
    """One row per block: photos, image observations (each an x, y pair), check points,
    their RMS errors ``m_x_m`` ..., sigma0, rejected observations, the predicted a-priori
    sigmas ``sigma_X_m`` ... (RMS over the check points; metres) and the seconds."""
    rows = []
    for it in items:
        row = {"block": it.name, "path": it.path, "ok": it.ok, "error": it.error or None}
        if it.report is not None:
            r = it.report
            cp, adj, pr = r["check_points"], r["adjustment"], r["predicted"]
            # a-priori predicted sigmas (RMS over the check points), as aerotri block prints
            row.update(photos=len(r["photos"]), observations=adj["observations"],
                       n_check=cp["n"], m_x_m=cp["m_x_m"], m_y_m=cp["m_y_m"],
                       m_z_m=cp["m_z_m"], sigma0=adj["sigma0"],
                       rejected=len(adj["rejected"]),
                       sigma_X_m=pr.get("check_sX_apriori_m"),
                       sigma_Y_m=pr.get("check_sY_apriori_m"),
                       sigma_Z_m=pr.get("check_sZ_apriori_m"), seconds_s=it.seconds)
        rows.append(row)
    return rows


def format_batch(items: Sequence[BatchItem]) -> str:
    """The summary table (cm), failures listed below it."""
    def cm(v):
        return f"{'-':>6}" if v is None or not math.isfinite(v) else f"{100 * v:6.1f}"

    head = (f"{'block':<16}{'photos':>7}{'obs':>7}{'check':>6} {'m_x':>6} {'m_y':>6} "
            f"{'m_z':>6} {'sigma0':>7} {'sX':>6} {'sY':>6} {'sZ':>6} {'rej':>4}")
    lines = ["check-point RMS errors and predicted a-priori sigmas (cm)", head,
             "-" * len(head)]
    for r in summary_rows(items):
        if not r["ok"]:
            lines.append(f"{r['block']:<16} failed")
            continue
        s0 = r["sigma0"]
        lines.append(f"{r['block']:<16}{r['photos']:>7}{r['observations']:>7}"
                     f"{r['n_check']:>6} {cm(r['m_x_m'])} {cm(r['m_y_m'])} "
                     f"{cm(r['m_z_m'])} {'-' if s0 is None else format(s0, '.3f'):>7} "
                     f"{cm(r['sigma_X_m'])} {cm(r['sigma_Y_m'])} {cm(r['sigma_Z_m'])} "
                     f"{r['rejected']:>4}")
    lines.append("-" * len(head))
    bad = [it for it in items if not it.ok]
    lines.append(f"{len(items) - len(bad)} of {len(items)} block(s) adjusted")
    for it in bad:
        lines.append(f"{it.name}: {it.error}")
    return "\n".join(lines) + "\n"


BATCH_SCHEMA = "aerotri.batch/1"
"""Schema of batch ``summary.json`` and ``aerotri batch --json``."""
SUMMARY_COLUMNS = ("block", "path", "ok", "photos", "observations", "n_check", "m_x_m",
                   "m_y_m", "m_z_m", "sigma0", "rejected", "sigma_X_m", "sigma_Y_m",
                   "sigma_Z_m", "seconds_s", "error")
"""The columns of batch ``summary.csv`` (metres; the screen shows cm)."""


def summary_body(items: Sequence[BatchItem], method: str) -> dict:
    """The content of ``summary.json`` (without schema and provenance)."""
    rows = summary_rows(items)
    return {"method": method, "units": {"m_x_m ...": "m", "screen": "cm"},
            "blocks": rows, "failed": [r["block"] for r in rows if not r["ok"]]}


def summary_csv(items: Sequence[BatchItem]) -> str:
    """``summary.csv``: :data:`SUMMARY_COLUMNS`, one row per block."""
    cols = SUMMARY_COLUMNS
    lines = [",".join(cols)]
    for r in summary_rows(items):
        vals = []
        for c in cols:
            v = r.get(c)
            v = "" if v is None else str(v)
            vals.append(f"\"{v}\"" if ("," in v or "\"" in v) else v)
        lines.append(",".join(vals))
    return "\n".join(lines) + "\n"
