"""Writing the block ``aerotri measure`` measured: FORMAT v2, read back before it is kept.

The files (docs/formats.md): ``block.toml`` (``format_version = 2``; one camera table per
EXIF camera with ``f``, ``format``, ``pixel_size_mm``, ``image_size``, ``pixel_axes =
"row_down"``, no distortion and ``calibrated = false``: EXIF values, left to the bundle's
default self-calibration; the ``[photos]``
mapping; ``[ground] crs``; ``[gnss]`` sigmas; the strips), ``image_points.csv``
(``photo,point,col,row`` as measured), ``gnss.csv`` (the EXIF positions in the CRS with
their sigmas and the exposure time) and ``measure.json`` (what was measured and how).  The
directory is written as a whole (:func:`aerotri.io.atomic.atomic_dir`, kind ``measure``)
after :func:`aerotri.io.reader.read_block` has accepted it in its temporary place: a block
the reader refuses is never written.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

from aerotri.errors import AerotriError
from aerotri.io.atomic import atomic_dir
from aerotri.io.text import csv_field, float_text
from aerotri.io.writer import _toml_key as toml_key
from aerotri.io.writer import _toml_str as toml_str


@dataclass(frozen=True)
class MeasuredCamera:
    """One camera of a measured block (mm; the image size in pixels)."""

    id: str
    f_mm: float
    pixel_mm: float
    width_px: int
    height_px: int
    sigma_px: float


@dataclass(frozen=True)
class MeasuredBlock:
    """Everything the writer needs, in plain arrays.

    Attributes
    ----------
    photos : list of str
        Photo ids.
    photo_camera : list of str
        Camera id of each photo.
    strips : list of (str, list of str)
        Strip id and photos in flight order.
    obs_photo : ndarray of int, obs_point : ndarray of str, obs_xy_px : ndarray (m, 2)
        Observations: photo index, point id, column and row.
    gnss_xyz_m, gnss_sigma_m : ndarray (n, 3)
        Antenna positions in ``crs`` and their sigmas (NaN rows: no GNSS).
    time_s : ndarray (n,)
        Exposure times (NaN: unknown).
    """

    name: str
    description: str
    cameras: tuple[MeasuredCamera, ...]
    photos: list
    photo_camera: list
    strips: list
    obs_photo: np.ndarray
    obs_point: np.ndarray
    obs_xy_px: np.ndarray
    crs: str | None
    gnss_xyz_m: np.ndarray
    gnss_sigma_m: np.ndarray
    time_s: np.ndarray
    summary: dict


def measured_toml(mb: MeasuredBlock) -> str:
    lines = ["format_version = 2", f"name = {toml_str(mb.name)}",
             f"description = {toml_str(mb.description)}", ""]
    for c in mb.cameras:
        lines += [f"[cameras.{toml_key(c.id)}]", f"f = {float_text(c.f_mm)}",
                  "x0 = 0.0", "y0 = 0.0",
                  f"format = [{float_text(c.width_px * c.pixel_mm)}, "
                  f"{float_text(c.height_px * c.pixel_mm)}]",
                  f"sigma = {float_text(c.sigma_px * c.pixel_mm)}",
                  f"pixel_size_mm = {float_text(c.pixel_mm)}",
                  f"image_size = [{c.width_px}, {c.height_px}]", 'pixel_axes = "row_down"',
                  "calibrated = false", ""]
    lines.append("[photos]")
    lines += [f"{toml_key(p)} = {toml_str(c)}" for p, c in zip(mb.photos, mb.photo_camera)]
    lines += ["", "[ground]"]
    if mb.crs:
        lines.append(f"crs = {toml_str(mb.crs)}")
    has = np.isfinite(mb.gnss_xyz_m).all(axis=1)
    if has.any():
        s = np.median(mb.gnss_sigma_m[has], axis=0)
        lines += ["", "[gnss]", f"sigma_xy = {float_text(s[0])}", f"sigma_z = {float_text(s[2])}"]
    lines.append("")
    for sid, photos in mb.strips:
        lines += ["[[strips]]", f"id = {toml_str(sid)}",
                  "photos = [" + ", ".join(toml_str(p) for p in photos) + "]", ""]
    return "\n".join(lines)


def measured_points_csv(mb: MeasuredBlock) -> str:
    buf = io.StringIO()
    buf.write("photo,point,col,row\n")
    photos = np.array([csv_field(p) for p in mb.photos], dtype=object)[mb.obs_photo]
    points = [csv_field(p) for p in mb.obs_point]
    buf.writelines(f"{a},{b},{x!r},{y!r}\n" for a, b, x, y in zip(
        photos.tolist(), points, mb.obs_xy_px[:, 0].tolist(), mb.obs_xy_px[:, 1].tolist()))
    return buf.getvalue()


def measured_gnss_csv(mb: MeasuredBlock) -> str:
    has = np.isfinite(mb.gnss_xyz_m).all(axis=1)
    with_time = bool(np.isfinite(mb.time_s[has]).all()) and has.any()
    t0 = float(np.nanmin(mb.time_s)) if with_time else 0.0
    buf = io.StringIO()
    buf.write("photo,X,Y,Z,sigma_X,sigma_Y,sigma_Z" + (",time\n" if with_time else "\n"))
    for i in np.flatnonzero(has):
        vals = [*mb.gnss_xyz_m[i], *mb.gnss_sigma_m[i]]
        row = csv_field(mb.photos[i]) + "," + ",".join(float_text(v) for v in vals)
        buf.write(row + (f",{float_text(mb.time_s[i] - t0)}\n" if with_time else "\n"))
    return buf.getvalue()


def write_measured(mb: MeasuredBlock, path) -> Path:
    """Write the block to ``path`` as a whole, after the reader has accepted it.

    Raises
    ------
    BlockFormatError
        The reader refuses the block (nothing is written).
    OutputPathError
        ``path`` exists and is not a block written by ``aerotri measure``.
    """
    from aerotri.io.atomic import atomic_write_text
    from aerotri.io.reader import read_block

    with atomic_dir(path, kind="measure") as tmp:
        atomic_write_text(tmp / "block.toml", measured_toml(mb))
        atomic_write_text(tmp / "image_points.csv", measured_points_csv(mb))
        if np.isfinite(mb.gnss_xyz_m).all(axis=1).any():
            atomic_write_text(tmp / "gnss.csv", measured_gnss_csv(mb))
        block = read_block(tmp)  # refuses what aerotri block would refuse
        summary = dict(mb.summary, reader_warnings=[str(w) for w in block.warnings])
        atomic_write_text(tmp / "measure.json", json.dumps(summary, indent=1) + "\n")
    return Path(path)


def read_camera_file(path) -> dict:
    """Cameras (``[camera]`` or ``[cameras.<id>]``: ``f``, ``pixel_size_mm``) and strips
    (``[[strips]] photos``) of a camera file or block.toml; they win over the EXIF."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise AerotriError(f"{p}: cannot read the camera file ({e})",
                           code="measure.bad_camera_file") from e
    cams = dict(doc.get("cameras", {}))
    if "camera" in doc:
        cams["camera"] = doc["camera"]
    for cid, c in cams.items():
        for key in ("f", "pixel_size_mm"):
            v = c.get(key)
            if v is not None and not (isinstance(v, (int, float)) and v > 0):
                raise AerotriError(f"{p}, field '{cid}.{key}': expected a positive number "
                                   f"(mm), got {v!r}", code="measure.bad_camera_file")
    strips = [[str(x) for x in s.get("photos", [])] for s in doc.get("strips", [])]
    return {"cameras": cams, "strips": strips or None}
