"""The self-calibrating bundle: additional parameters (Brown, Ebner) estimated jointly with
the exterior orientation and the points, their tests and their selection.

One vector variable per calibrated camera (or strip; key ``c<k>``) holds the selected
parameters of :mod:`aerotri.adjust.calibration`.  Each image observation of a calibrated
camera is a ``gtsam.CustomFactor`` on (pose, point, parameters) whose error and analytic
Jacobians are in :mod:`aerotri.adjust.apfactor` (the correction form: the displacement at
the measured point, as PhotoModeler and DBAT; dc, dx0, dy0 enter exactly).  Photos of other
cameras keep the C++ factors, so ``--calibrate none`` is the plain bundle.

A weak prior (``prior_mm``: the sigma of each parameter's displacement at the model's
reference radius) keeps the normal equations regular where a parameter is not determined;
sigma0 takes the priors' share of the redundancy out (:func:`calibration_results`).

:class:`SelfCalibration` is what :func:`aerotri.adjust.bundle.adjust_bundle` calls (its
``selfcal`` argument); :func:`adjust_selfcal` adjusts, tests (t, correlations with the
other parameters and with the exterior orientation) and drops or flags
(:func:`to_drop`).  Cost: docs/camera.md.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

import numpy as np

from aerotri.adjust.apfactor import (
    AP_KEY_BASE,
    POINT_KEY_LIMIT,
    Batch,
    Layout,
    residual_uv,
)
from aerotri.adjust.calibration import (
    BAL_SPEC,
    UNITS,
    APFamily,
    APModel,
    CalibrationSpecError,
    jacobian,
    model_for_camera,
)
from aerotri.adjust.datum import WEAK_RAY_ANGLE_DEG, sparse_normal
from aerotri.diagnostics import note, warning
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.collinearity import ray_spread_deg
from aerotri.geometry.robust import sigma0 as sigma0_of

T_MIN = 3.0
"""|estimate / sigma| below which a parameter is insignificant (99.7 %, two-sided).  At 2
(95 %) one parameter in twenty of an error-free camera passes by chance, and on the
sample areas such chance parameters (t 2.1-2.8) made the check points worse
(docs/camera.md)."""
CORR_MAX = 0.9
"""|correlation| with another parameter or an exterior-orientation element above which a
parameter is flagged (and, by default, the less significant of the pair dropped)."""
PRIOR_MM = 1.0
"""Default a-priori sigma of every parameter, as its displacement at the reference radius
(Brown: r0; Ebner: one grid spacing), mm: loose for aerial film and close-range cameras
alike, so that it regularises without biasing."""
SIGMA0_WARN = 1.3
"""sigma0 of the self-calibrated block above which the output warns that its remaining
errors are not what block-invariant parameters model."""
AUTO = "auto"
"""``--calibrate`` default: :data:`AUTO_SPEC` for the cameras the block marks uncalibrated
(``calibrated = false``), none for the others (:func:`resolve_calibration`)."""
AUTO_SPEC = "brown:k1,k2,p1,p2"
"""What ``auto`` estimates for an uncalibrated camera: radial (k1, k2) and decentring (p1,
p2) distortion.  The principal distance and point stay at their nominal values: with nadir
photos over flat ground and GNSS centres they are nearly inseparable from the flying height
and the centres (docs/measure.md).  On odm_dji_block all four are significant for both
cameras (FC350 k1 t = -78, k2 t = 349) and the residuals drop to about a pixel."""
MAX_PASSES = 3
"""Most adjustments of the selection: all parameters, then those the backward elimination
on that solution keeps (:func:`to_drop`), and once more if that adjustment still drops one
(rejections and the non-linearity can move a borderline t)."""


def ap_key(k: int) -> int:
    """gtsam key of the additional parameters of calibrated camera k (``symbol('c', k)``)."""
    return AP_KEY_BASE + int(k)


class Select(enum.Enum):
    """What the significance and correlation tests do: drop (re-solve without) or flag."""

    DROP = "drop"
    FLAG = "flag"


class Per(enum.Enum):
    """One parameter set per camera, or per strip (of each camera)."""

    CAMERA = "camera"
    STRIP = "strip"


class Reason(enum.Enum):
    """Why a parameter failed the tests."""

    INSIGNIFICANT = "insignificant"
    CORRELATED_AP = "correlated with another parameter"
    CORRELATED_EO = "correlated with the exterior orientation"


@dataclass(frozen=True)
class SelfCalOptions:
    """Options of the self-calibrating bundle.

    Attributes
    ----------
    spec : str
        ``--calibrate`` text (:func:`aerotri.adjust.calibration.parse_calibrate`).
    prior_mm : float
        A-priori sigma of each parameter as its displacement at the reference radius, mm.
    select : Select or None
        Drop the parameters that fail the tests and re-solve, or only flag them.  None
        (the default): drop, but flag for ``bal`` (BAL's problem estimates every camera's
        f, k1, k2, as Ceres does; a dropped k would pose another problem).
    t_min, corr_max : float
        Thresholds of the tests (:data:`T_MIN`, :data:`CORR_MAX`).
    per : Per
        One parameter set per camera (default) or per strip.
    cameras : tuple of str or None
        The cameras calibrated; None: every camera of the block.
    """

    spec: str = "none"
    prior_mm: float = PRIOR_MM
    select: Select | None = None
    t_min: float = T_MIN
    corr_max: float = CORR_MAX
    per: Per = Per.CAMERA
    cameras: tuple[str, ...] | None = None

    def __post_init__(self):
        if self.select is None:
            bal = str(self.spec).strip().lower() == BAL_SPEC
            object.__setattr__(self, "select", Select.FLAG if bal else Select.DROP)
        object.__setattr__(self, "select", Select(self.select))
        object.__setattr__(self, "per", Per(self.per))
        if self.cameras is not None:
            object.__setattr__(self, "cameras", tuple(str(c) for c in self.cameras))
        if not (np.isfinite(self.prior_mm) and self.prior_mm > 0):
            raise CalibrationSpecError(f"the a-priori sigma of the additional parameters must "
                                       f"be > 0 mm, got {self.prior_mm}")

    @property
    def auto(self) -> bool:
        """The default: decided per camera by :func:`resolve_calibration`."""
        return self.spec.strip().lower() == AUTO


AUTO_CALIBRATE = SelfCalOptions(AUTO)
"""The default self-calibration of :class:`aerotri.adjust.options.AdjustOptions`."""


def resolve_calibration(block, calibrate: SelfCalOptions | None, method: str = "bundle"):
    """The self-calibration to run on ``block``: ``calibrate`` itself unless it is ``auto``.

    ``auto`` calibrates the cameras with ``calibrated = false`` (nominal EXIF values, as
    ``aerotri measure`` writes them) by :data:`AUTO_SPEC`, each with its own parameters,
    and leaves calibrated cameras as they are: a block of calibrated cameras gets the plain
    bundle, exactly as with ``--calibrate none``.

    Returns
    -------
    (SelfCalOptions or None, tuple of Diagnostic)
        The options (None: no self-calibration) and the note saying what ``auto`` chose.
    """
    if calibrate is None or not calibrate.auto:
        return calibrate, ()
    nominal = tuple(c for c, cam in block.cameras.items() if not cam.calibrated)
    if not nominal:
        return None, ()
    figures = {"n_cameras": len(nominal)}
    if method != "bundle":
        return None, (note("selfcal.auto_not_possible",
                           f"camera{'s' if len(nominal) > 1 else ''} {', '.join(nominal)} "
                           f"{'are' if len(nominal) > 1 else 'is'} not calibrated "
                           "(block.toml calibrated = false) but the independent-model method "
                           "cannot self-calibrate: adjust with the bundle (the default) to "
                           f"estimate {AUTO_SPEC}", figures=figures),)
    which = ", ".join(nominal)
    return replace(calibrate, spec=AUTO_SPEC, cameras=nominal), (note(
        "selfcal.auto",
        f"camera{'s' if len(nominal) > 1 else ''} {which} "
        f"{'are' if len(nominal) > 1 else 'is'} not calibrated (block.toml calibrated = "
        f"false: nominal values from EXIF): self-calibrating {AUTO_SPEC} (radial and "
        "decentring distortion) per camera; --calibrate none adjusts without, --calibrate "
        "MODEL:p,q chooses the parameters", figures=figures),)


# --- the hook object the bundle calls ---------------------------------------------------

BAL_K_PRIOR = 10.0
"""A-priori sigma of BAL's k1, k2, k3 (dimensionless, normalised coordinates) at the
default ``prior_mm`` (it scales with ``--ap-prior``).  A displacement at r0 = f, as for
Brown, would pin k to 1/f: a lens of f = 12,000 px sees its points within |p| < 0.05,
where k2's term is 6e-6 of the radius, and Ceres' k2 there is -4.3 (Trafalgar camera 13);
held to 0.008 by such a prior, the block's cost stayed 0.8 % above Ceres'.  A k of 10
moves a point at 45 degrees off the axis by ten times its radius: the prior regularises
only a k that the points do not determine."""


def _prior_sigmas(model: APModel, prior_mm: float) -> np.ndarray:
    """Sigma of each parameter whose largest displacement on the reference circle (radius
    r0 for Brown, one grid spacing b for Ebner, at 8 directions) is ``prior_mm``; BAL's k
    (``model.at_projection``): :data:`BAL_K_PRIOR` scaled by ``prior_mm / PRIOR_MM``."""
    if model.at_projection:
        k = np.array([n.startswith("k") for n in model.names])
        out = np.full(len(model), float(prior_mm))        # dc: displacement at r0 = f
        out[k] = BAL_K_PRIOR * prior_mm / PRIOR_MM
        return out
    rad = model.r0_mm if model.family is APFamily.BROWN else model.b_mm
    t = np.arange(8) * np.pi / 4
    pts = rad * np.column_stack([np.cos(t), np.sin(t)])
    if model.family is APFamily.EBNER:
        pts = np.vstack([pts, model.b_mm * np.array([[1, 1], [-1, 1], [1, -1], [-1, -1]])])
    J = jacobian(None, pts, model)                            # (8, 2, k)
    size = np.max(np.hypot(J[:, 0], J[:, 1]), axis=0)
    return prior_mm / size


class SelfCalibration:
    """The additional parameters of one adjustment (what :func:`adjust_bundle` calls).

    Parameters
    ----------
    models : dict
        Group -> APModel of the parameter sets to estimate: a camera id, or with
        ``photo_group`` any name (a camera's strip); photos of no group keep the C++
        factors.
    f_mm : dict
        Group -> a-priori principal distance.
    prior_mm : float
    photo_group : dict, optional
        Photo id -> group (default: the photo's camera id).
    """

    def __init__(self, models: dict, f_mm: dict, prior_mm: float = PRIOR_MM,
                 photo_group: dict | None = None):
        self.photo_group = photo_group
        self.cameras = tuple(c for c, m in models.items() if m is not None and len(m))
        self.layouts = {c: Layout.of(models[c], f_mm[c]) for c in self.cameras}
        self.key = {c: ap_key(k) for k, c in enumerate(self.cameras)}
        self.params = {c: np.zeros(len(self.layouts[c])) for c in self.cameras}
        self.prior_sigma = {c: _prior_sigmas(self.layouts[c].model, prior_mm)
                            for c in self.cameras}
        self.prior_mm = float(prior_mm)
        self.covariance_warnings: list = []     # of calibration_results (weak points)

    def __bool__(self):
        return bool(self.cameras)

    @property
    def at_projection(self) -> bool:
        """Whether a camera has BAL's form (``APModel.at_projection``)."""
        return any(self.layouts[c].model.at_projection for c in self.cameras)

    def group_of(self, photo: str, camera: str):
        """The parameter group of a photo, None when it has none."""
        g = camera if self.photo_group is None else self.photo_group.get(photo)
        return g if g in self.layouts else None

    def calibrates_photo(self, i: int) -> bool:
        """Whether photo i of :meth:`bind` has parameters."""
        return self.groups[i] is not None

    @property
    def n_prior_rows(self) -> int:
        return int(sum(len(self.layouts[c]) for c in self.cameras))

    def insert_values(self, values) -> None:
        for c in self.cameras:
            values.insert(self.key[c], self.params[c].copy())

    def bind(self, photo_ids, photo_cam, obs_photo, obs_point, xy_mm, n_points) -> None:
        """The photos (ids, camera of each) and observations (photo, point index and
        measured (n, 2) mm of every row) of the adjustment."""
        self.groups = [self.group_of(p, c) for p, c in zip(photo_ids, photo_cam)]
        self.obs_group = np.array([g if g is not None else "" for g in self.groups],
                                  object)[np.asarray(obs_photo, int)]
        rows = np.flatnonzero(np.isin(self.obs_group, self.cameras))
        self.batch = Batch(self, rows, obs_photo, obs_point, self.obs_group, xy_mm,
                            n_points)

    def add_photo_factors(self, graph, i, pose_k, rows, point_keys, noise_model):
        """The factors of observation ``rows`` (of :meth:`bind`) of photo i."""
        ak = self.key[self.groups[i]]
        for r, j in zip(rows, point_keys):
            graph.add(self.batch.factor(r, pose_k, int(j), ak, noise_model))

    def add_priors(self, graph) -> None:
        import gtsam

        for c in self.cameras:
            graph.add(gtsam.PriorFactorVector(
                self.key[c], np.zeros(len(self.layouts[c])),
                gtsam.noiseModel.Diagonal.Sigmas(self.prior_sigma[c])))

    def update(self, values) -> None:
        for c in self.cameras:
            self.params[c] = np.array(values.atVector(self.key[c]), float)

    def prior_chi2(self) -> float:
        return float(sum(np.sum((self.params[c] / self.prior_sigma[c]) ** 2)
                         for c in self.cameras))

    def image_residuals(self, v, xy_mm, R, C, X):
        """Measured minus computed (mm, aerotri's frame) of every observation of
        :meth:`bind`: ``v`` (the plain collinearity residuals, (n, 2)) replaced on the
        calibrated rows.  R, C, X : (n, 3, 3), (n, 3), (n, 3) per observation."""
        from aerotri.adjust.frames import P_PHOTO_TO_CAM

        out = np.array(v, float, copy=True)
        cam = self.obs_group
        for c in self.cameras:
            rows = np.flatnonzero(cam == c)
            if not rows.size:
                continue
            vp = np.einsum("nji,nj->ni", R[rows], X[rows] - C[rows])   # photo frame
            q = vp @ P_PHOTO_TO_CAM
            e, _, _ = residual_uv(q, xy_mm[rows], self.params[c], self.layouts[c])
            out[rows] = np.column_stack([-e[:, 0], e[:, 1]])
        return out


# --- results --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """The additional parameters of one camera after the adjustment.

    Attributes
    ----------
    camera : str
    model : APModel
        The parameters estimated in the final adjustment.
    value : ndarray, shape (k,)
        Estimates, in :data:`aerotri.adjust.calibration.UNITS`.
    sigma : ndarray, shape (k,)
        A-posteriori sigmas (a priori times sigma0).
    t : ndarray, shape (k,)
        ``value / sigma``.
    correlation : ndarray, shape (k, k)
    corr_eo : ndarray, shape (k,)
        Largest |correlation| with an exterior-orientation element of the camera's photos.
    corr_eo_with : tuple of str
        That element (``"Z0 1003"``, ``"phi 2005"``; X0 Y0 Z0 on ground axes, the
        rotations about them).
    prior_sigma : ndarray, shape (k,)
    f_mm : float
        The a-priori principal distance.
    flags : tuple of str
        Per parameter: "" or the failed tests (``Reason`` values joined by "; ").
    dropped : tuple of dict
        Parameters dropped by the selection: name, unit, value, sigma, t, reason, and the
        parameter or element it was correlated with.
    joint_cov : ndarray, shape (k + 6 m, 6 k + 6 m) or None
        A-posteriori covariance of the parameters and the m photos' exterior orientation
        (rotations, then the centre, on ground axes) -- what the selection conditions on.
    eo_labels : tuple of str, shape (6 m,)
        The exterior-orientation element of each of its columns after the parameters.
    """

    camera: str
    model: APModel
    value: np.ndarray
    sigma: np.ndarray
    t: np.ndarray
    correlation: np.ndarray
    corr_eo: np.ndarray
    corr_eo_with: tuple[str, ...]
    prior_sigma: np.ndarray
    f_mm: float
    flags: tuple[str, ...] = ()
    dropped: tuple = ()
    joint_cov: np.ndarray | None = None
    eo_labels: tuple[str, ...] = ()

    def __repr__(self):
        body = ", ".join(f"{n} {v:.3g}+-{s:.2g}" for n, v, s in
                         zip(self.model.names, self.value, self.sigma))
        return f"CameraCalibration({self.camera}, {self.model.family.value}: {body})"

    def get(self, name: str):
        """(value, sigma) of a parameter estimated in the final adjustment (0, NaN if not)."""
        if name in self.model.names:
            i = self.model.names.index(name)
            return float(self.value[i]), float(self.sigma[i])
        return 0.0, float("nan")

    @property
    def principal_distance_mm(self) -> float:
        return self.f_mm + self.get("dc")[0]

    def as_dict(self) -> dict:
        def num(x):
            return float(x) if np.isfinite(x) else None

        k = len(self.model)
        params = []
        for i, n in enumerate(self.model.names):
            others = [j for j in range(k) if j != i]
            jmax = max(others, key=lambda j: abs(self.correlation[i, j])) if others else None
            params.append({
                "name": n, "unit": UNITS[n], "value": num(self.value[i]),
                "sigma": num(self.sigma[i]), "t": num(self.t[i]),
                "prior_sigma": num(self.prior_sigma[i]),
                "max_corr_ap": num(abs(self.correlation[i, jmax])) if jmax is not None
                else None,
                "max_corr_ap_with": self.model.names[jmax] if jmax is not None else None,
                "max_corr_eo": num(self.corr_eo[i]), "max_corr_eo_with": self.corr_eo_with[i],
                "flag": self.flags[i] if self.flags else ""})
        return {"camera": self.camera, "model": self.model.family.value,
                "f_apriori_mm": self.f_mm, "r0_mm": self.model.r0_mm,
                "b_mm": self.model.b_mm,
                "principal_distance_mm": self.principal_distance_mm,
                "principal_distance_sigma_mm": num(self.get("dc")[1]),
                "parameters": params,
                "correlation": [[num(x) for x in row] for row in self.correlation],
                "dropped": [dict(d) for d in self.dropped]}


_EO_NAMES = ("omega", "phi", "kappa", "X0", "Y0", "Z0")


def calibration_results(cal: SelfCalibration, graph, values, chi2: float, redundancy: int,
                        photo_ids, pose_key, options: SelfCalOptions):
    """Estimates, sigmas, correlations and tests of every calibrated camera, and sigma0.

    The joint marginal covariance of the parameters and the poses of the camera's photos
    (gtsam tangent: rotation, then translation in the camera frame) is turned to ground
    axes (``R`` of each pose on both blocks) for the correlations with the exterior
    orientation.

    The priors on the parameters regularise; they are not measurements.  A prior's share
    of the redundancy is ``1 - Q / sigma_prior^2`` (Q the parameter's a-priori marginal
    variance): ~1 for a weak prior on a determined parameter, whose residual is tiny for
    no statistical reason.  sigma0 is ``sqrt(chi2 / r)`` with that share taken out, so a
    determined parameter costs one redundancy, as in a bundle without the priors (DBAT's
    count), and one the prior alone fixes costs none.

    Parameters
    ----------
    chi2 : float
        Squared whitened residuals of every observation and prior.
    redundancy : int
        Observation components (control priors included) minus the unknowns of the bundle
        without the parameters.

    Returns
    -------
    calibration : tuple of CameraCalibration
    sigma0 : float
    redundancy : int
    """
    import gtsam

    try:
        marg = _marginals_despite_weak_points(cal, graph, values)
    except RuntimeError as e:      # gtsam's IndeterminateSystemException
        names = sorted({n for c in cal.cameras for n in cal.layouts[c].model.names})
        raise DegenerateGeometryError(
            "self-calibration: the block with its additional parameters "
            f"({', '.join(names)}) has "
            "singular normal equations, so no sigmas or tests can be computed: the control "
            "and the geometry do not determine the parameters together with the datum "
            "(e.g. 4 corner points only). Calibrate fewer parameters (--calibrate "
            "brown:k1,b1), add control, or adjust without --calibrate",
            code="selfcal.singular") from e
    covs = {}
    shares = 0.0
    for c in cal.cameras:
        photos = [i for i, g in enumerate(cal.groups) if g == c]
        keys = gtsam.KeyVector([cal.key[c]] + [pose_key(i) for i in photos])
        covs[c] = (photos, marg.jointMarginalCovariance(keys).fullMatrix())
        k = len(cal.layouts[c])
        shares += float(np.sum(np.clip(np.diagonal(covs[c][1])[:k]
                                       / cal.prior_sigma[c] ** 2, 0.0, 1.0)))
    # with the priors as observations the count is unchanged (k more of each); less the
    # priors' shares sum(1 - Q / sigma_prior^2) = k - shares
    red = int(round(redundancy - cal.n_prior_rows + shares))
    sigma0 = sigma0_of(chi2, red)
    s0 = sigma0 if np.isfinite(sigma0) else 1.0
    out = []
    for c in cal.cameras:
        lay = cal.layouts[c]
        k = len(lay)
        photos, S = covs[c]
        T = np.eye(len(S))
        for m, i in enumerate(photos):
            Rw = values.atPose3(pose_key(i)).rotation().matrix()
            o = k + 6 * m
            T[o:o + 3, o:o + 3] = Rw
            T[o + 3:o + 6, o + 3:o + 6] = Rw
        S = s0 ** 2 * (T @ S @ T.T)
        labels = tuple(f"{_EO_NAMES[a % 6]} {photo_ids[photos[a // 6]]}"
                       for a in range(6 * len(photos)))
        val = cal.params[c].copy()
        sig, t, corr, ce, with_ = _statistics(val, S, k, labels)
        out.append(CameraCalibration(c, lay.model, val, sig, t, corr, ce, with_,
                                     cal.prior_sigma[c], lay.f_mm,
                                     _flags(t, corr, ce, options), joint_cov=S,
                                     eo_labels=labels))
    return tuple(out), sigma0, red


def _marginals_despite_weak_points(cal: SelfCalibration, graph, values):
    """``gtsam.Marginals`` of the adjustment; where gtsam finds the system singular, again
    without the weak points (rays spread under :data:`WEAK_RAY_ANGLE_DEG`), which are
    named in ``cal.covariance_warnings``: they take no part in the parameters' sigmas."""
    import gtsam

    cal.covariance_warnings = []
    try:
        return gtsam.Marginals(graph, values)
    except RuntimeError:
        pass
    weak = weak_points(graph, values, WEAK_RAY_ANGLE_DEG)
    reduced = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if f is not None and not any(k in weak for k in f.keys()):
            reduced.add(f)
    vals = gtsam.Values(values)
    for k in weak:
        vals.erase(k)
    try:
        marg = gtsam.Marginals(reduced, vals) if weak else None
    except RuntimeError:
        marg = None
    if marg is None:
        # gtsam's Cholesky of the whole system gives up on a near-singular pivot (BAL's
        # Ladybug at Ceres' minimum): the points eliminated in closed form instead, each
        # 3 x 3 block inverted on the directions its rays determine
        marg = SchurMarginals(reduced, vals)
        if marg.n_deficient:
            cal.covariance_warnings.append(warning(
                "selfcal.points_depth_left_out", f"{marg.n_deficient} point(s) whose "
                "position the rays do not determine in every direction (a 3 x 3 normal "
                "block of rank below 3): the parameters' sigmas and correlations are "
                "computed without the undetermined direction of each",
                figures={"n_points": marg.n_deficient}))
        if not weak:
            return marg
    cal.covariance_warnings.insert(0, warning(
        "selfcal.weak_points_left_out", f"{len(weak)} weak point(s) (rays spread under "
        f"{WEAK_RAY_ANGLE_DEG:g} degree: depth barely determined) made the normal "
        "equations singular; the parameters' sigmas and correlations are computed without "
        "them (their adjusted coordinates stand, without sigmas)",
        figures={"n_points": len(weak)}))
    return marg


class SchurMarginals:
    """Joint marginal covariances of the non-point variables of a graph (photos,
    additional parameters), from its sparse normal matrix with the points eliminated:
    ``S = N_cc - sum_j N_cj N_jj^+ N_jc`` (the reduced camera system), ``Q_cc = S^-1``.
    A point's 3 x 3 block is inverted on its eigen-directions above ``RANK_TOL`` of its
    largest (``n_deficient`` counts the points with a direction left out).  The same
    interface as ``gtsam.Marginals`` for :func:`calibration_results`."""

    RANK_TOL = 1e-12
    CONDITION_MAX = 1e14
    """Largest condition number of the reduced camera system taken as regular.  Measured:
    1.1e11 for a regular simulated block with dc, k1, b1 (the covariances equal gtsam's
    to 1e-6); 3e16 for area5 with 4 corner points, GNSS shift and drift and Brown's ten
    (refused, ``selfcal.singular``)."""

    def __init__(self, graph, values):
        from scipy.sparse import csr_matrix

        N, keys, where = sparse_normal(graph, values)
        pts = [k for k in keys if k < POINT_KEY_LIMIT and where[k][1] == 3]
        pcol = np.array([where[k][0] for k in pts], int).reshape(-1)
        is_p = np.zeros(N.shape[0], bool)
        is_p[(pcol[:, None] + np.arange(3)).ravel()] = True
        ccols = np.flatnonzero(~is_p)
        pidx = (pcol[:, None] + np.arange(3)).ravel()
        N = N.tocsr()
        Ncc = N[ccols][:, ccols].toarray()
        Ncp = N[ccols][:, pidx]                # sparse: a photo sees few of the points
        sub = N[pidx][:, pidx].tocoo()        # block diagonal: points meet no point
        Npp = np.zeros((len(pts), 3, 3))
        same = sub.row // 3 == sub.col // 3
        Npp[sub.row[same] // 3, sub.row[same] % 3, sub.col[same] % 3] = sub.data[same]
        w, V = np.linalg.eigh(Npp)
        keep = w > self.RANK_TOL * np.maximum(w[:, -1:], 1e-300)
        self.n_deficient = int(np.sum(~keep.all(axis=1)))
        inv_w = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
        Vs = V * np.sqrt(inv_w)[:, None, :]                  # N_jj^+ = Vs Vs^T
        # B = N_cp blockdiag(Vs), the block diagonal as a sparse matrix
        j, r, c = np.meshgrid(np.arange(len(pts)), np.arange(3), np.arange(3), indexing="ij")
        D = csr_matrix((Vs.ravel(), ((3 * j + r).ravel(), (3 * j + c).ravel())),
                       shape=(3 * len(pts), 3 * len(pts)))
        B = Ncp @ D
        S = Ncc - (B @ B.T).toarray()
        w_s = np.linalg.eigvalsh(S)
        self.condition = float(w_s[-1] / w_s[0]) if w_s[0] > 0 else np.inf
        if not self.condition < self.CONDITION_MAX:    # as gtsam's IndeterminateSystem
            raise RuntimeError(f"reduced camera system singular (condition "
                               f"{self.condition:.3g})")
        self.Q = np.linalg.inv(S)
        pos = np.full(N.shape[0], -1)
        pos[ccols] = np.arange(len(ccols))
        self._cols = {k: pos[where[k][0]:where[k][0] + where[k][1]] for k in keys
                      if not (k < POINT_KEY_LIMIT and where[k][1] == 3)}

    def jointMarginalCovariance(self, keys):  # noqa: N802 -- gtsam.Marginals' name
        idx = np.concatenate([self._cols[int(k)] for k in keys])
        return _Full(self.Q[np.ix_(idx, idx)])


@dataclass(frozen=True, eq=False)
class _Full:
    matrix: np.ndarray

    def fullMatrix(self):  # noqa: N802 -- gtsam's name
        return self.matrix


def weak_points(graph, values, angle_deg: float) -> set:
    """Keys of the points (plain integer keys) whose rays, from the photos (``x`` keys)
    of the factors on them, spread less than ``angle_deg``
    (:func:`aerotri.geometry.collinearity.ray_spread_deg`)."""
    import gtsam

    pairs = []
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None:
            continue
        ks = list(f.keys())
        pts = [k for k in ks if gtsam.symbolChr(k) == 0]
        pos = [k for k in ks if gtsam.symbolChr(k) == ord("x")]
        if len(pts) == 1 and len(pos) == 1:
            pairs.append((pts[0], pos[0]))
    if not pairs:
        return set()
    q = np.array([a for a, _ in pairs])
    X = np.array([values.atPoint3(int(a)) for a in q])
    C = np.array([values.atPose3(int(b)).translation() for _, b in pairs])
    keys, inv = np.unique(q, return_inverse=True)
    spread = ray_spread_deg(C, X, inv, len(keys))
    return {int(k) for k in keys[spread < angle_deg]}


def _statistics(value, cov, k: int, eo_labels):
    """sigma, t, the k x k correlations and the largest |correlation| with an
    exterior-orientation column (and its label) of k parameters whose joint covariance
    with the exterior orientation is ``cov``."""
    d = np.sqrt(np.clip(np.diagonal(cov), 1e-300, None))
    corr = cov / np.outer(d, d)
    sig = d[:k]
    ce = np.abs(corr[:k, k:]) if cov.shape[0] > k else np.zeros((k, 1))
    arg = np.argmax(ce, axis=1)
    with_ = tuple(eo_labels[a] if eo_labels else "" for a in arg)
    return sig, np.asarray(value) / sig, corr[:k, :k], ce[np.arange(k), arg], with_


def _flags(t, corr, corr_eo, options: SelfCalOptions) -> tuple[str, ...]:
    k = len(t)
    out = []
    for i in range(k):
        why = []
        if abs(t[i]) < options.t_min:
            why.append(Reason.INSIGNIFICANT.value)
        if any(abs(corr[i, j]) > options.corr_max for j in range(k) if j != i):
            why.append(Reason.CORRELATED_AP.value)
        if corr_eo[i] > options.corr_max:
            why.append(Reason.CORRELATED_EO.value)
        out.append("; ".join(why))
    return tuple(out)


def to_drop(cc: CameraCalibration, options: SelfCalOptions) -> list[dict]:
    """Parameters the selection drops after one adjustment, one at a time, each with its
    figures when it went and the reason.

    Backward elimination on the adjustment's solution: fixing parameters D at zero moves
    the others by ``-S_RD S_DD^-1 x_D`` and leaves them the covariance ``S_RR - S_RD
    S_DD^-1 S_DR`` (exact for the linearised problem), so every step re-tests the rest
    without a new adjustment; the caller re-adjusts once with what is left.  Each step
    drops, in this order: of the most correlated pair of parameters above the threshold,
    the less significant when it is insignificant (the later in the family's order, the
    higher-order term, when both are: a correlation inflates both sigmas, so it is
    resolved first); else the parameter most correlated above the threshold with the
    exterior orientation (which absorbs it: a principal point offset on a near-flat aerial
    block is a shift of the photos, whatever its t); else the least significant when it is
    insignificant.  A parameter significant in spite of a high correlation with another
    stays, flagged (k2 and k3 of a close-range calibration: both determined, correlated
    0.98).
    """
    names = cc.model.names
    k = len(names)
    S = cc.joint_cov
    if S is None or not k:
        return []
    x = np.asarray(cc.value, float)
    keep = list(range(k))
    out = []
    while keep:
        gone = [i for i in range(k) if i not in keep]
        rest = keep + list(range(k, len(S)))
        Sc = S[np.ix_(rest, rest)]
        xc = x[keep]
        if gone:
            G = np.linalg.solve(S[np.ix_(gone, gone)], S[np.ix_(gone, rest)])   # S_DD^-1 S_DO
            Sc = Sc - S[np.ix_(rest, gone)] @ G
            xc = xc - G[:, :len(keep)].T @ x[gone]
        sig, t, corr, ce, with_ = _statistics(xc, Sc, len(keep), cc.eo_labels)
        at = np.abs(t)
        weak = at < options.t_min
        pick = None
        a = np.abs(corr - np.eye(len(keep)))
        pairs = sorted(((a[i, j], i, j) for i in range(len(keep))
                        for j in range(i + 1, len(keep)) if a[i, j] > options.corr_max),
                       reverse=True)
        for r, i, j in pairs:
            # both insignificant: the later of the family's order goes (the higher order
            # term: k3 before k2 before k1, Ebner's by degree); else the weaker
            lo, hi = (j, i) if weak[i] and weak[j] else ((i, j) if at[i] < at[j] else (j, i))
            if weak[lo]:
                pick = (lo, Reason.CORRELATED_AP, names[keep[hi]], float(r))
                break
        if pick is None and np.any(ce > options.corr_max):
            m = int(np.argmax(ce))
            pick = (m, Reason.CORRELATED_EO, with_[m], float(ce[m]))
        if pick is None and np.any(weak):
            m = int(np.argmin(at))
            pick = (m, Reason.INSIGNIFICANT, None, None)
        if pick is None:
            break
        m, reason, with_m, r = pick
        i = keep[m]
        out.append({"name": names[i], "unit": UNITS[names[i]], "value": float(xc[m]),
                    "sigma": float(sig[m]), "t": float(t[m]), "reason": reason.value,
                    "correlated_with": with_m, "correlation": r})
        keep.remove(i)
    return out


def models_for_block(block, spec: str, cameras=None) -> dict:
    """camera id -> APModel of ``spec`` for every camera of the block (or of ``cameras``);
    r0 is the camera's distortion radius where it has one."""
    out = {}
    for cid, cam in block.cameras.items():
        if cameras is not None and cid not in cameras:
            continue
        r0 = None
        if cam.model is not None and cam.model.distortion is not None:
            r0 = getattr(cam.model.distortion, "r0_mm", None)
        out[cid] = model_for_camera(spec, cam.f_mm, cam.format_mm, r0_mm=r0)
    return out


def groups_for_block(block, options: SelfCalOptions):
    """The parameter sets of a block: (group -> APModel, group -> f_mm, photo -> group or
    None).  Per camera the group is the camera id; per strip ``"<camera> strip <id>"``
    for every camera of every strip (a photo in two strips takes its first)."""
    models = models_for_block(block, options.spec, options.cameras)
    if options.per is Per.CAMERA:
        return models, {c: block.cameras[c].f_mm for c in models}, None
    photo_group, out, f_mm = {}, {}, {}
    for s in block.strips:
        for p in s.photos:
            if p in photo_group or block.photo_camera[p] not in models:
                continue
            cid = block.photo_camera[p]
            g = f"{cid} strip {s.id}"
            photo_group[p] = g
            out[g] = models[cid]
            f_mm[g] = block.cameras[cid].f_mm
    return out, f_mm, photo_group


def adjust_selfcal(block, initial, options=None, **changes):
    """Self-calibrating bundle with the significance and correlation selection.

    Adjusts with every parameter of ``options.spec``; with ``Select.DROP`` the
    parameters that fail the tests (:func:`to_drop`) leave and the block is adjusted
    again, until none fails (at most :data:`MAX_PASSES` adjustments).  Every dropped
    parameter is listed in the result's ``calibration[...].dropped``.

    Parameters
    ----------
    block, initial
        As :func:`aerotri.adjust.bundle.adjust_bundle`.
    options : aerotri.adjust.options.AdjustOptions, optional
        The bundle's options with ``calibrate`` (a :class:`SelfCalOptions`: which
        parameters, their priors, the selection); ``changes`` replace fields
        (:meth:`AdjustOptions.of <aerotri.adjust.options.AdjustOptions.of>`).

    Returns
    -------
    AdjustmentResult
        With ``calibration``: a :class:`CameraCalibration` per calibrated camera (or per
        strip: its ``camera`` is then ``"<camera> strip <id>"``).
    """
    from aerotri.adjust.bundle import adjust_bundle
    from aerotri.adjust.options import AdjustOptions

    bundle_options = AdjustOptions.of(options, **changes)
    options = bundle_options.calibrate
    if options is None:
        raise ValueError("adjust_selfcal needs options.calibrate (a SelfCalOptions)")
    models, f_mm, photo_group = groups_for_block(block, options)
    dropped: dict[str, list] = {c: [] for c in models}
    res = None
    for _ in range(MAX_PASSES):
        cal = SelfCalibration(models, f_mm, options.prior_mm, photo_group)
        res = adjust_bundle(block, initial, bundle_options, selfcal=(cal, options))
        if options.select is Select.FLAG:
            break
        changed = False
        for cc in res.calibration:
            drop = to_drop(cc, options)
            if drop:
                dropped[cc.camera] += drop
                gone = {d["name"] for d in drop}
                models[cc.camera] = replace(cc.model, names=tuple(
                    n for n in cc.model.names if n not in gone))
                changed = True
        if not changed:
            break
    cals = tuple(replace(cc, dropped=tuple(dropped[cc.camera])) for cc in res.calibration)
    # cameras whose every parameter was dropped: an empty entry that lists them
    done = {cc.camera for cc in cals}
    for c, m in models.items():
        if c not in done and dropped.get(c):
            z = np.zeros(0)
            cals += (CameraCalibration(c, m, z, z, z, np.zeros((0, 0)), z, (),
                                       z, f_mm[c], (), tuple(dropped[c])),)
    warnings = res.warnings
    if np.isfinite(res.sigma0) and res.sigma0 > SIGMA0_WARN:
        warnings += (warning(
            "selfcal.high_sigma0", f"self-calibration leaves sigma0 at {res.sigma0:.2f}: the "
            "remaining image errors are not one camera's (or strip's) systematic errors, "
            "and parameters estimated from them may harm the block",
            figures={"sigma0": res.sigma0}),)
    return replace(res, calibration=cals, warnings=warnings)
