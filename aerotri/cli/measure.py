"""``aerotri measure IMAGES OUT``: tie points measured from the photographs (issue 27).

Only parses: the work is :func:`aerotri.measure.run.measure`.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import click

from aerotri.cli.output import is_quiet, say
from aerotri.io.measured import read_camera_file
from aerotri.measure.features import SiftSettings
from aerotri.measure.options import DEFAULT_POINTS, MeasureOptions, parse_points


def _progress(stage, items):
    items = list(items)
    return click.progressbar(items, label=f"{stage:<14}", file=sys.stderr, show_pos=True,
                             show_eta=len(items) > 3)


@click.command()
@click.argument("images", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.argument("out", type=click.Path(path_type=Path))
@click.option("--points", default=DEFAULT_POINTS, show_default=True,
              help="Tie points per model: gruber:6|9|12|16 (the standard positions), all "
                   "(every track), or N (N per model spread over the overlap).")
@click.option("--cross-points", type=click.IntRange(0), default=6, show_default=True,
              help="Points kept per matched pair of photos of neighbouring strips.")
@click.option("--camera", "camera_file", type=click.Path(exists=True, dir_okay=False),
              help="TOML with [camera] / [cameras.ID] f and pixel_size_mm and optionally "
                   "[[strips]] (a block.toml will do): wins over the EXIF and the track.")
@click.option("--neighbours", type=click.IntRange(0), default=6, show_default=True,
              help="Photos of other strips matched with each photo.")
@click.option("--max-features", type=click.IntRange(100), default=8192, show_default=True)
@click.option("--max-image-size", type=click.IntRange(min=-1), default=-1, show_default=True,
              help="Downscale larger images for SIFT (pixels; -1: never).")
@click.option("--first-octave", type=click.IntRange(-1, 2), default=0, show_default=True,
              help="-1 upsamples for finer features (4x slower).")
@click.option("--sigma-px", type=click.FloatRange(min=0.01), default=0.5, show_default=True,
              help="Precision of a measured coordinate, pixels.")
@click.option("--ground-height", "ground_height_m", type=float, default=0.0, show_default=True,
              help="Terrain height in the GPS altitude's datum, m (sizes the footprints).")
@click.option("--workdir", type=click.Path(file_okay=False, path_type=Path),
              help="Keep the feature database here (default: a temporary directory).")
@click.option("--threads", type=click.IntRange(min=-1), default=-1, show_default=True,
              help="SIFT and matching threads (-1: all cores).")
def measure(images, out, points, cross_points, camera_file, neighbours, max_features,
            max_image_size, first_octave, sigma_px, ground_height_m, workdir, threads):
    """Measure tie points on the photographs in IMAGES; write the block OUT."""
    from aerotri.measure.run import measure as run

    parse_points(points)
    given = read_camera_file(camera_file) if camera_file else None
    sift = SiftSettings(max_features=max_features, max_image_size=max_image_size,
                        first_octave=first_octave, threads=threads)
    opts = MeasureOptions(points=points, cross_points=cross_points, neighbours=neighbours,
                          sigma_px=sigma_px, ground_height_m=ground_height_m, sift=sift)
    res = run(images, out, opts, workdir=workdir, given=given,
              progress=_no_bar if is_quiet() or not sys.stderr.isatty() else _progress)
    for d in res.diagnostics:
        say(f"{'warning' if d.severity == 'warning' else 'note'}: {d}")
    mc = res.models_complete
    click.echo(f"{res.out}: {res.photos} photos, {res.points} tie points, "
               f"{res.observations} observations; {res.pairs_verified} of "
               f"{sum(res.pairs_planned.values())} pairs verified; {res.components} "
               f"connected group(s); models with all 6/9/12/16 standard points: "
               f"{mc['6']}/{mc['9']}/{mc['12']}/{mc['16']} of {res.models}; "
               f"{sum(res.seconds.values()):.0f} s")
    # the cameras are written calibrated = false: aerotri block self-calibrates them
    click.echo(f"next: aerotri block {res.out} (its cameras are marked calibrated = false: "
               "the bundle self-calibrates their lens distortion; docs/measure.md)")


def _no_bar(stage, items):
    say(f"{stage} ...", prefix="")
    return contextlib.nullcontext(items)
