"""Value objects of GNSS/IMU-aided blocks: antenna positions, IMU attitudes and the
``[gnss]`` settings of block.toml (data-model layer: no I/O, no gtsam).

Frames and signs (pinned in ``docs/gnss.md``):

* ``gnss.csv`` positions are of the GNSS antenna phase centre, in the block's ground frame
  (its CRS; the pipeline localizes them with the control);
* the lever arm is the vector from the projection centre to the antenna, in the photo
  frame of :mod:`aerotri.geometry.rotations` (x along the flight, y left, z up), metres:
  ``antenna = C + R_photo_to_ground @ lever_arm_m`` (+ the per-strip corrections);
* ``imu.csv`` attitudes are (omega, phi, kappa) of the IMU body frame in the block's
  convention, ``R_imu_to_ground = Rx(omega) Ry(phi) Rz(kappa)``; the boresight
  misalignment ``R_b`` maps photo to IMU body: ``R_photo_to_ground = R_imu_to_ground @
  R_b``, ``R_b = opk_to_matrix(*boresight_rad)`` (small angles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.arrays import arrays_equal, frozen_array

GNSS_MODES = ("none", "shift", "shift-drift")
"""Per-strip corrections of the GNSS positions: none, a constant shift, shift and linear
drift."""
IMU_CONVENTIONS = ("opk", "rph")
"""Attitude conventions of ``imu.csv``: omega-phi-kappa
(:func:`aerotri.geometry.rotations.opk_to_matrix`) or roll-pitch-heading
(:func:`aerotri.geometry.rotations.rph_to_matrix`); both are held as omega-phi-kappa once
read."""


@dataclass(frozen=True)
class GnssSettings:
    """The ``[gnss]`` table of block.toml.

    Attributes
    ----------
    sigma_xy_m, sigma_z_m : float
        Default precision of one antenna position (plan, height), metres; ``gnss.csv``
        ``sigma_X, sigma_Y, sigma_Z`` override it per photo.
    lever_arm_m : tuple of float, shape (3,)
        Projection centre to antenna, photo frame (x flight, y left, z up), metres.
    imu_sigma_rad : tuple of float, shape (3,)
        Precision of one IMU attitude about the photo x, y, z axes (omega, phi, kappa of a
        vertical photo), radians (block.toml: ``imu_sigma_deg``).
    boresight_rad : tuple of float, shape (3,)
        A-priori boresight misalignment (omega, phi, kappa of ``R_b``), radians
        (block.toml: ``boresight_deg``).
    boresight_sigma_rad : float
        Precision of the a-priori boresight, radians (block.toml: ``boresight_sigma_deg``).
    imu_convention : str
        ``opk`` (the block's omega-phi-kappa); ``imu.csv`` may state it per file.
    """

    sigma_xy_m: float = 0.05
    sigma_z_m: float = 0.05
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imu_sigma_rad: tuple[float, float, float] = tuple(np.radians([0.005, 0.005, 0.008]))
    boresight_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    boresight_sigma_rad: float = float(np.radians(1.0))
    imu_convention: str = "opk"

    def __post_init__(self):
        for name in ("sigma_xy_m", "sigma_z_m", "boresight_sigma_rad"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"[gnss] {name} must be > 0, got {v}")
        for name in ("lever_arm_m", "imu_sigma_rad", "boresight_rad"):
            v = tuple(float(x) for x in np.ravel(getattr(self, name)))
            if len(v) != 3 or not all(np.isfinite(v)):
                raise ValueError(f"[gnss] {name} must be three finite numbers, got {v}")
            object.__setattr__(self, name, v)
        if not all(s > 0 for s in self.imu_sigma_rad):
            raise ValueError(f"[gnss] imu sigmas must be > 0, got {self.imu_sigma_rad}")
        if self.imu_convention not in IMU_CONVENTIONS:
            raise ValueError(f"[gnss] imu_convention must be one of "
                             f"{', '.join(IMU_CONVENTIONS)}, got {self.imu_convention!r}")


@dataclass(frozen=True, eq=False, repr=False)
class GnssPositions:
    """Antenna positions of ``gnss.csv``.

    Attributes
    ----------
    photo_ids : tuple of str, shape (n,)
    XYZ_m : ndarray, shape (n, 3)
        Antenna phase centre, ground frame (CRS as read; local after ``localize``).
    sigma_m : ndarray, shape (n, 3)
        Per-photo sigmas, metres; NaN where the file gives none (the ``[gnss]`` default).
    time_s : ndarray, shape (n,)
        Exposure time, seconds (any origin); NaN where the file gives none.
    line : ndarray of int, shape (n,)
        Line of each row in the file (0 when made in memory).
    """

    photo_ids: tuple[str, ...]
    XYZ_m: np.ndarray
    sigma_m: np.ndarray | None = None
    time_s: np.ndarray | None = None
    line: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "photo_ids", tuple(map(str, self.photo_ids)))
        n = len(self.photo_ids)
        xyz = frozen_array(self.XYZ_m, shape_tail=(3,), name="XYZ_m")
        sig = frozen_array(np.full((n, 3), np.nan) if self.sigma_m is None else self.sigma_m,
                           shape_tail=(3,), name="sigma_m")
        t = np.array(np.full(n, np.nan) if self.time_s is None else self.time_s, float)
        t.flags.writeable = False
        line = np.array(np.zeros(n) if self.line is None else self.line, np.int64)
        line.flags.writeable = False
        if not (len(xyz) == len(sig) == len(t) == len(line) == n):
            raise ValueError("gnss photo_ids, XYZ_m, sigma_m, time_s must have one row each")
        if len(set(self.photo_ids)) != n:
            raise ValueError("a photo is listed twice in the GNSS positions")
        if not np.all(np.isfinite(xyz)):
            raise ValueError("GNSS positions must be finite")
        if np.any(sig <= 0):
            raise ValueError("GNSS sigmas must be > 0")
        for name, v in (("XYZ_m", xyz), ("sigma_m", sig), ("time_s", t), ("line", line)):
            object.__setattr__(self, name, v)
        object.__setattr__(self, "_pos", {p: i for i, p in enumerate(self.photo_ids)})

    def __len__(self):
        return len(self.photo_ids)

    def get(self, photo: str):
        return self._pos.get(photo)

    @property
    def has_time(self) -> bool:
        """Every row has an exposure time."""
        return bool(len(self.time_s)) and bool(np.all(np.isfinite(self.time_s)))

    def __repr__(self):
        return f"GnssPositions({len(self)} photos{', timed' if self.has_time else ''})"

    def equals(self, other: GnssPositions, atol: float = 0.0) -> bool:
        return (self.photo_ids == other.photo_ids
                and arrays_equal(self.XYZ_m, other.XYZ_m, atol)
                and arrays_equal(self.sigma_m, other.sigma_m, atol)
                and arrays_equal(self.time_s, other.time_s, atol))


@dataclass(frozen=True, eq=False, repr=False)
class ImuAttitudes:
    """IMU attitudes of ``imu.csv``.

    Attributes
    ----------
    photo_ids : tuple of str, shape (n,)
    opk_rad : ndarray, shape (n, 3)
        (omega, phi, kappa) of the IMU body frame, radians (the file stores degrees).
    line : ndarray of int, shape (n,)
    """

    photo_ids: tuple[str, ...]
    opk_rad: np.ndarray
    line: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "photo_ids", tuple(map(str, self.photo_ids)))
        n = len(self.photo_ids)
        opk = frozen_array(self.opk_rad, shape_tail=(3,), name="opk_rad")
        line = np.array(np.zeros(n) if self.line is None else self.line, np.int64)
        line.flags.writeable = False
        if len(opk) != n or len(line) != n:
            raise ValueError("imu photo_ids and opk_rad must have one row each")
        if len(set(self.photo_ids)) != n:
            raise ValueError("a photo is listed twice in the IMU attitudes")
        if not np.all(np.isfinite(opk)):
            raise ValueError("IMU attitudes must be finite")
        object.__setattr__(self, "opk_rad", opk)
        object.__setattr__(self, "line", line)
        object.__setattr__(self, "_pos", {p: i for i, p in enumerate(self.photo_ids)})

    def __len__(self):
        return len(self.photo_ids)

    def get(self, photo: str):
        return self._pos.get(photo)

    def __repr__(self):
        return f"ImuAttitudes({len(self)} photos)"

    def equals(self, other: ImuAttitudes, atol: float = 0.0) -> bool:
        return (self.photo_ids == other.photo_ids
                and arrays_equal(self.opk_rad, other.opk_rad, atol))


@dataclass(frozen=True, eq=False, repr=False)
class Navigation:
    """The GNSS/IMU data of a block: positions (``gnss.csv``), attitudes (``imu.csv``,
    optional) and the ``[gnss]`` settings."""

    gnss: GnssPositions
    imu: ImuAttitudes | None = None
    settings: GnssSettings = GnssSettings()

    def __repr__(self):
        return f"Navigation({self.gnss!r}{', ' + repr(self.imu) if self.imu else ''})"

    def equals(self, other: Navigation, atol: float = 0.0) -> bool:
        return (self.settings == other.settings and self.gnss.equals(other.gnss, atol)
                and (self.imu is None) == (other.imu is None)
                and (self.imu is None or self.imu.equals(other.imu, atol)))


@dataclass(frozen=True, eq=False)
class NavigationTruth:
    """True GNSS/IMU errors of a simulated block.

    Attributes
    ----------
    strip_ids : tuple of str
    shift_m : ndarray, shape (n_strips, 3)
    drift_m_per_s : ndarray, shape (n_strips, 3)
        Per second of exposure time, from the strip's mean time.
    boresight_rad : ndarray, shape (3,)
        (omega, phi, kappa) of ``R_b``; zeros without IMU.
    lever_arm_m : ndarray, shape (3,)
    """

    strip_ids: tuple[str, ...]
    shift_m: np.ndarray
    drift_m_per_s: np.ndarray
    boresight_rad: np.ndarray
    lever_arm_m: np.ndarray

    def __repr__(self):
        return f"NavigationTruth({len(self.strip_ids)} strips)"
