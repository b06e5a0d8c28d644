"""Accuracy and reliability pre-analysis of a planned block, from its geometry alone.

The image points are predicted by collinearity (:mod:`aerotri.design.planned`), so the
bundle adjustment is at its solution from the start: the planned values are the truth and
the linearisation point.  From the normal equations there:

* predicted sigmas of the points: the gtsam marginals of the bundle
  (:func:`aerotri.adjust.adjust_bundle` with ``covariance``, a priori, sigma0 = 1) for the
  check points; the same numbers for every point from the dense inverse ``Q`` of the
  normal matrix built here (tested equal);
* redundancy numbers ``r_i = 1 - (A Q A^T P)_ii`` of every image coordinate and control
  coordinate (their sum is the redundancy);
* minimal detectable blunders (Baarda): ``nabla_i = delta0 sigma_i / sqrt(r_i)`` with
  ``delta0 = 4.13``, the non-centrality of a one-dimensional test at significance
  alpha0 = 0.1 % (two-sided) with power beta0 = 80 %;
* their effect on the ground: ``dX = Q A^T P e_i nabla_i``, on the point the observation
  belongs to, largest over its observations, horizontal and vertical (the external
  reliability of that point).

Unknowns of the dense system: per photo a small rotation about the ground axes
(``R' = (I + [dtheta]x) R``) and the projection centre, per point X, Y, Z.  Point
covariances do not depend on how the rotations are parametrised, so they match gtsam's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aerotri.adjust import adjust_bundle
from aerotri.adjust.noise import AXES_OF_ROLE
from aerotri.design.planned import PlannedBlock
from aerotri.diagnostics import as_records, note, warning
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.collinearity import jacobian_pose
from aerotri.report.build import json_ready

DELTA0 = 4.13
"""Baarda's non-centrality for alpha0 = 0.1 % (two-sided, one dimension), beta0 = 80 %."""
ALPHA0, BETA0 = 0.001, 0.80
PLAN_SCHEMA = "aerotri.plan/1"
"""Schema of ``aerotri plan --json`` (:meth:`PlanResult.report` with its provenance)."""
PLAN_COLUMNS = ("point", "role", "X_m", "Y_m", "Z_m", "rays", "sigma_X_m", "sigma_Y_m",
                "sigma_Z_m", "r_min", "uncontrolled", "mdb_mm", "effect_xy_m", "effect_z_m",
                "control_mdb_m")
"""The columns of ``aerotri plan --csv`` (one row per point; empty: not computed, or
uncontrolled)."""
DENSE_MAX_UNKNOWNS = 6000
"""Largest system inverted densely for the redundancy numbers (the inverse and its
right-hand side take 2 x 8 u^2 bytes, 0.6 GB at this size; beyond it only the gtsam sigmas
of the check points are computed)."""
R_UNCONTROLLED = 0.01
"""Redundancy numbers below this are uncontrolled observations: a blunder there cannot be
found (its MDB would exceed delta0 / 0.1 = 41 sigma; the x coordinates of a two-ray tie point
have r ~ 1e-5), so no MDB and no effect are given for them (None, with the flag
``uncontrolled``), nor for the points they belong to."""


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A pre-analysis (:func:`plan_block`).

    Attributes
    ----------
    planned : PlannedBlock
    point_ids, roles : tuple of str, shape (k,)
        The points of the adjustment (role ``tie`` for points not in ground_points.csv).
    XYZ_m : ndarray, shape (k, 3)
    rays : ndarray of int, shape (k,)
    sigma_m : ndarray, shape (k, 3)
        Predicted a-priori sigma X, Y, Z (metres): gtsam marginals for the check points,
        the dense inverse for the others (NaN without it).
    r_min : ndarray, shape (k,)
        Smallest redundancy number of the point's image coordinates (and control
        coordinates).
    mdb_mm : ndarray, shape (k,)
        Largest minimal detectable blunder of its image coordinates, mm.
    effect_xy_m, effect_z_m : ndarray, shape (k,)
        Largest effect of such a blunder on the point, horizontal and vertical, metres.
    control_mdb_m : ndarray, shape (k,)
        Largest minimal detectable blunder of its control coordinates (NaN for points
        without control), metres.
    obs_photo, obs_point : tuple of str, shape (n,)
    obs_r : ndarray, shape (n, 2)
        Redundancy numbers of x and y of every image observation.
    obs_mdb_mm : ndarray, shape (n, 2)
    redundancy : int
        Observation and prior components minus unknowns.
    n_unknowns : int
    dense : bool
        Whether the reliability figures were computed (the system was small enough).
    warnings : tuple of aerotri.diagnostics.Diagnostic
    """

    planned: PlannedBlock
    point_ids: tuple
    roles: tuple
    XYZ_m: np.ndarray = field(repr=False)
    rays: np.ndarray = field(repr=False)
    sigma_m: np.ndarray = field(repr=False)
    r_min: np.ndarray = field(repr=False)
    mdb_mm: np.ndarray = field(repr=False)
    effect_xy_m: np.ndarray = field(repr=False)
    effect_z_m: np.ndarray = field(repr=False)
    control_mdb_m: np.ndarray = field(repr=False)
    obs_photo: tuple = field(repr=False)
    obs_point: tuple = field(repr=False)
    obs_r: np.ndarray = field(repr=False)
    obs_mdb_mm: np.ndarray = field(repr=False)
    redundancy: int = 0
    n_unknowns: int = 0
    dense: bool = True
    warnings: tuple = ()

    def __repr__(self):
        return (f"PlanResult({self.planned.block.name}: {len(self.point_ids)} points, "
                f"{len(self.obs_photo)} observations, redundancy {self.redundancy})")

    def select(self, role: str) -> np.ndarray:
        return np.flatnonzero(np.array(self.roles, dtype=object) == role)

    def report(self) -> dict:
        """JSON-ready report (metres, mm for image blunders; NaN as null)."""
        def rms(rows):
            s = self.sigma_m[rows]
            s = s[np.all(np.isfinite(s), axis=1)]
            if not len(s):
                return {"n": 0}
            r = np.sqrt(np.mean(s ** 2, axis=0))
            return {"n": int(len(s)), "sigma_X_m": float(r[0]), "sigma_Y_m": float(r[1]),
                    "sigma_Z_m": float(r[2])}

        b = self.planned.block
        every = np.arange(len(self.point_ids))
        # coordinates in the design's CRS; sigmas in the axes of the adjustment's frame
        XYZ = self.planned.XYZ_crs_m(self.XYZ_m)
        dem = self.planned.dem
        out = {
            "block": b.name,
            "design": {"photos": len(b.photos), "points": len(self.point_ids),
                       "observations": len(self.obs_photo),
                       "generated_tie_points": self.planned.generated_ties,
                       "terrain_Z_m": self.planned.terrain_Z_m,
                       "crs": self.planned.crs,
                       "dem": None if dem is None else dem.source},
            "adjustment": {"unknowns": self.n_unknowns, "redundancy": self.redundancy},
            "test": {"delta0": DELTA0, "alpha0": ALPHA0, "beta0": BETA0,
                     "note": "Baarda: minimal detectable blunder delta0 sigma / sqrt(r)"},
            "predicted": {"note": "a-priori sigmas (sigma0 = 1), metres; check points from "
                                  "gtsam marginals, the others from the dense inverse"
                                  + ("; in the local east, north, up axes of the CRS's "
                                     "topocentric frame" if self.planned.crs else ""),
                          "check": rms(self.select("check")), "all": rms(every)},
            "reliability": self._reliability_summary(),
            "points": [{"point": p, "role": self.roles[k], "X_m": XYZ[k, 0],
                        "Y_m": XYZ[k, 1], "Z_m": XYZ[k, 2],
                        "rays": int(self.rays[k]), "sigma_X_m": self.sigma_m[k, 0],
                        "sigma_Y_m": self.sigma_m[k, 1], "sigma_Z_m": self.sigma_m[k, 2],
                        "r_min": self.r_min[k],
                        "uncontrolled": bool(self.dense and self.mdb_mm[k] == np.inf),
                        "mdb_mm": self.mdb_mm[k],
                        "effect_xy_m": self.effect_xy_m[k], "effect_z_m": self.effect_z_m[k],
                        "control_mdb_m": self.control_mdb_m[k]}
                       for k, p in enumerate(self.point_ids)],
            "observations": [{"photo": a, "point": q, "r_x": r[0], "r_y": r[1],
                              "uncontrolled_x": bool(m[0] == np.inf),
                              "uncontrolled_y": bool(m[1] == np.inf),
                              "mdb_x_mm": m[0], "mdb_y_mm": m[1]}
                             for a, q, r, m in zip(self.obs_photo, self.obs_point, self.obs_r,
                                                   self.obs_mdb_mm)],
            "warnings": as_records(self.warnings),
        }
        return json_ready(out)

    def _reliability_summary(self) -> dict:
        if not self.dense:
            return {"computed": False}
        r = self.obs_r.ravel()
        m = self.obs_mdb_mm.ravel()
        fin = np.isfinite(m)
        return {"computed": True, "uncontrolled_below_r": R_UNCONTROLLED,
                "r_min": float(r.min()), "r_median": float(np.median(r)),
                "r_mean": float(r.mean()), "uncontrolled": int((~fin).sum()),
                "mdb_median_mm": float(np.median(m[fin])) if fin.any() else None,
                "mdb_max_mm": float(m[fin].max()) if fin.any() else None,
                "effect_xy_max_m": float(np.nanmax(self.effect_xy_m))
                if np.isfinite(self.effect_xy_m).any() else None,
                "effect_z_max_m": float(np.nanmax(self.effect_z_m))
                if np.isfinite(self.effect_z_m).any() else None}


def _control_components(ground, point_ids):
    """(point index, axis, sigma) of every control prior component."""
    out = []
    for j, p in enumerate(point_ids):
        g = ground.get(p)
        if g is None:
            continue
        for ax in AXES_OF_ROLE.get(ground.roles[g], ()):
            out.append((j, ax, float(ground.sigma_m[g, ax])))
    return out


def _dense_reliability(pb: PlannedBlock, point_pos, photo_pos):
    """Normal matrix, its inverse and the reliability figures (module docstring)."""
    from scipy import sparse
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

    b, net = pb.block, pb.planned
    img = b.image
    ph = np.array([photo_pos[img.photo_ids[i]] for i in img.photo_idx], int)
    pt = np.array([point_pos[img.point_ids[j]] for j in img.point_idx], int)
    n_ph, n_pt = len(net.photo_ids), len(net.point_ids)
    u = 6 * n_ph + 3 * n_pt
    f = np.array([b.camera_of(p).f_mm for p in net.photo_ids])[ph]
    sig = np.array([b.camera_of(p).sigma_mm for p in net.photo_ids])[ph]
    # columns: small rotation about the ground axes (rad), centre (m), point (m)
    J_pose = jacobian_pose(net.R_photo_to_frame[ph], net.C_m[ph], net.XYZ_m[pt], f,
                           rotation="ground")
    J = np.concatenate([J_pose, -J_pose[..., 3:]], axis=-1)      # (n, 2, 9)
    a = J / sig[:, None, None]                       # whitened: unit-variance coordinates
    cols = np.concatenate([6 * ph[:, None] + np.arange(6),
                           6 * n_ph + 3 * pt[:, None] + np.arange(3)], axis=1)   # (n, 9)
    n = len(ph)
    rows = (2 * np.arange(n))[:, None, None] + np.arange(2)[None, :, None]
    A = sparse.csr_matrix((a.ravel(), (np.broadcast_to(rows, a.shape).ravel(),
                                       np.broadcast_to(cols[:, None, :], a.shape).ravel())),
                          shape=(2 * n, u))
    N = (A.T @ A).toarray()
    ctrl = _control_components(b.ground, net.point_ids)
    for j, ax, s in ctrl:
        # a control prior: one observed coordinate of sigma s
        N[6 * n_ph + 3 * j + ax, 6 * n_ph + 3 * j + ax] += 1.0 / s ** 2
    try:
        Q = cho_solve(cho_factor(N, lower=True), np.eye(u))
    except LinAlgError:
        raise DegenerateGeometryError(
            f"block {b.name}: the planned normal equations are singular: the control does "
            "not fix the datum, or a point or photo is not determined",
            code="plan.singular") from None
    Qs = Q[cols[:, :, None], cols[:, None, :]]              # (n, 9, 9)
    h = np.einsum("nki,nij,nkj->nk", a, Qs, a)
    r = 1.0 - h
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(r >= R_UNCONTROLLED,
                     DELTA0 / np.sqrt(np.clip(r, R_UNCONTROLLED, None)), np.inf)
    mdb = k * sig[:, None]
    # effect of each MDB on its own point: Q a^T (nabla / sigma), rows of the point
    pcols = 6 * n_ph + 3 * pt[:, None] + np.arange(3)
    Qp = Q[pcols[:, :, None], cols[:, None, :]]              # (n, 3, 9)
    eff = np.einsum("npi,nki->nkp", Qp, a) * np.where(np.isfinite(k), k, np.nan)[:, :, None]
    sig_pts = np.sqrt(np.diagonal(Q)[6 * n_ph:].reshape(-1, 3))
    c_r = np.array([1.0 - Q[6 * n_ph + 3 * j + ax, 6 * n_ph + 3 * j + ax] / s ** 2
                    for j, ax, s in ctrl])
    return {"ph": ph, "pt": pt, "r": r, "mdb": mdb, "eff": eff, "sigma": sig_pts,
            "ctrl": ctrl, "ctrl_r": c_r, "u": u,
            "redundancy": 2 * n + len(ctrl) - u}


def plan_block(pb: PlannedBlock, *, dense: bool | None = None) -> PlanResult:
    """Predicted sigmas and reliability of a planned block.

    Parameters
    ----------
    pb : PlannedBlock
        From :func:`aerotri.design.planned.read_planned_block`.
    dense : bool, optional
        Compute the redundancy numbers and blunders from the dense inverse (default: when
        the system has at most :data:`DENSE_MAX_UNKNOWNS` unknowns).

    Raises
    ------
    DegenerateGeometryError
        The control does not fix the datum (the message names the strips).
    """
    b, net = pb.block, pb.planned
    warnings = list(pb.warnings)
    check = [p for p in net.point_ids if b.point_role(p) == "check"]
    # the planned values are the solution: the bundle starts there and stops at once
    res = adjust_bundle(b, net, covariance=check, reject_threshold=None, robust="none")
    warnings += list(res.warnings)
    point_pos = {p: j for j, p in enumerate(net.point_ids)}
    photo_pos = {p: i for i, p in enumerate(net.photo_ids)}
    k = len(net.point_ids)
    roles = tuple(b.point_role(p) if b.ground is not None and b.ground.get(p) is not None
                  else "tie" for p in net.point_ids)
    u = 6 * len(net.photo_ids) + 3 * k
    if dense is None:
        dense = u <= DENSE_MAX_UNKNOWNS
    nan_k = np.full(k, np.nan)
    sigma = np.full((k, 3), np.nan)
    img = b.image
    obs_photo = tuple(img.photo_ids[i] for i in img.photo_idx)
    obs_point = tuple(img.point_ids[j] for j in img.point_idx)
    n = len(obs_photo)
    rays = np.bincount([point_pos[p] for p in obs_point], minlength=k)
    fields_ = dict(r_min=nan_k.copy(), mdb_mm=nan_k.copy(), effect_xy_m=nan_k.copy(),
                   effect_z_m=nan_k.copy(), control_mdb_m=nan_k.copy(),
                   obs_r=np.full((n, 2), np.nan), obs_mdb_mm=np.full((n, 2), np.nan))
    redundancy = res.redundancy
    if dense:
        d = _dense_reliability(pb, point_pos, photo_pos)
        sigma = d["sigma"]
        pt = d["pt"]
        r_pt = np.full(k, np.inf)
        np.minimum.at(r_pt, pt, d["r"].min(axis=1))
        mdb_pt = np.zeros(k)
        np.maximum.at(mdb_pt, pt, np.where(np.isfinite(d["mdb"]), d["mdb"], np.inf).max(axis=1))
        exy = np.nan_to_num(np.hypot(d["eff"][:, :, 0], d["eff"][:, :, 1]), nan=np.inf)
        ez = np.nan_to_num(np.abs(d["eff"][:, :, 2]), nan=np.inf)
        e_xy, e_z = np.zeros(k), np.zeros(k)
        np.maximum.at(e_xy, pt, exy.max(axis=1))
        np.maximum.at(e_z, pt, ez.max(axis=1))
        c_mdb = nan_k.copy()
        for (j, _, s), rc in zip(d["ctrl"], d["ctrl_r"]):
            r_pt[j] = min(r_pt[j], rc)
            m = DELTA0 * s / np.sqrt(rc) if rc >= R_UNCONTROLLED else np.inf
            c_mdb[j] = m if np.isnan(c_mdb[j]) else max(c_mdb[j], m)
        fields_ = dict(r_min=r_pt, mdb_mm=mdb_pt, effect_xy_m=e_xy, effect_z_m=e_z,
                       control_mdb_m=c_mdb, obs_r=d["r"], obs_mdb_mm=d["mdb"])
        redundancy = d["redundancy"]
        if redundancy != res.redundancy:
            warnings.append(warning("plan.redundancy_mismatch", f"redundancy {redundancy} of "
                                    f"the dense system differs from the bundle's "
                                    f"{res.redundancy}",
                                    figures={"dense": int(redundancy),
                                             "bundle": int(res.redundancy)}))
    else:
        warnings.append(note("plan.reliability_skipped", f"{u} unknowns: redundancy numbers "
                             f"and blunders not computed (more than {DENSE_MAX_UNKNOWNS}); "
                             "sigmas of the check points only",
                             figures={"unknowns": u, "dense_max_unknowns": DENSE_MAX_UNKNOWNS}))
    # the check points' sigmas as the bundle reports them (gtsam marginals)
    for p, s in zip(res.predicted_ids, res.predicted_sigma_m):
        sigma[point_pos[p]] = s
    return PlanResult(pb, tuple(net.point_ids), roles, np.asarray(net.XYZ_m), rays, sigma,
                      obs_photo=obs_photo, obs_point=obs_point, redundancy=int(redundancy),
                      n_unknowns=u, dense=bool(dense), warnings=tuple(warnings), **fields_)


def format_plan(result: PlanResult, *, weakest: int = 10) -> str:
    """The terminal report: design, predicted sigmas (cm), reliability, the check points
    and the weakest points."""
    rep = result.report()

    def cm(v, w=6):
        return f"{'-':>{w}}" if v is None or not np.isfinite(v) else f"{100 * v:{w}.1f}"

    d = rep["design"]
    lines = [f"{rep['block']}: plan of {d['photos']} photos, {d['points']} points "
             f"({d['generated_tie_points']} tie points generated), {d['observations']} "
             f"predicted image points; redundancy {rep['adjustment']['redundancy']}"]
    if d["crs"] or d["dem"]:
        lines.append("; ".join(filter(None, [
            d["crs"] and f"ground CRS {d['crs']} (adjusted in its local east-north-up frame)",
            d["dem"] and f"heights of generated points from the DEM {d['dem']}"])))
    for what in ("check", "all"):
        s = rep["predicted"][what]
        if s.get("n"):
            lines.append(f"predicted sigmas (a priori, RMS of {s['n']} {what} points, cm): "
                         f"{cm(s['sigma_X_m'], 0)} {cm(s['sigma_Y_m'], 0)} "
                         f"{cm(s['sigma_Z_m'], 0)}")
    rel = rep["reliability"]
    if rel.get("computed"):
        lines.append(f"redundancy numbers: min {rel['r_min']:.3f}, median {rel['r_median']:.3f}"
                     f"; minimal detectable blunders (delta0 {DELTA0}, alpha0 0.1 %, beta0 "
                     f"80 %): median {1000 * rel['mdb_median_mm']:.0f} um, max "
                     f"{1000 * rel['mdb_max_mm']:.0f} um"
                     + (f"; {rel['uncontrolled']} image coordinate(s) uncontrolled (r < "
                        f"{R_UNCONTROLLED:g}: a blunder there cannot be found)"
                        if rel["uncontrolled"] else ""))
    head = (f"{'point':<10} {'role':<10} {'rays':>4} {'sX':>6} {'sY':>6} {'sZ':>6} "
            f"{'r_min':>6} {'MDB um':>8} {'dXY':>6} {'dZ':>6}")
    lines += ["", "cm unless stated; r_min: smallest redundancy number of the point's "
              "observations; dXY, dZ: effect of its largest MDB on it; uncontr.: an "
              "observation of the point is uncontrolled (no MDB)", head, "-" * len(head)]

    def row(k):
        p = rep["points"][k]
        mdb = p["mdb_mm"]
        mdb_txt = ("uncontr." if p["uncontrolled"] else
                   "-" if mdb is None else format(1000 * mdb, ".0f"))
        return (f"{p['point']:<10} {p['role']:<10} {p['rays']:>4} {cm(p['sigma_X_m'])} "
                f"{cm(p['sigma_Y_m'])} {cm(p['sigma_Z_m'])} "
                f"{'-' if p['r_min'] is None else format(p['r_min'], '.3f'):>6} "
                f"{mdb_txt:>8} {cm(p['effect_xy_m'])} {cm(p['effect_z_m'])}")

    for k in result.select("check"):
        lines.append(row(k))
    if result.dense and weakest:
        order = np.argsort(result.r_min, kind="stable")[:weakest]
        lines += ["", f"the {len(order)} weakest points (smallest redundancy numbers)", head,
                  "-" * len(head)]
        lines += [row(k) for k in order]
    for w in result.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines) + "\n"
