"""``aerotri batch BLOCK...``: many blocks through the default block adjustment."""

from __future__ import annotations

from contextlib import ExitStack

import click

from aerotri.cli.options import (
    adjust_from,
    adjust_options,
    check_outputs,
    csv_opt,
    json_opt,
    output_path_callback,
)
from aerotri.cli.output import document, emit_json, emit_text, say, to_stdout
from aerotri.design.batch import BATCH_SCHEMA, format_batch, run_batch, summary_body, summary_csv
from aerotri.io.atomic import atomic_dir
from aerotri.report.build import write_json


@click.command("batch")
@click.argument("blocks", nargs=-1, required=True, type=click.Path(file_okay=False))
@adjust_options("method")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              callback=output_path_callback,
              help="Write each block's report to DIR/NAME.json (the JSON of aerotri block) "
                   "and summary.json, summary.csv.")
@click.option("--workers", type=click.IntRange(min=0), default=0, show_default=True,
              help="Worker processes of an embedded Dask LocalCluster (0 or 1: serially in "
                   "this process).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Use an existing Dask cluster (the block paths must be visible to its "
                   "workers).")
@json_opt
@csv_opt
def batch(blocks, out_dir, workers, scheduler, json_path, csv_path, **params):
    """Adjust every BLOCK with the defaults of 'aerotri block' (initial values from
    relative orientation and chaining, bundle, rejection at |w| > 4) and print a summary
    table (cm).  A block that fails is reported and the others carry on; the exit code is 1
    when any failed."""
    check_outputs({"BLOCK": list(blocks)},
                  {"--out": out_dir, "--json": json_path, "--csv": csv_path},
                  replaced={"--out": "batch"})
    to_stdout(json_path, csv_path)
    with ExitStack() as stack:
        # --out is built beside its target and swapped in whole when the batch is done
        out = stack.enter_context(atomic_dir(out_dir, "batch")) if out_dir else None
        items, doc = _run(blocks, out, workers, scheduler, json_path, csv_path, params)
    emit_json(json_path, doc)
    emit_text(csv_path, None if csv_path is None else summary_csv(items))
    if doc["failed"]:
        click.get_current_context().exit(1)


def _run(blocks, out, workers, scheduler, json_path, csv_path, params):
    """The batch, each report written into ``out`` (the temporary directory) as it comes;
    the items and the summary document (schema, provenance, units in the keys)."""
    n = len(blocks)
    done = []

    def on_item(item):
        done.append(item)
        if out is not None and item.report is not None:
            write_json(item.report, out / f"{item.name}.json")
        say(f"{item.name}: {'ok' if item.ok else 'FAILED'} ({item.seconds:.1f} s)",
            prefix=f"[{len(done)}/{n}] ")

    options = adjust_from(params)
    items = run_batch(list(blocks), options, workers=workers, scheduler=scheduler,
                      on_item=on_item)
    doc = document(BATCH_SCHEMA, summary_body(items, options.method), inputs=list(blocks),
                   options={**options.as_dict(), "workers": workers, "scheduler": scheduler})
    click.echo(format_batch(items), nl=False, err=to_stdout(json_path, csv_path))
    if out is not None:
        emit_json(out / "summary.json", doc)
        emit_text(out / "summary.csv", summary_csv(items))
    return items, doc
