"""What a photograph says about itself: camera and GNSS position from its EXIF (Pillow).

Camera constant: EXIF ``FocalLength`` (mm).  Pixel pitch, in this order: the EXIF focal
plane resolution (``FocalPlaneXResolution`` with ``FocalPlaneResolutionUnit``; given for
the EXIF image width, so scaled to the stored image), else the 35 mm equivalent focal length
(``FocalLengthIn35mmFilm``: the sensor diagonal is ``43.27 mm * f / f35``, spread over the
image diagonal in pixels; the 35 mm equivalent is a property of the frame, so a downscaled
copy still gives the right pitch for its own pixels).  The image size is the stored one
(``Image.size``), never the EXIF width and height fields, which downscaling tools leave
as they were.

GNSS: ``GPSLatitude``/``GPSLongitude`` (degrees, minutes, seconds with their N/S, E/W
references) and ``GPSAltitude`` (``GPSAltitudeRef`` 1 = below sea level).  Its precision
from the EXIF accuracy class: ``GPSHPositioningError`` (m) when given, else ``GPSDOP`` times
a consumer receiver's 2.5 m UERE, else the class of an autonomous consumer receiver
(:data:`CONSUMER_SIGMA_XY_M`, :data:`CONSUMER_SIGMA_Z_M`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from aerotri.errors import AerotriError

FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)  # 43.27 mm: the 35 mm equivalent's frame
CONSUMER_SIGMA_XY_M = 3.0   # autonomous single-frequency GNSS of a consumer drone, 1 sigma
CONSUMER_SIGMA_Z_M = 5.0    # (barometric or GNSS height)
UERE_M = 2.5                # user equivalent range error of a code receiver: sigma = DOP * UERE
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".tif", ".tiff")

_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 1e-3}  # FocalPlaneResolutionUnit: inch, cm, mm, um

# EXIF tag numbers (Pillow's ExifTags names, kept here so that the parser reads plainly)
_EXIF_IFD, _GPS_IFD = 0x8769, 0x8825
_MAKE, _MODEL, _DATETIME = 0x010F, 0x0110, 0x0132
_FOCAL, _FOCAL35, _DATETIME_ORIGINAL = 0x920A, 0xA405, 0x9003
_FP_XRES, _FP_UNIT, _EXIF_WIDTH = 0xA20E, 0xA210, 0xA002
_GPS_LAT_REF, _GPS_LAT, _GPS_LON_REF, _GPS_LON, _GPS_ALT_REF, _GPS_ALT = 1, 2, 3, 4, 5, 6
_GPS_DOP, _GPS_HPOS_ERROR = 11, 31


class ExifError(AerotriError):
    """A photograph that cannot be read, or whose EXIF cannot give what is needed."""

    def __init__(self, message: str, code: str = "measure.unreadable"):
        super().__init__(message, code=code)


@dataclass(frozen=True)
class PhotoExif:
    """One photograph as its file describes it (None: the EXIF does not say).

    Attributes
    ----------
    name : str
        File name (the photo id is its stem).
    width_px, height_px : int
        Stored image size.
    camera : str
        EXIF make and model (``"DJI FC350"``), ``"unknown"`` without them.
    f_mm : float or None
        EXIF focal length, mm.
    pixel_mm : float or None
        Pixel pitch of the stored image, mm.
    pixel_source : str
        ``"focal_plane"``, ``"35mm_equivalent"`` or ``"none"``.
    lat_deg, lon_deg, alt_m : float or None
        EXIF GPS (WGS 84 degrees; altitude m as the receiver gives it).
    sigma_xy_m, sigma_z_m : float
        Precision of the GPS position from its EXIF accuracy class (module docstring).
    time_s : float or None
        Exposure time, seconds since the epoch (EXIF DateTimeOriginal, local time).
    """

    name: str
    width_px: int
    height_px: int
    camera: str
    f_mm: float | None
    pixel_mm: float | None
    pixel_source: str
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None
    sigma_xy_m: float
    sigma_z_m: float
    time_s: float | None

    @property
    def photo_id(self) -> str:
        return Path(self.name).stem

    @property
    def has_gps(self) -> bool:
        return self.lat_deg is not None and self.lon_deg is not None


def _num(v) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return x if math.isfinite(x) else None


def _text(v) -> str:
    if isinstance(v, bytes):
        v = v.decode("ascii", "replace")
    return str(v or "").replace("\x00", "").strip()


def dms_to_deg(dms, ref) -> float | None:
    """Degrees from EXIF (degrees, minutes, seconds) and a reference (S and W negative)."""
    try:
        d, m, s = (float(x) for x in dms)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    val = d + m / 60.0 + s / 3600.0
    return -val if _text(ref).upper() in ("S", "W") else val


def pixel_pitch_mm(width_px: int, height_px: int, f_mm, f35_mm, fp_xres, fp_unit,
                   exif_width) -> tuple[float | None, str]:
    """The stored image's pixel pitch in mm and where it came from (module docstring)."""
    res, unit_mm = _num(fp_xres), _UNIT_MM.get(int(fp_unit or 2), None)
    if res and res > 0 and unit_mm:
        pitch = unit_mm / res  # for the EXIF width: a downscaled copy has larger pixels
        ew = _num(exif_width)
        if ew and ew > 0 and max(width_px, height_px) > 0:
            pitch *= max(ew, 1.0) / float(width_px if abs(ew - width_px) < abs(ew - height_px)
                                          else height_px)
        return pitch, "focal_plane"
    f, f35 = _num(f_mm), _num(f35_mm)
    if f and f35 and f > 0 and f35 > 0:
        diag_mm = FULL_FRAME_DIAGONAL_MM * f / f35
        return diag_mm / math.hypot(width_px, height_px), "35mm_equivalent"
    return None, "none"


def _gps_sigmas(gps: dict) -> tuple[float, float]:
    herr = _num(gps.get(_GPS_HPOS_ERROR))
    if herr and herr > 0:
        return herr, 1.5 * herr
    dop = _num(gps.get(_GPS_DOP))
    if dop and dop > 0:
        return dop * UERE_M, 1.5 * dop * UERE_M
    return CONSUMER_SIGMA_XY_M, CONSUMER_SIGMA_Z_M


def _time(exif: dict, base: dict) -> float | None:
    stamp = _text(exif.get(_DATETIME_ORIGINAL) or base.get(_DATETIME))
    try:
        return datetime.strptime(stamp, "%Y:%m:%d %H:%M:%S").timestamp()
    except ValueError:
        return None


def read_exif(path) -> PhotoExif:
    """Read one photograph's size, camera and GPS.

    Raises
    ------
    ExifError
        The file is no image Pillow can open (naming the file and the likely cause).
    """
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    try:
        with Image.open(p) as im:
            width, height = im.size
            base = im.getexif()
            # a TIFF may hold the EXIF tags in its first IFD: the sub-IFD wins
            exif = {**dict(base), **dict(base.get_ifd(_EXIF_IFD))}
            gps = dict(base.get_ifd(_GPS_IFD))
    except (OSError, UnidentifiedImageError, ValueError) as e:
        raise ExifError(f"{p}: cannot read the image ({e}) (likely cause: not a JPEG or "
                        f"TIFF photograph, or a truncated file)", code="measure.unreadable") from e
    f = _num(exif.get(_FOCAL))
    pitch, source = pixel_pitch_mm(width, height, f, exif.get(_FOCAL35), exif.get(_FP_XRES),
                                   exif.get(_FP_UNIT), exif.get(_EXIF_WIDTH))
    camera = " ".join(t for t in (_text(base.get(_MAKE)), _text(base.get(_MODEL))) if t)
    lat = dms_to_deg(gps.get(_GPS_LAT), gps.get(_GPS_LAT_REF)) if _GPS_LAT in gps else None
    lon = dms_to_deg(gps.get(_GPS_LON), gps.get(_GPS_LON_REF)) if _GPS_LON in gps else None
    alt = _num(gps.get(_GPS_ALT))
    if alt is not None and gps.get(_GPS_ALT_REF) in (1, b"\x01"):
        alt = -alt
    sxy, sz = _gps_sigmas(gps)
    return PhotoExif(name=p.name, width_px=int(width), height_px=int(height),
                     camera=camera or "unknown", f_mm=f, pixel_mm=pitch, pixel_source=source,
                     lat_deg=lat, lon_deg=lon, alt_m=alt, sigma_xy_m=sxy, sigma_z_m=sz,
                     time_s=_time(exif, base))


def list_images(folder) -> list[Path]:
    """The JPEG and TIFF files of a folder, sorted by name (or one file)."""
    p = Path(folder)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise ExifError(f"{p}: no such folder of photographs", code="measure.no_images")
    files = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ExifError(f"{p}: no JPEG or TIFF photographs in this folder (looked for "
                        f"{', '.join(IMAGE_SUFFIXES)})", code="measure.no_images")
    return files
