"""``aerotri strip BLOCK``: every strip as a single network on its own control."""

from __future__ import annotations

import click

from aerotri.cli.options import (
    block_arg,
    crs_opt,
    csv_opt,
    json_opt,
    load_block,
    network_ro_options,
    stdout_outputs,
)
from aerotri.errors import AerotriError
from aerotri.pipeline import run_strips
from aerotri.report.build import STRIP_SCHEMA, write_json, write_points_csv
from aerotri.report.provenance import provenance
from aerotri.report.tables import format_table

ORIENT_METHODS = ("similarity", "polynomial2", "polynomial3", "bundle")


@click.command("strip")
@block_arg
@click.option("--strip", "strip_ids", multiple=True, metavar="ID",
              help="Strip to build (repeatable; default: every strip).")
@click.option("--method", "method", type=click.Choice(ORIENT_METHODS), default="similarity",
              show_default=True,
              help="Orientation to control: 7-parameter similarity, similarity plus 2nd or "
                   "3rd degree polynomial, or a gtsam bundle adjustment of the strip alone.")
@network_ro_options
@crs_opt
@json_opt
@csv_opt
def strip(block, strip_ids, method, ro_method, ro_system, ro_weights, ro_reject,
          ro_tolerance_mm, ro_init, crs, json_path, csv_path):
    """Build every strip of BLOCK (or those named) by relative orientation and successive
    connection of its models, orient it on its own control and report the control
    residuals and the check-point errors m_x, m_y, m_z (a table like the paper's Table 4;
    centimetres on screen, metres in JSON and CSV)."""
    to_stdout = stdout_outputs(json_path=json_path, csv_path=csv_path)
    result = run_strips(load_block(block), strip_ids, method, crs=crs, ro_method=ro_method,
                        ro_system=ro_system, ro_weights=ro_weights, ro_reject=ro_reject,
                        ro_tolerance_mm=ro_tolerance_mm, ro_init=ro_init)
    groups = result.groups()
    if json_path is not None:
        rep = result.report()
        options = {"method": method, "strips": list(strip_ids), "crs": crs,
                   "ro_method": ro_method, "ro_system": ro_system, "ro_weights": ro_weights,
                   "ro_reject": ro_reject, "ro_tolerance_mm": ro_tolerance_mm,
                   "ro_init": ro_init}
        write_json({"schema": STRIP_SCHEMA, "provenance": provenance(block, options),
                    "units": {"coordinates": "m"}, **rep}, json_path)
    if csv_path is not None:
        write_points_csv(groups, csv_path)
    title = (f"{result.block}: single strips, orientation by {method}, RO {ro_method} "
             f"({ro_system}, weights {ro_weights}, reject {ro_reject})")
    click.echo(format_table(groups, title=title), nl=False, err=to_stdout)
    for r in result.runs:
        if r.rejected:
            pts = ", ".join(f"{p} (model {m})" for m, p in r.rejected)
            click.echo(f"strip {r.strip}: rejected in RO: {pts}", err=to_stdout)
        for w in r.warnings:
            click.echo(f"warning: strip {r.strip}: {w}", err=True)
    if result.failed:
        for r in result.failed:
            click.echo(f"aerotri: strip {r.strip} failed: {r.error}", err=True)
        raise AerotriError(f"{len(result.failed)} of {len(result.runs)} strip(s) failed: "
                           f"{', '.join(r.strip for r in result.failed)}")
