"""Monte Carlo studies of a simulated design: many seeded realisations through the full
pipeline, their check-point errors and the spread of them.

A *design* is a :class:`aerotri.simulation.SimulationConfig` (a preset, or a design file with
a preset and the fields it changes).  Realisation ``i`` of a study with first seed ``S`` is
the design with ``seed = S + i`` (every random stream of the simulator is spawned from that
seed, so realisation ``i`` is the same block whoever computes it and whatever else runs).

Each realisation runs what ``aerotri report table4`` runs (:data:`COLUMNS`): the single
strips oriented by second-degree polynomials on their own control, and the block bundle
adjustment (initial values from relative orientation and chaining, rejection at
``|w| > 4``), each with parallax weights (``propagated``, the default of every command) and
without (``equal``); ``block_only`` runs the default block bundle alone.  The block bundle
with weights also gives the predicted a-priori check-point sigmas (gtsam marginals) and
sigma0.

A realisation's result is a JSON-ready dict with no timings: the same seed gives the same
bytes (:func:`result_text`).  Timings go to a separate file.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from aerotri.accuracy import Accuracy
from aerotri.design.runner import run_tasks
from aerotri.errors import AerotriError
from aerotri.io.study_store import StudyDir
from aerotri.pipeline import ro_options_for, run_strips
from aerotri.pipeline.block import run_block
from aerotri.pipeline.table4 import COLUMNS, PAPER_TABLE4, WEIGHTS
from aerotri.report.build import json_ready
from aerotri.simulation import PRESETS, SimulationConfig, config_as_dict, preset, simulate
from aerotri.simulation.config import SimulationError

AXES = ("m_x", "m_y", "m_z")
STUDY_SCHEMA = "aerotri.montecarlo-study/1"
"""Schema of a study directory's ``study.json`` (what the study is; a resume must match
it, the provenance of the run that started it aside)."""
BLOCK_COLUMN = "block, with weights"
"""The column of the default ``aerotri block`` run (bundle, propagated weights)."""
STRIP_METHOD = "polynomial2"
PERCENTILES = (5.0, 95.0)
_COMPUTE_ERRORS = (AerotriError, RuntimeError, ValueError, np.linalg.LinAlgError)
"""Failures of one column of one realisation (recorded, the study goes on)."""


@dataclass(frozen=True)
class Study:
    """A Monte Carlo study: a design and its seeds.

    Attributes
    ----------
    design : SimulationConfig
        The design; its ``seed`` is ignored (see ``seed``).
    runs : int
        Number of realisations.
    seed : int
        First seed: realisation ``i`` uses ``seed + i``.
    block_only : bool
        Run only the default block bundle (not the strips, nor the unweighted block).
    """

    design: SimulationConfig
    runs: int
    seed: int
    block_only: bool = False

    def __post_init__(self):
        if self.runs < 1:
            raise AerotriError(f"--runs must be >= 1, got {self.runs}")

    @property
    def columns(self) -> tuple[str, ...]:
        return (BLOCK_COLUMN,) if self.block_only else COLUMNS

    def task(self, index: int) -> Task:
        return Task(index, replace(self.design, seed=self.seed + index), self.block_only)

    def identity(self) -> dict:
        """What makes two studies the same (``runs`` is not part of it: a study may be
        extended by more runs)."""
        d = config_as_dict(self.design)
        d.pop("seed")
        return {"schema": STUDY_SCHEMA, "design": d, "first_seed": self.seed,
                "pipeline": "block" if self.block_only else "table4",
                "seeds": "realisation i uses first_seed + i"}


@dataclass(frozen=True)
class Task:
    """One realisation: its index and its configuration (seed included)."""

    index: int
    config: SimulationConfig
    block_only: bool = False


def read_design(path) -> SimulationConfig:
    """A design file: TOML with an optional ``preset`` and any
    :class:`~aerotri.simulation.SimulationConfig` field, at the top level or in a
    ``[simulation]`` table.

    Example::

        preset = "area5"
        control = "corners-chains"
        sigma_mm = 0.008

    Raises
    ------
    AerotriError
        Unreadable file, unknown field (the valid ones are listed) or bad value.
    """
    import tomllib

    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise AerotriError(f"{p}: cannot read the design file ({e})") from None
    table = dict(doc.get("simulation", doc))
    base = table.pop("preset", None)
    valid = {f.name for f in fields(SimulationConfig)}
    bad = sorted(set(table) - valid)
    if bad:
        raise AerotriError(f"{p}: unknown design field(s) {', '.join(bad)}; valid: preset, "
                           f"{', '.join(sorted(valid))}")
    for k in ("format_mm", "origin_m", "origin_lonlat_h"):
        if isinstance(table.get(k), list):
            table[k] = tuple(table[k])
    try:
        return preset(base, **table) if base else SimulationConfig(**table)
    except (SimulationError, TypeError) as e:
        raise AerotriError(f"{p}: {e}") from None


def _stats(acc: Accuracy) -> dict:
    """The check-point statistics of one cell (metres)."""
    return {k: getattr(acc, k) for k in ("n", "m_x", "m_y", "m_z", "mean_x", "mean_y", "mean_z")}


def _block_cell(block, weights: str, covariance: str):
    run = run_block(block, covariance=covariance,
                    ro=ro_options_for(block, weights=weights)).accepted()
    cell = {**_stats(run.accuracy), "rejected": len(run.result.rejected),
            "sigma0": float(run.result.sigma0)}
    return cell, run


def _check_rows(run) -> list:
    """Per check point of a run: id, adjusted minus known dX, dY, dZ and the a-priori
    predicted sigma_X, sigma_Y, sigma_Z (metres; None where not computed)."""
    res = run.result
    sig = dict(zip(res.predicted_ids, np.asarray(res.predicted_sigma_m, float).reshape(-1, 3)))
    out = []
    for p, d in zip(run.check.ids, run.check.dXYZ_m):
        s = sig.get(p)
        out.append([p, *map(float, d), *([None] * 3 if s is None else map(float, s))])
    return out


def run_realisation(task: Task) -> dict:
    """Simulate one realisation and run it through the pipeline (Dask task).

    Returns
    -------
    dict
        ``index``, ``seed``, ``cells`` (per column of :data:`COLUMNS`: n, m_x, m_y, m_z
        and means of the check points, metres, or ``{"error": message}``), ``predicted``
        (RMS over the check points of the a-priori sigmas of the default block bundle,
        metres, and their number) and ``check_points`` (per check point of that run: id,
        adjusted minus known dX, dY, dZ and a-priori sigma_X, sigma_Y, sigma_Z, metres).
        No timings: the same task gives the same dict.
    """
    out = {"index": task.index, "seed": task.config.seed, "cells": {}, "predicted": None,
           "check_points": []}
    try:
        block = simulate(task.config).block
    except _COMPUTE_ERRORS as e:
        out["error"] = f"simulation failed: {e}"
        return out
    for label, weights in WEIGHTS.items():
        tag = "with weights" if label == "with" else "without"
        if not task.block_only:
            try:
                sr = run_strips(block, None, STRIP_METHOD, weights=weights)
                cell = _stats(sr.accuracy)
                cell["failed_strips"] = [r.strip for r in sr.failed]
                out["cells"][f"single, {tag}"] = cell
            except _COMPUTE_ERRORS as e:
                out["cells"][f"single, {tag}"] = {"error": str(e)}
        col = f"block, {tag}"
        if task.block_only and col != BLOCK_COLUMN:
            continue
        try:
            # the predicted sigmas do not depend on the weights (a-priori, same geometry):
            # computed once
            cell, run = _block_cell(block, weights, "check" if col == BLOCK_COLUMN else "none")
            out["cells"][col] = cell
            if col == BLOCK_COLUMN:
                pred = run.result.predicted()
                out["predicted"] = {k: pred.get(k) for k in ("sigma_X", "sigma_Y", "sigma_Z")}
                out["predicted"]["n"] = len(run.result.predicted_ids)
                out["check_points"] = _check_rows(run)
        except _COMPUTE_ERRORS as e:
            out["cells"][col] = {"error": str(e)}
    return json_ready(out)


def result_text(result: dict) -> str:
    """The bytes of a result file: JSON, floats by ``repr`` (exact), keys in insertion
    order, no NaN."""
    return json.dumps(json_ready(result), indent=1, allow_nan=False) + "\n"


# -- summary -----------------------------------------------------------------------------

def _band(values, unit: str = "_m") -> dict:
    """n, median, 5 % and 95 % percentiles and RMS of the finite ``values``; the keys but
    ``n`` end in ``unit`` (``_m``; ``""`` for sigma0, a number)."""
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    keys = [f"{k}{unit}" for k in ("median", "p5", "p95", "rms")]
    if not a.size:
        return {"n": 0, **dict.fromkeys(keys)}
    lo, hi = np.percentile(a, PERCENTILES)
    return {"n": int(a.size), **dict(zip(keys, (float(np.median(a)), float(lo), float(hi),
                                                float(np.sqrt(np.mean(a * a))))))}


def summarise(study: Study, results: list[dict]) -> dict:
    """The distribution of m_x, m_y, m_z per column over the realisations.

    Parameters
    ----------
    study : Study
    results : list of dict
        :func:`run_realisation` results, in index order.

    Returns
    -------
    dict
        ``columns``: per column, per axis the median, 5 % and 95 % percentiles (linear
        interpolation) and the RMS over the realisations (metres), and the failures;
        ``predicted``: median over the realisations of the RMS a-priori check sigma
        (sigma0 = 1) and of it times the realisation's sigma0 (a posteriori), metres;
        ``paper``: the paper's Table 4 values (cm) when the design is one of its areas
        unchanged (any seed).
    """
    cols = {}
    for col in study.columns:
        cells = [r["cells"].get(col) for r in results]
        ok = [c for c in cells if c is not None and "error" not in c]
        errors = sorted({c["error"] for c in cells if c is not None and "error" in c})
        cols[col] = {"n_ok": len(ok), "n_failed": len(results) - len(ok),
                     "errors": errors[:5],
                     **{ax: _band(c.get(ax) for c in ok) for ax in AXES}}
    pred, post = {}, {}
    s0 = [(r["cells"].get(BLOCK_COLUMN) or {}).get("sigma0") for r in results]
    for ax in "XYZ":
        a = [(r.get("predicted") or {}).get(f"sigma_{ax}") for r in results]
        pred[f"sigma_{ax}_m"] = _band(a)["median_m"]
        post[f"sigma_{ax}_m"] = _band(None if v is None or s is None else v * s
                                      for v, s in zip(a, s0))["median_m"]
    ident = {k: v for k, v in study.identity().items() if k != "schema"}
    out = {"study": ident, "runs": len(results),
           "seeds": [study.seed, study.seed + len(results) - 1],
           "failed": sum(1 for r in results if "error" in r),
           "columns": cols,
           "predicted": {"a_priori": pred, "a_posteriori": post, "sigma0": _band(s0, ""),
                         "note": "median over the realisations of the RMS over the check "
                                 "points of the marginal sigmas of the default block "
                                 "bundle; a_priori with sigma0 = 1, a_posteriori times "
                                 "each realisation's sigma0 (metres)"}}
    paper = PAPER_TABLE4.get(study.design.name)
    base = PRESETS.get(study.design.name)
    # the paper's numbers belong to the preset area as it is, not to a variant of it
    if paper is not None and base is not None and replace(study.design, seed=base.seed) == base:
        out["paper_cm"] = {"columns": {c: dict(zip(AXES, v))
                                       for c, v in zip(COLUMNS, paper[:4])},
                           "n_check": paper[4], "strips": paper[5]}
    return json_ready(out)


def summary_csv(summary: dict) -> str:
    """One row per column and axis: median, p5, p95, rms (metres), paper (cm)."""
    lines = ["column,axis,n,median_m,p5_m,p95_m,rms_m,paper_cm"]
    paper = (summary.get("paper_cm") or {}).get("columns", {})

    def f(v):
        return "" if v is None else repr(float(v))

    for col, c in summary["columns"].items():
        for ax in AXES:
            b = c[ax]
            p = paper.get(col, {}).get(ax)
            lines.append(f"\"{col}\",{ax},{b['n']},{f(b['median_m'])},{f(b['p5_m'])},"
                         f"{f(b['p95_m'])},{f(b['rms_m'])},{'' if p is None else p}")
    for kind in ("a_priori", "a_posteriori"):
        for ax in "XYZ":
            lines.append(f"\"predicted, {kind.replace('_', ' ')}\",sigma_{ax},"
                         f"{summary['runs']},{f(summary['predicted'][kind][f'sigma_{ax}_m'])},,,,")
    return "\n".join(lines) + "\n"


def format_summary(summary: dict) -> str:
    """The table of the terminal: per column, m_x, m_y, m_z as median [5 %, 95 %] in cm,
    the paper's values beside them, then the predicted sigmas."""
    def cm(v):
        return "   -" if v is None else f"{100 * v:5.1f}"

    st = summary["study"]
    name = st["design"]["name"]
    lines = [f"{name}: {summary['runs']} realisations (seeds {summary['seeds'][0]}.."
             f"{summary['seeds'][1]}), pipeline {st['pipeline']}; check-point RMS errors, cm: "
             "median [5 %, 95 %] over the realisations"]
    paper = (summary.get("paper_cm") or {}).get("columns", {})
    head = (f"{'column':<22}{'ok':>5} |" + "|".join(f"{ax:^21}" for ax in AXES)
            + ("| paper m_x m_y m_z" if paper else ""))
    lines += [head, "-" * len(head)]
    for col, c in summary["columns"].items():
        cells = "|".join(f"{cm(c[ax]['median_m'])} [{cm(c[ax]['p5_m'])},"
                         f"{cm(c[ax]['p95_m'])}] "
                         for ax in AXES)
        p = paper.get(col)
        ptxt = ("| " + " ".join(f"{p[ax]:g}".rjust(4) for ax in AXES)) if p else ""
        lines.append(f"{col:<22}{c['n_ok']:>5} |{cells}{ptxt}")
    lines.append("-" * len(head))
    pr = summary["predicted"]
    for kind, label in (("a_priori", "predicted (a priori)"),
                        ("a_posteriori", "predicted x sigma0")):
        vals = pr[kind]
        lines.append(f"{label:<22}{'':>5} |" + "|".join(
            f"{cm(vals[f'sigma_{ax}_m'])}{'':16}" for ax in "XYZ"))
    s0 = pr["sigma0"]
    if s0["median"] is not None:
        lines.append(f"sigma0 of the block bundle: median {s0['median']:.3f} "
                     f"[{s0['p5']:.3f}, {s0['p95']:.3f}]")
    for col, c in summary["columns"].items():
        if c["n_failed"]:
            lines.append(f"{col}: {c['n_failed']} failed: " + "; ".join(c["errors"]))
    return "\n".join(lines) + "\n"


# -- running a study ---------------------------------------------------------------------

@dataclass(frozen=True)
class StudyOutcome:
    """What :func:`run_study` did.

    Attributes
    ----------
    summary : dict
        :func:`summarise` of every realisation.
    directory : Path
    computed, skipped : int
        Realisations computed now, and found done in the directory (resumed).
    backend : str
        ``serial``, ``local`` or ``scheduler`` (:func:`aerotri.design.runner.backend_of`).
    wall_s : float
        Seconds of this run.
    """

    summary: dict
    directory: Path
    computed: int
    skipped: int
    backend: str
    wall_s: float


def timed_realisation(task: Task) -> tuple[str, float]:
    """:func:`run_realisation` as the bytes of its result file, and its seconds (kept
    apart from the result so that result files do not depend on the machine)."""
    t0 = time.perf_counter()
    text = result_text(run_realisation(task))
    return text, time.perf_counter() - t0


MONTECARLO_SCHEMA = "aerotri.montecarlo/1"
"""Schema of a study's ``summary.json`` and of ``aerotri montecarlo --json``."""


def summary_document(summary: dict, provenance: dict | None) -> dict:
    """``summary.json``: the schema, the provenance of the run that wrote it, then the
    :func:`summarise` content (every key with its unit)."""
    return {"schema": MONTECARLO_SCHEMA, "provenance": provenance, **summary}


def run_study(study: Study, directory, *, workers: int | None = None,
              scheduler: str | None = None,
              progress: Callable[[int, int], None] | None = None,
              provenance: dict | None = None) -> StudyOutcome:
    """Run the realisations missing from ``directory`` and summarise them all.

    Parameters
    ----------
    study : Study
    directory : str or Path
        The study directory (:class:`aerotri.io.study_store.StudyDir`); created if absent.
    workers, scheduler
        See :func:`aerotri.design.runner.run_tasks` (0 workers: serial).
    progress : callable, optional
        ``progress(done, total)`` after each realisation (``done`` counts those found
        done at the start).
    provenance : dict, optional
        The provenance of ``summary.json`` (:func:`summary_document`).

    Returns
    -------
    StudyOutcome
        ``summary.json``, ``summary.csv`` and ``timings.json`` are written in the directory.
    """
    t0 = time.perf_counter()
    store = StudyDir(directory, study.identity(), provenance).open()
    todo = [i for i in range(study.runs) if store.load(i) is None]
    skipped = study.runs - len(todo)
    seconds: dict[int, float] = {}
    if progress is not None:
        progress(skipped, study.runs)

    def on_result(i, res):
        text, s = res
        store.save(i, text)
        seconds[i] = s
        if progress is not None:
            progress(skipped + len(seconds), study.runs)

    backend = run_tasks(timed_realisation, [(i, study.task(i)) for i in todo],
                        workers=workers, scheduler=scheduler, on_result=on_result,
                        key_prefix=f"aerotri-mc-{study.design.name}-{study.seed}")
    results = [store.load(i) for i in range(study.runs)]
    missing = [i for i, r in enumerate(results) if r is None]
    if missing:
        raise AerotriError(f"{store.root}: results of realisation(s) "
                           f"{', '.join(map(str, missing[:10]))} missing after the run")
    summary = summarise(study, results)
    store.write("summary.json", result_text(summary_document(summary, provenance)))
    store.write("summary.csv", summary_csv(summary))
    wall = time.perf_counter() - t0
    store.write("timings.json", json.dumps(
        {"backend": backend, "workers": workers, "scheduler": scheduler,
         "computed": len(todo), "skipped": skipped, "wall_s": wall,
         "task_s": {str(i): seconds[i] for i in sorted(seconds)}}, indent=1) + "\n")
    return StudyOutcome(summary, store.root, len(todo), skipped, backend, wall)
