"""Parameters of a synthetic block (:class:`SimulationConfig`, validated on creation)
and the presets: the paper's Table 4 areas and the demo block."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from aerotri.adjust.calibration import CalibrationSpecError, parse_ap_values
from aerotri.crs import resolve_crs
from aerotri.errors import AerotriError
from aerotri.simulation.gnss import check_config as _check_gnss

TIE_PATTERNS = {
    # n points: (columns as fractions of the base, rows as fractions of d)
    6: ((0.0, 1.0), (-1.0, 0.0, 1.0)),
    9: ((0.0, 0.5, 1.0), (-1.0, 0.0, 1.0)),
    12: ((0.0, 1 / 3, 2 / 3, 1.0), (-1.0, 0.0, 1.0)),
    16: ((0.0, 1 / 3, 2 / 3, 1.0), (-1.0, -1 / 3, 1 / 3, 1.0)),
}
CONTROL_LAYOUTS = ("strip", "block", "corners", "corners-chains", "none")
CONTROL_BLUNDER_AXES = ("z", "xy")
FAULT_FIELDS = ("triple_gaps", "gap_keep", "control_blunders", "control_blunder_m",
                "control_blunder_axis", "cross_strips")
"""Fault (and flight-plan) options: listed in truth/README only when set, so older blocks
keep their bytes."""
CAMERA_FIELDS = ("fiducials", "fiducial_sigma_mm", "pixel_size_mm", "systematic")
"""Scan, fiducial and named lens-error options: listed in truth/README only when set (as
FAULT_FIELDS)."""
FIDUCIAL_COUNTS = (0, 4, 8)
CROSS_STRIP_COUNTS = (0, 2)
EXTERIOR_CHOICES = ("none", "nominal", "true")
CAMERA_SIGMA_FLOOR_MM = 0.001
"""Camera sigma written when the simulated noise is 0 (a sigma must be > 0)."""


class SimulationError(AerotriError, ValueError):
    """Impossible simulation parameters (says which and what is allowed)."""

    code = "simulation.invalid_config"


@dataclass(frozen=True)
class SimulationConfig:
    """Parameters of a synthetic block.  Lengths in metres unless ``_mm``; angles in
    degrees (``_deg``), converted to radians inside.

    Attributes
    ----------
    name, description : str
        Written to block.toml (an empty description is generated).
    seed : int
        Seed of every random stream.
    n_strips, photos_per_strip : int
    f_mm : float
        Camera constant.
    format_mm : (float, float)
        Frame size along x (flight) and y.
    H_m : float
        Flying height above the mean terrain.
    forward_overlap, side_overlap : float
        Fractions of the frame (0.6 and 0.3: 60 % / 30 %).
    terrain_Z_m, relief_m : float
        Mean terrain height and amplitude of the smooth random relief (max |Z - mean|).
    origin_m : (float, float)
        Nominal projection centre of the first photo of strip 1 (X, Y).
    tilt_sigma_deg : float
        Standard deviation of omega and phi.
    kappa_sigma_deg, kappa_max_deg : float
        Swing: heading (0 or 180 deg) + normal(kappa_sigma) + uniform(-kappa_max, kappa_max).
    position_sigma_m, height_sigma_m : float
        Deviation of the projection centres from the flight plan, horizontal and vertical.
    alternate : bool
        Fly even strips westward (kappa near pi).
    tie_points : int
        Standard positions per model: 6, 9, 12 or 16.
    jitter_mm : float
        Maximum offset of a point from its standard position, image mm.
    control : str
        ``strip``: full control at both ends and the middle of every strip (two points
        each, in the side-overlap rows, shared by neighbouring strips), so every strip
        can be adjusted alone; ``block``: horizontal control on the block perimeter every
        ``block_xy_every`` bases, vertical-control chains across the strips every
        ``block_z_every`` bases (full control where they meet); ``corners``: four full
        control points at the block corners only (the sparse control of GNSS-aided
        blocks); ``corners-chains``: the corners plus vertical control at both ends of
        every strip (height chains across the strips); ``none``.
    n_check : int
        Exact number of check points, chosen among the measured points not used as
        control.
    sigma_mm : float
        Image noise per coordinate.
    blunder_rate, blunder_mm : float
        Fraction of observations with a blunder, and its size.
    k1_per_mm2, film_affinity, film_shear, film_sigma : float
        Systematic image errors (see the module docstring).
    systematic : str
        Further named lens errors as additional parameters of the self-calibration,
        ``family:name=value,...`` (``brown:k2=-2e-5,p1=1e-5``, ``ebner:e3=0.004``; units
        and formulas of :mod:`aerotri.adjust.calibration`, r0 and b the defaults of
        :func:`aerotri.adjust.calibration.model_for_camera` for the format): the
        displacement of the ideal point, added with the radial ``k1`` before the film
        deformation.  Empty: none.
    control_sigma_xy_m, control_sigma_z_m : float
        Precisions written for the ground points.
    triple_gaps, gap_keep : int
        Faults of the tie-point layout: at ``triple_gaps`` interior photos (drawn at
        random, never a strip end) the triple-overlap points of the photo's two models in
        its strip (its nadir column) are not measured, except ``gap_keep`` of them (the
        one on the strip axis first): a connection of successive models with fewer than
        two common points.  Points with a control role are kept.
    control_blunders, control_blunder_m, control_blunder_axis : int, float, str
        Gross errors of the control: ``control_blunders`` control points (drawn at random
        among those whose role uses the coordinate) get ``control_blunder_m`` added to
        their written Z (``z``) or to X, Y in a random direction (``xy``); recorded in
        ``truth/control_blunders.csv``.
    control_noise : bool
        Add normal noise of those sigmas to the written control coordinates (the truth
        stays exact).  Check points are always exact truth.
    exterior : str
        ``none``, ``nominal`` (flight plan: nominal centres, zero tilts, heading) or
        ``true`` written as exterior.csv.
    crs : str or None
        Ground CRS (anything :func:`aerotri.crs.resolve_crs` accepts, e.g. ``EPSG:28404``):
        simulate on the curved earth and write the ground in this CRS (module docstring).
        None: a plane local frame (the default; nothing changes).
    origin_lonlat_h : (float, float, float) or None
        With ``crs`` (and only then): longitude, latitude (degrees, on the CRS's datum) and
        ellipsoidal height (m) of the local frame's origin, the centre of the block.  Two
        values: the height is ``terrain_Z_m``.
    fiducials : int
        0, 4 (the frame corners) or 8 (corners and edge midpoints) fiducial marks, exposed
        on the film with its deformation (not the lens distortion) and measured with noise
        ``fiducial_sigma_mm``; the block is then FORMAT v2 measured in pixels of
        ``pixel_size_mm`` (needed), each film laid on the scanner with a small random shift
        and rotation, and its interior orientation (affine) removes the per-photo film
        deformation.
    fiducial_sigma_mm : float
        Noise of a measured fiducial coordinate, mm.
    pixel_size_mm : float or None
        Write the image points in pixels of this size (FORMAT v2): of the scan with
        ``fiducials``, else of a digital camera whose sensor is the format (the format must
        be a whole number of pixels).  None: photo mm (FORMAT v1, the default).
    gnss : bool
        Write gnss.csv: antenna positions with noise ``gnss_sigma_xy_m``,
        ``gnss_sigma_z_m``, per-strip shifts (sigma ``gnss_shift_m``) and drifts (sigma
        ``gnss_drift_m_per_s``), lever arm ``gnss_lever_arm_m`` (photo frame), exposure
        times at ``gnss_speed_m_s`` (see :mod:`aerotri.simulation.gnss`).
    imu : bool
        Write imu.csv: attitudes with noise ``imu_sigma_deg`` through the boresight
        ``imu_boresight_deg`` (omega, phi, kappa).
    cross_strips : int
        0 or 2 cross strips flown northward (kappa about 90 deg, along the block's Y) over
        the first and the last photo column, same camera and height, base ``base_m``,
        covering the whole width of the point grid: strips ``n_strips + 1`` and
        ``n_strips + 2`` (:func:`aerotri.simulation.geometry.cross_strip_plan`); their
        random orientation, film and GNSS errors come from their own stream, so the normal
        strips keep their values.
    """

    name: str = "simulated"
    description: str = ""
    seed: int = 0
    n_strips: int = 2
    photos_per_strip: int = 6
    f_mm: float = 100.0
    format_mm: tuple[float, float] = (180.0, 180.0)
    H_m: float = 800.0
    forward_overlap: float = 0.6
    side_overlap: float = 0.3
    terrain_Z_m: float = 100.0
    relief_m: float = 20.0
    origin_m: tuple[float, float] = (10000.0, 20000.0)
    tilt_sigma_deg: float = 1.0
    kappa_sigma_deg: float = 1.0
    kappa_max_deg: float = 0.0
    position_sigma_m: float = 5.0
    height_sigma_m: float = 5.0
    alternate: bool = True
    tie_points: int = 9
    jitter_mm: float = 2.0
    control: str = "strip"
    block_xy_every: int = 2
    block_z_every: int = 4
    n_check: int = 10
    sigma_mm: float = 0.005
    blunder_rate: float = 0.0
    blunder_mm: float = 0.05
    k1_per_mm2: float = 0.0
    film_affinity: float = 0.0
    film_shear: float = 0.0
    film_sigma: float = 0.0
    systematic: str = ""
    control_sigma_xy_m: float = 0.05
    control_sigma_z_m: float = 0.05
    control_noise: bool = False
    exterior: str = "none"
    triple_gaps: int = 0
    gap_keep: int = 1
    control_blunders: int = 0
    control_blunder_m: float = 2.0
    control_blunder_axis: str = "z"
    crs: str | None = None
    origin_lonlat_h: tuple[float, float, float] | None = None
    fiducials: int = 0
    fiducial_sigma_mm: float = 0.002
    pixel_size_mm: float | None = None
    gnss: bool = False
    gnss_sigma_xy_m: float = 0.05
    gnss_sigma_z_m: float = 0.08
    gnss_shift_m: float = 0.0
    gnss_drift_m_per_s: float = 0.0
    gnss_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gnss_speed_m_s: float = 70.0
    imu: bool = False
    imu_sigma_deg: float = 0.005
    imu_boresight_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    cross_strips: int = 0

    def __post_init__(self):
        object.__setattr__(self, "format_mm", tuple(float(v) for v in self.format_mm))
        object.__setattr__(self, "origin_m", tuple(float(v) for v in self.origin_m))
        for name in ("gnss_lever_arm_m", "imu_boresight_deg"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        bad = _check_crs(self)
        if self.n_strips < 1:
            bad.append(f"n_strips must be >= 1, got {self.n_strips}")
        if self.photos_per_strip < 2:
            bad.append(f"photos_per_strip must be >= 2, got {self.photos_per_strip}")
        for name in ("f_mm", "H_m", "blunder_mm", "control_sigma_xy_m", "control_sigma_z_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                bad.append(f"{name} must be > 0, got {v}")
        if len(self.format_mm) != 2 or not all(math.isfinite(v) and v > 0
                                               for v in self.format_mm):
            bad.append(f"format_mm must be two sizes > 0, got {self.format_mm}")
        for name in ("forward_overlap", "side_overlap"):
            v = getattr(self, name)
            if not (0.0 <= v < 1.0):
                bad.append(f"{name} must be in [0, 1), got {v}")
        if not 0.5 <= self.forward_overlap:
            bad.append("forward_overlap must be >= 0.5 so that successive models share "
                       f"the nadir points, got {self.forward_overlap}")
        for name in ("relief_m", "tilt_sigma_deg", "kappa_sigma_deg", "kappa_max_deg",
                     "position_sigma_m", "height_sigma_m", "jitter_mm", "sigma_mm",
                     "film_sigma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                bad.append(f"{name} must be >= 0, got {v}")
        if not 0.0 <= self.blunder_rate <= 1.0:
            bad.append(f"blunder_rate must be in [0, 1], got {self.blunder_rate}")
        for name in ("k1_per_mm2", "film_affinity", "film_shear", "terrain_Z_m"):
            if not math.isfinite(getattr(self, name)):
                bad.append(f"{name} must be finite")
        if self.tie_points not in TIE_PATTERNS:
            bad.append(f"tie_points must be one of {', '.join(map(str, TIE_PATTERNS))}, "
                       f"got {self.tie_points}")
        if self.control not in CONTROL_LAYOUTS:
            bad.append(f"control must be one of {', '.join(CONTROL_LAYOUTS)}, "
                       f"got {self.control!r}")
        if self.exterior not in EXTERIOR_CHOICES:
            bad.append(f"exterior must be one of {', '.join(EXTERIOR_CHOICES)}, "
                       f"got {self.exterior!r}")
        if self.block_xy_every < 1 or self.block_z_every < 1:
            bad.append("block_xy_every and block_z_every must be >= 1")
        n_interior = self.n_strips * max(self.photos_per_strip - 2, 0)
        if not 0 <= self.triple_gaps <= n_interior:
            bad.append(f"triple_gaps must be in [0, {n_interior}] (the interior photos), "
                       f"got {self.triple_gaps}")
        if not 0 <= self.gap_keep <= 1:
            bad.append(f"gap_keep must be 0 or 1 (a gap leaves fewer than two points), "
                       f"got {self.gap_keep}")
        if self.control_blunders < 0:
            bad.append(f"control_blunders must be >= 0, got {self.control_blunders}")
        if not (math.isfinite(self.control_blunder_m) and self.control_blunder_m > 0):
            bad.append(f"control_blunder_m must be > 0, got {self.control_blunder_m}")
        if self.control_blunder_axis not in CONTROL_BLUNDER_AXES:
            bad.append(f"control_blunder_axis must be one of {', '.join(CONTROL_BLUNDER_AXES)}"
                       f", got {self.control_blunder_axis!r}")
        if self.n_check < 0:
            bad.append(f"n_check must be >= 0, got {self.n_check}")
        if self.cross_strips not in CROSS_STRIP_COUNTS:
            bad.append(f"cross_strips must be 0 or 2 (one at each end of the block), got "
                       f"{self.cross_strips}")
        bad += _check_scan(self)
        bad += _check_gnss(self)
        try:
            parse_ap_values(self.systematic)
        except CalibrationSpecError as e:
            bad.append(str(e))
        if self.relief_m >= 0.5 * self.H_m:
            bad.append(f"relief_m ({self.relief_m}) must be below half the flying height")
        if bad:
            raise SimulationError("bad simulation parameters: " + "; ".join(bad))

    @property
    def in_crs(self) -> bool:
        """True when the block is simulated on the earth and written in ``crs``."""
        return self.crs is not None

    @property
    def scale(self) -> float:
        """Photo scale number H / f (ground metres per image metre)."""
        return self.H_m / (self.f_mm * 1e-3)

    @property
    def base_m(self) -> float:
        return (1.0 - self.forward_overlap) * self.format_mm[0] * 1e-3 * self.scale

    @property
    def strip_spacing_m(self) -> float:
        return (1.0 - self.side_overlap) * self.format_mm[1] * 1e-3 * self.scale


def _check_scan(cfg: SimulationConfig) -> list[str]:
    """Validate the fiducial and pixel options; returns the problems."""
    bad = []
    if cfg.fiducials not in FIDUCIAL_COUNTS:
        bad.append(f"fiducials must be one of {', '.join(map(str, FIDUCIAL_COUNTS))}, "
                   f"got {cfg.fiducials}")
    if not (math.isfinite(cfg.fiducial_sigma_mm) and cfg.fiducial_sigma_mm >= 0):
        bad.append(f"fiducial_sigma_mm must be >= 0, got {cfg.fiducial_sigma_mm}")
    px = cfg.pixel_size_mm
    if px is not None and not (math.isfinite(px) and px > 0):
        bad.append(f"pixel_size_mm must be > 0, got {px}")
    elif px is None and cfg.fiducials:
        bad.append("fiducials need pixel_size_mm (the scan's pixel size): the marks and "
                   "points are written in pixels")
    elif px is not None and not cfg.fiducials:
        n = [v / px for v in cfg.format_mm]
        if any(abs(v - round(v)) > 1e-6 for v in n):
            bad.append(f"a digital camera (pixel_size_mm without fiducials) needs a format "
                       f"of whole pixels; {cfg.format_mm} mm is {n[0]:g} x {n[1]:g} pixels "
                       f"of {px} mm")
    return bad


def _check_crs(cfg: SimulationConfig) -> list[str]:
    """Validate and normalise ``crs`` and ``origin_lonlat_h``; returns the problems."""
    if cfg.crs is None and cfg.origin_lonlat_h is None:
        return []
    if cfg.crs is None:
        return [("origin_lonlat_h (--origin) is only used with a crs (--crs); give both, or "
                "neither for a local Cartesian block")]
    if not isinstance(cfg.crs, str) or not cfg.crs.strip():
        return [f"crs must be a non-empty text such as 'EPSG:28404', got {cfg.crs!r}"]
    if cfg.origin_lonlat_h is None:
        return [(f"crs {cfg.crs!r} needs origin_lonlat_h (--origin LON,LAT[,H]): the "
                "longitude, latitude (degrees) and ellipsoidal height of the block centre")]
    try:
        o = tuple(float(v) for v in cfg.origin_lonlat_h)
    except (TypeError, ValueError):
        o = ()
    if len(o) == 2:
        o = (*o, float(cfg.terrain_Z_m))
    if len(o) != 3 or not all(math.isfinite(v) for v in o):
        return [("origin_lonlat_h must be 2 or 3 finite numbers (lon, lat[, h]), got "
                f"{cfg.origin_lonlat_h!r}")]
    if not (-180.0 <= o[0] <= 360.0 and -90.0 < o[1] < 90.0):
        return [(f"origin_lonlat_h {o!r}: longitude must be in [-180, 360] and latitude in "
                "(-90, 90) degrees (longitude first)")]
    object.__setattr__(cfg, "origin_lonlat_h", o)
    resolve_crs(cfg.crs)  # CRSError naming an unknown or unusable CRS
    return []


_AREA_COMMON = {"f_mm": 100.0, "format_mm": (180.0, 180.0), "forward_overlap": 0.6,
                "side_overlap": 0.3, "control": "strip", "tie_points": 9,
                "photos_per_strip": 12, "blunder_rate": 0.003, "blunder_mm": 0.1}


def _area(k, n_strips, H_m, n_check, **kw):
    """An area of the paper's Table 4: f = 100 mm, 180 x 180 mm, 60/30 % overlap, 12
    photos per strip, control at the ends and the middle of every strip, 9 points per
    model."""
    # a few blunders (0.3 % of the observations, 0.1 mm: about 10 sigma) for the rejection
    return SimulationConfig(name=f"area{k}", seed=100 + k, n_strips=n_strips, H_m=H_m,
                            n_check=n_check, **_AREA_COMMON, **kw,
                            description=f"Table 4 area {k}: {n_strips} strips, f = 100 mm, "
                                        f"H = {H_m:g} m")


PRESETS: dict[str, SimulationConfig] = {
    "demo": SimulationConfig(name="demo", seed=7, n_strips=2, photos_per_strip=6,
                             H_m=800.0, relief_m=30.0, n_check=8, sigma_mm=0.005,
                             description="demo: 2 strips x 6 photos, f = 100 mm, H = 800 m"),
    # image noise 0.010-0.012 mm, a little radial distortion and film deformation (mostly
    # per-photo random, which bends the strips in planimetry): check-point errors of single
    # strips of some tens of cm at H = 800 m and 10-20 cm at H = 400 m, as in Table 4
    "area1": _area(1, 8, 800.0, 102, relief_m=40.0, sigma_mm=0.010, k1_per_mm2=1.0e-9,
                   film_affinity=1.0e-4, film_sigma=2.5e-4),
    "area2": _area(2, 8, 800.0, 100, relief_m=60.0, sigma_mm=0.011, k1_per_mm2=1.5e-9,
                   film_affinity=1.5e-4, film_sigma=3.5e-4, tilt_sigma_deg=1.5),
    "area3": _area(3, 8, 800.0, 116, relief_m=50.0, sigma_mm=0.010, k1_per_mm2=1.2e-9,
                   film_affinity=1.2e-4, film_sigma=3.0e-4),
    "area4": _area(4, 8, 800.0, 110, relief_m=80.0, sigma_mm=0.012, k1_per_mm2=2.0e-9,
                   film_affinity=2.0e-4, film_sigma=5.0e-4, tilt_sigma_deg=1.5,
                   kappa_sigma_deg=2.0),
    "area5": _area(5, 6, 400.0, 55, relief_m=20.0, sigma_mm=0.010, k1_per_mm2=1.0e-9,
                   film_affinity=1.0e-4, film_sigma=2.0e-4),
    "area6": _area(6, 6, 400.0, 50, relief_m=30.0, sigma_mm=0.012, k1_per_mm2=2.0e-9,
                   film_affinity=2.0e-4, film_sigma=4.0e-4, tilt_sigma_deg=1.5),
}


def preset(name: str, **overrides) -> SimulationConfig:
    """A preset configuration, optionally with some fields replaced."""
    if name not in PRESETS:
        raise SimulationError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)}")
    return replace(PRESETS[name], **overrides) if overrides else PRESETS[name]


def config_as_dict(cfg: SimulationConfig) -> dict:
    """Plain dict of the parameters (tuples as lists), e.g. for JSON."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()}
