"""Ground coordinate reference systems and the local topocentric frame.

Every adjustment of aerotri runs in local Cartesian metres.  When a block gives its ground
coordinates in a CRS (``[ground] crs`` in block.toml, or ``--crs``), this module moves them
into a local topocentric frame and moves results back; pyproj does all the geodesy.

How the pipeline uses it (:func:`aerotri.pipeline.frame.localize` moves a whole block)::

    from aerotri.pipeline.frame import localize
    local_block, frame = localize(block, crs_override=crs_option)   # crs_option may be None
    ...  # every adjustment runs on local_block (crs=None, ENU metres)
    XYZ_crs = frame.to_crs(XYZ_local)                 # (n, 3) results back in the CRS
    dXYZ_m = frame.differences(XYZ_local, XYZ_known)  # check points, CRS axes, metres
    # or, with aerotri.accuracy: d = point_differences(ids, XYZ_local, local_block.ground)
    d = frame.crs_point_differences(d, block.ground)  # same object, in the CRS

Without a CRS ``localize`` returns the block unchanged and an identity frame, so the same
code serves local blocks.  For the simulator, :func:`georeference_truth` writes true local
coordinates of a simulated block in a real CRS (and :meth:`LocalFrame.opk_to_crs` its
angles); :meth:`LocalFrame.local_at_height` puts terrain heights on the curved earth.
``describe_crs`` is what ``aerotri info`` shows (name, datum, ellipsoid, axes, units).

The local frame (exact, no linear approximation)
------------------------------------------------
``LocalFrame`` is the east-north-up (ENU) frame tangent to the ellipsoid of the CRS's datum
at an origin (the block centre).  A CRS point (X, Y, Z) (always easting/longitude first,
``always_xy=True``) goes

1. to geodetic (lon, lat, h) on the CRS's own datum with a pyproj ``Transformer`` from the
   CRS (made 3D) to the geographic 3D CRS of its datum: the inverse map projection, and for
   a compound CRS the vertical datum's geoid model (grid); no datum shift happens;
2. to geocentric (x, y, z) of that datum (pyproj, the geocentric CRS of the datum);
3. to ENU by the rigid motion ``enu = R0 @ (xyz - xyz0)``, where ``xyz0`` is the origin's
   geocentric position and ``R0`` has rows east, north, up at the origin's (lon0, lat0).

``to_crs`` runs the same steps backwards.  Both directions are exact to the floating point
of the geocentric coordinates (round trip < 1e-6 m / 1e-10 degree).

Z of a 2D CRS is the height over the CRS's ellipsoid in metres (PROJ's 3D promotion of a 2D
CRS; also for a CRS in feet).  A compound CRS (e.g. ``EPSG:32632+5773``) has heights above
its vertical datum; they are converted to ellipsoidal heights when PROJ has the geoid grid,
otherwise :class:`CRSError` names the grid that is missing and what to do.

Partial control (NaN coordinates)
---------------------------------
The ENU conversion mixes axes, so a point whose X, Y or Z is unknown needs a value for it
to be converted.  Rule (the same for ``to_local`` and ``to_crs``): a missing coordinate is
filled from ``fill`` (default: the origin's coordinate), the row is converted, and the
output columns that correspond to missing input columns (0-1 horizontal, 2 vertical) are
set back to NaN.  Accuracy of what is returned:

* vertical-only point (X, Y missing), returned Up: error ``~ (d^2 - d'^2) / 2R`` where d is
  the true and d' the assumed distance from the origin: with the default fill (origin's
  X, Y) this is the full curvature drop, 7.8 m at 10 km.  Give its approximate position
  (``localize(..., approx=...)`` from a first adjustment): an error e in the assumed
  position gives ``d e / R``, 1.6 mm for e = 1 m at d = 10 km.
* horizontal-only point (Z missing), returned E, N: error ``|h - h_fill| d / R``, where the
  fill height is the origin's (mean control height); 0.16 m for 100 m of relief at 10 km,
  1.6 mm for 1 m.  Again a first adjustment's height makes it exact.

Angles, scale
-------------
Exterior orientation angles in a CRS are taken with respect to the CRS's axes at the
photo: grid east, grid north (meridian convergence applied) and the ellipsoid normal.
:meth:`LocalFrame.rotation_crs_to_local` gives that rotation; :meth:`LocalFrame.opk_to_local`
and :meth:`LocalFrame.opk_to_crs` convert omega-phi-kappa.  :meth:`LocalFrame.scale_factor`
and :meth:`LocalFrame.convergence` give the projection's point scale factor and meridian
convergence (see ``docs/crs.md`` for the numbers).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from aerotri.errors import AerotriError
from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix, rot_z

__all__ = ["CRSError", "LocalFrame", "curvature_drop_m", "describe_crs", "georeference_truth",
           "resolve_crs"]


class CRSError(AerotriError, ValueError):
    """A ground CRS cannot be used: unknown, malformed, unsupported, or a grid is missing."""

    code = "crs.invalid"


_HINT = ("give an EPSG code (e.g. 'EPSG:28404', 'EPSG:32637', 'EPSG:4326'), a WKT string, a "
         "PROJ string or a PROJJSON text; omit the CRS for local Cartesian metres")


def resolve_crs(user_input):
    """The pyproj CRS of a ``[ground] crs`` value or ``--crs`` option.

    Parameters
    ----------
    user_input : str, int, pyproj.CRS or None
        Anything ``pyproj.CRS.from_user_input`` accepts.  None or an empty string means
        no CRS (local Cartesian metres).

    Returns
    -------
    pyproj.CRS or None

    Raises
    ------
    CRSError
        Unknown or malformed input (the message names it), or a CRS that has no easting
        and northing (geocentric, vertical-only, engineering).
    """
    from pyproj import CRS
    from pyproj.exceptions import CRSError as ProjCRSError

    if user_input is None or (isinstance(user_input, str) and not user_input.strip()):
        return None
    try:
        crs = CRS.from_user_input(user_input)
    except (ProjCRSError, TypeError, ValueError) as e:
        cause = str(e).split("(Internal Proj Error:")[-1].strip(" )") or str(e)
        raise CRSError(f"unknown or malformed CRS {str(user_input)!r} ({cause}); {_HINT}") from e
    name = f"{str(user_input)!r} ({crs.name})"
    if crs.is_geocentric:
        raise CRSError(f"CRS {name} is geocentric; aerotri needs easting/longitude, "
                       "northing/latitude and height: use the datum's projected or geographic "
                       "CRS (e.g. 'EPSG:4979' for WGS 84 with ellipsoidal heights)")
    if crs.is_vertical and not crs.is_compound:
        raise CRSError(f"CRS {name} is vertical only; give a compound CRS such as "
                       f"'EPSG:32637+{crs.to_epsg() or 5773}' or a horizontal CRS")
    if crs.geodetic_crs is None:
        raise CRSError(f"CRS {name} is not tied to the earth ({crs.type_name}); for local "
                       "Cartesian metres omit the CRS")
    return crs


def describe_crs(user_input) -> dict:
    """What ``aerotri info`` shows of a CRS: name, type, datum, ellipsoid, axes and units.

    Returns a JSON-ready dict; ``{"name": None}`` without a CRS.
    """
    crs = resolve_crs(user_input)
    if crs is None:
        return {"name": None, "type": "local Cartesian", "units": ["metre"] * 3}
    axes = _axes_xy(crs)
    ell = crs.ellipsoid
    return {
        "name": crs.name,
        "epsg": crs.to_epsg(),
        "type": crs.type_name,
        "datum": crs.datum.name if crs.datum is not None else crs.geodetic_crs.datum.name,
        "ellipsoid": None if ell is None else {
            "name": ell.name, "a_m": ell.semi_major_metre,
            "inverse_flattening": ell.inverse_flattening},
        "axes": [a.name for a in axes],
        "units": [a.unit_name for a in axes],
        "vertical": (crs.sub_crs_list[1].name if crs.is_compound and len(crs.sub_crs_list) > 1
                     else "ellipsoidal height"),
    }


# -- pyproj plumbing ------------------------------------------------------------------

def _to_3d(crs):
    """The CRS with a height axis (2D CRSs get PROJ's ellipsoidal height in metres)."""
    if crs.is_compound or len(crs.axis_info) >= 3:
        return crs
    return crs.to_3d()


def _axes_xy(crs):
    """Axis descriptions in aerotri's order (east/longitude, north/latitude, height)."""
    axes = list(_to_3d(crs).axis_info)
    if axes[0].direction.lower() in ("north", "south"):
        axes[0], axes[1] = axes[1], axes[0]
    return axes


def _geocentric_of(geodetic):
    """Geocentric CRS of the datum (or datum ensemble) of a geodetic CRS."""
    from pyproj import CRS

    j = geodetic.to_json_dict()
    for k in ("id", "ids", "usages", "area", "bbox", "scope", "remarks"):
        j.pop(k, None)
    j["type"] = "GeodeticCRS"
    j["name"] = f"{geodetic.name} (geocentric)"
    j["coordinate_system"] = {
        "subtype": "Cartesian",
        "axis": [{"name": f"Geocentric {a}", "abbreviation": a, "direction": f"geocentric{a}",
                  "unit": "metre"} for a in "XYZ"]}
    return CRS.from_json_dict(j)


def _missing_grid_message(crs, src, dst):
    """Explain why no exact transformation from ``src`` to ``dst`` is available."""
    from pyproj.exceptions import ProjError
    from pyproj.transformer import TransformerGroup

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            group = TransformerGroup(src, dst, always_xy=True)
            unavailable = group.unavailable_operations
        except ProjError:  # pragma: no cover - pyproj failing to even list operations
            unavailable = []
    grids = []
    for op in unavailable:
        for g in op.grids:
            if not g.available:
                grids.append(g.short_name + (f" ({g.url})" if g.url else ""))
    horiz = crs.sub_crs_list[0] if crs.is_compound else crs
    horiz_code = horiz.to_epsg()
    horiz_txt = f"'EPSG:{horiz_code}'" if horiz_code else f"'{horiz.name}'"
    vert = (f"heights above {crs.sub_crs_list[1].name}"
            if crs.is_compound and len(crs.sub_crs_list) > 1 else "its heights")
    if grids:
        uniq = list(dict.fromkeys(grids))
        return (f"CRS {crs.name!r}: converting {vert} to ellipsoidal heights needs the "
                f"grid {' or '.join(uniq)}, which this PROJ installation does not have; "
                "install it (e.g. `projsync --file <grid>` or PROJ_NETWORK=ON), or give "
                f"ellipsoidal heights with the horizontal CRS {horiz_txt}")
    return (f"CRS {crs.name!r}: PROJ knows no transformation from {vert} to heights "
            f"over the ellipsoid of {crs.geodetic_crs.name}; give ellipsoidal heights with the "
            f"horizontal CRS {horiz_txt} (heights above the geoid used as ellipsoidal heights "
            "are off by the geoid undulation, whose constant part is harmless but whose slope "
            "over the block tilts it)")


def _geodetic_transformer(crs):
    """Transformer CRS (3D, always_xy) -> geographic 3D (lon, lat, h) of the same datum."""
    from pyproj import Transformer
    from pyproj.exceptions import ProjError

    src = _to_3d(crs)
    dst = crs.geodetic_crs.to_3d()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t = Transformer.from_crs(src, dst, always_xy=True, allow_ballpark=False,
                                     only_best=True)
    except ProjError as e:
        raise CRSError(_missing_grid_message(crs, src, dst)) from e
    # A ballpark step would silently drop the geoid: refuse it.
    if "ballpark" in t.description.lower():
        raise CRSError(_missing_grid_message(crs, src, dst))
    return t


def _run(transformer, crs, *coords, inverse=False):
    """``transformer.transform`` with errcheck; PROJ failures become CRSError."""
    from pyproj.exceptions import ProjError

    try:
        return transformer.transform(*coords, direction="INVERSE" if inverse else "FORWARD",
                                     errcheck=True)
    except ProjError as e:
        raise CRSError(f"cannot convert coordinates in {crs.name!r}: {e} (a point outside "
                       "the CRS's area or its grid?)") from e


def _enu_rows(lon_rad, lat_rad):
    """Rotation geocentric -> ENU at (lon, lat): rows east, north, up. Shape (..., 3, 3)."""
    sl, cl = np.sin(lon_rad), np.cos(lon_rad)
    sp, cp = np.sin(lat_rad), np.cos(lat_rad)
    z = np.zeros_like(sl)
    return np.stack([np.stack([-sl, cl, z], -1),
                     np.stack([-sp * cl, -sp * sl, cp], -1),
                     np.stack([cp * cl, cp * sl, sp], -1)], -2)


def _as_points(a, name):
    arr = np.array(a, dtype=float, copy=True)
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {np.shape(a)}")
    return arr


def _fill_missing(xyz, fill):
    """Fill NaN coordinates from ``fill`` ((3,) or (n, 3)); return the filled copy and the
    masks of rows with missing horizontal and missing vertical coordinates."""
    fill = np.broadcast_to(np.asarray(fill, float), xyz.shape)
    miss_h = np.any(np.isnan(xyz[:, :2]), axis=1)
    miss_v = np.isnan(xyz[:, 2])
    out = xyz.copy()
    out[miss_h, :2] = fill[miss_h, :2]
    out[miss_v, 2] = fill[miss_v, 2]
    return out, miss_h, miss_v


def _renan(out, miss_h, miss_v):
    out[miss_h, :2] = np.nan
    out[miss_v, 2] = np.nan
    return out


def curvature_drop_m(d_m, R_m=6_371_000.0):
    """Drop of the ellipsoid below the tangent plane at distance d: ``R - sqrt(R^2 - d^2)``
    (about ``d^2 / 2R``), metres.  d_m : array_like."""
    d = np.asarray(d_m, float)
    return R_m - np.sqrt(R_m * R_m - d * d)


# -- the frame ------------------------------------------------------------------------

class LocalFrame:
    """Local topocentric ENU frame at an origin, for one ground CRS.

    Build with :meth:`at` (origin in CRS coordinates), :meth:`from_geodetic` (origin in
    lon/lat/h of the CRS's datum) or :meth:`identity` (no CRS).  Instances are immutable.

    Attributes
    ----------
    crs : pyproj.CRS or None
    origin_crs : ndarray, shape (3,)
        Origin in CRS coordinates (X easting/longitude, Y northing/latitude, Z).
    origin_lonlat_h : ndarray, shape (3,)
        Origin in degrees and metres of the ellipsoidal height (datum of the CRS).
    """

    def __init__(self, crs, origin_crs, _geodetic=None, _geocentric=None):
        self.crs = crs
        self._geo = _geodetic
        self._cart = _geocentric
        if crs is None:
            self.origin_crs = np.zeros(3)
            self.origin_lonlat_h = np.full(3, np.nan)
            self._R0 = np.eye(3)
            self._xyz0 = np.zeros(3)
        else:
            o = np.asarray(origin_crs, float).reshape(3)
            if not np.all(np.isfinite(o)):
                raise CRSError(f"the local frame origin must be finite, got {o.tolist()}")
            lon, lat, h = _run(self._geo, crs, o[0], o[1], o[2])
            self.origin_crs = o
            self.origin_lonlat_h = np.array([lon, lat, h], float)
            self._xyz0 = np.array(_run(self._cart, crs, lon, lat, h), float)
            self._R0 = _enu_rows(np.radians(lon), np.radians(lat))
        for a in (self.origin_crs, self.origin_lonlat_h, self._R0, self._xyz0):
            a.flags.writeable = False

    # constructors
    @classmethod
    def identity(cls):
        """No CRS: local Cartesian metres, every conversion is the identity."""
        return cls(None, None)

    @classmethod
    def at(cls, crs, origin_crs):
        """Frame at ``origin_crs`` ((3,), CRS coordinates, X first) of ``crs`` (any input
        :func:`resolve_crs` accepts; None gives the identity)."""
        from pyproj import Transformer

        crs = resolve_crs(crs)
        if crs is None:
            return cls.identity()
        geo = _geodetic_transformer(crs)
        g3 = crs.geodetic_crs.to_3d()
        cart = Transformer.from_crs(g3, _geocentric_of(crs.geodetic_crs), always_xy=True)
        return cls(crs, origin_crs, geo, cart)

    @classmethod
    def from_geodetic(cls, crs, origin_lonlat_h):
        """Frame at (lon deg, lat deg, ellipsoidal height m) on the datum of ``crs``."""
        crs = resolve_crs(crs)
        if crs is None:
            raise CRSError("a geographic origin needs a CRS")
        o = np.asarray(origin_lonlat_h, float).reshape(3)
        geo = _geodetic_transformer(crs)
        x, y, z = _run(geo, crs, o[0], o[1], o[2], inverse=True)
        return cls.at(crs, [x, y, z])

    @property
    def is_identity(self) -> bool:
        return self.crs is None

    @property
    def is_geographic(self) -> bool:
        """True when X, Y are longitude and latitude in degrees."""
        return self.crs is not None and not self.crs.is_projected and self._units()[0] == "degree"

    def _units(self):
        return [a.unit_name for a in _axes_xy(self.crs)]

    def _unit_factors(self):
        """Metres (or radians for angular axes) per CRS unit, shape (3,)."""
        return np.array([a.unit_conversion_factor for a in _axes_xy(self.crs)], float)

    def __repr__(self):
        if self.crs is None:
            return "LocalFrame(identity)"
        lon, lat, h = self.origin_lonlat_h
        return (f"LocalFrame({self.crs.name!r}, origin lon {lon:.6f} lat {lat:.6f} "
                f"h {h:.3f} m)")

    # points
    def _crs_to_geodetic(self, xyz):
        lon, lat, h = _run(self._geo, self.crs, xyz[:, 0], xyz[:, 1], xyz[:, 2])
        return np.column_stack([lon, lat, h])

    def _check_finite(self, out, what):
        bad = ~np.all(np.isfinite(out), axis=1)
        if np.any(bad):
            raise CRSError(f"{what}: {int(bad.sum())} point(s) cannot be converted in "
                           f"{self.crs.name!r} (outside the CRS's domain?), first row "
                           f"{int(np.flatnonzero(bad)[0])}")

    def to_local(self, XYZ_crs, fill=None):
        """CRS coordinates to local ENU metres.

        Parameters
        ----------
        XYZ_crs : array_like, shape (n, 3)
            X easting (or longitude, degrees), Y northing (or latitude), Z height; NaN where
            unknown.
        fill : array_like, shape (3,) or (n, 3), optional
            CRS values for the NaN entries (default: the origin's); see the module's rule.

        Returns
        -------
        ndarray, shape (n, 3)
            East, north, up in metres from the origin; NaN where the input was NaN.
        """
        xyz = _as_points(XYZ_crs, "XYZ_crs")
        if self.crs is None:
            return xyz
        filled, mh, mv = _fill_missing(xyz, self.origin_crs if fill is None else fill)
        if len(filled) == 0:
            return filled
        llh = self._crs_to_geodetic(filled)
        self._check_finite(llh, "to_local")
        g = np.column_stack(_run(self._cart, self.crs, llh[:, 0], llh[:, 1], llh[:, 2]))
        return _renan((g - self._xyz0) @ self._R0.T, mh, mv)

    def to_crs(self, XYZ_local, fill=None):
        """Local ENU metres to CRS coordinates (inverse of :meth:`to_local`).

        XYZ_local : array_like, shape (n, 3).  fill : (3,) or (n, 3) local values for NaN
        entries (default: the origin, 0).  Returns ndarray, shape (n, 3).
        """
        enu = _as_points(XYZ_local, "XYZ_local")
        if self.crs is None:
            return enu
        filled, mh, mv = _fill_missing(enu, np.zeros(3) if fill is None else fill)
        if len(filled) == 0:
            return filled
        g = self._xyz0 + filled @ self._R0
        lon, lat, h = _run(self._cart, self.crs, g[:, 0], g[:, 1], g[:, 2], inverse=True)
        x, y, z = _run(self._geo, self.crs, lon, lat, h, inverse=True)
        out = np.column_stack([x, y, z])
        self._check_finite(out, "to_crs")
        return _renan(out, mh, mv)

    def local_at_height(self, EN_local, Z_crs, tol_m=1e-7, max_iter=20):
        """Local points at given local east, north whose CRS height is ``Z_crs``.

        For a simulator that models terrain as heights (over the ellipsoid, or over the
        vertical datum of a compound CRS) on a local E, N grid: the ground 11 km from the
        origin then lies 9.5 m below the frame's plane, as on the earth.

        Parameters
        ----------
        EN_local : array_like, shape (n, 2), metres
        Z_crs : array_like, shape (n,)
            Target heights in the CRS's Z.

        Returns
        -------
        ndarray, shape (n, 3)
            (E, N, U) with ``to_crs(...)[:, 2] == Z_crs`` to ``tol_m`` (Newton steps along
            the local up axis, whose slope to the height is cos(d/R) ~ 1).
        """
        en = np.asarray(EN_local, float).reshape(-1, 2)
        z = np.asarray(Z_crs, float).reshape(-1)
        if len(z) != len(en):
            raise ValueError("EN_local and Z_crs must have the same length")
        if self.crs is None:
            return np.column_stack([en, z])
        enu = np.column_stack([en, z - self.origin_crs[2]])
        for _ in range(max_iter):
            dz = z - self.to_crs(enu)[:, 2]
            enu[:, 2] += dz
            if np.max(np.abs(dz), initial=0.0) < tol_m:
                return enu
        raise CRSError("local_at_height did not converge (points outside the CRS's domain?)")

    def geodetic(self, XYZ_crs):
        """CRS coordinates to (lon deg, lat deg, ellipsoidal height m), shape (n, 3)."""
        xyz = _as_points(XYZ_crs, "XYZ_crs")
        if self.crs is None:
            raise CRSError("a local Cartesian block has no geodetic coordinates")
        filled, mh, mv = _fill_missing(xyz, self.origin_crs)
        return _renan(self._crs_to_geodetic(filled), mh, mv)

    # axes, angles, scale
    def convergence(self, XYZ_crs):
        """Meridian convergence: azimuth of grid north from true north, clockwise, radians.

        XYZ_crs : array_like, shape (n, 3) (Z may be NaN).  Zero for a geographic CRS and
        without a CRS.  Computed from the CRS's own transformation by a central difference
        along the meridian (1e-6 rad of latitude, error ~1e-10 rad).
        """
        xyz = _as_points(XYZ_crs, "XYZ_crs")
        if self.crs is None or self.is_geographic:
            return np.zeros(len(xyz))
        llh = self.geodetic(np.column_stack([xyz[:, :2], np.nan_to_num(xyz[:, 2])]))
        d = np.degrees(1e-6)
        x1, y1, _ = _run(self._geo, self.crs, llh[:, 0], llh[:, 1] - d, llh[:, 2], inverse=True)
        x2, y2, _ = _run(self._geo, self.crs, llh[:, 0], llh[:, 1] + d, llh[:, 2], inverse=True)
        # grid azimuth of true north is -gamma
        return -np.arctan2(np.asarray(x2) - x1, np.asarray(y2) - y1)

    def scale_factor(self, XYZ_crs):
        """Point scale factor k of the map projection (grid distance / ellipsoid distance),
        along the parallel, shape (n,).

        For the conformal projections of mapping (Gauss-Krueger, UTM, Lambert) k is the
        same in every direction.  A true ground distance at height h is the grid distance
        times ``(R + h) / (R k)``.  1 without a CRS; a geographic CRS has none (CRSError).
        """
        xyz = _as_points(XYZ_crs, "XYZ_crs")
        if self.crs is None:
            return np.ones(len(xyz))
        if self.is_geographic:
            raise CRSError(f"{self.crs.name!r} is geographic: it has no grid scale factor")
        llh = self.geodetic(np.column_stack([xyz[:, :2], np.zeros(len(xyz))]))
        dlon = 1e-6  # radians
        d = np.degrees(dlon)
        zero = np.zeros(len(llh))
        x1, y1, _ = _run(self._geo, self.crs, llh[:, 0] - d, llh[:, 1], zero, inverse=True)
        x2, y2, _ = _run(self._geo, self.crs, llh[:, 0] + d, llh[:, 1], zero, inverse=True)
        grid_m = np.hypot(np.asarray(x2) - x1, np.asarray(y2) - y1) * self._unit_factors()[0]
        ell = self.crs.ellipsoid
        a, e2 = ell.semi_major_metre, 1.0 - (ell.semi_minor_metre / ell.semi_major_metre) ** 2
        lat = np.radians(llh[:, 1])
        N = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)  # prime-vertical radius
        return grid_m / (2.0 * dlon * N * np.cos(lat))

    def rotation_crs_to_local(self, XYZ_crs):
        """Rotation from the CRS's axes at points to the local frame, shape (n, 3, 3).

        The CRS's axes at a point P are grid east, grid north (true north turned by the
        meridian convergence) and the ellipsoid normal at P; for a geographic CRS true east
        and north.  ``R = R0 @ R_P.T @ Rz(-gamma_P)``, R0 and R_P the geocentric-to-ENU
        rotations at the origin and at P.  A vector v given in the CRS's axes at P is
        ``R @ v`` in the local frame.
        """
        xyz = _as_points(XYZ_crs, "XYZ_crs")
        if self.crs is None:
            return np.broadcast_to(np.eye(3), (len(xyz), 3, 3)).copy()
        llh = self.geodetic(np.column_stack([xyz[:, :2], np.nan_to_num(xyz[:, 2])]))
        RP = _enu_rows(np.radians(llh[:, 0]), np.radians(llh[:, 1]))
        gamma = self.convergence(xyz)
        return self._R0 @ np.swapaxes(RP, -1, -2) @ rot_z(-gamma)

    def opk_to_local(self, opk_crs_rad, XYZ_crs):
        """Exterior-orientation angles in the CRS's axes at the projection centres to the
        local frame.  opk_crs_rad, XYZ_crs : shape (n, 3).  Returns (n, 3) radians."""
        R = opk_to_matrix(*np.moveaxis(_as_points(opk_crs_rad, "opk"), -1, 0))
        return matrix_to_opk(self.rotation_crs_to_local(XYZ_crs) @ R)

    def opk_to_crs(self, opk_local_rad, XYZ_local):
        """Inverse of :meth:`opk_to_local`; XYZ_local are the projection centres in the
        local frame, shape (n, 3).  Returns (n, 3) radians in the CRS's axes."""
        R = opk_to_matrix(*np.moveaxis(_as_points(opk_local_rad, "opk"), -1, 0))
        Rc = self.rotation_crs_to_local(self.to_crs(XYZ_local))
        return matrix_to_opk(np.swapaxes(Rc, -1, -2) @ R)

    # results
    def differences(self, XYZ_adjusted_local, XYZ_known_crs):
        """Adjusted minus known, in the CRS's axes, metres, shape (n, 3).

        Projected CRS: grid differences dE, dN (converted from the CRS's unit to metres) and
        the height difference.  Geographic CRS: the horizontal difference in metres east and
        north at the known point (the local-frame difference turned into the known point's
        east-north axes), and the height difference.  NaN where the known value is NaN.
        """
        adj = _as_points(XYZ_adjusted_local, "XYZ_adjusted_local")
        known = _as_points(XYZ_known_crs, "XYZ_known_crs")
        if adj.shape != known.shape:
            raise ValueError("adjusted and known points must have the same shape")
        if self.crs is None:
            return adj - known
        adj_crs = self.to_crs(adj)
        known_f = np.where(np.isnan(known), adj_crs, known)
        f = self._unit_factors()
        if self.is_geographic:
            d_loc = adj - self.to_local(known_f)
            llh = self.geodetic(known_f)
            RP = _enu_rows(np.radians(llh[:, 0]), np.radians(llh[:, 1]))
            d = np.einsum("nij,jk,nk->ni", RP, self._R0.T, d_loc)
            d[:, 2] = (adj_crs[:, 2] - known_f[:, 2]) * f[2]
        else:
            d = (adj_crs - known_f) * f
        d[np.isnan(known)] = np.nan
        return d

    def crs_point_differences(self, d_local, ground_crs):
        """A :class:`aerotri.accuracy.PointDifferences` computed on the localized block,
        restated in the CRS: ``XYZ_m`` adjusted coordinates in the CRS (degrees for X, Y of
        a geographic CRS), ``known_m`` the CRS values of ``ground_crs`` (the original
        block's ground points), ``dXYZ_m`` from :meth:`differences` (metres, CRS axes).
        The identity frame returns ``d_local`` itself."""
        if self.crs is None:
            return d_local
        if len(d_local) == 0:
            return d_local
        rows = np.array([ground_crs.index(p) for p in d_local.ids], int)
        known = np.where(ground_crs.used_mask()[rows], ground_crs.XYZ_m[rows], np.nan)
        return dataclasses.replace(d_local, XYZ_m=self.to_crs(d_local.XYZ_m), known_m=known,
                                   dXYZ_m=self.differences(d_local.XYZ_m, known))


def georeference_truth(XYZ_local, crs, origin_lonlat_h):
    """CRS coordinates of a simulated block's true local (ENU) coordinates.

    A block simulated flat in an ENU frame is its true geometry in space: the frame is
    tangent to the ellipsoid at ``origin_lonlat_h``, so the ground 11 km away lies 9.5 m
    below the frame's plane only if the simulator puts it there.  Writing the points in
    the CRS is what a user of that CRS gets (map coordinates, heights over the ellipsoid
    or, for a compound CRS with its grid, over the vertical datum).

    Parameters
    ----------
    XYZ_local : array_like, shape (n, 3), metres (east, north, up from the origin)
    crs : str or pyproj.CRS
    origin_lonlat_h : array_like, shape (3,)
        Longitude and latitude (degrees, the CRS's own datum) and ellipsoidal height (m)
        of the simulation's origin.

    Returns
    -------
    ndarray, shape (n, 3)
        CRS coordinates (X easting or longitude first).  For the projection centres'
        angles use ``LocalFrame.from_geodetic(crs, origin_lonlat_h).opk_to_crs``.
    """
    return LocalFrame.from_geodetic(crs, origin_lonlat_h).to_crs(XYZ_local)
