"""``aerotri import FORMAT IN... OUT_BLOCK`` and ``aerotri export FORMAT SOURCE OUT``:
COLMAP, BAL and PAT-B to and from a block directory (parsing only; the work is in
:mod:`aerotri.exchange`)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from aerotri.cli.options import check_outputs, quiet
from aerotri.cli.output import say
from aerotri.errors import AerotriError
from aerotri.exchange import load_oriented
from aerotri.exchange.bal import export_bal, import_bal
from aerotri.exchange.colmap import DEFAULT_PIXEL_SIZE_UM, export_colmap, import_colmap
from aerotri.exchange.common import read_strip_file, write_imported_checked
from aerotri.exchange.patb import ORI_MATRICES, export_patb, import_patb
from aerotri.exchange.photomodeler import import_photomodeler
from aerotri.exchange.rejected import without_rejected
from aerotri.report.provenance import input_checksum

FORMATS = ("colmap", "bal", "patb")
IMPORT_FORMATS = FORMATS + ("photomodeler",)

pixel_opt = click.option("--pixel-size-um", type=click.FloatRange(min=0, min_open=True),
                         default=DEFAULT_PIXEL_SIZE_UM, show_default=True,
                         help="Pixel size in micrometres (colmap, bal): pixels <-> mm. "
                              "The default maps any frame given to 0.01 mm to whole pixels.")
ori_opt = click.option("--ori-matrix", type=click.Choice(ORI_MATRICES),
                       default=ORI_MATRICES[0], show_default=True,
                       help="patb: what the rotation matrix of exterior.ori maps.")


@click.command("import")
@click.argument("fmt", metavar="FORMAT", type=click.Choice(IMPORT_FORMATS))
@click.argument("inputs", metavar="IN...", nargs=-1, required=True,
                type=click.Path(exists=True))
@click.argument("out_block", type=click.Path(file_okay=False))
@pixel_opt
@ori_opt
@click.option("--strip-file", type=click.Path(exists=True, dir_okay=False), default=None,
              help="CSV photo,strip (rows in flight order) giving the strips; default: the "
                   "aerotri_ids.csv beside the input, else one strip in name order.")
@click.option("--units", type=click.Choice(["mm", "um"]), default="mm", show_default=True,
              help="patb: unit of the image coordinates in the .im file.")
@click.option("--camera-constant-mm", type=click.FloatRange(min=0, min_open=True),
              default=None, help="patb: camera constant of photo records in the .im file "
                                 "that give none.")
@click.option("--sigma-um", type=click.FloatRange(min=0, min_open=True), default=5.0,
              show_default=True, help="Precision of an image coordinate, micrometres "
                                      "(unless the sidecar gives it).")
@click.option("--name", default=None, help="Block name (default: the OUT_BLOCK directory name).")
def import_(fmt, inputs, out_block, pixel_size_um, ori_matrix, strip_file, units,
            camera_constant_mm, sigma_um, name):
    """Read a COLMAP model (directory with cameras/images/points3D .txt or .bin), a BAL
    file or PAT-B files (a directory, or the .im/.con/.ori/.at files) and write the block
    directory OUT_BLOCK (with exterior.csv and the foreign 3-D points as points.csv), only
    once the written block reads back (docs/exchange.md).  photomodeler: a PhotoModeler
    text export and, optionally, a control file id,label,X,Y,Z[,sigma] (fixed without
    sigma); docs/camera.md."""
    check_outputs({"IN": list(inputs), "--strip-file": strip_file}, {"OUT_BLOCK": out_block},
                  whole=["OUT_BLOCK"])
    if fmt == "photomodeler" and len(inputs) > 2:
        raise click.BadParameter("photomodeler takes the export and optionally a control "
                                 f"file, got {len(inputs)} inputs", param_hint="IN")
    if fmt not in ("patb", "photomodeler") and len(inputs) != 1:
        raise click.BadParameter(f"{fmt} takes one input, got {len(inputs)}",
                                 param_hint="IN")
    strips = read_strip_file(strip_file) if strip_file else None
    name = name or Path(out_block).resolve().name
    sigma_mm = sigma_um / 1000.0
    if fmt == "photomodeler":
        imp = import_photomodeler(inputs[0], inputs[1] if len(inputs) > 1 else None,
                                  name=name)
    elif fmt == "colmap":
        imp = import_colmap(inputs[0], pixel_size_um=pixel_size_um, sigma_mm=sigma_mm,
                            strips=strips, name=name)
    elif fmt == "bal":
        if Path(inputs[0]).is_dir():
            raise AerotriError(f"{inputs[0]}: bal takes a file, not a directory")
        imp = import_bal(inputs[0], pixel_size_um=pixel_size_um, sigma_mm=sigma_mm,
                         strips=strips, name=name)
    else:
        imp = import_patb(inputs, units=units, ori_matrix=ori_matrix, sigma_mm=sigma_mm,
                          strips=strips, name=name, camera_constant_mm=camera_constant_mm)
    root, warns = write_imported_checked(imp, out_block)
    if not quiet():
        for w in warns:
            click.echo(f"aerotri: warning: {w}", err=True)
    b = imp.block
    click.echo(f"wrote {root}: {len(b.photos)} photos in {len(b.strips)} strip(s), "
               f"{len(b.image)} image observations, {len(b.image.point_ids)} points, "
               f"{0 if b.ground is None else len(b.ground)} ground points, "
               f"{len(imp.point_ids)} 3-D points")


def block_of_report(source) -> str | None:
    """The block a report directory names (``report.json``'s provenance input), when SOURCE
    has no block.toml; None for a block directory, or a report without one.  A block
    whose files changed since the report is used with a warning (the checksums differ)."""
    src = Path(source)
    rep = src / "report.json"
    if (src / "block.toml").is_file() or not rep.is_file():
        return None
    try:
        inp = (json.loads(rep.read_text()).get("provenance") or {}).get("input") or {}
    except (OSError, ValueError) as e:
        raise AerotriError(f"{rep}: cannot read the block it names ({e}); give --block "
                           "BLOCK") from None
    path = inp.get("path")
    if not path:
        return None
    cands = [Path(path)] + ([src.parent / path] if not Path(path).is_absolute() else [])
    found = next((c for c in cands if (c / "block.toml").is_file()), None)
    if found is None:
        raise AerotriError(f"{rep}: the block it names, {path}, is not there (from here or "
                           f"beside the report); give --block BLOCK")
    if inp.get("sha256") and input_checksum(found)["sha256"] != inp["sha256"]:
        say(f"{found}: the block's files changed since {rep} was written; the export "
            "takes the report's orientation with the block's current files",
            prefix="aerotri: warning: ")
    return str(found)


@click.command("export")
@click.argument("fmt", metavar="FORMAT", type=click.Choice(FORMATS))
@click.argument("source", type=click.Path(exists=True, file_okay=False))
@click.argument("out", type=click.Path())
@click.option("--block", "block_dir", type=click.Path(exists=True, file_okay=False),
              default=None, help="The block of a report directory SOURCE (exterior.csv, "
                                 "points.csv; default: the block its report.json names).")
@pixel_opt
@ori_opt
def export(fmt, source, out, block_dir, pixel_size_um, ori_matrix):
    """Write the oriented block SOURCE (exterior.csv; 3-D points from points.csv, else the
    control, else intersected rays) as a COLMAP text model (OUT a directory), a BAL file
    (OUT a file) or PAT-B files (OUT a directory).  From a report directory the block is the
    one its report.json names (--block to override), and the image observations the
    adjustment rejected (observations.csv) are left out."""
    if block_dir is None:
        block_dir = block_of_report(source)
    check_outputs({"SOURCE": source, "--block": block_dir}, {"OUT": out})
    oriented = load_oriented(source, block_dir)
    oriented, n_rejected = without_rejected(oriented)
    if fmt == "colmap":
        path = export_colmap(oriented, out, pixel_size_um)
    elif fmt == "bal":
        path = export_bal(oriented, out, pixel_size_um)
    else:
        path = export_patb(oriented, out, ori_matrix)
    click.echo(f"wrote {path}: {len(oriented.photo_ids)} oriented photos, "
               f"{len(oriented.point_ids)} 3-D points"
               + (f"; {n_rejected} observation(s) rejected by the adjustment left out "
                  f"({Path(source) / 'observations.csv'})" if n_rejected else ""))
