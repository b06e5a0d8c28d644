"""Simulated GNSS antenna positions and IMU attitudes (``SimulationConfig.gnss``/``imu``).

For photo i of strip k (true centre C_i, photo-to-ground rotation R_i, exposure time t_i):

* GNSS: ``A_i = C_i + R_i l + s_k + d_k (t_i - mean_k(t)) + n_i`` with the lever arm
  ``l = gnss_lever_arm_m`` (photo frame), per-strip shift ``s_k ~ N(0, gnss_shift_m^2)`` and
  drift ``d_k ~ N(0, gnss_drift_m_per_s^2)`` per axis, noise ``n_i ~ N(0, diag(sigma_xy^2,
  sigma_xy^2, sigma_z^2))``;
* exposure times: every ``base / gnss_speed_m_s`` seconds along a strip, with a turn of
  :data:`TURN_S` between strips (gnss.csv ``time``);
* IMU: ``R_imu,i = R_i R_b^T Exp(e_i)`` with the boresight ``R_b =
  opk_to_matrix(imu_boresight_deg)`` (photo -> IMU body) and ``e_i ~ N(0, imu_sigma_deg^2)``
  about the body axes; written as omega-phi-kappa (imu.csv).

With a CRS the corrections and noise are drawn in the local ENU frame and the positions and
attitudes written in the CRS, like the control.  The truth (shifts, drifts, boresight) is
:class:`NavigationTruth`, written as ``truth/gnss.csv`` and ``truth/imu.csv``.
"""

from __future__ import annotations

import math

import numpy as np

from aerotri.geometry.rotations import matrix_to_opk, opk_to_matrix
from aerotri.navigation import (
    GnssPositions,
    GnssSettings,
    ImuAttitudes,
    Navigation,
    NavigationTruth,
)

TURN_S = 120.0
"""Time between the last exposure of a strip and the first of the next one, seconds."""

GNSS_FIELDS = ("gnss", "gnss_sigma_xy_m", "gnss_sigma_z_m", "gnss_shift_m",
               "gnss_drift_m_per_s", "gnss_lever_arm_m", "gnss_speed_m_s", "imu",
               "imu_sigma_deg", "imu_boresight_deg")
"""GNSS/IMU options: listed in truth/README only when set, so older blocks keep their bytes."""


def check_config(cfg) -> list[str]:
    """The problems of the GNSS/IMU fields of a SimulationConfig."""
    bad = []
    for name in ("gnss_sigma_xy_m", "gnss_sigma_z_m", "gnss_speed_m_s"):
        v = getattr(cfg, name)
        if not (math.isfinite(v) and v > 0):
            bad.append(f"{name} must be > 0, got {v}")
    for name in ("gnss_shift_m", "gnss_drift_m_per_s", "imu_sigma_deg"):
        v = getattr(cfg, name)
        if not (math.isfinite(v) and v >= 0):
            bad.append(f"{name} must be >= 0, got {v}")
    for name in ("gnss_lever_arm_m", "imu_boresight_deg"):
        v = getattr(cfg, name)
        if len(v) != 3 or not all(math.isfinite(x) for x in v):
            bad.append(f"{name} must be three finite numbers, got {v}")
    if cfg.imu and not cfg.gnss:
        bad.append("imu needs gnss (imu.csv is used with gnss.csv)")
    return bad


def exposure_times(cfg, strips) -> dict:
    """Exposure time (s) of every photo: along each strip in flight order every
    ``base / gnss_speed_m_s``, :data:`TURN_S` between strips."""
    dt = cfg.base_m / cfg.gnss_speed_m_s
    out, t0 = {}, 0.0
    for st in strips:
        for j, p in enumerate(st.photos):
            out[p] = t0 + j * dt
        t0 += (len(st.photos) - 1) * dt + TURN_S
    return out


def simulate_navigation(cfg, rng_gnss, rng_imu, strips, photo_ids, C_local, R_local,
                        frame=None):
    """The simulated :class:`aerotri.navigation.Navigation` and its truth.

    Parameters
    ----------
    cfg : SimulationConfig
    rng_gnss, rng_imu : numpy.random.Generator
        Their own streams (the rest of the block does not move when these change).
    strips : sequence of aerotri.block.Strip
    photo_ids : sequence of str, shape (n,)
    C_local : ndarray, shape (n, 3)
        True projection centres in the simulation frame (local ENU with a CRS).
    R_local : ndarray, shape (n, 3, 3)
        True photo-to-ground rotations in that frame.
    frame : aerotri.crs.LocalFrame, optional
        With a CRS: positions and attitudes are written in it.

    Returns
    -------
    (Navigation, NavigationTruth) or (None, None) when ``cfg.gnss`` is off.
    """
    if not cfg.gnss:
        return None, None
    # the cross strips (the last ones, their photos last) draw after the normal strips,
    # so that these keep their values
    sig = np.array([cfg.gnss_sigma_xy_m, cfg.gnss_sigma_xy_m, cfg.gnss_sigma_z_m])
    shift, drift, noise = [], [], []
    for st in (strips[:len(strips) - cfg.cross_strips], strips[len(strips) - cfg.cross_strips:]):
        shift.append(cfg.gnss_shift_m * rng_gnss.standard_normal((len(st), 3)))
        drift.append(cfg.gnss_drift_m_per_s * rng_gnss.standard_normal((len(st), 3)))
        noise.append(sig * rng_gnss.standard_normal((sum(len(s.photos) for s in st), 3)))
    shift, drift, noise = np.vstack(shift), np.vstack(drift), np.vstack(noise)
    times = exposure_times(cfg, strips)
    pos = {p: i for i, p in enumerate(photo_ids)}
    lever = np.asarray(cfg.gnss_lever_arm_m, float)
    A = C_local + np.einsum("nij,j->ni", R_local, lever) + noise
    t = np.array([times[p] for p in photo_ids])
    for k, st in enumerate(strips):
        rows = [pos[p] for p in st.photos]
        tc = t[rows] - np.mean(t[rows])
        A[rows] += shift[k] + tc[:, None] * drift[k]
    Rb = opk_to_matrix(*np.radians(cfg.imu_boresight_deg))
    imu = None
    if cfg.imu:
        e = np.radians(cfg.imu_sigma_deg) * rng_imu.standard_normal((len(photo_ids), 3))
        R_imu = R_local @ Rb.T @ _expmap(e)
        opk = matrix_to_opk(R_imu)
        if frame is not None:
            opk = frame.opk_to_crs(opk, A)
        imu = ImuAttitudes(tuple(photo_ids), opk)
    A_out = A if frame is None else frame.to_crs(A)
    settings = GnssSettings(sigma_xy_m=float(cfg.gnss_sigma_xy_m),
                            sigma_z_m=float(cfg.gnss_sigma_z_m), lever_arm_m=tuple(lever),
                            imu_sigma_rad=tuple(np.radians([max(cfg.imu_sigma_deg, 1e-4)] * 3)))
    nav = Navigation(GnssPositions(tuple(photo_ids), A_out, time_s=t), imu, settings)
    truth = NavigationTruth(tuple(st.id for st in strips), shift, drift,
                            np.radians(np.asarray(cfg.imu_boresight_deg, float))
                            if cfg.imu else np.zeros(3), lever)
    return nav, truth


def _expmap(w):
    """Rotation matrices Exp(w) (Rodrigues), w shape (n, 3) radians -> (n, 3, 3)."""
    th = np.linalg.norm(w, axis=1)
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K = K - np.swapaxes(K, 1, 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(th > 1e-12, np.sin(th) / th, 1.0)
        b = np.where(th > 1e-12, (1 - np.cos(th)) / th ** 2, 0.5)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)
