"""EXIF parsing: camera constant, pixel pitch, GPS and its accuracy class."""

import math

import numpy as np
import pytest

PIL = pytest.importorskip("PIL")
from PIL import Image, TiffImagePlugin  # noqa: E402

from aerotri.io.exif import (  # noqa: E402
    CONSUMER_SIGMA_XY_M,
    ExifError,
    dms_to_deg,
    list_images,
    pixel_pitch_mm,
    read_exif,
)

R = TiffImagePlugin.IFDRational


def _photo(path, size=(240, 180), gps=True, f35=20, fp=None, dop=None, fmt="JPEG"):
    ex = Image.Exif()
    ex[0x010F], ex[0x0110] = "DJI", "FC350"
    e = ex.get_ifd(0x8769)
    e[0x920A] = R(361, 100)
    e[0x9003] = "2015:10:16 13:23:16"
    if f35:
        e[0xA405] = f35
    if fp:
        e[0xA20E], e[0xA210], e[0xA002] = R(fp[0]), fp[1], fp[2]
    if gps:
        g = ex.get_ifd(0x8825)
        g[1], g[2] = "N", (R(41), R(32), R(549462, 10000))
        g[3], g[4] = "W", (R(83), R(41), R(551356, 10000))
        g[5], g[6] = b"\x00", R(1197, 10)
        if dop:
            g[11] = R(dop)
    Image.new("RGB", size, (90, 120, 60)).save(path, fmt, exif=ex)
    return path


def test_the_dji_exif_gives_f_pitch_from_the_35mm_equivalent_and_gps(tmp_path):
    e = read_exif(_photo(tmp_path / "DJI_0061.JPG"))
    assert (e.width_px, e.height_px, e.camera, e.photo_id) == (240, 180, "DJI FC350", "DJI_0061")
    assert e.f_mm == pytest.approx(3.61)
    # sensor diagonal 43.27 * 3.61 / 20 mm over the 300 px diagonal
    assert e.pixel_mm == pytest.approx(math.hypot(36, 24) * 3.61 / 20 / 300)
    assert e.pixel_source == "35mm_equivalent"
    assert e.lat_deg == pytest.approx(41 + 32 / 60 + 54.9462 / 3600)
    assert e.lon_deg == pytest.approx(-(83 + 41 / 60 + 55.1356 / 3600))
    assert e.alt_m == pytest.approx(119.7)
    assert e.sigma_xy_m == CONSUMER_SIGMA_XY_M  # no accuracy tag: a consumer receiver
    assert e.time_s is not None


def test_the_focal_plane_resolution_wins_and_is_scaled_to_the_stored_image(tmp_path):
    # 4000 px wide sensor at 1600 px/cm (6.25 um), stored 240 px wide: 1/60 of the width
    e = read_exif(_photo(tmp_path / "a.jpg", fp=(1600, 3, 4000)))
    assert e.pixel_source == "focal_plane"
    assert e.pixel_mm == pytest.approx(10.0 / 1600 * 4000 / 240)
    assert pixel_pitch_mm(240, 180, 3.61, None, None, None, None) == (None, "none")


def test_gps_dop_gives_the_sigma_and_a_tiff_without_camera_is_refused(tmp_path):
    assert read_exif(_photo(tmp_path / "a.jpg", dop=2)).sigma_xy_m == pytest.approx(5.0)
    # Pillow writes no EXIF sub-IFD into a TIFF: size and make/model only
    e = read_exif(_photo(tmp_path / "b.tif", gps=False, fmt="TIFF"))
    assert (e.width_px, e.camera, e.has_gps, e.f_mm) == (240, "DJI FC350", False, None)
    from aerotri.errors import AerotriError
    from aerotri.measure.options import MeasureOptions
    from aerotri.measure.run import cameras_of
    with pytest.raises(AerotriError, match="b.tif: the EXIF gives no focal length") as err:
        cameras_of([e], MeasureOptions())
    assert err.value.code == "measure.no_camera"
    # a camera file wins over (missing) EXIF
    cams = cameras_of([e], MeasureOptions(), {"DJI_FC350": {"f": 3.6, "pixel_size_mm": 0.002}})
    assert cams["DJI_FC350"].f_mm == 3.6 and cams["DJI_FC350"].pixel_mm == 0.002


def test_south_and_west_are_negative():
    assert dms_to_deg((10, 30, 0), "S") == -10.5
    assert dms_to_deg((10, 30, 0), "E") == 10.5
    assert dms_to_deg(("x", 1, 2), "N") is None


def test_a_file_that_is_no_image_is_refused_naming_it(tmp_path):
    bad = tmp_path / "x.jpg"
    bad.write_bytes(b"not a jpeg")
    with pytest.raises(ExifError, match="x.jpg: cannot read the image") as e:
        read_exif(bad)
    assert e.value.code == "measure.unreadable"
    with pytest.raises(ExifError) as e:
        list_images(tmp_path / "none")
    assert e.value.code == "measure.no_images"
    (tmp_path / "notes.txt").write_text("x")
    assert [p.name for p in list_images(tmp_path)] == ["x.jpg"]
    assert np.isfinite(dms_to_deg((1, 2, 3), "N"))
