"""``aerotri report``: reports across blocks (``table4``: the paper's Table 4)."""

from __future__ import annotations

import click

from aerotri.cli.options import adjust_from, adjust_options, check_outputs, json_opt, load_block
from aerotri.cli.output import Progress, document, emit_json, to_stdout
from aerotri.errors import AerotriError
from aerotri.pipeline.strip import STRIP_METHODS
from aerotri.pipeline.table4 import columns_for, columns_note, paper_for, row_json, table4_row
from aerotri.report.tables import format_table4

TABLE4_SCHEMA = "aerotri.table4/2"
"""Schema of ``aerotri report table4 --json`` (2: keys with units, the columns of the
method)."""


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
    --calibrate a column of the self-calibrating bundle too.  The bundle (default) shows
    one block column: the weights reach it only through its initial values; with
    --block-method independent-models the block with and without weights."""
    check_outputs({"BLOCK": list(blocks)}, {"--json": json_path})
    options = adjust_from(params)
    calibrate = options.calibrate
    columns = columns_for(calibrate, options.method)
    rows = []
    progress = Progress("report table4", len(blocks))
    with progress:
        for path in blocks:
            b = load_block(path)
            rows.append(table4_row(b, options, strip_method=strip_method))
            progress.step(b.name)
    title = (f"Table 4: check-point RMS errors (cm); single strips by {strip_method}, "
             f"block by {options.method}; {columns_note(options.method)}"
             + (f"; self-calibrated: {calibrate.spec}" if calibrate is not None else ""))
    click.echo(format_table4(rows, columns=columns, paper=paper_for(columns), title=title),
               nl=False, err=to_stdout(json_path))
    emit_json(json_path, document(
        TABLE4_SCHEMA, {"strip_method": strip_method, "block_method": options.method,
                        "columns": list(columns), "columns_note": columns_note(options.method),
                        "rows": [row_json(r) for r in rows]},
        inputs=list(blocks), options={"strip_method": strip_method, **options.as_dict()}))
    cells = [c for r in rows for c in r.cells.values()]
    if cells and all(isinstance(c, str) for c in cells):
        # a table of failures only is no result: scripts must see it in the exit code
        raise AerotriError(f"every run failed ({len(cells)} of {len(cells)}); see the notes "
                           "above")
