"""``aerotri strip BLOCK``: every strip as a single network on its own control."""

from __future__ import annotations

from dataclasses import asdict

import click

from aerotri.cli.options import (
    block_arg,
    check_outputs,
    crs_opt,
    csv_opt,
    json_opt,
    load_block,
    network_ro_options,
    ro_from,
    stdout_outputs,
)
from aerotri.cli.output import say
from aerotri.errors import AerotriError, ResultFailedError
from aerotri.pipeline.strip import STRIP_METHODS, run_strips
from aerotri.report.build import STRIP_SCHEMA, write_json, write_points_csv
from aerotri.report.provenance import provenance
from aerotri.report.tables import format_table


@click.command("strip")
@block_arg
@click.option("--strip", "strip_ids", multiple=True, metavar="ID",
              help="Strip to build (repeatable; default: every strip).")
@click.option("--method", "method", type=click.Choice(STRIP_METHODS), default="similarity",
              show_default=True,
              help="Orientation to control: 7-parameter similarity, similarity plus 2nd or "
                   "3rd degree polynomial, or a gtsam bundle adjustment of the strip alone.")
@network_ro_options
@crs_opt
@json_opt
@csv_opt
def strip(block, strip_ids, method, crs, json_path, csv_path, **params):
    """Build every strip of BLOCK (or those named) by relative orientation and successive
    connection of its models, orient it on its own control and report the control
    residuals and the check-point errors m_x, m_y, m_z (a table like the paper's Table 4;
    centimetres on screen, metres in JSON and CSV)."""
    check_outputs({"BLOCK": block}, {"--json": json_path, "--csv": csv_path})
    to_stdout = stdout_outputs(json_path=json_path, csv_path=csv_path)
    b = load_block(block)
    ro = ro_from(b, params)
    result = run_strips(b, strip_ids, method, ro=ro, crs=crs)
    groups = result.groups()
    if json_path is not None:
        rep = result.report()
        options = {"method": method, "strips": list(strip_ids), "crs": crs,
                   "ro": asdict(ro)}
        write_json({"schema": STRIP_SCHEMA, "provenance": provenance(block, options),
                    "units": {"coordinates": "m"}, **rep}, json_path)
    if csv_path is not None:
        write_points_csv(groups, csv_path)
    title = (f"{result.block}: single strips, orientation by {method}, RO {ro.method} "
             f"({ro.system}, weights {ro.weights}, reject {ro.reject})")
    click.echo(format_table(groups, title=title), nl=False, err=to_stdout)
    for r in result.runs:
        if r.rejected:
            pts = ", ".join(f"{p} (model {m})" for m, p in r.rejected)
            click.echo(f"strip {r.strip}: rejected in RO: {pts}", err=to_stdout)
        for w in r.warnings:
            say(f"strip {r.strip}: {w}", prefix="warning: ")
    if result.failed:
        for r in result.failed:
            click.echo(f"aerotri: strip {r.strip} failed: {r.error}", err=True)
        error = AerotriError if len(result.failed) == len(result.runs) else ResultFailedError
        raise error(
            f"{len(result.failed)} of {len(result.runs)} strip(s) failed: "
            f"{', '.join(r.strip for r in result.failed)}" + (
                "; the others are in the table and the outputs, the failed ones marked"
                if len(result.failed) < len(result.runs) else ""),
            code="strip.failed", strips=[r.strip for r in result.failed],
            **({} if error is AerotriError else
               {"failures": [r.failure for r in result.failed if r.failure is not None]}))
