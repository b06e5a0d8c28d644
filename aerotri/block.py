"""Value objects of a block (FORMAT v1 and v2), frozen and validated on creation.

A :class:`Block` is what the reader returns and the writer takes.  Bulk numbers are
read-only numpy arrays; look-ups go through index maps, never dicts of dicts.  A FORMAT v2
block also keeps its measurements as given (:class:`MeasuredImage`: pixels or comparator
units, and the fiducial marks) and the interior orientation of every photo computed from
them (:attr:`Block.interior`, :class:`aerotri.camera.InteriorOrientation`).

Units: image coordinates mm, ground coordinates metres, angles radians.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from aerotri.arrays import arrays_equal as _arrays_equal
from aerotri.arrays import frozen_array as _frozen_array
from aerotri.camera.interior import FitDirection, InteriorOrientation, Transformation
from aerotri.camera.model import CameraModel
from aerotri.geometry.rotations import opk_to_matrix
from aerotri.navigation import Navigation

ROLES = ("control", "horizontal", "vertical", "check", "tie")
"""Ground-point roles.  ``tie`` is never in a file: it is the role of a measured point
that has no ground coordinates."""


@dataclass(frozen=True)
class Camera:
    """Interior orientation of a metric camera.

    Attributes
    ----------
    id : str
    f_mm : float
        Camera constant (principal distance), mm, > 0.
    x0_mm, y0_mm : float
        Principal point offset, mm; image coordinates are reduced by it on reading
        (see :meth:`Block.image_xy_reduced`).
    format_mm : tuple of float or None
        Frame size (width along x, height along y), mm.
    sigma_mm : float
        Precision of one measured image coordinate, mm.
    model : CameraModel or None
        The full interior model of FORMAT v2 (pixel size and axes, fiducials, distortion);
        its f, principal point and format equal the fields above.  None: a v1 camera whose
        photo coordinates arrive in mm.
    transformation : Transformation
        Fiducial transformation of the interior orientation (v2, film cameras).
    fit_direction : FitDirection
        Which side of the fiducial fit carries the residuals.
    tolerance_um : float or None
        Fiducial residual above which a mark is flagged; None: 1.5 pixels
        (:func:`aerotri.camera.interior_orientation`).
    calibrated : bool
        False: f, the principal point and the distortion are nominal (a camera read from
        EXIF by ``aerotri measure``), not a calibration; the bundle's default
        self-calibrates such a camera (:func:`aerotri.adjust.selfcal.resolve_calibration`).
    mounting_kappa_rad : float
        The camera's mounting rotation in the aircraft, radians (block.toml
        ``mounting_kappa_deg``): the photo frame (x along the flight) is the camera's
        measuring (sensor, fiducial) frame turned by it about the principal point,
        ``x_photo = cos k x - sin k y``, ``y_photo = sin k x + cos k y``
        (:meth:`Block.image_xy_reduced`).  0: the camera's x runs along the flight.
    """

    id: str
    f_mm: float
    x0_mm: float = 0.0
    y0_mm: float = 0.0
    format_mm: tuple[float, float] | None = None
    sigma_mm: float = 0.005
    model: CameraModel | None = None
    transformation: Transformation = Transformation.AFFINE
    fit_direction: FitDirection = FitDirection.PIXEL_TO_PHOTO
    tolerance_um: float | None = None
    calibrated: bool = True
    mounting_kappa_rad: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "calibrated", bool(self.calibrated))
        for name in ("f_mm", "x0_mm", "y0_mm", "sigma_mm", "mounting_kappa_rad"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"camera {self.id}: {name} must be finite, got {v}")
        if self.f_mm <= 0:
            raise ValueError(f"camera {self.id}: f must be > 0 mm, got {self.f_mm}")
        if self.sigma_mm <= 0:
            raise ValueError(f"camera {self.id}: sigma must be > 0 mm, got {self.sigma_mm}")
        if self.format_mm is not None:
            fm = tuple(float(v) for v in self.format_mm)
            if len(fm) != 2 or not all(np.isfinite(v) and v > 0 for v in fm):
                raise ValueError(f"camera {self.id}: format must be two positive sizes in mm")
            object.__setattr__(self, "format_mm", fm)
        object.__setattr__(self, "transformation", Transformation(self.transformation))
        object.__setattr__(self, "fit_direction", FitDirection(self.fit_direction))
        if self.tolerance_um is not None and not (np.isfinite(self.tolerance_um)
                                                  and self.tolerance_um > 0):
            raise ValueError(f"camera {self.id}: fiducial tolerance must be > 0 um, got "
                             f"{self.tolerance_um}")
        m = self.model
        if m is not None and (m.f_mm, m.principal_point_mm, m.format_mm) != (
                self.f_mm, (self.x0_mm, self.y0_mm), self.format_mm):
            raise ValueError(f"camera {self.id}: its interior model disagrees with f, x0, y0 "
                             "or format")

    @property
    def mounting_matrix(self) -> np.ndarray | None:
        """The 2 x 2 rotation from the camera's measuring frame to the photo frame (see
        ``mounting_kappa_rad``), None for a camera mounted unturned.  Multiples of 90
        degrees are exact (the coordinates only swap and change sign)."""
        k = float(self.mounting_kappa_rad)
        if k == 0.0:
            return None
        quarter = k / (np.pi / 2)
        if abs(quarter - round(quarter)) < 1e-12:
            c, s = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[round(quarter) % 4]
        else:
            c, s = np.cos(k), np.sin(k)
        return np.array([[c, -s], [s, c]])

    @property
    def photo_format_mm(self) -> tuple[float, float] | None:
        """The frame's extent along the photo axes (x along the flight), mm: ``format_mm``
        turned by the mounting rotation (its bounding box for an oblique angle)."""
        m = self.mounting_matrix
        if self.format_mm is None or m is None:
            return self.format_mm
        w, h = self.format_mm
        return (abs(m[0, 0]) * w + abs(m[0, 1]) * h, abs(m[1, 0]) * w + abs(m[1, 1]) * h)

    @property
    def measures_pixels(self) -> bool:
        """Whether the camera can turn measured pixels into photo coordinates: a model with
        fiducials (film) or with pixel and image size (digital)."""
        m = self.model
        return m is not None and (bool(m.fiducials_mm) or (m.pixel_size_mm is not None
                                                           and m.image_size_px is not None))


@dataclass(frozen=True, eq=False, repr=False)
class MeasuredImage:
    """Image measurements as given in a FORMAT v2 block: pixels or comparator units in the
    pixel axes of each photo's camera (:class:`aerotri.camera.PixelAxes`).

    Attributes
    ----------
    xy : ndarray, shape (n, 2)
        Measured (column, row) of every row of :attr:`Block.image`, same order.
    fiducial_photos, fiducial_ids : tuple of str, shape (m,)
        Photo and fiducial id of every measured fiducial mark, in file order.
    fiducial_xy : ndarray, shape (m, 2)
        Measured (column, row) of the marks.
    fiducial_line : ndarray of int, shape (m,)
        Source line in fiducials.csv (0 when not read from a file).
    """

    xy: np.ndarray
    fiducial_photos: tuple[str, ...] = ()
    fiducial_ids: tuple[str, ...] = ()
    fiducial_xy: np.ndarray | None = None
    fiducial_line: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "xy", _frozen_array(self.xy, shape_tail=(2,), name="xy"))
        object.__setattr__(self, "fiducial_photos", tuple(map(str, self.fiducial_photos)))
        object.__setattr__(self, "fiducial_ids", tuple(map(str, self.fiducial_ids)))
        m = len(self.fiducial_photos)
        fxy = np.zeros((0, 2)) if self.fiducial_xy is None else self.fiducial_xy
        fxy = _frozen_array(fxy, shape_tail=(2,), name="fiducial_xy")
        line = np.zeros(m, np.int64) if self.fiducial_line is None else self.fiducial_line
        if len(self.fiducial_ids) != m or len(fxy) != m or len(line) != m:
            raise ValueError("fiducial_photos, fiducial_ids, fiducial_xy and fiducial_line "
                             "must have the same length")
        if not (np.all(np.isfinite(self.xy)) and np.all(np.isfinite(fxy))):
            raise ValueError("measured image coordinates must be finite")
        object.__setattr__(self, "fiducial_xy", fxy)
        object.__setattr__(self, "fiducial_line",
                           _frozen_array(line, dtype=np.int64, name="fiducial_line"))

    def __repr__(self):
        return (f"MeasuredImage({len(self.xy)} measurements, {len(self.fiducial_ids)} "
                "fiducial marks)")

    def fiducials_by_photo(self) -> dict[str, dict[str, tuple[float, float]]]:
        """photo -> fiducial id -> measured (column, row), photos in first-seen order."""
        out: dict[str, dict[str, tuple[float, float]]] = {}
        for p, f, xy in zip(self.fiducial_photos, self.fiducial_ids, self.fiducial_xy.tolist()):
            out.setdefault(p, {})[f] = (xy[0], xy[1])
        return out

    def equals(self, other: MeasuredImage, atol: float = 0.0) -> bool:
        return ((self.fiducial_photos, self.fiducial_ids)
                == (other.fiducial_photos, other.fiducial_ids)
                and _arrays_equal(self.xy, other.xy, atol)
                and _arrays_equal(self.fiducial_xy, other.fiducial_xy, atol))


@dataclass(frozen=True)
class Model:
    """A stereo model: two successive photos of a strip.

    Attributes
    ----------
    strip : str
    index : int
        0-based position of the model in its strip.
    left, right : str
        Photo ids in flight order.
    """

    strip: str
    index: int
    left: str
    right: str


@dataclass(frozen=True)
class Strip:
    """A flight line: photos in flight order; successive photos form the models."""

    id: str
    photos: tuple[str, ...]

    def __post_init__(self):
        object.__setattr__(self, "photos", tuple(str(p) for p in self.photos))
        if len(set(self.photos)) != len(self.photos):
            raise ValueError(f"strip {self.id}: a photo is listed twice")

    @property
    def models(self) -> tuple[Model, ...]:
        return tuple(Model(self.id, i, a, b)
                     for i, (a, b) in enumerate(zip(self.photos[:-1], self.photos[1:])))


@dataclass(frozen=True, eq=False, repr=False)
class ImageObservations:
    """Measured image coordinates, one row per (photo, point).

    Attributes
    ----------
    photo_ids : tuple of str, shape (n_photos,)
        Photos in first-seen order; ``photo_idx`` indexes it.
    point_ids : tuple of str, shape (n_points,)
        Points in first-seen order; ``point_idx`` indexes it.
    photo_idx, point_idx : ndarray of int, shape (n,)
    xy_mm : ndarray, shape (n, 2), mm
        As measured (not yet reduced to the principal point).
    line : ndarray of int, shape (n,)
        Source line in image_points.csv (0 when not read from a file).
    """

    photo_ids: tuple[str, ...]
    point_ids: tuple[str, ...]
    photo_idx: np.ndarray
    point_idx: np.ndarray
    xy_mm: np.ndarray
    line: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "photo_ids", tuple(map(str, self.photo_ids)))
        object.__setattr__(self, "point_ids", tuple(map(str, self.point_ids)))
        pi = _frozen_array(self.photo_idx, dtype=np.int64, name="photo_idx")
        qi = _frozen_array(self.point_idx, dtype=np.int64, name="point_idx")
        xy = _frozen_array(self.xy_mm, shape_tail=(2,), name="xy_mm")
        n = len(xy)
        if pi.shape != (n,) or qi.shape != (n,):
            raise ValueError("photo_idx, point_idx and xy_mm must have the same length")
        if n and (pi.min() < 0 or pi.max() >= len(self.photo_ids)
                  or qi.min() < 0 or qi.max() >= len(self.point_ids)):
            raise ValueError("observation index out of range")
        if not np.all(np.isfinite(xy)):
            raise ValueError("image coordinates must be finite")
        line = np.zeros(n, np.int64) if self.line is None else self.line
        object.__setattr__(self, "photo_idx", pi)
        object.__setattr__(self, "point_idx", qi)
        object.__setattr__(self, "xy_mm", xy)
        object.__setattr__(self, "line", _frozen_array(line, dtype=np.int64, name="line"))
        object.__setattr__(self, "_photo_pos", {p: i for i, p in enumerate(self.photo_ids)})
        object.__setattr__(self, "_point_pos", {p: i for i, p in enumerate(self.point_ids)})

    def __len__(self):
        return len(self.xy_mm)

    def __repr__(self):
        return (f"ImageObservations({len(self)} measurements, {len(self.photo_ids)} photos, "
                f"{len(self.point_ids)} points)")

    def __eq__(self, other):
        if not isinstance(other, ImageObservations):
            return NotImplemented
        return self.equals(other)

    __hash__ = None

    def equals(self, other: ImageObservations, atol: float = 0.0) -> bool:
        """Same ids and indices, coordinates within ``atol`` mm (source lines ignored)."""
        return ((self.photo_ids, self.point_ids) == (other.photo_ids, other.point_ids)
                and _arrays_equal(self.photo_idx, other.photo_idx)
                and _arrays_equal(self.point_idx, other.point_idx)
                and _arrays_equal(self.xy_mm, other.xy_mm, atol))

    def photo_index(self, photo: str) -> int:
        """Index of a photo id in ``photo_ids`` (KeyError if never measured)."""
        return self._photo_pos[photo]

    def point_index(self, point: str) -> int:
        return self._point_pos[point]

    def _by_photo(self):
        """Rows sorted by (photo, point) and the start of every photo's run (built once:
        one sort, so that per-photo and per-model look-ups are O(k), not O(n))."""
        idx = self.__dict__.get("_photo_index")
        if idx is None:
            order = np.lexsort((self.point_idx, self.photo_idx))
            starts = np.searchsorted(self.photo_idx[order],
                                     np.arange(len(self.photo_ids) + 1))
            order.flags.writeable = False
            idx = (order, starts)
            object.__setattr__(self, "_photo_index", idx)
        return idx

    def rows_of_photo(self, photo: str) -> np.ndarray:
        """Row numbers of the observations on one photo, ordered by point index."""
        i = self._photo_pos.get(photo)
        if i is None:
            return np.zeros(0, np.int64)
        order, starts = self._by_photo()
        return order[starts[i]:starts[i + 1]]

    def rays_per_point(self) -> np.ndarray:
        """Number of photos each point is measured on, shape (n_points,)."""
        return np.bincount(self.point_idx, minlength=len(self.point_ids))

    def common_points(self, left: str, right: str):
        """Points measured on both photos of a pair.

        Returns
        -------
        point_idx : ndarray of int, shape (k,)
            Indexes into ``point_ids``, ascending.
        rows_left, rows_right : ndarray of int, shape (k,)
            Observation rows on the left and the right photo.
        """
        rl, rr = self.rows_of_photo(left), self.rows_of_photo(right)
        common, il, ir = np.intersect1d(self.point_idx[rl], self.point_idx[rr],
                                        assume_unique=True, return_indices=True)
        return common, rl[il], rr[ir]


@dataclass(frozen=True, eq=False, repr=False)
class GroundPoints:
    """Control and check points on the ground.

    Attributes
    ----------
    ids : tuple of str, shape (n,)
    roles : tuple of str, shape (n,)
        One of ``control``, ``horizontal``, ``vertical``, ``check``.
    XYZ_m : ndarray, shape (n, 3), metres
        In the ground CRS (easting, northing, height); NaN where the role ignores a
        coordinate (Z of a horizontal point, X and Y of a vertical one): a value given there
        on creation moves to ``approx_m``.
    sigma_m : ndarray, shape (n, 3), metres
        Precision of each coordinate (the block's defaults unless given per point).
    line : ndarray of int, shape (n,)
        Source line in ground_points.csv (0 when not read from a file).
    approx_m : ndarray, shape (n, 3), metres
        Values the file gives for coordinates the role ignores (Z of a horizontal point,
        X, Y of a vertical one), NaN elsewhere.  Never control: only an approximation, e.g.
        to convert partial control between a CRS and the local frame exactly.
    """

    ids: tuple[str, ...]
    roles: tuple[str, ...]
    XYZ_m: np.ndarray
    sigma_m: np.ndarray
    line: np.ndarray | None = None
    approx_m: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "ids", tuple(map(str, self.ids)))
        object.__setattr__(self, "roles", tuple(map(str, self.roles)))
        xyz = _frozen_array(self.XYZ_m, shape_tail=(3,), name="XYZ_m")
        sig = _frozen_array(self.sigma_m, shape_tail=(3,), name="sigma_m")
        n = len(self.ids)
        if len(self.roles) != n or xyz.shape[0] != n or sig.shape[0] != n:
            raise ValueError("ids, roles, XYZ_m and sigma_m must have the same length")
        if len(set(self.ids)) != n:
            raise ValueError("a ground point is listed twice")
        for r in self.roles:
            if r not in ROLES[:-1]:
                raise ValueError(f"unknown role {r!r}; valid: {', '.join(ROLES[:-1])}")
        used = self.used_mask()
        if not np.all(np.isfinite(xyz[used])):
            raise ValueError("a used ground coordinate is not finite")
        if not np.all(np.isfinite(sig[used]) & (sig[used] > 0)):
            raise ValueError("a used ground sigma is not finite and > 0")
        line = np.zeros(n, np.int64) if self.line is None else self.line
        approx = np.full((n, 3), np.nan) if self.approx_m is None else self.approx_m
        approx = _frozen_array(approx, shape_tail=(3,), name="approx_m")
        # canonical form: ignored coordinates are NaN in XYZ_m; a value given for one there
        # moves to approx_m (unless approx_m has its own)
        approx = np.where(used, np.nan, np.where(np.isnan(approx), xyz, approx))
        approx.flags.writeable = False
        xyz = np.where(used, xyz, np.nan)
        xyz.flags.writeable = False
        object.__setattr__(self, "approx_m", approx)
        object.__setattr__(self, "XYZ_m", xyz)
        object.__setattr__(self, "sigma_m", sig)
        object.__setattr__(self, "line", _frozen_array(line, dtype=np.int64, name="line"))
        object.__setattr__(self, "_pos", {p: i for i, p in enumerate(self.ids)})

    def __len__(self):
        return len(self.ids)

    def __repr__(self):
        counts = ", ".join(f"{r} {self.roles.count(r)}" for r in ROLES if r in self.roles)
        return f"GroundPoints({len(self)} points: {counts})"

    def __eq__(self, other):
        if not isinstance(other, GroundPoints):
            return NotImplemented
        return self.equals(other)

    __hash__ = None

    def equals(self, other: GroundPoints, atol: float = 0.0) -> bool:
        """Same ids and roles, coordinates and sigmas within ``atol`` m (lines ignored)."""
        return ((self.ids, self.roles) == (other.ids, other.roles)
                and all(_arrays_equal(getattr(self, k), getattr(other, k), atol)
                        for k in ("XYZ_m", "sigma_m", "approx_m")))

    def index(self, point: str) -> int:
        return self._pos[point]

    def get(self, point: str):
        """Row of a point or None."""
        return self._pos.get(point)

    def used_mask(self) -> np.ndarray:
        """Which coordinates the role says are known, shape (n, 3) bool.

        ``check`` points count as known here (they are compared, never adjusted to).
        """
        r = np.array(self.roles, dtype=object)
        m = np.zeros((len(r), 3), bool)
        full = (r == "control") | (r == "check")
        m[full] = True
        m[r == "horizontal", :2] = True
        m[r == "vertical", 2] = True
        return m

    def with_role(self, *roles: str) -> np.ndarray:
        """Row numbers of the points whose role is one of ``roles``."""
        return np.flatnonzero(np.isin(np.array(self.roles, dtype=object), roles))


@dataclass(frozen=True, eq=False, repr=False)
class Exterior:
    """Known or approximate exterior orientation (exterior.csv).

    Attributes
    ----------
    photo_ids : tuple of str, shape (n,)
    XYZ_m : ndarray, shape (n, 3)
        Projection centres, metres, ground CRS.
    opk_rad : ndarray, shape (n, 3)
        (omega, phi, kappa), radians; ``R = Rx(omega) Ry(phi) Rz(kappa)`` maps photo to
        ground (see :mod:`aerotri.geometry.rotations`).  The file stores degrees.
    """

    photo_ids: tuple[str, ...]
    XYZ_m: np.ndarray
    opk_rad: np.ndarray
    line: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "photo_ids", tuple(map(str, self.photo_ids)))
        xyz = _frozen_array(self.XYZ_m, shape_tail=(3,), name="XYZ_m")
        opk = _frozen_array(self.opk_rad, shape_tail=(3,), name="opk_rad")
        n = len(self.photo_ids)
        if xyz.shape[0] != n or opk.shape[0] != n:
            raise ValueError("photo_ids, XYZ_m and opk_rad must have the same length")
        if len(set(self.photo_ids)) != n:
            raise ValueError("a photo is listed twice in the exterior orientation")
        if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(opk))):
            raise ValueError("exterior orientation values must be finite")
        line = np.zeros(n, np.int64) if self.line is None else self.line
        object.__setattr__(self, "XYZ_m", xyz)
        object.__setattr__(self, "opk_rad", opk)
        object.__setattr__(self, "line", _frozen_array(line, dtype=np.int64, name="line"))
        object.__setattr__(self, "_pos", {p: i for i, p in enumerate(self.photo_ids)})

    def get(self, photo: str):
        return self._pos.get(photo)

    def __repr__(self):
        return f"Exterior({len(self.photo_ids)} photos)"

    def __eq__(self, other):
        if not isinstance(other, Exterior):
            return NotImplemented
        return self.equals(other)

    __hash__ = None

    def equals(self, other: Exterior, atol: float = 0.0) -> bool:
        """Same photos, centres and angles within ``atol`` (m, rad; lines ignored)."""
        return (self.photo_ids == other.photo_ids
                and _arrays_equal(self.XYZ_m, other.XYZ_m, atol)
                and _arrays_equal(self.opk_rad, other.opk_rad, atol))


@dataclass(frozen=True, eq=False, repr=False)
class Block:
    """A block of aerial photographs with its measurements (FORMAT v1 or v2).

    Attributes
    ----------
    name, description : str
    cameras : mapping of str to Camera
    photo_camera : mapping of str to str
        Camera id of every photo in a strip.
    strips : tuple of Strip
    image : ImageObservations
    ground : GroundPoints or None
    exterior : Exterior or None
    crs : str or None
        ``[ground] crs`` as written (any pyproj user input); None = local Cartesian.
    sigma_xy_m, sigma_z_m : float
        Default ground-point precisions, metres.
    path : str or None
        Directory the block was read from.
    warnings : tuple of aerotri.diagnostics.Diagnostic
        Problems found on reading that do not stop processing (a point measured once, a
        model with fewer than 6 common points, a flagged fiducial).
    measured : MeasuredImage or None
        FORMAT v2 blocks measured in pixels: the measurements as given (``image.xy_mm``
        holds the photo coordinates computed from them).  None: measured in mm.
    interior : mapping of str to InteriorOrientation
        Fiducial interior orientation of every photo with measured fiducials (empty for a
        v1 block and for digital cameras): transformation, residuals, RMS, flagged marks.
    navigation : aerotri.navigation.Navigation or None
        GNSS antenna positions (gnss.csv), IMU attitudes (imu.csv) and the ``[gnss]``
        settings; None without gnss.csv.
    """

    name: str
    cameras: Mapping[str, Camera]
    photo_camera: Mapping[str, str]
    strips: tuple[Strip, ...]
    image: ImageObservations
    ground: GroundPoints | None = None
    exterior: Exterior | None = None
    description: str = ""
    crs: str | None = None
    sigma_xy_m: float = 0.05
    sigma_z_m: float = 0.05
    path: str | None = field(default=None, compare=False)
    warnings: tuple = field(default=(), compare=False)
    measured: MeasuredImage | None = None
    interior: Mapping[str, InteriorOrientation] = field(default_factory=dict)
    navigation: Navigation | None = None

    def __post_init__(self):
        object.__setattr__(self, "warnings", tuple(self.warnings))
        object.__setattr__(self, "interior", MappingProxyType(dict(self.interior)))
        if self.measured is not None and len(self.measured.xy) != len(self.image):
            raise ValueError("measured image coordinates must have one row per observation")
        object.__setattr__(self, "cameras", MappingProxyType(dict(self.cameras)))
        object.__setattr__(self, "photo_camera", MappingProxyType(dict(self.photo_camera)))
        object.__setattr__(self, "strips", tuple(self.strips))
        ids = [s.id for s in self.strips]
        if len(set(ids)) != len(ids):
            raise ValueError("two strips have the same id")
        for s in self.strips:
            for p in s.photos:
                cam = self.photo_camera.get(p)
                if cam is None or cam not in self.cameras:
                    raise ValueError(f"photo {p} of strip {s.id} has no camera")

    # -- look-ups ---------------------------------------------------------------------
    @property
    def photos(self) -> tuple[str, ...]:
        """Every photo of every strip, in strip and flight order (a photo in two strips
        appears twice)."""
        return tuple(p for s in self.strips for p in s.photos)

    @property
    def models(self) -> tuple[Model, ...]:
        return tuple(m for s in self.strips for m in s.models)

    def strip(self, strip_id: str) -> Strip:
        for s in self.strips:
            if s.id == strip_id:
                return s
        raise KeyError(f"no strip {strip_id!r}; strips: {', '.join(s.id for s in self.strips)}")

    def camera_of(self, photo: str) -> Camera:
        return self.cameras[self.photo_camera[photo]]

    def image_xy_reduced(self, rows=None) -> np.ndarray:
        """Photo coordinates reduced to the principal point, shape (n, 2), mm: every
        computation's image coordinates.  The one place where a camera's mounting
        rotation (``Camera.mounting_kappa_rad``) turns the coordinates as measured
        (``image.xy_mm``, the camera's frame) into the photo frame, x along the flight."""
        rows = np.arange(len(self.image)) if rows is None else np.asarray(rows)
        xy = self._xy_minus_pp(rows)
        turn = self.__dict__.get("_turn")
        if turn is None:  # mounting rotation of every measured photo, built once
            mats = [self.camera_of(p).mounting_matrix if p in self.photo_camera else None
                    for p in self.image.photo_ids]
            turn = (np.array([np.eye(2) if m is None else m for m in mats]).reshape(-1, 2, 2)
                    if any(m is not None for m in mats) else False)
            object.__setattr__(self, "_turn", turn)
        if turn is not False:
            xy = np.einsum("nij,nj->ni", turn[self.image.photo_idx[rows]], xy)
        return xy

    def _xy_minus_pp(self, rows) -> np.ndarray:
        xy = self.image.xy_mm[rows]
        pp = self.__dict__.get("_pp")
        if pp is None:  # principal point of every measured photo, built once
            pp = np.array([[self.camera_of(p).x0_mm, self.camera_of(p).y0_mm]
                           if p in self.photo_camera else [0.0, 0.0]
                           for p in self.image.photo_ids]).reshape(-1, 2)
            pp = pp if np.any(pp != 0) else None
            object.__setattr__(self, "_pp", pp if pp is not None else False)
        if pp is not None and pp is not False:
            return xy - pp[self.image.photo_idx[rows]]
        return xy.copy()

    @property
    def format_version(self) -> int:
        """2 when a camera has an interior model (FORMAT v2), else 1."""
        return 2 if any(c.model is not None for c in self.cameras.values()) else 1

    @property
    def flagged_photos(self) -> tuple[str, ...]:
        """Photos whose interior orientation flags a fiducial."""
        return tuple(p for p, io in self.interior.items() if io.flagged)

    def pair(self, left: str, right: str):
        """Common points of a photo pair, reduced to the principal point.

        Returns
        -------
        point_ids : tuple of str, shape (k,)
        xy_left_mm, xy_right_mm : ndarray, shape (k, 2)
        """
        common, rl, rr = self.image.common_points(left, right)
        return (tuple(self.image.point_ids[i] for i in common),
                self.image_xy_reduced(rl), self.image_xy_reduced(rr))

    def point_role(self, point: str) -> str:
        """Role of a point: its ground role, or ``tie`` when it has no ground entry."""
        if self.ground is None:
            return "tie"
        i = self.ground.get(point)
        return "tie" if i is None else self.ground.roles[i]

    def __repr__(self):
        n_ground = 0 if self.ground is None else len(self.ground)
        return (f"Block({self.name!r}: {len(self.strips)} strips, {len(self.photos)} photos, "
                f"{len(self.image)} measurements, {n_ground} ground points"
                f"{', exterior' if self.exterior is not None else ''})")

    def __eq__(self, other):
        if not isinstance(other, Block):
            return NotImplemented
        return self.equals(other)

    __hash__ = None

    def equals(self, other: Block, atol: float = 0.0) -> bool:
        """Content equality (arrays compared with ``atol``), ignoring ``path`` and
        ``warnings``."""
        if (self.name, self.description, self.crs, dict(self.cameras), dict(self.photo_camera),
                self.strips) != (other.name, other.description, other.crs, dict(other.cameras),
                                 dict(other.photo_camera), other.strips):
            return False
        if (self.sigma_xy_m, self.sigma_z_m) != (other.sigma_xy_m, other.sigma_z_m):
            return False
        if not self.image.equals(other.image, atol):
            return False
        for a, b in ((self.ground, other.ground), (self.exterior, other.exterior),
                     (self.measured, other.measured), (self.navigation, other.navigation)):
            if (a is None) != (b is None) or (a is not None and not a.equals(b, atol)):
                return False
        return True


# -- simulated blocks ------------------------------------------------------------------

@dataclass(frozen=True)
class Blunder:
    """A gross error added to one image observation (mm)."""

    photo: str
    point: str
    dx_mm: float
    dy_mm: float


@dataclass(frozen=True)
class ControlBlunder:
    """A gross error added to the written coordinates of one control point (metres)."""

    point: str
    dX_m: float
    dY_m: float
    dZ_m: float


@dataclass(frozen=True)
class Truth:
    """True values of a simulated block.

    Attributes
    ----------
    photo_ids : tuple of str, shape (n,)
        Every photo, in strip and flight order.
    C_m : ndarray, shape (n, 3)
        Projection centres.
    opk_rad : ndarray, shape (n, 3)
        (omega, phi, kappa); ``R = opk_to_matrix(*opk.T)`` maps photo to ground.
    point_ids : tuple of str, shape (k,)
        Every measured point (tie, control and check).
    XYZ_m : ndarray, shape (k, 3)
    blunders : tuple of Blunder
    control_blunders : tuple of ControlBlunder
        Errors in the control coordinates written to ground_points.csv.
    gaps : tuple of str
        Photos whose two models in their strip were left with fewer than two common
        (triple-overlap) points.
    """

    photo_ids: tuple[str, ...]
    C_m: np.ndarray
    opk_rad: np.ndarray
    point_ids: tuple[str, ...]
    XYZ_m: np.ndarray
    blunders: tuple[Blunder, ...] = ()
    control_blunders: tuple[ControlBlunder, ...] = ()
    gaps: tuple[str, ...] = ()

    @property
    def R_photo_to_ground(self) -> np.ndarray:
        """shape (n, 3, 3)."""
        return opk_to_matrix(self.opk_rad[:, 0], self.opk_rad[:, 1], self.opk_rad[:, 2])

    def point_xyz(self, ids) -> np.ndarray:
        """True XYZ of the given point ids, shape (len(ids), 3)."""
        pos = {p: i for i, p in enumerate(self.point_ids)}
        return self.XYZ_m[[pos[p] for p in ids]]

    def photo_pose(self, photo: str):
        """(R (3, 3), C (3,)) of one photo."""
        i = self.photo_ids.index(photo)
        return self.R_photo_to_ground[i], self.C_m[i]
