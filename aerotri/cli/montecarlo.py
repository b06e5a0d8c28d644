"""``aerotri montecarlo``: N simulated realisations of a design through the full pipeline,
serially or on Dask, resumable, with the spread of m_x, m_y, m_z."""

from __future__ import annotations

import click

from aerotri.cli.options import check_outputs, csv_opt, json_opt, output_path_callback, quiet
from aerotri.cli.output import Progress, emit_text, say, to_stdout
from aerotri.design.montecarlo import (
    Study,
    format_summary,
    read_design,
    result_text,
    run_study,
    summary_csv,
    summary_document,
)
from aerotri.design.runner import backend_of, dask_available, local_workers
from aerotri.report.provenance import provenance
from aerotri.simulation import PRESETS, preset


@click.command("montecarlo")
@click.option("--preset", "preset_name", type=click.Choice(sorted(PRESETS)), default=None,
              help="Design: a preset (the paper's areas, demo).")
@click.option("--design", "design_path", type=click.Path(exists=True, dir_okay=False),
              default=None, help="Design file (TOML: preset = ..., and SimulationConfig "
                                 "fields to change).")
@click.option("--runs", type=click.IntRange(min=1), required=True,
              help="Number of realisations.")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="First seed: realisation i uses seed + i (default: the design's seed).")
@click.option("--workers", type=click.IntRange(min=0), default=None,
              help="Worker processes of the embedded Dask LocalCluster (default: the CPU "
                   "count; 0 or 1: serially in this process, no Dask).")
@click.option("--serial", is_flag=True, help="Run in this process without Dask "
                                             "(same as --workers 0).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Use an existing Dask cluster (e.g. tcp://host:8786).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              callback=output_path_callback,
              help="Study directory (default montecarlo-NAME-sSEED): one JSON per "
                   "realisation, summary.json, summary.csv; rerun to resume.")
@click.option("--block-only", is_flag=True,
              help="Only the default block bundle (not the single strips nor the "
                   "unweighted block).")
@json_opt
@csv_opt
def montecarlo(preset_name, design_path, runs, seed, workers, serial, scheduler, out_dir,
               block_only, json_path, csv_path):
    """Run RUNS seeded realisations of a design (the paper's Table 4 pipeline: single
    strips and the block, with and without parallax weights) and report m_x, m_y, m_z of
    the check points as median and 5-95 % band per column, beside the predicted sigmas and
    the paper's Table 4 (cm).  Realisation i uses seed + i; results are byte-identical
    whatever the back end or the number of workers."""
    check_outputs({"--design": design_path},
                  {"--out": out_dir, "--json": json_path, "--csv": csv_path})
    to_stdout(json_path, csv_path)

    if (preset_name is None) == (design_path is None):
        raise click.UsageError("give exactly one of --preset and --design")
    if scheduler and (serial or workers is not None):
        raise click.UsageError("--scheduler uses the cluster's workers: leave out "
                               "--workers and --serial")
    design = preset(preset_name) if preset_name else read_design(design_path)
    if seed is None:
        seed = design.seed
    if serial:
        workers = 0
    if out_dir is None:
        out_dir = f"montecarlo-{design.name}-s{seed}"
    study = Study(design, runs, seed, block_only)
    if (local_workers(workers) > 1 and not scheduler and not dask_available()
            and not quiet()):
        click.echo("aerotri: dask.distributed is not installed: running serially "
                   "(pip install 'aerotri[dask]')", err=True)
    backend = backend_of(workers, scheduler)
    prov = provenance(None, {"preset": preset_name, "design": design_path, "runs": runs,
                             "seed": seed, "block_only": block_only, "workers": workers,
                             "scheduler": scheduler, "out": str(out_dir)},
                      inputs=[design_path] if design_path else [])
    bar = None

    def progress(done, total):
        nonlocal bar
        if bar is None:
            bar = Progress(f"{design.name} ({backend})", total, done=done).__enter__()
        else:
            bar.set(done, "realisation done")

    try:
        out = run_study(study, out_dir, workers=workers, scheduler=scheduler,
                        progress=progress, provenance=prov)
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    say(f"{out.computed} realisation(s) computed, {out.skipped} resumed from "
        f"{out.directory}, {out.wall_s:.1f} s ({out.backend})", prefix="")
    click.echo(format_summary(out.summary), nl=False, err=to_stdout(json_path, csv_path))
    emit_text(json_path, result_text(summary_document(out.summary, prov)))
    emit_text(csv_path, summary_csv(out.summary))
