"""COLMAP's binary sparse model (cameras.bin, images.bin, points3D.bin), read without
pycolmap.

Every count the files announce is checked against the bytes that follow before anything
is allocated (a corrupt count of 2^40 points is an error, not 4 GB of memory), a file that
ends inside a record or goes on after the last one is refused naming the file and the
record, and every id is range-checked.  The layout (little-endian, COLMAP
``src/colmap/scene/reconstruction_io.cc``; unchanged by the rigs and frames of COLMAP 3.12,
whose rigs.bin and frames.bin are not needed here):

* cameras.bin: ``uint64 n``; per camera ``uint32 CAMERA_ID, int32 MODEL_ID, uint64 WIDTH,
  uint64 HEIGHT, double PARAMS[k]`` (k fixed by the model);
* images.bin: ``uint64 n``; per image ``uint32 IMAGE_ID, double QW QX QY QZ, double TX TY TZ,
  uint32 CAMERA_ID, char NAME[] (0-terminated), uint64 n2, n2 x (double X, double Y,
  uint64 POINT3D_ID)`` (``2^64 - 1``: no 3-D point);
* points3D.bin: ``uint64 n``; per point ``uint64 POINT3D_ID, double X Y Z, uint8 R G B,
  double ERROR, uint64 n_track, n_track x (uint32 IMAGE_ID, uint32 POINT2D_IDX)``.
"""

from __future__ import annotations

import os
import stat
import struct
from pathlib import Path

import numpy as np

from aerotri.errors import BlockFormatError
from aerotri.io.text import id_problem

MODELS = {0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4),
          3: ("RADIAL", 5), 4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12),
          7: ("FOV", 5), 8: ("SIMPLE_RADIAL_FISHEYE", 4), 9: ("RADIAL_FISHEYE", 5),
          10: ("THIN_PRISM_FISHEYE", 12), 11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16)}
"""COLMAP's camera models by MODEL_ID: name and number of parameters."""

SUPPORTED = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL")
NO_POINT = 2 ** 64 - 1
ID_MAX = 2 ** 63 - 1
UINT32_MAX = 2 ** 32 - 1
MAX_IMAGE_PX = 10 ** 6
"""Largest width or height of an image, pixels (the largest aerial sensors have ~3e4)."""

_CAMERA = struct.Struct("<IiQQ")
_IMAGE = struct.Struct("<I4d3dI")
_POINT = struct.Struct("<Q3d3BdQ")
_OBS = np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<u8")])
_MIN_CAMERA = _CAMERA.size + 3 * 8
_MIN_IMAGE = _IMAGE.size + 1 + 8
_MIN_POINT = _POINT.size


class _Reader:
    """A binary file read front to back; every read checked against what is left."""

    def __init__(self, path: Path):
        self.path = path
        self.file = str(path)
        try:
            st = os.stat(path)
            if not stat.S_ISREG(st.st_mode):
                raise BlockFormatError("not a regular file", self.file)
            self.raw = path.read_bytes()
            self.data = memoryview(self.raw)
        except FileNotFoundError:
            raise BlockFormatError(f"missing file {path.name} of the COLMAP model",
                                   self.file) from None
        except OSError as e:
            raise BlockFormatError(f"cannot read: {e}", self.file) from None
        self.pos = 0

    @property
    def left(self) -> int:
        return len(self.data) - self.pos

    def truncated(self, n: int, record: str):
        return BlockFormatError(f"truncated: {n} more bytes needed at byte {self.pos}, the "
                                f"file has {self.left}", self.file,
                                field=record, code="import.truncated")

    def unpack(self, st: struct.Struct, record: str):
        if st.size > self.left:
            raise self.truncated(st.size, record)
        out = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return out

    def count(self, min_size: int, what: str) -> int:
        """The record count at the start of the file, checked against the file's size."""
        (n,) = self.unpack(struct.Struct("<Q"), "the count of " + what)
        if n * min_size > self.left:
            raise BlockFormatError(f"the file announces {n} {what} of at least {min_size} "
                                   f"bytes each; only {self.left} bytes follow (truncated or "
                                   "not a COLMAP file)", self.file, field="count",
                                   code="import.truncated")
        return n

    def array(self, n: int, dtype, record: str) -> np.ndarray:
        size = n * np.dtype(dtype).itemsize
        if size > self.left:
            raise self.truncated(size, record)
        out = np.frombuffer(self.data, dtype, n, self.pos)
        self.pos += size
        return out

    def name(self, record: str) -> str:
        end = self.raw.find(b"\0", self.pos) - self.pos
        if end < 0:
            raise self.truncated(1, record + ": NAME (no terminating 0 byte)")
        raw = bytes(self.data[self.pos:self.pos + end])
        self.pos += end + 1
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise BlockFormatError(f"the name {raw[:40]!r} is not UTF-8 text", self.file,
                                   field=record + ": NAME") from None

    def end(self):
        if self.left:
            raise BlockFormatError(f"{self.left} bytes after the last record (a corrupt count "
                                   "or a file of another kind)", self.file,
                                   field="end of file", code="import.truncated")

    def bad(self, message: str, record: str):
        return BlockFormatError(message, self.file, field=record, code="import.out_of_range")


def _finite(r: _Reader, values, names, record):
    for v, n in zip(values, names):
        if not np.isfinite(v):
            raise r.bad(f"expected a finite number, got {v!r}", f"{record}: {n}")


def read_cameras_bin(path) -> dict:
    """cameras.bin: CAMERA_ID -> (MODEL, WIDTH, HEIGHT, params)."""
    r = _Reader(Path(path))
    cams = {}
    for k in range(r.count(_MIN_CAMERA, "cameras")):
        rec = f"camera record {k + 1}"
        cid, mid, w, h = r.unpack(_CAMERA, rec)
        rec = f"camera record {k + 1} (CAMERA_ID {cid})"
        if mid not in MODELS:
            raise r.bad(f"unknown camera MODEL_ID {mid}", f"{rec}: MODEL_ID")
        model, n_par = MODELS[mid]
        params = np.array(r.array(n_par, "<f8", rec + ": PARAMS"))
        if model not in SUPPORTED:
            raise r.bad(f"camera model {model} is not supported (aerotri has no distortion "
                        f"model beyond radial); supported: {', '.join(SUPPORTED)}",
                        f"{rec}: MODEL_ID")
        for v, n in ((w, "WIDTH"), (h, "HEIGHT")):
            if not 0 < v <= MAX_IMAGE_PX:
                raise r.bad(f"{n} {v} is not in 1..{MAX_IMAGE_PX} pixels", f"{rec}: {n}")
        _finite(r, params, [f"PARAMS[{i}]" for i in range(n_par)], rec)
        if cid in cams:
            raise r.bad(f"camera {cid} listed twice", f"{rec}: CAMERA_ID")
        cams[cid] = (model, int(w), int(h), params)
    r.end()
    if not cams:
        raise BlockFormatError("no camera in the model", r.file, code="import.empty")
    return cams


def read_images_bin(path, cams: dict):
    """images.bin: the columns of :class:`aerotri.exchange.colmap.ColmapModel` it gives."""
    r = _Reader(Path(path))
    ids, names, cam_ids, qt, obs_img, obs_uv, obs_p3 = [], [], [], [], [], [], []
    seen = set()
    for k in range(r.count(_MIN_IMAGE, "images")):
        rec = f"image record {k + 1}"
        iid, *pose, cid = r.unpack(_IMAGE, rec)
        rec = f"image record {k + 1} (IMAGE_ID {iid})"
        _finite(r, pose, ("QW", "QX", "QY", "QZ", "TX", "TY", "TZ"), rec)
        if abs(float(np.linalg.norm(pose[:4])) - 1.0) > 1e-6:
            raise r.bad("QW QX QY QZ must be a unit quaternion", f"{rec}: QW")
        if cid not in cams:
            raise r.bad(f"unknown camera {cid} (not in cameras.bin)", f"{rec}: CAMERA_ID")
        if iid in seen:
            raise r.bad(f"IMAGE_ID {iid} used twice", f"{rec}: IMAGE_ID")
        seen.add(iid)
        name = r.name(rec)
        why = id_problem(name) if name else "is empty"
        if why:
            raise BlockFormatError(f"photo name {name!r} {why}", r.file, field=f"{rec}: NAME",
                                   code="import.bad_name")
        (n2,) = r.unpack(struct.Struct("<Q"), rec + ": the count of POINTS2D")
        if n2 * _OBS.itemsize > r.left:
            raise r.truncated(n2 * _OBS.itemsize, f"{rec}: POINTS2D ({n2} announced)")
        pts = r.array(n2, _OBS, f"{rec}: POINTS2D")
        has3d = pts["id"] != NO_POINT
        p3 = pts["id"][has3d]
        if np.any(p3 > ID_MAX):
            raise r.bad(f"POINT3D_ID {int(p3[p3 > ID_MAX][0])} is beyond 2^63 - 1",
                        f"{rec}: POINTS2D[{int(np.flatnonzero(pts['id'] > ID_MAX)[0])}]")
        uv = np.column_stack([pts["x"][has3d], pts["y"][has3d]])
        if not np.all(np.isfinite(uv)):
            raise r.bad("POINTS2D must be finite", f"{rec}: POINTS2D")
        obs_img.append(np.full(len(p3), len(ids), np.int64))
        obs_uv.append(uv)
        obs_p3.append(p3.astype(np.int64))
        ids.append(iid)
        names.append(name)
        cam_ids.append(cid)
        qt.append(pose)
    r.end()
    if not ids:
        raise BlockFormatError("no image in the model", r.file, code="import.empty")
    return ids, names, cam_ids, qt, obs_img, obs_uv, obs_p3


def read_points3d_bin(path):
    """points3D.bin: POINT3D_IDs (each once) and their X, Y, Z."""
    r = _Reader(Path(path))
    n = r.count(_MIN_POINT, "points")
    p_ids = np.empty(n, np.int64)
    xyz = np.empty((n, 3))
    seen = set()
    for k in range(n):
        rec = f"point record {k + 1}"
        pid, x, y, z, _, _, _, _, n_track = r.unpack(_POINT, rec)
        rec = f"point record {k + 1} (POINT3D_ID {pid})"
        if pid > ID_MAX:
            raise r.bad(f"POINT3D_ID {pid} is beyond 2^63 - 1", f"{rec}: POINT3D_ID")
        if pid in seen:
            raise r.bad(f"point {pid} listed twice", f"{rec}: POINT3D_ID")
        seen.add(pid)
        _finite(r, (x, y, z), "XYZ", rec)
        if n_track * 8 > r.left:
            raise r.truncated(n_track * 8, f"{rec}: TRACK ({n_track} announced)")
        r.pos += n_track * 8
        p_ids[k], xyz[k] = pid, (x, y, z)
    r.end()
    return p_ids, xyz
