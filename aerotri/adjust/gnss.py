"""GNSS antenna positions and IMU attitudes as observations of the bundle (gtsam factors).

The model (``docs/gnss.md``), in the adjustment's ground frame (local ENU with a CRS):

* GNSS, one observation of three coordinates per photo::

      A_i = C_i + R_i l + s_k + d_k t_i

  ``C_i`` the projection centre, ``R_i`` its camera-to-ground rotation, ``l`` the lever
  arm (camera frame, metres), ``s_k`` and ``d_k`` the shift (m) and drift (m per second,
  or per photo without exposure times) of the photo's strip ``k``, ``t_i`` the exposure
  time (or the photo's position in the strip's flight order) minus the strip's mean.
  ``--gnss none``: no s, d (gtsam's C++ ``GPSFactorArm``); ``shift``: s only;
  ``shift-drift``: s and d (one ``CustomFactor`` per photo on the pose and the strip's
  correction vector: photos are few beside the image observations);
* IMU, one attitude per photo: ``R_imu,i = R_i R_b^T`` with the block-wide boresight
  ``R_b`` (photo -> IMU body) estimated as a ``Rot3`` with an a-priori prior; the error is
  ``Log(R_imu,meas^T R_i R_b^T)`` (radians about the IMU body axes), a ``CustomFactor`` on
  the pose and the boresight.

Noise models: GNSS diagonal ``(sigma_xy, sigma_xy, sigma_z)`` metres (per photo from
gnss.csv where given); IMU diagonal ``imu_sigma_rad`` about the body x, y, z (omega, phi,
kappa of a vertical photo); boresight prior isotropic ``boresight_sigma_rad``.

Datum (:func:`check_gnss_datum`): ``none`` fixes all seven parameters by itself (the
antenna positions of three photos or more, not on a line); ``shift`` fixes rotation and
scale but not the translation (a common shift of every strip moves the whole block), so
one point known in plan and one known in height are needed; ``shift-drift`` fixes nothing
(a common drift absorbs a rotation about Z and the scale, the Z drifts the tilt along the
strips, the Z shifts the tilt across them): the control must fix the datum alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.adjust import frames
from aerotri.adjust.covariance import joint_covariance
from aerotri.diagnostics import Diagnostic, warning
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix, skew
from aerotri.navigation import GNSS_MODES

_G = ord("g") << 56
_B = ord("b") << 56
BORESIGHT_KEY = _B
"""gtsam key of the block-wide boresight ``Rot3`` (``symbol('b', 0)``)."""

WEAK_FACTOR = 5.0
"""The per-strip corrections are weakly determined when the a-priori sigma of a strip's
correction at its end photos (shift plus drift times the half-length) exceeds this many
times the larger of the GNSS sigma and the photogrammetric precision of a projection
centre (photo scale times the image sigma): even dense control leaves the corrections at
about the latter (a centre's Y trades with its roll).  Measured (docs/gnss.md): 4 strips x
10 photos at 1:8,000, 5 um: corners alone 0.9-2.2 m in Y and Z, corners plus height chains
at most 0.16 m, limit 0.25 m; area1 (1:8,000, 10 um) with its dense strip control 0.18 m,
limit 0.40 m."""


def correction_key(k: int) -> int:
    """gtsam key of the correction vector of strip k (``symbol('g', k)``): a Vector of 3
    (shift) or 6 (shift, then drift) components."""
    return _G + int(k)


@dataclass(frozen=True, eq=False)
class GnssSetup:
    """The GNSS/IMU observations of one bundle adjustment, as arrays.

    Attributes
    ----------
    mode : str
        One of :data:`aerotri.navigation.GNSS_MODES`.
    photo : ndarray of int, shape (k,)
        Index (in the adjustment's photos) of every photo with a GNSS position.
    antenna_m : ndarray, shape (k, 3)
    sigma_m : ndarray, shape (k, 3)
    strip : ndarray of int, shape (k,)
        Index into ``strip_ids`` of each such photo.
    t : ndarray, shape (k,)
        Centred time (s) or photo sequence of each photo in its strip.
    time_unit : str
        ``"s"`` or ``"photo"``.
    strip_ids : tuple of str
        Strips with at least one GNSS photo.
    lever_cam_m : ndarray, shape (3,)
        The lever arm in gtsam's camera frame.
    imu_photo : ndarray of int, shape (m,)
    R_imu_cam : ndarray, shape (m, 3, 3)
        Measured IMU attitude as a camera-to-ground rotation (``R_imu_to_ground @ P``).
    imu_sigma_rad : ndarray, shape (3,)
    boresight0_cam : ndarray, shape (3, 3)
        A-priori boresight in the camera frame (``P R_b P``).
    boresight_sigma_rad : float
    """

    mode: str
    photo: np.ndarray
    antenna_m: np.ndarray
    sigma_m: np.ndarray
    strip: np.ndarray
    t: np.ndarray
    time_unit: str
    strip_ids: tuple[str, ...]
    lever_cam_m: np.ndarray
    imu_photo: np.ndarray
    R_imu_cam: np.ndarray
    imu_sigma_rad: np.ndarray
    boresight0_cam: np.ndarray
    boresight_sigma_rad: float

    def __repr__(self):
        return (f"GnssSetup({self.mode}, {len(self.photo)} GNSS photos in "
                f"{len(self.strip_ids)} strips, {len(self.imu_photo)} IMU)")

    @property
    def n_corr(self) -> int:
        """Components of one strip's correction vector (0, 3 or 6)."""
        return {"none": 0, "shift": 3, "shift-drift": 6}[self.mode]

    @property
    def has_imu(self) -> bool:
        return len(self.imu_photo) > 0

    @property
    def has_custom_factors(self) -> bool:
        """True when :func:`add_factors` adds Python ``CustomFactor``s (corrections or
        IMU); ``none`` without IMU is gtsam's C++ ``GPSFactorArm`` alone."""
        return self.n_corr > 0 or self.has_imu

    @property
    def extra_keys(self) -> list[int]:
        """Keys of the variables besides photos and points (corrections, boresight)."""
        keys = [correction_key(k) for k in range(len(self.strip_ids))] if self.n_corr else []
        return keys + ([BORESIGHT_KEY] if self.has_imu else [])

    @property
    def redundancy_delta(self) -> int:
        """Observation components less the unknowns these observations add."""
        n = 3 * len(self.photo) - self.n_corr * len(self.strip_ids)
        if self.has_imu:
            n += 3 * len(self.imu_photo)   # the boresight's 3 unknowns meet its 3-row prior
        return n

    @property
    def n_rows(self) -> int:
        """Rows of the factors :func:`add_factors` adds, in its order."""
        return 3 * len(self.photo) + (3 * len(self.imu_photo) + 3 if self.has_imu else 0)


def prepare_gnss(block, photo_ids, photo_strip, mode: str) -> GnssSetup | None:
    """The :class:`GnssSetup` of the adjustment's photos, or None (no navigation data).

    Parameters
    ----------
    block : aerotri.block.Block
        In the adjustment's frame (localized).
    photo_ids : sequence of str
        The adjustment's photos.
    photo_strip : mapping of str to str
        Strip of each photo (the first strip a photo is in).
    mode : str
        ``none``, ``shift`` or ``shift-drift``.
    """
    if mode not in GNSS_MODES:
        raise ValueError(f"unknown GNSS mode {mode!r}; valid: {', '.join(GNSS_MODES)}")
    nav = block.navigation
    if nav is None:
        return None
    s, g = nav.settings, nav.gnss
    rows = [(i, g.get(p)) for i, p in enumerate(photo_ids) if g.get(p) is not None]
    photo = np.array([i for i, _ in rows], int)
    gi = np.array([r for _, r in rows], int)
    sig = np.where(np.isfinite(g.sigma_m[gi]), g.sigma_m[gi],
                   [s.sigma_xy_m, s.sigma_xy_m, s.sigma_z_m]).reshape(-1, 3)
    strips = [photo_strip[photo_ids[i]] for i in photo]
    strip_ids = tuple(dict.fromkeys(st.id for st in block.strips if st.id in set(strips)))
    k_of = {sid: k for k, sid in enumerate(strip_ids)}
    strip = np.array([k_of[sid] for sid in strips], int)
    timed = g.has_time
    if timed:
        t = np.array(g.time_s[gi], float)
    else:
        seq = {p: j for st in block.strips for j, p in enumerate(st.photos)}
        t = np.array([seq[photo_ids[i]] for i in photo], float)
    # centred per strip: the shift is the correction at the strip's mean time, and shift
    # and drift are uncorrelated for evenly spaced photos
    if len(t):
        mean = np.bincount(strip, t, len(strip_ids)) / np.bincount(strip, None, len(strip_ids))
        t = t - mean[strip]
    imu = nav.imu
    ip = [(i, imu.get(p)) for i, p in enumerate(photo_ids)
          if imu is not None and imu.get(p) is not None]
    imu_photo = np.array([i for i, _ in ip], int)
    if ip:
        o = imu.opk_rad[[r for _, r in ip]]
        R_imu_cam = frames.photo_to_cam_rotation(opk_to_matrix(o[:, 0], o[:, 1], o[:, 2]))
    else:
        R_imu_cam = np.zeros((0, 3, 3))
    P = frames.P_PHOTO_TO_CAM
    Rb = opk_to_matrix(*s.boresight_rad)
    return GnssSetup(mode, photo, np.asarray(g.XYZ_m[gi], float).reshape(-1, 3), sig, strip, t,
                     "s" if timed else "photo", strip_ids, P @ np.asarray(s.lever_arm_m),
                     imu_photo, R_imu_cam, np.asarray(s.imu_sigma_rad, float), P @ Rb @ P,
                     float(s.boresight_sigma_rad))


def check_gnss_datum(setup: GnssSetup, control_rows) -> list[Diagnostic]:
    """What the datum lacks for the chosen GNSS model, or warnings about it.

    Raises
    ------
    DegenerateGeometryError
        When the control cannot supply what the GNSS model leaves free (message names it
        and the remedies).
    """
    if setup.mode == "shift-drift":
        n = np.bincount(setup.strip, minlength=len(setup.strip_ids))
        lone = [sid for sid, k in zip(setup.strip_ids, n) if k < 2]
        if lone:
            raise DegenerateGeometryError(
                f"--gnss shift-drift: strip(s) {', '.join(lone)} have fewer than two photos "
                "with a GNSS position, which cannot determine a drift; use --gnss shift or "
                "complete gnss.csv", code="gnss.drift_strip_too_short", strips=lone)
    plan = sum(r in ("control", "horizontal") for _, r, _, _ in control_rows)
    height = sum(r in ("control", "vertical") for _, r, _, _ in control_rows)
    have = f"the block has {plan} point(s) known in plan and {height} in height"
    if setup.mode == "none":
        if not control_rows:
            return [warning("gnss.datum_without_control",
                            "no ground control: the datum is the GNSS antenna positions' "
                            "alone; a common GNSS error (datum, antenna height) moves the "
                            "whole block undetected, and --gnss shift or shift-drift would "
                            "leave the block's translation (shift) or its whole datum "
                            "(shift-drift) undetermined")]
        return []
    if setup.mode == "shift" and (plan < 1 or height < 1):
        raise DegenerateGeometryError(
            "--gnss shift: a shift per strip leaves the block's translation undetermined "
            "(the GNSS fixes rotation and scale only); at least one control point known in "
            f"plan and one in height are needed, {have}. Add control, or run --gnss none "
            "for the GNSS-only datum", code="gnss.shift_needs_control",
            figures={"plan_points": plan, "height_points": height})
    if setup.mode == "shift-drift" and (plan < 2 or height < 3):
        lacks = []
        if plan < 2:
            lacks.append("the translation, rotation about Z and scale (a common shift and "
                         "drift of every strip)" if plan == 0 else
                         "the rotation about Z and the scale (a common X, Y drift)")
        if height < 3:
            lacks.append("the height" if height == 0 else "")
            lacks.append("the tilts along and across the strips (the Z drift and the Z "
                         "shifts of the strips)")
        raise DegenerateGeometryError(
            "--gnss shift-drift: a shift and drift per strip take the datum from the "
            f"control alone, and it lacks {', '.join(x for x in lacks if x)}; at least 2 "
            f"points known in plan and 3 in height, not on a line, are needed ({have}). "
            "Add control (the 4 block corners, and height control at both ends of the "
            "strips), or use --gnss shift", code="gnss.drift_needs_control",
            figures={"plan_points": plan, "height_points": height})
    return []


def insert_initial(values, setup: GnssSetup) -> None:
    """Zero corrections and the a-priori boresight into ``values``."""
    import gtsam

    if setup.n_corr:
        for k in range(len(setup.strip_ids)):
            values.insert(correction_key(k), np.zeros(setup.n_corr))
    if setup.has_imu:
        values.insert(BORESIGHT_KEY, gtsam.Rot3(setup.boresight0_cam))


def _gnss_error(l_cam, A, t, n_corr):
    """The error function of one photo's GNSS factor (pose, [corrections])."""
    drift = n_corr == 6

    def error(this, values, jacobians):
        keys = this.keys()
        pose = values.atPose3(keys[0])
        R = pose.rotation().matrix()
        e = np.asarray(pose.translation()) + R @ l_cam - A
        if n_corr:
            c = values.atVector(keys[1])
            e = e + c[:3] + (t * c[3:6] if drift else 0.0)
        if jacobians is not None:
            # Pose3 retract: R' = R Exp(w), C' = C + R v (tangent order: w, v)
            jacobians[0] = np.hstack([-R @ skew(l_cam), R])
            if n_corr:
                jacobians[1] = np.hstack([np.eye(3), t * np.eye(3)]) if drift else np.eye(3)
        return e

    return error


def _imu_error(R_meas):
    """The error function of one photo's IMU factor (pose, boresight):
    ``Log(R_meas^T R B^T)``; d/dw = J B, d/du = -J B with J the inverse right Jacobian."""
    import gtsam

    Rm_T = np.asarray(R_meas).T

    def error(this, values, jacobians):
        keys = this.keys()
        R = values.atPose3(keys[0]).rotation().matrix()
        B = values.atRot3(keys[1]).matrix()
        e = gtsam.Rot3.Logmap(gtsam.Rot3(Rm_T @ R @ B.T))
        if jacobians is not None:
            JB = gtsam.Rot3.LogmapDerivative(e) @ B
            jacobians[0] = np.hstack([JB, np.zeros((3, 3))])
            jacobians[1] = -JB
        return np.asarray(e, float)

    return error


def add_factors(graph, setup: GnssSetup, pose_key) -> list:
    """Add the GNSS, IMU and boresight-prior factors to ``graph``; returns them."""
    import gtsam

    out = []
    for i, A, sig, k, t in zip(setup.photo, setup.antenna_m, setup.sigma_m, setup.strip,
                               setup.t):
        # one antenna position: diagonal sigmas in metres (plan, plan, height)
        nm = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sig, float))
        if setup.n_corr == 0:
            f = gtsam.GPSFactorArm(pose_key(int(i)), np.asarray(A, float), setup.lever_cam_m, nm)
        else:
            f = gtsam.CustomFactor(nm, [pose_key(int(i)), correction_key(int(k))],
                                   _gnss_error(setup.lever_cam_m, np.asarray(A, float),
                                               float(t), setup.n_corr))
        out.append(f)
    if setup.has_imu:
        # one IMU attitude: radians about the body axes
        nm = gtsam.noiseModel.Diagonal.Sigmas(setup.imu_sigma_rad)
        for i, Rm in zip(setup.imu_photo, setup.R_imu_cam):
            out.append(gtsam.CustomFactor(nm, [pose_key(int(i)), BORESIGHT_KEY],
                                          _imu_error(Rm)))
        # the a-priori boresight (calibration flight or the manufacturer's), isotropic
        out.append(gtsam.PriorFactorRot3(BORESIGHT_KEY, gtsam.Rot3(setup.boresight0_cam),
                                         gtsam.noiseModel.Isotropic.Sigma(
                                             3, setup.boresight_sigma_rad)))
    for f in out:
        graph.add(f)
    return out


def chi2(factors, values) -> float:
    """Sum of squared whitened residuals of the GNSS/IMU factors."""
    return float(sum(2.0 * f.error(values) for f in factors))


@dataclass(frozen=True, eq=False)
class GnssCorrections:
    """The estimated GNSS/IMU parameters of an adjustment, with sigmas and correlations.

    Attributes
    ----------
    mode : str
    strip_ids : tuple of str
    time_unit : str
        ``"s"`` (drift in m/s) or ``"photo"`` (drift in m per photo).
    shift_m, shift_sigma_m : ndarray, shape (n_strips, 3)
        NaN with ``mode="none"``.
    drift_m, drift_sigma_m : ndarray, shape (n_strips, 3)
        Per ``time_unit``; NaN unless ``mode="shift-drift"``.
    boresight_rad, boresight_sigma_rad : ndarray, shape (3,)
        (omega, phi, kappa) of ``R_b`` (photo -> IMU body); NaN without IMU.
    parameter_names : tuple of str
        Names of the rows of ``correlation`` (``shift_X[1]``, ``drift_Z[2]``,
        ``boresight_omega``...).
    correlation : ndarray, shape (p, p)
    photo_ids : tuple of str
        Photos with a GNSS position.
    gnss_residual_m : ndarray, shape (k, 3)
        Adjusted minus measured antenna position.
    imu_photo_ids : tuple of str
    imu_residual_rad : ndarray, shape (m, 3)
        ``Log(R_meas^T R R_b^T)`` about the photo x, y, z axes.
    sigma_factor : float
        The a-priori sigmas are multiplied by this (the adjustment's sigma0) in the
        ``*_sigma_*`` fields.
    warnings : tuple of aerotri.diagnostics.Diagnostic
        Weakly determined drifts and what would fix them (``gnss.weak_correction``,
        ``gnss.indeterminate_correction``), suspect antenna positions.
    """

    mode: str
    strip_ids: tuple[str, ...]
    time_unit: str
    shift_m: np.ndarray
    shift_sigma_m: np.ndarray
    drift_m: np.ndarray
    drift_sigma_m: np.ndarray
    boresight_rad: np.ndarray
    boresight_sigma_rad: np.ndarray
    parameter_names: tuple[str, ...]
    correlation: np.ndarray
    photo_ids: tuple[str, ...]
    gnss_residual_m: np.ndarray
    imu_photo_ids: tuple[str, ...]
    imu_residual_rad: np.ndarray
    sigma_factor: float = 1.0
    warnings: tuple[Diagnostic, ...] = ()

    def __repr__(self):
        return (f"GnssCorrections({self.mode}, {len(self.strip_ids)} strips, "
                f"{len(self.photo_ids)} GNSS photos, {len(self.imu_photo_ids)} IMU)")

    @property
    def gnss_rms_m(self) -> np.ndarray:
        """RMS of the antenna residuals in X, Y, Z, shape (3,)."""
        r = self.gnss_residual_m
        return np.sqrt(np.mean(r ** 2, axis=0)) if len(r) else np.full(3, np.nan)

    @property
    def imu_rms_rad(self) -> np.ndarray:
        r = self.imu_residual_rad
        return np.sqrt(np.mean(r ** 2, axis=0)) if len(r) else np.full(3, np.nan)


def _names(setup: GnssSetup) -> list[str]:
    out = []
    for sid in setup.strip_ids:
        if setup.n_corr:
            out += [f"shift_{a}[{sid}]" for a in "XYZ"]
        if setup.n_corr == 6:
            out += [f"drift_{a}[{sid}]" for a in "XYZ"]
    if setup.has_imu:
        out += ["boresight_omega", "boresight_phi", "boresight_kappa"]
    return out


def corrections(setup: GnssSetup, graph, values, factors, photo_ids, ordering=None,
                sigma0: float = 1.0, reference_m: float = 0.0) -> GnssCorrections:
    """The :class:`GnssCorrections` of a solved adjustment.

    ``ordering``: the adjustment's elimination ordering (the joint marginal of the
    corrections eliminates everything else first).  ``sigma0``: the sigmas are the
    a-priori ones times this when it exceeds 1 (an optimistic a-priori model).
    ``reference_m``: :func:`reference_sigma_m` of the block (the weak-correction test).
    """
    ns = len(setup.strip_ids)
    shift = np.full((ns, 3), np.nan)
    drift = np.full((ns, 3), np.nan)
    for k in range(ns if setup.n_corr else 0):
        c = values.atVector(correction_key(k))
        shift[k] = c[:3]
        if setup.n_corr == 6:
            drift[k] = c[3:6]
    keys = setup.extra_keys
    names = _names(setup)
    cov = np.full((len(names), len(names)), np.nan)
    if keys:
        try:
            cov = joint_covariance(graph, values, keys, ordering)
        except (RuntimeError, np.linalg.LinAlgError):
            pass
    P = frames.P_PHOTO_TO_CAM
    bs = np.full(3, np.nan)
    if setup.has_imu:
        Bc = values.atRot3(BORESIGHT_KEY).matrix()
        bs = matrix_to_opk(P @ Bc @ P)
        # camera-frame tangent -> photo frame: u_photo = P u_cam (signs of y, z flip)
        flip = np.ones(len(names))
        flip[-2:] = -1.0
        cov = cov * flip[:, None] * flip[None, :]
    cov_apriori = cov
    factor = max(1.0, float(sigma0)) if np.isfinite(sigma0) else 1.0
    sd = np.sqrt(np.clip(np.diagonal(cov), 0.0, None)) * factor
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd) * factor ** 2
    per = setup.n_corr
    shift_sd = np.full((ns, 3), np.nan)
    drift_sd = np.full((ns, 3), np.nan)
    for k in range(ns if per else 0):
        shift_sd[k] = sd[per * k:per * k + 3]
        if per == 6:
            drift_sd[k] = sd[per * k + 3:per * k + 6]
    bs_sd = sd[-3:] if setup.has_imu else np.full(3, np.nan)
    # residuals: the factors' unwhitened errors (adjusted minus measured)
    n_g = len(setup.photo)
    res_g = np.array([f.unwhitenedError(values) for f in factors[:n_g]]).reshape(-1, 3)
    res_i = np.array([P @ f.unwhitenedError(values)
                      for f in factors[n_g:n_g + len(setup.imu_photo)]]).reshape(-1, 3)
    warnings = _weak_corrections(setup, cov_apriori, reference_m)
    warnings += _suspect_positions(setup, res_g, photo_ids, factor)
    return GnssCorrections(setup.mode, setup.strip_ids, setup.time_unit, shift, shift_sd,
                           drift, drift_sd, bs, bs_sd, tuple(names), corr,
                           tuple(photo_ids[i] for i in setup.photo), res_g,
                           tuple(photo_ids[i] for i in setup.imu_photo), res_i, factor,
                           tuple(warnings))



DRIFT_TEST_ALPHA = 1e-3
"""Significance level of :func:`drift_test` (``--gnss auto`` keeps the shift model unless
the drifts are significant at this level)."""


@dataclass(frozen=True)
class DriftTest:
    """The F test of the per-strip drifts: ``shift`` (the null model) against
    ``shift-drift``.

    ``F = ((chi2_shift - chi2_drift) / q) / (chi2_drift / r_drift)``, with ``q`` the number
    of drift parameters (3 per strip) and ``chi2 = sigma0^2 r`` of each solution; under the
    null hypothesis (no drift) F follows Fisher's F(q, r_drift).  That compares the two
    solutions on the same observations only: when their data snooping rejected different
    observations (a drift the shift model cannot take up is rejected as image blunders,
    which lowers its chi2), the test is the equivalent one on the drift solution alone,
    ``F = d^T Sigma_dd^-1 d / q`` with the drifts ``d`` and their a-posteriori covariance
    (``kind`` ``"wald"``; ``"lr"`` for the chi2 difference).
    """

    F: float
    q: int
    redundancy: int
    p_value: float
    kind: str = "lr"

    @property
    def significant(self) -> bool:
        return self.p_value < DRIFT_TEST_ALPHA


def drift_test(shift, drift) -> DriftTest:
    """:class:`DriftTest` of two adjustment results of the same block (``shift`` and
    ``shift-drift``; AdjustmentResult-like: ``sigma0``, ``redundancy``, ``gnss``)."""
    from scipy.stats import f as fisher

    q = 3 * int(np.sum(np.isfinite(drift.gnss.drift_m[:, 0])))
    r = int(drift.redundancy)
    if not _same_rejections(shift, drift):
        F = _wald_drifts(drift.gnss, q)
        if F is not None:
            return DriftTest(F, q, r, float(fisher.sf(F, q, r)) if r > 0 else 1.0, "wald")
    c_s = float(shift.sigma0) ** 2 * int(shift.redundancy)
    c_d = float(drift.sigma0) ** 2 * r
    if q <= 0 or r <= 0 or not np.isfinite(c_s + c_d) or c_d <= 0:
        return DriftTest(float("nan"), q, r, 1.0)
    F = max(c_s - c_d, 0.0) / q / (c_d / r)
    return DriftTest(float(F), q, r, float(fisher.sf(F, q, r)))


def _same_rejections(a, b) -> bool:
    """Whether two results rejected the same observations (results without the record
    count as the same)."""
    ra, rb = getattr(a, "rejected", None), getattr(b, "rejected", None)
    if ra is None or rb is None:
        return True
    return {(x.photo, x.point) for x in ra} == {(x.photo, x.point) for x in rb}


def _wald_drifts(g, q: int) -> float | None:
    """``d^T Sigma^-1 d / q`` of the drifts of corrections ``g`` (their a-posteriori sigmas
    and correlations); None when they are not all finite or the covariance is singular."""
    names = list(g.parameter_names)
    idx, d, s = [], [], []
    for k, sid in enumerate(g.strip_ids):
        for a, ax in enumerate("XYZ"):
            name = f"drift_{ax}[{sid}]"
            if name in names and np.isfinite(g.drift_m[k, a]):
                idx.append(names.index(name))
                d.append(g.drift_m[k, a])
                s.append(g.drift_sigma_m[k, a])
    if len(idx) != q or q == 0:
        return None
    d, s = np.asarray(d), np.asarray(s)
    C = np.asarray(g.correlation, float)[np.ix_(idx, idx)]
    cov = C * np.outer(s, s)
    if not (np.all(np.isfinite(cov)) and np.all(s > 0)):
        return None
    try:
        x = np.linalg.solve(cov, d)
    except np.linalg.LinAlgError:
        return None
    return float(d @ x) / q


def end_sigmas(setup: GnssSetup, cov) -> np.ndarray:
    """Sigma of each strip's GNSS correction ``s + d t`` at its first and last photo
    (the larger), per axis, shape (n_strips, 3), metres; from the joint covariance
    ``cov`` of :func:`corrections` (before any sigma0 factor)."""
    per, ns = setup.n_corr, len(setup.strip_ids)
    out = np.full((ns, 3), np.nan)
    for k in range(ns if per else 0):
        on = setup.strip == k
        ts = [float(np.min(setup.t[on])), float(np.max(setup.t[on]))] if np.any(on) else [0.0]
        for a in range(3):
            i = per * k + a
            v = [cov[i, i] + (t * t * cov[i + 3, i + 3] + 2 * t * cov[i, i + 3]
                              if per == 6 else 0.0) for t in ts]
            out[k, a] = np.sqrt(max(max(v), 0.0))
    return out


SUSPECT_RESIDUAL = 4.0
"""An antenna residual above this many sigmas (times sigma0 when > 1) names the photo as a
suspect GNSS position (not rejected: data snooping covers the image observations and the
control only)."""


def _suspect_positions(setup: GnssSetup, residual_m, photo_ids,
                       factor: float) -> list[Diagnostic]:
    """A warning naming the photos whose antenna residual exceeds
    :data:`SUSPECT_RESIDUAL` sigmas (cycle slips, a wrong time match)."""
    if not len(residual_m):
        return []
    z = np.abs(residual_m) / (setup.sigma_m * factor)
    bad = np.flatnonzero(np.max(z, axis=1) > SUSPECT_RESIDUAL)
    if not len(bad):
        return []
    worst = bad[np.argsort(-np.max(z[bad], axis=1))][:10]
    return [warning(
        "gnss.suspect_position", f"GNSS position(s) of {len(bad)} photo(s) suspect (antenna "
        f"residual above {SUSPECT_RESIDUAL:g} sigmas): " + ", ".join(
            f"{photo_ids[setup.photo[i]]} ({float(np.max(np.abs(residual_m[i]))):.2f} m)"
            for i in worst) + ("..." if len(bad) > 10 else "")
        + "; check gnss.csv there (cycle slips, exposure time matching)",
        photos=[photo_ids[setup.photo[i]] for i in bad],
        figures={"n_photos": len(bad),
                 "max_residual_m": float(np.max(np.abs(residual_m[bad])))})]


def reference_sigma_m(C_m, X_m, f_mm, sigma_mm) -> float:
    """Photogrammetric precision of a projection centre, about the photo scale times the
    image sigma: ``(median C_Z - median X_Z) / median f * median sigma``, metres."""
    H = float(np.median(np.asarray(C_m)[:, 2]) - np.median(np.asarray(X_m)[:, 2])) \
        if len(X_m) else 0.0
    return abs(H) / float(np.median(f_mm)) * float(np.median(sigma_mm))


def _weak_corrections(setup: GnssSetup, cov, reference_m: float) -> list[Diagnostic]:
    """A warning naming the strips whose correction at the strip ends is known worse than
    :data:`WEAK_FACTOR` times the GNSS sigma or ``reference_m`` (the larger), and what
    control would fix it."""
    if not setup.n_corr:
        return []
    what = "drifts" if setup.n_corr == 6 else "shifts"
    end = end_sigmas(setup, cov)
    if not np.all(np.isfinite(end)):
        return [warning("gnss.indeterminate_correction",
                        f"the per-strip GNSS {what} are indeterminate (singular system): add "
                        "height control at both ends of every strip (height chains) or fly "
                        "cross strips", strips=setup.strip_ids)]
    weak = []
    for k, sid in enumerate(setup.strip_ids):
        on = setup.strip == k
        limit = WEAK_FACTOR * np.maximum(np.median(setup.sigma_m[on], axis=0), reference_m)
        bad = [a for a in range(3) if end[k, a] > limit[a]]
        if bad:
            weak.append((sid, bad))
    if not weak:
        return []
    axes = sorted({a for _, b in weak for a in b})
    fixes = ("add height control (vertical or full points) at both ends of every strip "
             "(height chains across the block) or fly cross strips at both ends of the block")
    if 0 in axes:
        fixes += "; X needs plan control at the strip ends (or cross strips)"
    return [warning(
        "gnss.weak_correction", f"GNSS {what} weakly determined: on strip(s) "
        f"{', '.join(s for s, _ in weak)} the {'/'.join('XYZ'[a] for a in axes)} correction "
        f"at the strip ends has a sigma of up to {float(np.nanmax(end)):.3f} m a priori, more "
        f"than {WEAK_FACTOR:g} times the GNSS or photogrammetric precision of a projection "
        "centre: the control does not hold the strips (their roll and bending trade against "
        f"the corrections) and the GNSS adds little there. To fix it, {fixes}",
        strips=[s for s, _ in weak],
        figures={"sigma_end_max_m": float(np.nanmax(end)), "weak_factor": WEAK_FACTOR})]
