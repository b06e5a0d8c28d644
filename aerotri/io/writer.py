"""Writer of the FORMAT v1 and v2 block directories (the inverse of :func:`read_block`).

A block whose cameras have an interior model (:attr:`aerotri.block.Camera.model`) is
written as FORMAT v2 (``format_version = 2``, the camera's v2 keys; measured pixels as
``col,row`` and fiducials.csv when the block keeps them in ``block.measured``), any other
block as v1, byte for byte as before.  Floats are written with ``repr`` so that writing and
reading give back the same numbers bit for bit (angles in exterior.csv go through degrees
and come back to ~1e-16 rad).  Every file is written atomically.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from aerotri.block import Block, Camera
from aerotri.io.atomic import atomic_write_text
from aerotri.io.gnss import gnss_csv, imu_csv, settings_toml
from aerotri.io.text import csv_field as _csv
from aerotri.io.text import float_text as _f


def _toml_str(s: str) -> str:
    # JSON string escapes are valid TOML basic-string escapes; DEL, which JSON leaves as it
    # is, must be escaped in TOML too (the reader refuses such ids, a description may hold it)
    return json.dumps(str(s), ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_key(s: str) -> str:
    s = str(s)
    if s and s.isascii() and all(c.isalnum() or c in "_-" for c in s):  # TOML bare key
        return s
    return _toml_str(s)


def _floats_list(values) -> str:
    return "[" + ", ".join(_f(v) for v in values) + "]"


def _camera_lines(cam: Camera, table: str):
    out = [f"f = {_f(cam.f_mm)}", f"x0 = {_f(cam.x0_mm)}", f"y0 = {_f(cam.y0_mm)}"]
    if cam.format_mm is not None:
        out.append(f"format = [{_f(cam.format_mm[0])}, {_f(cam.format_mm[1])}]")
    out.append(f"sigma = {_f(cam.sigma_mm)}")
    if cam.mounting_kappa_rad != 0.0:
        out.append(f"mounting_kappa_deg = {_f(math.degrees(cam.mounting_kappa_rad))}")
    m = cam.model
    if m is None:
        return out
    if m.symmetry_point_mm is not None:
        out.append(f"symmetry_point = {_floats_list(m.symmetry_point_mm)}")
    if m.pixel_size_mm is not None:
        out.append(f"pixel_size_mm = {_f(m.pixel_size_mm)}")
    if m.image_size_px is not None:
        out.append(f"image_size = [{m.image_size_px[0]}, {m.image_size_px[1]}]")
    out.append(f"pixel_axes = {_toml_str(m.pixel_axes.value)}")
    if not cam.calibrated:
        out.append("calibrated = false")
    if m.fiducials_mm:
        out.append(f"transformation = {_toml_str(cam.transformation.value)}")
        out.append(f"fit = {_toml_str(cam.fit_direction.value)}")
        if cam.tolerance_um is not None:
            out.append(f"tolerance_um = {_f(cam.tolerance_um)}")
        out += ["", f"[{table}.fiducials]"]
        out += [f"{_toml_key(f)} = [{_f(x)}, {_f(y)}]" for f, x, y in m.fiducials_mm]
    d = m.distortion
    if d is not None:
        out += ["", f"[{table}.distortion]", f"r0 = {_f(d.r0_mm)}"]
        if d.table_radius_mm:
            out += [f"radius_mm = {_floats_list(d.table_radius_mm)}",
                    f"distortion_um = {_floats_list(d.table_distortion_um)}"]
            # the coefficients are refitted from the table on reading: say how
            first = 0 if d.k0 != 0 else 1
            n = max((i for i, k in enumerate(d.radial) if k != 0), default=first) - first + 1
            out += [f"terms = {n}", f"balanced = {'true' if first == 0 else 'false'}"]
        else:
            out += [f"{k} = {_f(getattr(d, k))}" for k in ("k0", "k1", "k2", "k3")
                    if getattr(d, k) != 0.0]
        out += [f"{k} = {_f(getattr(d, k))}" for k in ("p1", "p2") if getattr(d, k) != 0.0]
    return out


def block_toml(block: Block) -> str:
    """The text of block.toml for a block."""
    lines = [] if block.format_version < 2 else ["format_version = 2"]
    lines.append(f"name = {_toml_str(block.name)}")
    if block.description:
        lines.append(f"description = {_toml_str(block.description)}")
    lines.append("")
    cams = list(block.cameras.values())
    if len(cams) == 1 and cams[0].id == "camera":
        lines.append("[camera]")
        lines += _camera_lines(cams[0], "camera")
        lines.append("")
    else:
        for cam in cams:
            table = f"cameras.{_toml_key(cam.id)}"
            lines.append(f"[{table}]")
            lines += _camera_lines(cam, table)
            lines.append("")
        lines.append("[photos]")
        for p, c in block.photo_camera.items():
            lines.append(f"{_toml_key(p)} = {_toml_str(c)}")
        lines.append("")
    lines.append("[ground]")
    if block.crs is not None:
        lines.append(f"crs = {_toml_str(block.crs)}")
    lines.append(f"sigma_xy = {_f(block.sigma_xy_m)}")
    lines.append(f"sigma_z = {_f(block.sigma_z_m)}")
    lines.append("")
    if block.navigation is not None:
        lines += settings_toml(block.navigation.settings)
    for s in block.strips:
        lines.append("[[strips]]")
        lines.append(f"id = {_toml_str(s.id)}")
        lines.append("photos = [" + ", ".join(_toml_str(p) for p in s.photos) + "]")
        lines.append("")
    return "\n".join(lines)


def image_points_csv(block: Block) -> str:
    """image_points.csv: ``x,y`` in photo mm, or ``col,row`` as measured when the block
    keeps its measurements (``block.measured``, FORMAT v2)."""
    obs = block.image
    buf = io.StringIO()
    xy = obs.xy_mm if block.measured is None else block.measured.xy
    buf.write("photo,point,x,y\n" if block.measured is None else "photo,point,col,row\n")
    # every id quoted once, not once per row (a million rows: 5 s less)
    photos = np.array([_csv(p) for p in obs.photo_ids], dtype=object)[obs.photo_idx]
    points = np.array([_csv(p) for p in obs.point_ids], dtype=object)[obs.point_idx]
    buf.writelines(f"{a},{b},{x!r},{y!r}\n"
                   for a, b, x, y in zip(photos.tolist(), points.tolist(), xy[:, 0].tolist(),
                                         xy[:, 1].tolist()))
    return buf.getvalue()


def fiducials_csv(block: Block) -> str:
    """fiducials.csv (``photo,fiducial,col,row``) of a block measured in pixels."""
    m = block.measured
    buf = io.StringIO()
    buf.write("photo,fiducial,col,row\n")
    buf.writelines(f"{_csv(p)},{_csv(f)},{x!r},{y!r}\n"
                   for p, f, (x, y) in zip(m.fiducial_photos, m.fiducial_ids,
                                           m.fiducial_xy.tolist()))
    return buf.getvalue()


def ground_points_csv(block: Block) -> str:
    g = block.ground
    buf = io.StringIO()
    buf.write("point,role,X,Y,Z,sigma_x,sigma_y,sigma_z\n")
    xyz = np.where(np.isnan(g.XYZ_m), g.approx_m, g.XYZ_m)  # approximations in ignored cells
    for i, (p, r) in enumerate(zip(g.ids, g.roles)):
        vals = ",".join(_f(v) for v in xyz[i]) + "," + ",".join(_f(v) for v in g.sigma_m[i])
        buf.write(f"{_csv(p)},{r},{vals}\n")
    return buf.getvalue()


def exterior_csv(block: Block) -> str:
    e = block.exterior
    buf = io.StringIO()
    buf.write("photo,X,Y,Z,omega,phi,kappa\n")
    deg = np.degrees(e.opk_rad)
    for i, p in enumerate(e.photo_ids):
        buf.write(f"{_csv(p)}," + ",".join(_f(v) for v in e.XYZ_m[i]) + ","
                  + ",".join(_f(v) for v in deg[i]) + "\n")
    return buf.getvalue()


BLOCK_FILE_NAMES = ("block.toml", "image_points.csv", "ground_points.csv", "exterior.csv",
                    "fiducials.csv", "gnss.csv", "imu.csv")
"""Every file :func:`write_block` may write (it removes those a block lacks)."""


def write_block(block: Block, path) -> Path:
    """Write a block as a FORMAT v2 directory when a camera has an interior model, else v1.

    Parameters
    ----------
    block : Block
    path : str or Path
        Target directory, created if needed.  Existing block files are replaced
        atomically (an optional file the block lacks is removed); other files (e.g.
        ``truth/``) are left alone.

    Returns
    -------
    Path of the directory.
    """
    root = Path(path)
    root.mkdir(parents=True, exist_ok=True)
    atomic_write_text(root / "block.toml", block_toml(block))
    atomic_write_text(root / "image_points.csv", image_points_csv(block))
    # an optional file the block does not have must not survive from an earlier block in
    # the same place: it would be read back as part of this one
    with_fiducials = block.measured is not None and len(block.measured.fiducial_ids) > 0
    nav = block.navigation
    for name, present, text in (("ground_points.csv", block.ground is not None, ground_points_csv),
                                ("exterior.csv", block.exterior is not None, exterior_csv),
                                ("fiducials.csv", with_fiducials, fiducials_csv),
                                ("gnss.csv", nav is not None, lambda b: gnss_csv(b.navigation)),
                                ("imu.csv", nav is not None and nav.imu is not None,
                                 lambda b: imu_csv(b.navigation))):
        if present:
            atomic_write_text(root / name, text(block))
        elif (root / name).exists():
            (root / name).unlink()
    return root
