"""Photographs of a textured terrain rendered through a pinhole camera with known orientations.

The truth of :mod:`test_simulated_images`: a terrain surface ``Z(E, N)`` in UTM zone 17N
(EPSG:32617) carrying a seeded multi-scale noise texture, two serpentine strips of nadir
photos with small random tilts, each pixel rendered by intersecting its ray with the
surface (:func:`render`), and JPEGs written with the EXIF ``aerotri measure`` reads (focal
length, focal-plane resolution, GPS position with its accuracy, exposure time).

Conventions as aerotri's (docs/conventions.md): photo x along the flight, y to its left,
the ray ``R (x, y, -f)`` with R photo -> ground; the pixel whose centre is at column
``j + 0.5``, row ``i + 0.5`` lies at ``x = (j + 0.5 - W/2) p``, ``y = (H/2 - i - 0.5) p``
(:func:`aerotri.camera.interior.pixel_to_photo`'s ``(column - W/2) p``, ``(H/2 - row) p``
with COLMAP's pixel centres at half-integers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter, map_coordinates

CRS = "EPSG:32617"
E0, N0 = 300_000.0, 4_600_000.0          # south-west corner of the textured ground, m
CELL_M = 0.1                              # texture raster cell, m
EXTENT_M = (190.0, 130.0)                 # textured ground, east and north, m


@dataclass(frozen=True)
class Scene:
    """The truth: camera, photos (ids, R photo -> ground, centres in the CRS) and texture."""

    f_mm: float
    pixel_mm: float
    width_px: int
    height_px: int
    photo_ids: tuple
    R: np.ndarray                         # (n, 3, 3)
    C_m: np.ndarray                       # (n, 3), E N Z
    strips: tuple                         # strip -> photo ids in flight order
    texture: np.ndarray                   # (rows north, cols east), 0..1

    def terrain_z(self, e, n) -> np.ndarray:
        """Terrain height at (E, N), m: gentle hills of about 6 m over the block."""
        x, y = (np.asarray(e, float) - E0) / 40.0, (np.asarray(n, float) - N0) / 30.0
        return 200.0 + 3.0 * np.sin(x) * np.cos(0.8 * y) + 1.5 * np.sin(0.5 * x + y)


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _small_tilt(rng, sigma_rad):
    w, p = rng.normal(0.0, sigma_rad, 2)
    rx = np.array([[1, 0, 0], [0, np.cos(w), -np.sin(w)], [0, np.sin(w), np.cos(w)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    return rx @ ry


def make_scene(seed: int = 7, photos_per_strip: int = 5, width_px: int = 480,
               height_px: int = 360) -> Scene:
    """Two east-west strips (east, then back west) of nadir photos at 100 m above the
    ground: 70 % forward and 40 % side overlap, tilts of 1 degree (1 sigma), kappa
    within 2 degrees of the flight heading."""
    rng = np.random.default_rng(seed)
    f, p = 8.0, 0.01                       # mm: GSD 0.125 m at 100 m
    foot_e, foot_n = width_px * p / f * 100.0, height_px * p / f * 100.0
    base, gap = 0.3 * foot_e, 0.6 * foot_n
    ids, R, C, strips = [], [], [], []
    for s in range(2):
        east = s % 2 == 0
        row = []
        for k in range(photos_per_strip):
            i = k if east else photos_per_strip - 1 - k
            e = E0 + 45.0 + i * base + rng.normal(0, 0.5)
            n = N0 + 40.0 + s * gap + rng.normal(0, 0.5)
            heading = (0.0 if east else np.pi) + rng.normal(0, np.radians(1.0))
            pid = f"IMG_{s + 1}{k + 1:02d}"
            ids.append(pid)
            row.append(pid)
            R.append(_rot_z(heading) @ _small_tilt(rng, np.radians(1.0)))
            C.append([e, n, 300.0 + rng.normal(0, 0.3)])
        strips.append(tuple(row))
    shape = (int(EXTENT_M[1] / CELL_M), int(EXTENT_M[0] / CELL_M))
    fine = gaussian_filter(rng.normal(size=shape), 1.5)
    coarse = gaussian_filter(rng.normal(size=shape), 8.0)
    tex = fine / fine.std() + 0.6 * coarse / coarse.std()
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    return Scene(f, p, width_px, height_px, tuple(ids), np.array(R), np.array(C),
                 tuple(strips), tex)


def render(scene: Scene, i: int, rng=None) -> np.ndarray:
    """Photo ``i`` as a (rows, columns) uint8 image: every pixel's ray intersected with the
    terrain (fixed-point iteration on the height) and the texture sampled bilinearly."""
    w, h, p, f = scene.width_px, scene.height_px, scene.pixel_mm, scene.f_mm
    col, row = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    xy = np.stack([(col - w / 2) * p, (h / 2 - row) * p, np.full(col.shape, -f)], axis=-1)
    d = xy @ scene.R[i].T                                   # rays in the ground frame
    c = scene.C_m[i]
    z = np.full(col.shape, 200.0)
    for _ in range(8):                                     # converges to < 1 mm
        t = (z - c[2]) / d[..., 2]
        e, n = c[0] + t * d[..., 0], c[1] + t * d[..., 1]
        z = scene.terrain_z(e, n)
    grey = map_coordinates(scene.texture, [(n - N0) / CELL_M - 0.5, (e - E0) / CELL_M - 0.5],
                           order=1, mode="nearest")
    img = 30.0 + 195.0 * grey
    if rng is not None:
        img = img + rng.normal(0.0, 1.5, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _dms(deg):
    from PIL.TiffImagePlugin import IFDRational as R

    a = abs(deg)
    d = int(a)
    m = int((a - d) * 60)
    s = (a - d - m / 60) * 3600
    return (R(d), R(m), R(int(round(s * 1e6)), 1_000_000))


def write_photos(scene: Scene, folder, seed: int = 1, gps_sigma_m: float = 0.05) -> None:
    """JPEGs of every photo with EXIF: FC-like make and model, focal length, focal-plane
    resolution (pixels per cm), GPS latitude, longitude and altitude of the centre with
    ``GPSHPositioningError = gps_sigma_m``, one second between exposures."""
    from PIL import Image
    from PIL.TiffImagePlugin import IFDRational as R
    from pyproj import Transformer

    to_geo = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    rng = np.random.default_rng(seed)
    for i, pid in enumerate(scene.photo_ids):
        lon, lat = to_geo.transform(scene.C_m[i, 0], scene.C_m[i, 1])
        ex = Image.Exif()
        ex[0x010F], ex[0x0110] = "SIM", "PINHOLE8"
        e = ex.get_ifd(0x8769)
        e[0x920A] = R(int(scene.f_mm * 1000), 1000)
        e[0xA20E], e[0xA210], e[0xA002] = R(int(round(10.0 / scene.pixel_mm))), 3, \
            scene.width_px
        e[0x9003] = f"2026:01:01 12:{i // 60:02d}:{i % 60:02d}"
        g = ex.get_ifd(0x8825)
        g[1], g[2] = ("N" if lat >= 0 else "S"), _dms(lat)
        g[3], g[4] = ("E" if lon >= 0 else "W"), _dms(lon)
        g[5], g[6] = b"\x00", R(int(round(scene.C_m[i, 2] * 1000)), 1000)
        g[31] = R(int(round(gps_sigma_m * 1000)), 1000)
        Image.fromarray(render(scene, i, rng)).save(folder / f"{pid}.JPG", "JPEG",
                                                    quality=95, exif=ex)
