"""The flight from the photographs' GNSS: a projected frame and the strips.

Positions go from WGS 84 (EXIF latitude, longitude, altitude) to the UTM zone pyproj
chooses for the block's centre (``EPSG:326zz`` north, ``EPSG:327zz`` south); heights stay
as the receiver gives them.

Strips from the track: the photos of each camera (a camera is one flight) in time order
(name order without times); the heading of every leg between successive photos; a strip is
a run of legs whose headings stay within ``turn_deg`` of the run's mean heading and whose
lengths stay below ``gap_factor`` times the median leg.  A run of one leg more than
``turn_deg`` off the flight's main axis (the length-weighted axial mean of the legs) is a
turn: its photos belong to the runs on either side.  Longer runs claim their photos first
(a photo where two runs meet goes to the longer); a photo in no run is a strip of its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.errors import AerotriError


@dataclass(frozen=True)
class Flight:
    """The photos in a projected frame.

    Attributes
    ----------
    crs : str
        ``"EPSG:32617"``: the UTM zone of the block's centre.
    xyz_m : ndarray, shape (n, 3)
        Easting, northing, height of each photo's GNSS position, m.
    """

    crs: str
    xyz_m: np.ndarray


def utm_crs(lon_deg: float, lat_deg: float) -> str:
    """The WGS 84 UTM zone of a point, as ``EPSG:326zz``/``EPSG:327zz`` (pyproj's choice)."""
    from pyproj.aoi import AreaOfInterest
    from pyproj.database import query_utm_crs_info

    info = query_utm_crs_info(datum_name="WGS 84", area_of_interest=AreaOfInterest(
        west_lon_degree=lon_deg, south_lat_degree=lat_deg, east_lon_degree=lon_deg,
        north_lat_degree=lat_deg))
    if not info:
        raise AerotriError(f"no UTM zone for longitude {lon_deg}, latitude {lat_deg}",
                           code="measure.no_crs")
    return f"{info[0].auth_name}:{info[0].code}"


def project(lon_deg, lat_deg, alt_m, crs: str | None = None) -> Flight:
    """GNSS positions (degrees, m) to ``crs`` (default: the UTM zone of their centre)."""
    import pyproj

    lon, lat, alt = (np.asarray(v, float) for v in (lon_deg, lat_deg, alt_m))
    crs = crs or utm_crs(float(np.median(lon)), float(np.median(lat)))
    t = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    e, n = t.transform(lon, lat)
    return Flight(crs=crs, xyz_m=np.column_stack([e, n, alt]))


def _runs(xy: np.ndarray, turn_deg: float, gap_factor: float) -> list[list[int]]:
    """Runs of leg indices (leg i joins photo i and i + 1) of one camera's track."""
    legs = np.diff(xy, axis=0)
    if len(legs) == 0:
        return []
    length = np.hypot(legs[:, 0], legs[:, 1])
    heading = np.arctan2(legs[:, 1], legs[:, 0])
    gap = gap_factor * max(float(np.median(length)), 1e-9)
    runs: list[list[int]] = []
    cur: list[int] = []
    for i in range(len(legs)):
        ok = length[i] <= gap
        if cur and ok:
            mean = np.angle(np.mean(np.exp(1j * heading[cur])))
            ok = abs(np.angle(np.exp(1j * (heading[i] - mean)))) <= np.radians(turn_deg)
        if cur and not ok:
            runs.append(cur)
            cur = []
        if length[i] <= gap:
            cur.append(i)
    if cur:
        runs.append(cur)
    return runs


def _axis_offset(xy: np.ndarray, runs) -> np.ndarray:
    """Angle of each run's mean heading from the flight's main axis (mod 180 deg), rad."""
    legs = np.diff(xy, axis=0)
    length = np.hypot(legs[:, 0], legs[:, 1])
    heading = np.arctan2(legs[:, 1], legs[:, 0])
    axis = 0.5 * np.angle(np.sum(length * np.exp(2j * heading)))
    mean = np.array([np.angle(np.mean(np.exp(1j * heading[r]))) for r in runs])
    return np.abs(0.5 * np.angle(np.exp(2j * (mean - axis))))


def strips_from_track(xy_m, order, turn_deg: float = 30.0,
                      gap_factor: float = 3.0) -> list[list[int]]:
    """Strips (lists of photo indices in flight order) of one flight (module docstring).

    Parameters
    ----------
    xy_m : ndarray, shape (n, 2)
        Plan positions of all photos, m.
    order : sequence of int
        The photos of this flight in time order (indices into ``xy_m``).
    """
    order = list(order)
    xy = np.asarray(xy_m, float)[order]
    runs = _runs(xy, turn_deg, gap_factor)
    if runs:
        off = _axis_offset(xy, runs)
        # a run of one leg across the main axis is a turn; longer runs claim photos first
        keep = [k for k, r in enumerate(runs) if len(r) >= 2 or off[k] <= np.radians(turn_deg)]
        keep.sort(key=lambda k: (-len(runs[k]), off[k]))
        runs = [runs[k] for k in keep]
    taken = np.zeros(len(order), bool)
    strips: list[list[int]] = []
    for r in runs:
        photos = [k for k in range(r[0], r[-1] + 2) if not taken[k]]
        taken[photos] = True
        if photos:
            strips.append(photos)
    # photos left (at turns): each a strip of its own
    strips += [[int(k)] for k in np.flatnonzero(~taken)]
    strips.sort(key=lambda s: s[0])
    return [[order[k] for k in s] for s in strips]
