"""``aerotri ro BLOCK``: relative orientation of every model (or of the ones asked for)."""

from __future__ import annotations

from dataclasses import asdict

import click

from aerotri.cli.options import (
    block_arg,
    check_outputs,
    json_opt,
    load_block,
    quiet,
    ro_from,
    ro_options,
)
from aerotri.cli.output import say
from aerotri.diagnostics import listed
from aerotri.errors import AerotriError
from aerotri.pipeline import orient_models
from aerotri.report.build import ro_report, write_json
from aerotri.report.provenance import provenance
from aerotri.report.tables import format_ro_table, table


@click.command("ro")
@block_arg
@click.option("--strip", "strip_id", default=None, help="Only the models of this strip.")
@click.option("--pair", nargs=2, default=None, metavar="LEFT RIGHT",
              help="Only the model of these two photos.")
@ro_options
@click.option("--angles", type=click.Choice(["dms", "deg", "arcsec"]), default="dms",
              show_default=True,
              help="Angles in the table: d°m's\", decimal degrees or arc seconds.")
@click.option("--elements", type=click.Choice(["method", "opk"]), default="method",
              show_default=True,
              help="Elements in the table: the method's own system (--system), or omega, "
                   "phi, kappa of the right photo relative to the left (Rx Ry Rz) and "
                   "b_y, b_z in the left photo's frame, as textbooks publish them.")
@json_opt
def ro(block, strip_id, pair, angles, elements, json_path, **params):
    """Relative orientation of the models of BLOCK (successive photos of each strip):
    an aligned table of the elements with their sigmas (arc seconds; b_y, b_z as fractions
    of b_x), iterations, sigma0 and rejected points; --json writes both sets of elements
    (the method's in radians, opk in degrees) and mm (fields in docs/outputs.md)."""
    check_outputs({"BLOCK": block}, {"--json": json_path})
    blk = load_block(block)
    opts = ro_from(blk, params, strip_id)
    models = orient_models(blk, opts, strip=strip_id, pair=pair)
    options = {"ro": asdict(opts), "strip": strip_id, "pair": list(pair) if pair else None}
    doc = ro_report(models, provenance=provenance(block, options))
    if json_path == "-":
        write_json(doc, "-")
    else:
        header, rows = format_ro_table(models, angles, elements)
        what = (f"{opts.system} system" if elements == "method" else
                f"{opts.system} system, shown as omega, phi, kappa of the right photo (Rx Ry Rz) "
                "and b_y, b_z in the left photo's frame")
        click.echo(f"relative orientation: {opts.method}, {what}, {opts.weights} weights, "
                   f"reject {opts.reject}, init {opts.init}")
        click.echo(table(header, rows) if rows else "no models")
        if json_path:
            write_json(doc, json_path)
    if not quiet():
        for w in models.warnings:       # the block-level RO policy (tolerance, control kept)
            click.echo(f"warning: {w}", err=True)
    for mr in models:
        for w in dict.fromkeys(mr.result.warnings):
            say(f"model {mr.left}-{mr.right}: {w}", prefix="warning: ")
        if not mr.result.ok:
            say(f"model {mr.left}-{mr.right} failed: {mr.result.reason}", prefix="warning: ")
    failed = [f"{mr.left}-{mr.right}" for mr in models if not mr.result.ok]
    if failed:
        # every result is written; the exit code tells scripts that some model failed
        raise AerotriError(f"{len(failed)} of {len(models)} model(s) failed: "
                           + listed(failed, 10))
