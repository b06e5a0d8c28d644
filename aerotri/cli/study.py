"""``aerotri study``: rerun the method's relative-orientation experiments."""

from __future__ import annotations

import json
from pathlib import Path

import click

from aerotri.adjust.options import AdjustOptions
from aerotri.cli.options import (
    calibrate_options,
    check_outputs,
    json_opt,
    load_block,
    selfcal_options,
)
from aerotri.cli.output import Progress, document, emit_json, say, to_stdout
from aerotri.pipeline.table4 import PAPER_TABLE4, columns_for, paper_for, row_json, table4_row
from aerotri.relative import ROOptions
from aerotri.report.tables import format_table4
from aerotri.simulation import preset, simulate
from aerotri.study import experiments as E
from aerotri.study import gnss as G
from aerotri.study import report as R
from aerotri.study.pairs import make_pairs

TABLES = ("1", "2", "3", "iterations", "4")
STUDY_SCHEMA = "aerotri.study/1"
"""Schema of ``aerotri study --json``: ``config``, then per table run ``table1_rms_arcsec``
(RMS errors of the elements), ``table2_share_pct`` (shares of the pairs per error band),
``table3`` (``shares_pct``, ``max_change_arcsec``), ``iterations``, ``table4`` (rows with
``m_x_m`` ...), ``gnss`` (cells with ``m_x_m`` ...)."""


def _table3_json(t3: dict) -> dict:
    return {w: {n: {"shares_pct": c["shares"], "max_change_arcsec": c["max_change"]}
                for n, c in by_n.items()} for w, by_n in t3.items()}


def _iterations_json(it: dict) -> dict:
    ren = {"mean": "mean_iterations", "max": "max_iterations",
           "kappa_error_percent": "kappa_error_pct"}
    return {k: {ren.get(a, a): b for a, b in v.items()} if isinstance(v, dict) else v
            for k, v in it.items()}


@click.command("study")
@click.option("--table", "tables", type=click.Choice(TABLES + ("all", "gnss")), multiple=True,
              default=("all",), show_default=True,
              help="Which experiment (repeatable); gnss: the control-reduction study with "
                   f"GNSS (docs/gnss.md; not part of all, it runs "
                   f"{len(G.LAYOUTS) * len(G.VARIANTS)} bundles per area).")
@click.option("--areas", "gnss_areas", default="area1,area5", show_default=True,
              help="--table gnss: presets whose geometry the study simulates (comma-separated).")
@click.option("--pairs", "n_pairs", type=click.IntRange(1), default=120, show_default=True,
              help="Number of simulated stereo pairs (the paper used 120).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of the simulated pairs.")
@click.option("--sigma", "sigma_mm", type=click.FloatRange(min=0, min_open=True), default=0.010,
              show_default=True, help="Image-coordinate noise, mm.")
@click.option("--tilt", "tilt_deg", type=click.FloatRange(min=0), default=1.0, show_default=True,
              help="Standard deviation of the photo tilts, degrees.")
@click.option("--weights", type=click.Choice(["equal", "antipov", "propagated"]), default="equal",
              show_default=True, help="Parallax weights for Tables 1-2 (Table 3 compares them).")
@click.option("--blocks", "block_dirs", multiple=True,
              type=click.Path(exists=True, file_okay=False),
              help="Blocks for Table 4 (repeatable; default: sample_blocks/area1..area6 "
                   "under the current directory, else the same areas simulated from the "
                   "presets).")
@calibrate_options
@json_opt
def study(tables, n_pairs, seed, sigma_mm, tilt_deg, weights, block_dirs, gnss_areas,
          calibrate_spec, ap_prior_mm, ap_select, ap_per, json_path):
    """Rerun the paper's RO experiments on simulated pairs: Table 1 (RMS of the elements by
    method and point count), Table 2 (error distribution), Table 3 (with and without
    weights), iteration counts per initial-value strategy for large swings (20-25 deg), and
    Table 4 (check-point m_x, m_y, m_z of single strips and blocks, with and without weights)
    on the sample areas or the --blocks given (with --calibrate, a column of the
    self-calibrating bundle)."""
    check_outputs({"--blocks": list(block_dirs)}, {"--json": json_path})
    calibrate = selfcal_options(calibrate_spec, ap_prior_mm, ap_select, ap_per)
    want = set(TABLES) if "all" in tables else set(tables)
    if "gnss" in tables:
        areas = tuple(a.strip() for a in gnss_areas.split(",") if a.strip())
        bad = [a for a in areas if a not in PAPER_TABLE4]
        if bad:
            raise click.BadParameter(f"unknown area {', '.join(bad)}; valid: "
                                     f"{', '.join(PAPER_TABLE4)}", param_hint="--areas")
    blocks = []
    if "4" in want:
        if block_dirs:
            blocks = [load_block(d) for d in block_dirs]
        else:
            # the sample areas are the presets' simulations (tests/test_sample_blocks.py
            # checks they are the same bytes): simulate them where sample_blocks/ is absent
            shipped = [Path("sample_blocks") / f"area{k}" for k in range(1, 7)]
            if all(p.is_dir() for p in shipped):
                blocks = [load_block(p) for p in shipped]
            else:
                say("Table 4: sample_blocks/area1..area6 not here; simulating them "
                    "from the presets")
                blocks = [simulate(preset(f"area{k}")).block for k in range(1, 7)]
    base = ROOptions(sigma_mm=sigma_mm, weights=weights, reject="none")
    out = {"config": {"pairs": n_pairs, "seed": seed, "sigma_mm": sigma_mm,
                      "tilt_deg": tilt_deg, "weights": weights}}
    pairs = make_pairs(n_pairs, seed=seed, sigma_mm=sigma_mm, tilt_sigma_deg=tilt_deg)
    text = []
    steps = [t for t in TABLES if t in want]
    with Progress("study", len(steps)) as bar:
        for t in steps:
            bar.begin(f"table {t}" if t != "iterations" else "iteration counts")
            if t == "1":
                t1 = E.table1(pairs, base)
                out["table1_rms_arcsec"] = t1
                text.append(R.format_table1(t1))
            elif t == "2":
                t2 = E.table2(pairs, base)
                out["table2_share_pct"] = t2
                text.append(R.format_table2(t2))
            elif t == "3":
                t3 = E.table3(pairs, base)
                out["table3"] = _table3_json(t3)
                text.append(R.format_table3(t3))
            elif t == "4":
                rows = [table4_row(b, AdjustOptions(calibrate=calibrate)) for b in blocks]
                out["table4"] = [row_json(r) for r in rows]
                cols = columns_for(calibrate)
                text.append(format_table4(
                    rows, columns=cols, paper=paper_for(cols),
                    title="Table 4: check-point RMS errors (cm), single strips (polynomial2) "
                          "and blocks (bundle)" + (f"; self-calibrated: {calibrate_spec}"
                                                   if calibrate is not None else "")))
            else:
                big = make_pairs(n_pairs, seed=seed + 1, sigma_mm=sigma_mm,
                                 tilt_sigma_deg=min(tilt_deg, 1.0), kappa_range_deg=(20.0, 25.0))
                its = E.iterations(big, base)
                out["iterations"] = _iterations_json(its)
                text.append(R.format_iterations(its))
            bar.end()
    if "gnss" in tables:
        cells = G.gnss_study(areas, progress=lambda m: say(m, prefix="gnss study: "))
        out["gnss"] = G.cells_as_dicts(cells)
        text.append(G.format_gnss_study(cells))
    options = {**out["config"], "tables": list(tables), "gnss_areas": gnss_areas,
               "calibrate": calibrate_spec}
    emit_json(json_path, document(STUDY_SCHEMA, json.loads(json.dumps(out, default=float)),
                                  inputs=list(block_dirs), options=options))
    click.echo("\n".join(text), err=to_stdout(json_path))
