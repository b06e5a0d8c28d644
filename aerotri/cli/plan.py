"""``aerotri plan BLOCK``: accuracy and reliability pre-analysis of a planned block."""

from __future__ import annotations

import click

from aerotri.cli.options import check_outputs, csv_opt, json_opt, output_path_callback
from aerotri.cli.output import document, emit_json, emit_text, say, to_stdout
from aerotri.design.plan import PLAN_COLUMNS, PLAN_SCHEMA, format_plan, plan_block
from aerotri.design.planned import read_planned_block
from aerotri.network import footprints
from aerotri.report.build import rows_csv_text
from aerotri.report.plan_plot import plot_plan


@click.command("plan")
@click.argument("block", type=click.Path(exists=True, file_okay=False))
@click.option("--terrain-z", "terrain_z_m", type=float, default=None,
              help="Terrain height (m) of generated tie points (default: the median height "
                   "of the ground points).")
@click.option("--dem", "dem_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="DEM grid (ESRI ASCII .asc or CSV X,Y,Z) in the ground CRS for the heights "
                   "of generated tie points (default: dem.asc or dem.csv in BLOCK).")
@click.option("--geometry-only", is_flag=True,
              help="Ignore image_points.csv: predict which photo sees which point.")
@click.option("--weakest", type=click.IntRange(min=0), default=10, show_default=True,
              help="List this many points with the smallest redundancy numbers.")
@json_opt
@csv_opt
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              callback=output_path_callback,
              help="Write a PNG map of the predicted sigmas and redundancy numbers.")
def plan(block, terrain_z_m, dem_path, geometry_only, weakest, json_path, csv_path, plot_path):
    """Pre-analyse the planned BLOCK from its geometry alone (block.toml, the planned
    exterior.csv, ground_points.csv with control and check points, optional
    tie_points.csv and a DEM; a [ground] crs is handled as for a measured block): predict
    the image points, then the a-priori sigmas of every point
    (gtsam marginals for the check points), the redundancy numbers, the minimal detectable
    blunders (Baarda, delta0 = 4.13: alpha0 0.1 %, beta0 80 %) and their effect on the
    ground (cm on screen, metres in JSON and CSV)."""
    check_outputs({"BLOCK": block, "--dem": dem_path},
                  {"--json": json_path, "--csv": csv_path, "--plot": plot_path})
    import numpy as np

    pb = read_planned_block(block, terrain_Z_m=terrain_z_m, geometry_only=geometry_only,
                            dem=dem_path)
    res = plan_block(pb)
    rep = res.report()
    click.echo(format_plan(res, weakest=weakest), nl=False,
               err=to_stdout(json_path, csv_path))
    options = {"terrain_z_m": terrain_z_m, "dem": dem_path, "geometry_only": geometry_only}
    emit_json(json_path, document(PLAN_SCHEMA, rep, block=block, options=options))
    if csv_path:
        emit_text(csv_path, rows_csv_text(rep["points"], PLAN_COLUMNS,
                                          digits={"_m": 5, "_mm": 4}))
    if plot_path:
        _, fp = footprints(pb.block, pb.planned, Z_m=pb.terrain_Z_local_m, frame=pb.frame)
        plot_plan(plot_path, footprints_xy=fp, XY_m=pb.XYZ_crs_m(res.XYZ_m)[:, :2],
                  roles=res.roles,
                  sigma_m=res.sigma_m, r_min=np.where(np.isfinite(res.r_min), res.r_min,
                                                      np.nan),
                  title=f"{pb.block.name}: plan")
        say(f"map written to {plot_path}", prefix="")
