"""``aerotri block BLOCK``: gtsam block adjustment to ground control, with accuracy report."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import click

from aerotri.cli.options import (
    adjust_from,
    adjust_options,
    block_arg,
    check_outputs,
    csv_opt,
    exit_on_failed,
    json_opt,
    load_block,
    network_ro_options,
    output_path_callback,
    quiet,
    ro_from,
    stdout_outputs,
)
from aerotri.cli.output import say
from aerotri.pipeline.block import run_block
from aerotri.pipeline.report import report_covariance, write_report_dir
from aerotri.report.build import POINT_COLUMNS, rows_csv_text, write_json, write_output
from aerotri.report.provenance import provenance
from aerotri.report.tables import format_summary


@click.command("block")
@block_arg
@adjust_options("method")
@network_ro_options
@adjust_options("crs", "robust", "reject_threshold", "covariance", "model_covariance",
                "centre_sigma_m", "gnss", "calibrate", "datum", "engine")
@json_opt
@csv_opt
@click.option("--report", "report_dir", type=click.Path(file_okay=False), default=None,
              callback=output_path_callback,
              help="Write a report to DIR: report.html, exterior.csv, points.csv, "
                   "observations.csv, report.json, text tables and PNG figures.")
def block(block, json_path, csv_path, report_dir, **params):
    """Adjust BLOCK with gtsam to its ground control: initial values from relative
    orientation and model chaining, then a bundle (default) or independent-model
    adjustment; report the check-point errors m_x, m_y, m_z beside the predicted sigmas
    (centimetres on screen, metres in JSON and CSV; fields in docs/outputs.md)."""
    check_outputs({"BLOCK": block},
                  {"--json": json_path, "--csv": csv_path, "--report": report_dir},
                  replaced=["--report"])
    to_stdout = stdout_outputs(json_path=json_path, csv_path=csv_path)
    b = load_block(block)
    ro = ro_from(b, params)
    if params.get("covariance") is None:
        params["covariance"], why = report_covariance(b, report_dir is not None)
        if why and not quiet():
            click.echo(f"aerotri: note: {why}", err=True)
    options = adjust_from(params)
    t0 = time.perf_counter()

    def progress(msg):
        if not quiet():
            click.echo(f"[{time.perf_counter() - t0:7.1f} s] {msg}", err=True)

    run = run_block(b, options, ro=ro, progress=progress)
    options = run.options  # --calibrate auto resolved for this block
    rep = run.report(b, provenance=provenance(block, {**options.as_dict(),
                                                       "ro": asdict(ro)}))
    if json_path is not None:
        write_json(rep, json_path)
    if csv_path is not None:
        write_output(csv_path, rows_csv_text(rep["points"], POINT_COLUMNS))
    cal = options.calibrate
    title = (f"{run.block_name}: block adjustment by {options.method}, RO {ro.method} "
             f"({ro.system}, weights {ro.weights}, reject {ro.reject}), robust "
             f"{options.robust_kernel}"
             + (f", self-calibration {cal.spec}" if cal is not None else ""))
    click.echo(format_summary(run, rep, title), nl=False, err=to_stdout)
    if report_dir is not None:
        d = write_report_dir(run, b, rep, report_dir, title, options.reject_threshold,
                             on_note=lambda n: quiet() or click.echo(
                                 f"aerotri: note: {n.message}", err=True))
        say(f"report written to {d} (open {Path(d) / 'report.html'})", prefix="")
    exit_on_failed(run.verdict, f"the adjustment of {run.block_name}",
                   (json_path, csv_path, report_dir))
