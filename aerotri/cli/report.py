"""``aerotri report``: reports across blocks (``table4``: the paper's Table 4)."""

from __future__ import annotations

from dataclasses import asdict

import click

from aerotri.cli.options import adjust_from, adjust_options, check_outputs, json_opt, load_block
from aerotri.errors import AerotriError
from aerotri.pipeline.strip import STRIP_METHODS
from aerotri.pipeline.table4 import PAPER_TABLE4, columns_for, table4_row
from aerotri.report.build import to_json_text, write_json
from aerotri.report.provenance import input_checksum, provenance
from aerotri.report.tables import format_table4


@click.group("report")
def report():
    """Reports across blocks."""


@report.command("table4")
@click.argument("blocks", nargs=-1, required=True,
                type=click.Path(exists=True, file_okay=False))
@click.option("--strip-method", type=click.Choice(STRIP_METHODS), default="polynomial2",
              show_default=True, help="How single strips are oriented to their own control.")
@adjust_options("method", "reject_threshold", "calibrate", method_flag="--block-method")
@json_opt
def table4(blocks, strip_method, json_path, **params):
    """Single strips and the block of every BLOCK, with (propagated) and without (equal)
    parallax weights: check-point m_x, m_y, m_z in cm beside the paper's Table 4; with
    --calibrate a column of the self-calibrating bundle too."""
    check_outputs({"BLOCK": list(blocks)}, {"--json": json_path})
    options = adjust_from(params)
    calibrate = options.calibrate
    rows = []
    for path in blocks:
        b = load_block(path)
        click.echo(f"{b.name}: running ...", err=True)
        rows.append(table4_row(b, options, strip_method=strip_method))
    to_stdout = json_path == "-"
    title = (f"Table 4: check-point RMS errors (cm); single strips by {strip_method}, "
             f"block by {options.method}; with = propagated parallax weights, without = equal"
             + (f"; self-calibrated: {calibrate.spec}" if calibrate is not None else ""))
    click.echo(format_table4(rows, columns=columns_for(calibrate), paper=PAPER_TABLE4,
                             title=title), nl=False, err=to_stdout)
    if json_path is not None:
        prov = provenance(None, {"strip_method": strip_method, **options.as_dict()})
        prov["inputs"] = [input_checksum(p) for p in blocks]
        rep = {"schema": "aerotri.table4/1", "provenance": prov,
               "units": {"m_x, m_y, m_z": "m", "seconds": "s"},
               "strip_method": strip_method, "block_method": options.method,
               "rows": [asdict(r) for r in rows]}
        if to_stdout:
            click.echo(to_json_text(rep), nl=False)
        else:
            write_json(rep, json_path)
    cells = [c for r in rows for c in r.cells.values()]
    if cells and all(isinstance(c, str) for c in cells):
        # a table of failures only is no result: scripts must see it in the exit code
        raise AerotriError(f"every run failed ({len(cells)} of {len(cells)}); see the notes "
                           "above")
