"""``aerotri info BLOCK``: validate a block and summarise it."""

from __future__ import annotations

import click

from aerotri.cli.options import block_arg, check_outputs, json_opt, load_block
from aerotri.cli.output import document, emit_json, to_stdout
from aerotri.report.tables import table
from aerotri.summary import summarize


@click.command("info")
@block_arg
@json_opt
def info(block, json_path):
    """Validate BLOCK and summarise it: photos, strips, models, points by role, rays per
    point, common points per model and overlaps; for a FORMAT v2 block the camera model and
    the interior orientation of every photo (fiducial RMS, worst fiducial, flagged).
    Problems found on reading go to stderr (-q hides them)."""
    check_outputs({"BLOCK": block}, {"--json": json_path})
    s = summarize(load_block(block))
    click.echo(format_summary(s), err=to_stdout(json_path))
    emit_json(json_path, document(INFO_SCHEMA, info_json(s), block=block))


INFO_SCHEMA = "aerotri.info/1"
"""Schema of ``aerotri info --json``: :func:`aerotri.summary.summarize` with units in the
keys (``ground_extent_m`` or ``ground_extent_crs``: X, Y, Z ranges; ``forward_overlap``:
fractions)."""


def info_json(s: dict) -> dict:
    """The summary with the unit of the ground extent in its key (metres, or the CRS's
    units)."""
    out = dict(s)
    ext = out.pop("ground_extent", None)
    out["ground_extent_crs" if s.get("crs") else "ground_extent_m"] = ext
    return out


def format_summary(s) -> str:
    lines = [f"block      {s['name']}" + (f"  ({s['description']})" if s["description"] else ""),
             f"path       {s['path']}",
             f"crs        {s['crs'] or 'local Cartesian (metres)'}"]
    ci = s.get("crs_info")
    if ci:
        lines[-1] += f"  = {ci['name']}" + (f" (EPSG:{ci['epsg']})" if ci.get("epsg") else "")
        ell = ci.get("ellipsoid") or {}
        lines.append(f"           {ci['type']}; datum {ci['datum']}"
                     + (f", ellipsoid {ell['name']}" if ell else "")
                     + f"; axes {', '.join(f'{a} [{u}]' for a, u in zip(ci['axes'], ci['units']))}"
                     + f"; heights: {ci['vertical']}")
    for c in s["cameras"]:
        fmt = "x".join(f"{v:g}" for v in c["format_mm"]) + " mm" if c["format_mm"] else "-"
        # a block.toml with one [camera] table gives it the id "camera": not worth repeating
        name = "" if len(s["cameras"]) == 1 and c["id"] == "camera" else f"{c['id']}: "
        lines.append(f"camera     {name}f = {c['f_mm']:g} mm, principal point "
                     f"({c['x0_mm']:g}, {c['y0_mm']:g}) mm, format {fmt}, "
                     f"sigma {c['sigma_mm'] * 1000:g} um"
                     + (f", mounted turned {c['mounting_kappa_deg']:g} deg"
                        if "mounting_kappa_deg" in c else ""))
        if c.get("model"):
            lines += _model_lines(c["model"])
    lines.append(f"photos     {s['photos']} in {len(s['strips'])} strip(s), "
                 f"{s['models']} model(s)")
    lines.append(f"points     {s['points']} measured, {s['observations']} image observations")
    roles = ", ".join(f"{k} {v}" for k, v in s["roles"].items())
    lines.append(f"roles      {roles}")
    rays = ", ".join(f"{k} rays: {v}" for k, v in s["rays_per_point"].items())
    lines.append(f"rays       {rays}")
    nav = s.get("navigation")
    if nav:
        lines.append(f"gnss       {nav['gnss_photos']} antenna positions"
                     f"{' with exposure times' if nav['timed'] else ''}, sigma "
                     f"{100 * nav['sigma_xy_m']:.1f} / {100 * nav['sigma_z_m']:.1f} cm, lever arm "
                     + " ".join(f"{v:g}" for v in nav["lever_arm_m"]) + " m"
                     + (f"; IMU attitudes of {nav['imu_photos']} photos" if nav["imu_photos"]
                        else ""))
    if s["ground_extent"]:
        e = s["ground_extent"]
        lines.append(f"extent     X {e['X'][0]:.1f} .. {e['X'][1]:.1f}, Y {e['Y'][0]:.1f} .. "
                     f"{e['Y'][1]:.1f}, Z {e['Z'][0]:.1f} .. {e['Z'][1]:.1f} (ground points, "
                     f"{'CRS units' if s['crs'] else 'm'})")
    lines.append("")
    rows = []
    for st in s["strips"]:
        cp = st["common_points"]
        ov = st["forward_overlap"]
        rows.append([st["id"], str(st["photos"]), str(st["models"]),
                     f"{min(cp)}..{max(cp)}" if cp else "-",
                     f"{min(ov) * 100:.0f}..{max(ov) * 100:.0f} %" if ov else "-",
                     str(st["control"]), str(st["check"])])
    lines.append(table(["strip", "photos", "models", "common pts/model", "fwd overlap",
                        "control", "check"], rows))
    weak = [m for st in s["strips"] for m in st["weak_models"]]
    if weak:
        lines.append("")
        lines.append("models with fewer than 6 common points: " + ", ".join(weak))
    if s.get("interior"):
        lines += ["", "interior orientation (fiducial residuals, um)"]
        rows = [[io["photo"], io["camera"], io["transformation"], str(io["fiducials"]),
                 f"{io['rms_um']:.2f}", f"{io['worst_um']:.2f} ({io['worst_fiducial']})",
                 f"{io['tolerance_um']:.1f}", ", ".join(io["flagged"]) or "-"]
                for io in s["interior"]]
        lines.append(table(["photo", "camera", "transformation", "fiducials", "RMS",
                            "worst", "tolerance", "flagged"], rows))
    return "\n".join(lines)


def _model_lines(m: dict) -> list[str]:
    """The interior model of a v2 camera, indented under its camera line."""
    px = (f"pixel {m['pixel_size_mm'] * 1000:g} um, axes {m['pixel_axes']}"
          if m["pixel_size_mm"] else f"axes {m['pixel_axes']}")
    if m["kind"] == "film":
        out = [f"           film: {m['fiducials']} fiducials, {m['transformation']} "
               f"({m['fit']}), {px}"]
    else:
        size = "x".join(map(str, m["image_size_px"])) if m["image_size_px"] else "-"
        out = [f"           digital: {size} px, {px}"]
    if m["symmetry_point_mm"]:
        out.append("           point of best symmetry "
                   f"({m['symmetry_point_mm'][0]:g}, {m['symmetry_point_mm'][1]:g}) mm")
    d = m["distortion"]
    if d:
        terms = ", ".join(f"{k} {d[k]:.4g}" for k in ("k0", "k1", "k2", "k3", "p1", "p2")
                          if d[k]) or "none"
        table_txt = (f", fitted to a table of {d['table_points']} (max residual "
                     f"{d['table_residual_max_um']:.2f} um)" if d["table_points"] else "")
        out.append(f"           distortion r0 {d['r0_mm']:g} mm: {terms}{table_txt}")
    return out
