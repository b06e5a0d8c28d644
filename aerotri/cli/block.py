"""``aerotri block BLOCK``: gtsam block adjustment to ground control, with accuracy report."""

from __future__ import annotations

import time
from pathlib import Path

import click

from aerotri.cli.options import (
    block_arg,
    calibrate_options,
    crs_opt,
    csv_opt,
    json_opt,
    load_block,
    network_ro_options,
    output_path_callback,
    selfcal_options,
    stdout_outputs,
)
from aerotri.pipeline import ro_options_for
from aerotri.pipeline.block import DEFAULT_ROBUST, run_block
from aerotri.pipeline.report import write_report_dir
from aerotri.report.build import (
    POINT_COLUMNS,
    rows_csv_text,
    write_json,
    write_output,
)
from aerotri.report.provenance import provenance
from aerotri.report.tables import format_summary

ALL_POINTS_MAX = 3000
"""Up to this many points ``--report`` computes the sigmas of every point by default: the
marginals of all points take ~12 ms a point on a large block (45,000 points: 9 minutes)."""


def report_covariance(block, report: bool, quiet: bool = False) -> str:
    """The default of ``--covariance``: ``all`` for a report of a block of up to
    :data:`ALL_POINTS_MAX` points, else ``check`` (said on stderr when a report is written)."""
    if not report:
        return "check"
    n = len(block.image.point_ids)
    if n <= ALL_POINTS_MAX:
        return "all"
    if not quiet:
        click.echo(f"aerotri: note: {n} points: sigmas of the check points only (the marginals "
                   f"of all points take minutes beyond {ALL_POINTS_MAX}; --covariance all "
                   "computes them)", err=True)
    return "check"


@click.command("block")
@block_arg
@click.option("--method", "method", type=click.Choice(["bundle", "independent-models"]),
              default="bundle", show_default=True,
              help="Block adjustment: bundle (collinearity) or independent models "
                   "(a 7-parameter similarity per model).")
@network_ro_options
@crs_opt
@click.option("--robust", type=click.Choice(["none", "huber", "cauchy"]), default=None,
              help="Robust kernel of the first adjustment round, before data snooping "
                   "(default: huber for the bundle, none for independent models; measured "
                   "in docs/reliability.md).")
@click.option("--reject-threshold", type=float, default=4.0, show_default=True,
              help="Reject observations whose normalised residual exceeds this, one per "
                   "point and photo per round (0 = no rejection).")
@click.option("--covariance", type=click.Choice(["check", "all", "none"]), default=None,
              help="Points whose sigmas are computed [default: all with --report up to "
                   f"{ALL_POINTS_MAX} points, else check].")
@click.option("--model-covariance", type=click.Choice(["intersection", "propagated"]),
              default="intersection", show_default=True,
              help="Independent models: per-point intersection covariances, or each model's "
                   "joint covariance propagated through its relative orientation.")
@click.option("--centre-sigma", "centre_sigma_m", type=float, default=None,
              help="Use exterior.csv projection centres as priors with this sigma (m).")
@click.option("--gnss", "gnss", type=click.Choice(["auto", "none", "shift", "shift-drift"]),
              default="auto", show_default=True,
              help="Per-strip corrections of the gnss.csv antenna positions (bundle): none, "
                   "a shift, or shift and linear drift; auto = shift when the control knows "
                   "a point in plan and one in height (shift-drift when an F test finds the "
                   "drifts significant and the control holds them), none without control "
                   "(docs/gnss.md).")
@calibrate_options
@json_opt
@csv_opt
@click.option("--report", "report_dir", type=click.Path(file_okay=False), default=None,
              callback=output_path_callback,
              help="Write a report to DIR: report.html, exterior.csv, points.csv, "
                   "observations.csv, report.json, text tables and PNG figures.")
def block(block, method, ro_method, ro_system, ro_weights, ro_reject, ro_tolerance_mm, ro_init,
          crs, robust, reject_threshold, covariance, model_covariance, centre_sigma_m, gnss,
          calibrate_spec, ap_prior_mm, ap_select, ap_per, json_path, csv_path, report_dir):
    """Adjust BLOCK with gtsam to its ground control: initial values from relative
    orientation and model chaining, then a bundle (default) or independent-model
    adjustment; report the check-point errors m_x, m_y, m_z beside the predicted sigmas
    (centimetres on screen, metres in JSON and CSV; fields in docs/outputs.md)."""

    to_stdout = stdout_outputs(json_path=json_path, csv_path=csv_path)
    quiet = click.get_current_context().find_root().params.get("quiet", 0) > 0
    b = load_block(block)
    if covariance is None:
        covariance = report_covariance(b, report_dir is not None, quiet)
    opts = ro_options_for(b, ro_method=ro_method, ro_system=ro_system, ro_weights=ro_weights,
                          ro_reject=ro_reject, ro_tolerance_mm=ro_tolerance_mm, ro_init=ro_init)
    t0 = time.perf_counter()

    def progress(msg):
        if not quiet:
            click.echo(f"[{time.perf_counter() - t0:7.1f} s] {msg}", err=True)

    threshold = reject_threshold if reject_threshold > 0 else None
    robust = robust or DEFAULT_ROBUST[method]
    calibrate = selfcal_options(calibrate_spec, ap_prior_mm, ap_select, ap_per)
    if calibrate is not None and method != "bundle":
        raise click.BadParameter("self-calibration needs --method bundle",
                                 param_hint="--calibrate")
    run = run_block(b, method, opts, robust=robust, progress=progress,
                    reject_threshold=threshold, covariance=covariance,
                    centre_sigma_m=centre_sigma_m, model_covariance=model_covariance, crs=crs,
                    gnss=gnss, calibrate=calibrate)
    options = {"method": method, "ro_method": ro_method, "ro_system": ro_system,
               "ro_weights": ro_weights, "ro_reject": ro_reject,
               "ro_tolerance_mm": ro_tolerance_mm, "ro_init": ro_init, "crs": crs,
               "robust": robust, "reject_threshold": threshold, "covariance": covariance,
               "model_covariance": model_covariance, "centre_sigma_m": centre_sigma_m,
               "gnss": gnss,
               **({"calibrate": calibrate_spec, "ap_prior_mm": ap_prior_mm,
                   "ap_select": ap_select, "ap_per": ap_per} if calibrate is not None
                  else {})}
    rep = run.report(b, provenance=provenance(block, options))
    if json_path is not None:
        write_json(rep, json_path)
    if csv_path is not None:
        write_output(csv_path, rows_csv_text(rep["points"], POINT_COLUMNS))
    title = (f"{run.block_name}: block adjustment by {method}, RO {ro_method} ({ro_system}, "
             f"weights {ro_weights}, reject {ro_reject}), robust {robust}"
             + (f", self-calibration {calibrate_spec}" if calibrate is not None else ""))
    click.echo(format_summary(run, rep, title), nl=False, err=to_stdout)
    if report_dir is not None:
        d = write_report_dir(run, b, rep, report_dir, title, threshold)
        click.echo(f"report written to {d} (open {Path(d) / 'report.html'})", err=True)
