"""Bundle block adjustment with gtsam.

The factor graph:

* variables: a ``Pose3`` per photo (key ``x<i>``; camera-to-ground in gtsam's camera frame,
  converted in :mod:`aerotri.adjust.frames`) and a ``Point3`` per point (key ``j``,
  ground metres);
* one ``GenericProjectionFactorCal3_S2`` per image observation, with ``Cal3_S2(f, f, 0, 0,
  0)`` of the photo's camera so that the measurement is in mm (gtsam (u, v) = (x, -y)) and
  the noise is the camera's ``sigma_mm`` (isotropic), optionally under a robust kernel;
* control priors by role (:mod:`aerotri.adjust.noise`): they fix the datum -- seven
  degrees of freedom of a similarity are otherwise free;
* optional projection-centre priors from ``exterior.csv`` (``PoseTranslationPrior3D``);
* optional GNSS antenna positions and IMU attitudes with per-strip corrections and the
  boresight (:mod:`aerotri.adjust.gnss`).

Levenberg-Marquardt with an explicit points-first elimination ordering (the Schur
complement of photogrammetry: points eliminated first leave the reduced camera system; the
photos follow in COLAMD order) and the chaining network as initial values, so a few
iterations suffice.  Every factor is a C++ factor (no ``CustomFactor``, whose Python callback
made each iteration several times slower, see :mod:`aerotri.adjust.noise`), and the
projection factors are constructed in bulk in C++ (``insertProjectionFactors``).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from aerotri.adjust import frames, noise
from aerotri.adjust import gnss as gnss_obs
from aerotri.adjust.control import (
    control_kept_warning,
    control_sigma_warnings,
    control_tests,
    fixes_datum,
    iteration_limit_warning,
    prior_redundancy,
    without_axes,
)
from aerotri.adjust.control import control_warnings as _control_warnings
from aerotri.adjust.covariance import (
    marginal_sigmas,
    photo_sigmas,
    points_for_covariance,
)
from aerotri.adjust.datum import (
    WEAK_RAY_ANGLE_DEG,
    block_extent,
    choose_datum,
    datum_information,
    free_covariances,
    inner_similarity,
    undetermined_motions,
)
from aerotri.adjust.gnss_mode import resolve_gnss_mode
from aerotri.adjust.lm import levenberg_marquardt
from aerotri.adjust.loop import (
    OPTIMISTIC_SIGMA0,
    Residuals,
    Solve,
    adjust_test_reject,
    robust_sigma0,
)
from aerotri.adjust.options import FREE_DATUMS, AdjustOptions
from aerotri.adjust.result import (
    AdjustmentResult,
    ControlTest,
    Rejection,
    check_datum,
    components,
)
from aerotri.adjust.robust import robustify
from aerotri.adjust.selfcal import calibration_results
from aerotri.diagnostics import MANY_CAMERAS, Diagnostic, listed, note, warning
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.collinearity import jacobian_point, photo_ray, project_mm, ray_spread_deg
from aerotri.geometry.robust import sigma0 as sigma0_of
from aerotri.model import intersect_rays
from aerotri.network import Network

_X = ord("x") << 56


def pose_key(i: int) -> int:
    """gtsam key of photo i (``gtsam.symbol('x', i)``)."""
    return _X + int(i)


def point_key(j: int) -> int:
    """gtsam key of point j: the plain integer j.

    Small on purpose: ``gtsam.utilities.insertProjectionFactors`` (the bulk constructor of
    the projection factors) takes the point keys as doubles, exact below 2**53 (a
    ``symbol('l', j)`` key is not); the photos' ``symbol('x', i)`` keys are far above.
    """
    return int(j)


def _photo_strip(block):
    out = {}
    for s in block.strips:
        for p in s.photos:
            out.setdefault(p, s.id)
    return out


class _Problem:
    """The observations and unknowns of one bundle adjustment, as flat numpy arrays."""

    def __init__(self, block, initial: Network, photos, warnings, use_control: bool = True):
        img = block.image
        photo_set = [p for p in dict.fromkeys(photos)]
        have = set(initial.photo_ids)
        missing = [p for p in photo_set if p not in have]
        if missing:
            warnings.append(warning("adjust.photos_without_start", "photos without initial "
                                    f"values left out: {', '.join(missing)}", photos=missing))
        self.photo_ids = tuple(p for p in photo_set if p in have)
        if not self.photo_ids:
            raise DegenerateGeometryError("no photo of the adjustment has initial values",
                                          code="adjust.no_start_values")
        pmap = {p: i for i, p in enumerate(self.photo_ids)}
        photo_of_img = np.array([pmap.get(p, -1) for p in img.photo_ids], int)
        op = photo_of_img[img.photo_idx] if len(img) else np.zeros(0, int)
        init_pts = set(initial.point_ids)
        in_init = np.array([p in init_pts for p in img.point_ids], bool)
        # points the initial network lacks (rejected in RO, outside every model) get
        # initial values by intersecting their rays from the initial photos
        self.extra_X = _intersect_missing(block, initial, self.photo_ids, op, in_init)
        if self.extra_X:
            warnings.append(note("adjust.points_started_by_intersection",
                                 f"{len(self.extra_X)} point(s) without initial values from "
                                 "chaining started from a multi-ray intersection",
                                 points=[img.point_ids[q] for q in self.extra_X],
                                 figures={"n_points": len(self.extra_X)}))
            in_init = in_init.copy()
            in_init[list(self.extra_X)] = True
        rows = np.flatnonzero((op >= 0) & in_init[img.point_idx])
        # points: those measured on the adjustment's photos and present in the initial values
        used_pts, inv = np.unique(img.point_idx[rows], return_inverse=True)
        pt_ids = [img.point_ids[q] for q in used_pts]
        rays = np.bincount(inv, minlength=len(used_pts))
        ctrl_all = noise.control_rows(block.ground, pt_ids) if use_control else []
        has_prior = np.zeros(len(pt_ids), bool)
        has_prior[[r[0] for r in ctrl_all]] = True
        keep = (rays >= 2) | (has_prior & (rays >= 1))
        dropped = [p for p, k in zip(pt_ids, keep) if not k]
        lacking = (op >= 0) & ~in_init[img.point_idx]
        not_init = sorted({img.point_ids[q] for q in img.point_idx[lacking]})
        if not_init:
            warnings.append(warning(
                "adjust.points_without_start", f"{len(not_init)} point(s) without initial "
                f"values left out: {', '.join(not_init[:10])}"
                f"{' ...' if len(not_init) > 10 else ''}", points=not_init))
        if dropped:
            warnings.append(warning(
                "adjust.single_ray_points", f"{len(dropped)} point(s) on a single photo left "
                "out: " + listed(dropped, 10),
                points=dropped))
        new_index = np.cumsum(keep) - 1
        rows = rows[keep[inv]]
        inv = new_index[inv[keep[inv]]]
        self.point_ids = tuple(p for p, k in zip(pt_ids, keep) if k)
        self.rows = rows                       # rows of block.image
        self.obs_photo = op[rows]
        self.obs_point = inv
        self.xy_mm = block.image_xy_reduced(rows) if len(rows) else np.zeros((0, 2))  # (n, 2)
        cams = [block.camera_of(p) for p in self.photo_ids]
        self.photo_f = np.array([c.f_mm for c in cams])
        self.photo_sigma = np.array([c.sigma_mm for c in cams])
        self.photo_cam = [c.id for c in cams]
        self.control = noise.control_rows(block.ground, self.point_ids) if use_control else []
        self.R0 = np.array([initial.R_photo_to_frame[initial.photo_index(p)]
                            for p in self.photo_ids])
        self.C0 = np.array([initial.C_m[initial.photo_index(p)] for p in self.photo_ids])
        extra = {img.point_ids[q]: X for q, X in self.extra_X.items()}
        self.X0 = np.array([extra[p] if p in extra else initial.XYZ_m[initial.point_index(p)]
                            for p in self.point_ids]).reshape(-1, 3)


def _intersect_missing(block, initial, photo_ids, obs_photo, in_init):
    """Least-squares intersection of the rays of points missing from ``initial``.

    Returns dict: point index in ``block.image`` -> XYZ (3,), for points on two or more
    photos of the adjustment whose rays are not near-parallel.
    """
    img = block.image
    cand = np.flatnonzero((obs_photo >= 0) & ~in_init[img.point_idx])
    if cand.size == 0:
        return {}
    q, inv = np.unique(img.point_idx[cand], return_inverse=True)
    ph = [photo_ids[i] for i in obs_photo[cand]]
    R = np.array([initial.R_photo_to_frame[initial.photo_index(p)] for p in ph])
    C = np.array([initial.C_m[initial.photo_index(p)] for p in ph])
    f = np.array([block.camera_of(p).f_mm for p in ph])
    X = intersect_rays(R, C, block.image_xy_reduced(cand), f, inv, len(q))
    return {int(qq): X[k] for k, qq in enumerate(q) if np.isfinite(X[k, 0])}


def _centre_priors(block, photo_ids, centre_sigma_m):
    if centre_sigma_m is None or block.exterior is None:
        return []
    out = []
    for i, p in enumerate(photo_ids):
        e = block.exterior.get(p)
        if e is not None:
            out.append((i, np.asarray(block.exterior.XYZ_m[e], float)))
    return out


def _build_graph(prob: _Problem, active, robust, centre_priors, centre_sigma_m, gnss=None,
                 cal=None, gauge=()):
    """The factor graph; with ``cal`` (:class:`aerotri.adjust.selfcal.SelfCalibration`)
    the observations of calibrated photos are factors on their additional parameters too
    and the parameters' priors follow the centre priors; with ``gnss`` (a
    :class:`aerotri.adjust.gnss.GnssSetup`) its factors come last and the function returns
    ``(graph, gnss_factors)``."""
    import gtsam

    graph = gtsam.NonlinearFactorGraph()
    cam_K, cam_noise = {}, {}
    for cid, f, s in zip(prob.photo_cam, prob.photo_f, prob.photo_sigma):
        if cid not in cam_K:
            cam_K[cid] = gtsam.Cal3_S2(float(f), float(f), 0.0, 0.0, 0.0)
            # one measured image coordinate has sigma_mm of the camera (isotropic in x, y)
            cam_noise[cid] = robustify(noise.image_noise(s), robust)
    rows = np.flatnonzero(active)
    uv = frames.mm_to_gtsam_uv(prob.xy_mm[rows])
    op = prob.obs_photo[rows]
    # the point keys as doubles (exact: see point_key), the observations grouped by photo
    keys = prob.obs_point[rows].astype(float)
    by_photo = np.argsort(op, kind="stable")
    starts = np.searchsorted(op[by_photo], np.arange(len(prob.photo_ids) + 1))
    insert = gtsam.utilities.insertProjectionFactors
    for i, cid in enumerate(prob.photo_cam):
        r = by_photo[starts[i]:starts[i + 1]]
        if r.size and cal and cal.calibrates_photo(i):
            # self-calibration (aerotri.adjust.selfcal): a factor on the photo's APs too
            cal.add_photo_factors(graph, i, pose_key(i), rows[r], keys[r].astype(int),
                                  cam_noise[cid])
        elif r.size:
            # one GenericProjectionFactorCal3_S2 per observation, built in C++
            insert(graph, pose_key(i), keys[r], np.ascontiguousarray(uv[r].T),
                   cam_noise[cid], cam_K[cid])
    for j, role, known, sigma in prob.control:
        # control priors fix the datum (shift, rotation, scale of the block)
        graph.add(noise.control_prior(point_key(j), role, known, sigma))
    if centre_priors:
        nc = gtsam.noiseModel.Isotropic.Sigma(3, float(centre_sigma_m))
        for i, C in centre_priors:
            graph.add(gtsam.PoseTranslationPrior3D(pose_key(i), C, nc))
    if cal:
        cal.add_priors(graph)
    for factor in gauge:
        # a free network: the working datum's minimal gauge priors (rows after the APs')
        graph.add(factor)
    if gnss is not None:
        return graph, gnss_obs.add_factors(graph, gnss, pose_key)
    return graph


def _graph_rows(prob: _Problem, active) -> np.ndarray:
    """The active observation rows in the order of :func:`_build_graph`'s projection
    factors (by photo, stably): the exact redundancy numbers map the rows of the
    linearised graph back to them."""
    rows = np.flatnonzero(active)
    return rows[np.argsort(prob.obs_photo[rows], kind="stable")]


def _values(R, C, X, alive):
    import gtsam

    v = gtsam.Values()
    for i in range(len(R)):
        v.insert(pose_key(i), frames.pose3(R[i], C[i]))
    for j in np.flatnonzero(alive):
        v.insertPoint3(point_key(j), X[j])
    return v


def _unpack(values, n_photos, alive, X_prev, extra_keys=()):
    """Photos and points out of ``values`` in bulk (gtsam.utilities: every Pose3 as a row
    of the row-major rotation and the translation, every Point3, both in key order).
    ``extra_keys`` (GNSS corrections, boresight) are left out of a copy first: gtsam's
    ``extractPoint3`` misreads Vector values."""
    import gtsam

    if len(extra_keys):
        values = gtsam.Values(values)
        for k in extra_keys:
            values.erase(k)

    P = gtsam.utilities.extractPose3(values).reshape(-1, 12)
    if len(P) != n_photos:
        raise RuntimeError(f"{len(P)} poses in the solution, expected {n_photos}")
    R = frames.cam_to_photo_rotation(P[:, :9].reshape(-1, 3, 3))
    C = np.array(P[:, 9:], float)
    X = np.array(X_prev, float, copy=True)
    alive_idx = np.flatnonzero(alive)
    # the points' keys come first (a 3-vector of additional parameters reads as a Point3)
    X[alive_idx] = gtsam.utilities.extractPoint3(values).reshape(-1, 3)[:len(alive_idx)]
    return R, C, X


ROBUST_ROUND_MAX_ITER = 4
"""Most LM iterations of an exploratory round under a robust kernel (``robust_rounds=
"first"``)."""
ROBUST_MAX_ITER = 300
"""Least iteration limit of an adjustment whose result is a robust kernel's minimum
(``--reject-threshold 0`` or ``robust_rounds="all"``).  Reweighting converges linearly
where residuals sit in the kernel's linear part (at a kink of the cost): Huber alone on
the sample area1 needs 137 iterations (Gauss-Newton as many; 37 leave a point 0.23 m
from the minimum), where least squares needs 3-6."""
BAL_MAX_ITER = 300
"""Least iteration limit of an adjustment with BAL's camera (``--calibrate bal``, Ceres'
damping schedule): its minimum lies in a long, flat valley of focal lengths, k and depths.
Measured on Ladybug: 50 iterations end 5e-6 above Ceres' cost, still moving by 1e-8 of it
per iteration; the schedule stops by itself after about 100 (Ceres takes 131)."""
PHOTO_SIGMA_MAX = 300
"""Most photos whose sigmas come with ``covariance="check"`` (each ``gtsam.Marginals``
photo marginal costs ~13 ms at 1,000 photos); ``covariance="all"`` computes them always."""
EXACT_MAX_UNKNOWNS = 1200
"""Most unknowns (6 per photo, 3 per point) for the exact, dense redundancy numbers; above
it the loop uses the local ones (:func:`aerotri.adjust.robust.local_redundancy`)."""


def redundancy_numbers_dense(graph, values):
    """Exact redundancy numbers ``1 - diag(A (A^T A)^-1 A^T)`` of every row of the
    whitened, linearised ``graph`` at ``values`` (dense; for small problems).

    Returns
    -------
    r : ndarray, shape (m,)
        In the order of the graph's factors and their rows; None when the normal matrix
        is singular.
    """
    A, _ = graph.linearize(values).jacobian()
    N = A.T @ A
    try:
        L = np.linalg.cholesky(N)
    except np.linalg.LinAlgError:
        return None
    B = np.linalg.solve(L, A.T)                 # L^-1 A^T, (c, m)
    return 1.0 - np.einsum("cm,cm->m", B, B)


REL_ERROR_TOL = 1e-8
"""Relative error decrease below which the LM adjustment stops (see :func:`_optimise`)."""


def _ordering(graph, n_photos, extra_keys=()):
    """Points first, then the photos (and ``extra_keys``: GNSS corrections and boresight,
    which touch many photos) in COLAMD order of the reduced camera system.

    Eliminating the points first leaves the reduced camera system (the Schur complement of
    photogrammetry); COLAMD then orders the photos so that the camera system's fill stays
    small (strips side by side: the natural photo order has the bandwidth of a strip).
    """
    import gtsam

    poses = gtsam.KeyVector([pose_key(i) for i in range(n_photos)] + list(extra_keys))
    return gtsam.Ordering.ColamdConstrainedLastNonlinearFactorGraph(graph, poses)


def _optimise(graph, values, n_photos, alive, max_iter, ordering=None, python_lm=False,
              damping="gtsam"):
    """Levenberg-Marquardt on ``graph``: gtsam's optimiser, or with ``python_lm`` the same
    iteration driven from Python (:func:`aerotri.adjust.lm.levenberg_marquardt`, with
    ``damping``), for graphs with ``CustomFactor``s (self-calibration, GNSS corrections,
    IMU): inside gtsam's optimiser every callback gets a copy of the whole Values."""
    import gtsam

    if ordering is None:
        ordering = _ordering(graph, n_photos)
    if python_lm:
        run = levenberg_marquardt(graph, values, ordering, max_iter=int(max_iter),
                                  rel_tol=REL_ERROR_TOL, abs_tol=1e-12, damping=damping)
        return run.values, run.iterations, run.initial_error, run.final_error

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(int(max_iter))
    # LM stops when an iteration lowered the error by less than REL_ERROR_TOL.  Near the
    # optimum the decrease is quadratic in the step, so the step left untaken is
    # smaller than sqrt(2 REL_ERROR_TOL E) in units of the observation sigmas, summed over
    # every unknown (E ~ half the chi-square); 1e-10 bought one more iteration that moved
    # nothing on the benchmark blocks (docs/performance.md, section 3).
    params.setRelativeErrorTol(REL_ERROR_TOL)
    params.setAbsoluteErrorTol(1e-12)
    params.setOrdering(ordering)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    # the optimiser holds the graph error of its values (computed on construction and
    # for every accepted step): a second graph.error is a pass over every factor
    e0 = opt.error()
    result = opt.optimize()
    return result, int(opt.iterations()), float(e0), float(opt.error())


def adjust_bundle(block, initial: Network, options: AdjustOptions | None = None, *,
                  photos=None, selfcal=None, **changes) -> AdjustmentResult:
    """Bundle adjustment of a block (or of some of its photos) to its ground control.

    Parameters
    ----------
    block : aerotri.block.Block
    initial : Network
        Initial values in the ground frame (photos and points), e.g. from
        :func:`aerotri.chaining.assemble_block`.  Points missing from it are left out.
    options : AdjustOptions, optional
        Robust kernel, rejection threshold, covariance, centre priors, iteration limits and
        the GNSS corrections (``options.gnss``: ``auto`` is resolved by
        :func:`aerotri.adjust.gnss_mode.resolve_gnss_mode`; None: navigation not used; the
        estimates are ``result.gnss``).  Default ``AdjustOptions()``; ``changes`` replace
        fields (:meth:`AdjustOptions.of`).  The method is the bundle whatever
        ``options.method`` says.
    photos : sequence of str, optional
        Photos to adjust (default: every photo of the block).
    selfcal : (aerotri.adjust.selfcal.SelfCalibration, SelfCalOptions), optional
        Additional parameters estimated with the block (use
        :func:`aerotri.adjust.selfcal.adjust_selfcal`, which also selects them); the result's
        ``calibration`` holds their estimates and tests.

    Returns
    -------
    AdjustmentResult
        ``residuals`` are image residuals (measured - computed), mm, shape (n, 2);
        ``w`` and ``redundancy_numbers`` of the last test, ``control_tests`` of every
        control point; ``photo_sigma`` when ``covariance`` is ``"all"``, or not ``"none"``
        on blocks of up to :data:`PHOTO_SIGMA_MAX` photos.

    Raises
    ------
    DegenerateGeometryError
        When control does not fix the datum of some strips (named in the message).
    """
    t0 = time.perf_counter()
    o = AdjustOptions.of(options, **changes)
    robust, reject_threshold, covariance = o.robust_kernel, o.reject_threshold, o.covariance
    centre_sigma_m, max_iter = o.centre_sigma_m, o.max_iter
    if robust != "none" and (reject_threshold is None or o.robust_rounds == "all"):
        max_iter = max(max_iter, ROBUST_MAX_ITER)      # the result is the kernel's minimum
    if selfcal is not None and selfcal[0] and selfcal[0].at_projection:
        max_iter = max(max_iter, BAL_MAX_ITER)
    datum, free, gnss, centre_sigma_m, warnings = _datum_setup(
        block, o.datum, centre_sigma_m, resolve_gnss_mode(block, o.gnss))
    photos = tuple(dict.fromkeys(block.photos)) if photos is None else tuple(photos)
    prob = _Problem(block, initial, photos, warnings, use_control=datum == "control")
    cpriors = _centre_priors(block, prob.photo_ids, centre_sigma_m)
    warnings += _unused_control(block, prob, datum)
    setup = (_check_free(prob, datum) if free else
             _gnss_and_datum(block, prob, _photo_strip(block), cpriors, gnss, warnings))
    cal, cal_options = selfcal if selfcal is not None else (None, None)
    # without rejection the one round is the last: run to convergence, not capped
    problem = _problem_class(o.engine, setup, cal, warnings, free)
    rounds = o.robust_rounds if reject_threshold is not None else "all"
    gauge = _gauge_factors(prob) if free else ()
    adj = problem(prob, cpriors, centre_sigma_m, max_iter, warnings, rounds, gnss=setup,
                  cal=cal, gauge=gauge)
    if o.engine == "auto" and not adj.factors_fast():
        # the compiled block Cholesky cannot take the reduced camera system (SuperLU
        # would: 384 s against gtsam's 210 s at 20,000 photos, docs/performance.md)
        warnings.append(note("adjust.engine_auto_gtsam",
                             f"the reduced camera system of {len(prob.photo_ids)} photos is "
                             "too large for the Schur engine's block Cholesky: gtsam adjusts "
                             "this block (faster there)"))
        adj = _BundleProblem(prob, cpriors, centre_sigma_m, max_iter, warnings, rounds,
                             gnss=setup, cal=cal, gauge=gauge)
    warnings += _leave_out_behind(block, adj)
    loop = adjust_test_reject(adj, robust, reject_threshold, o.max_reject_rounds,
                              o.robust_rounds)
    if free:
        warnings += _to_inner_datum(adj, free)
    R, C, X, alive, active = adj.R, adj.C, adj.X, adj.alive, adj.active
    tests = _control_tests(adj, loop, reject_threshold)
    warnings += _control_warnings(tests)
    warnings += _sigma_warnings(prob, loop, active)
    res = loop.residuals
    chi2 = _chi2(res, adj, prob, cpriors, centre_sigma_m)
    sigma0 = sigma0_of(chi2, res.redundancy)
    last = loop.last
    converged = last.iterations < max_iter
    if not converged:
        warnings.append(iteration_limit_warning(max_iter))
    cov_idx = [j for j in points_for_covariance(covariance, prob.point_ids, block)
               if alive[j]]
    sig = _point_sigmas(adj, cov_idx, free, warnings)
    corr = _gnss_corrections(adj, prob, sigma0)
    warnings += list(corr.warnings) if corr is not None else []
    psig = _photo_sigma(adj, covariance, len(prob.photo_ids), free)
    v_out = np.where(active[:, None], adj.v, np.nan)
    calibration, redundancy = (), res.redundancy
    if cal:
        calibration, sigma0, redundancy = calibration_results(
            cal, adj.graph, adj.values, chi2, res.redundancy, prob.photo_ids, pose_key,
            cal_options)
        warnings += cal.covariance_warnings
    keep = np.flatnonzero(alive)
    net = Network(prob.photo_ids, R, C, [prob.point_ids[j] for j in keep], X[keep],
                  frame="ground")
    return AdjustmentResult(
        method="bundle", network=net, iterations=last.iterations,
        initial_error=last.initial_error, final_error=last.final_error, sigma0=sigma0,
        redundancy=redundancy, n_observations=int(active.sum()), converged=converged,
        robust=robust, rejected=loop.rejected,
        predicted_ids=tuple(prob.point_ids[j] for j in cov_idx), predicted_sigma_m=sig,
        residuals=v_out, residual_photo=tuple(prob.photo_ids[i] for i in prob.obs_photo),
        residual_point=tuple(prob.point_ids[j] for j in prob.obs_point),
        redundancy_numbers=np.sum(loop.redundancy, axis=1), w=loop.w, photo_sigma=psig,
        control_tests=tests, sigma0_test=loop.sigma0_test,
        iterations_total=loop.iterations_total, warnings=tuple(warnings),
        elapsed_s=time.perf_counter() - t0, gnss=corr, calibration=calibration)


def _gnss_corrections(adj, prob, sigma0):
    """The per-strip GNSS corrections with their sigmas and tests (None without GNSS)."""
    if adj.gnss is None:
        return None
    return gnss_obs.corrections(adj.gnss, adj.graph, adj.values, adj.gnss_factors,
                                prob.photo_ids, adj.ordering(), sigma0,
                                gnss_obs.reference_sigma_m(adj.C, adj.X[adj.alive], prob.photo_f,
                                                           prob.photo_sigma))


def _gnss_and_datum(block, prob, strip_of, cpriors, gnss, warnings):
    """The GNSS observations of ``gnss`` mode (None: not used) and the datum check of the
    control, the centre priors and the uncorrected GNSS centres (``warnings`` gains theirs)."""
    setup = None if gnss is None else gnss_obs.prepare_gnss(block, prob.photo_ids, strip_of,
                                                            gnss)
    gnss_centres = []
    if setup is not None:
        warnings += gnss_obs.check_gnss_datum(setup, prob.control)
        if setup.mode == "none":
            # uncorrected antenna positions fix the datum like projection-centre priors
            gnss_centres = [(int(i), A) for i, A in zip(setup.photo, setup.antenna_m)]
        elif _gnss_geometry_fixes_datum(block, prob, setup, cpriors):
            # corrected GNSS (and IMU) with the control fix every gauge motion: the
            # datum is judged by its geometry, not by counting control points
            gnss_centres = [(int(i), A) for i, A in zip(setup.photo, setup.antenna_m)]
    warnings += check_datum(prob.photo_ids, [strip_of.get(p, "?") for p in prob.photo_ids],
                            prob.obs_photo, prob.obs_point, prob.point_ids, prob.control,
                            [i for i, _ in cpriors + gnss_centres], point_xyz_m=prob.X0,
                            centre_xyz_m=[c for _, c in cpriors + gnss_centres],
                            attitude_priors=setup is not None and len(setup.imu_photo) > 0)
    return setup


def _gauge_information(prob, setup, cpriors, centre_sigma_m=None, mode=None):
    """The datum observations' information on the gauge (:func:`datum_information`) and
    the block extent; ``mode`` replaces the GNSS mode of ``setup``."""
    _, L = block_extent(np.vstack([prob.X0, prob.C0]))
    g = setup if mode is None else replace(setup, mode=mode)
    Rc = frames.photo_to_cam_rotation(prob.R0)
    M = datum_information(prob.X0, L, prob.control, [c for _, c in cpriors],
                          centre_sigma_m, g, prob.C0, Rc)
    return M, L


def _gnss_geometry_fixes_datum(block, prob, setup, cpriors) -> bool:
    """Whether the control, the corrected GNSS positions and the IMU attitudes fix all
    seven gauge motions (:func:`aerotri.adjust.datum.undetermined_motions`); when they do
    not, the refusal names what is free and the GNSS models that would fix it."""
    M, L = _gauge_information(prob, setup, cpriors)
    free = undetermined_motions(M, L)
    if not free:
        return True
    works = [m for m in ("none", "shift", "shift-drift") if m != setup.mode
             and not undetermined_motions(_gauge_information(prob, setup, cpriors, mode=m)[0],
                                          L)]
    what = "; ".join(f"{d} (sigma {s:.3g} m at the {L:.0f} m extent)" for d, s in free)
    raise DegenerateGeometryError(
        f"--gnss {setup.mode}: the control, the GNSS positions with a {setup.mode} per strip"
        + (" and the IMU attitudes" if setup.has_imu else "") + f" leave the datum free: "
        f"{what}.  " + (f"--gnss {' or --gnss '.join(works)} fixes it; " if works else "")
        + "or add control (plan control apart, height control off the strips' lines)"
        + ("" if setup.has_imu else ", or attitudes (imu.csv)"),
        code="datum.gnss_undetermined", strips=list(setup.strip_ids),
        figures={"sigma_m": float(max(s for _, s in free)), "extent_m": float(L)})


def _chi2(res, adj, prob, cpriors, centre_sigma_m) -> float:
    """The whitened sum of squares of every observation group: images, control, centre
    priors, GNSS/IMU and the additional parameters' priors."""
    chi2 = res.chi2 + float(np.sum(noise.prior_residuals(adj.X, prob.control) ** 2))
    if cpriors:
        chi2 += float(sum(np.sum((adj.C[i] - c) ** 2) for i, c in cpriors)
                      / centre_sigma_m ** 2)
    if adj.gnss is not None:
        chi2 += gnss_obs.chi2(adj.gnss_factors, adj.values)
    if adj.cal:
        chi2 += adj.cal.prior_chi2()
    return chi2


def _datum_setup(block, datum, centre_sigma_m, gnss):
    """The datum (:func:`aerotri.adjust.datum.choose_datum`), the free datum or None, the
    GNSS mode and centre sigma it keeps (a free network uses neither) and the warnings
    list, with the note of an automatic choice."""
    datum, why = choose_datum(block, datum, centre_sigma_m, gnss)
    free = datum if datum in FREE_DATUMS else None
    if free:
        gnss, centre_sigma_m = None, None       # no external datum: none of its priors
        over = "all points" if free == "free" else "the projection centres"
        why = why or note("datum.free", f"datum {free}: a free network (inner constraints "
                          f"over {over}); coordinates in the frame of the start values, "
                          f"covariances of the minimum-trace datum over {over}",
                          figures={"datum": free})
    return datum, free, gnss, centre_sigma_m, [why] if why is not None else []


def _point_sigmas(adj, cov_idx, free, warnings) -> np.ndarray:
    """Sigmas (k, 3) of the points ``cov_idx``: their joint marginal, eliminating the rest
    points first (Schur complement); ``free`` (a free datum): of its minimum-trace datum.
    ``warnings`` gains one when they are indeterminate."""
    sig, cov = adj.point_sigmas(cov_idx)
    if free is not None and cov_idx and np.isfinite(cov).all():
        sig = _free_point_sigmas(adj, cov_idx, cov, free)
    if np.isnan(sig).any():
        warnings.append(warning("adjust.covariance_indeterminate",
                                "marginal covariances are indeterminate (weak geometry)"))
    return sig


def _photo_sigma(adj, covariance, n_ph, free=None):
    """Sigmas of the exterior orientation (n, 6): with ``covariance`` ``all``, or any but
    ``none`` on blocks of up to :data:`PHOTO_SIGMA_MAX` photos; NaN otherwise.  ``free``
    (a free datum): those of its minimum-trace datum."""
    if covariance == "all" or (covariance is not None and covariance != "none"
                               and n_ph <= PHOTO_SIGMA_MAX):
        if free is None:
            return adj.photo_sigmas()
        keys = [pose_key(i) for i in range(n_ph)]
        return photo_sigmas(adj.graph, adj.values, keys, frames.cam_to_photo_rotation,
                            cov=_free_pose_covariances(adj, free))
    return np.full((n_ph, 6), np.nan)


# --- a free network (datum "free", "free-centres") -------------------------------------

GAUGE_SIGMA_RAD = 1e-3
"""Sigma of the working datum's attitude prior on the anchor photo, radians (any value
gives the same adjusted shape: the seven gauge priors are minimal, their residuals vanish
at the minimum)."""
GAUGE_SIGMA_SHARE = 1e-3
"""Sigma of its position prior and of the anchor distance, as a share of that distance."""


def _gauge_factors(prob: _Problem):
    """The working datum of a free network: a prior on the pose of the photo with the
    most observations and on its distance to the farthest photo centre (6 + 1 minimal
    constraints: they fix the gauge and not the shape).  The result is then taken to the
    minimum-norm datum (:func:`_to_inner_datum`)."""
    import gtsam

    n_obs = np.bincount(prob.obs_photo, minlength=len(prob.photo_ids))
    a = int(np.argmax(n_obs))
    d = np.linalg.norm(prob.C0 - prob.C0[a], axis=1)
    b = int(np.argmax(d))
    if not d[b] > 0:
        raise DegenerateGeometryError(
            "a free network needs two photo centres apart (its scale is a distance): every "
            "start centre coincides (a panorama has no scale)", code="datum.free_no_base")
    s_t = GAUGE_SIGMA_SHARE * float(d[b])
    pose_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, GAUGE_SIGMA_RAD),
                                                        np.full(3, s_t)])
    return (gtsam.PriorFactorPose3(pose_key(a), frames.pose3(prob.R0[a], prob.C0[a]),
                                   pose_noise),
            gtsam.RangeFactorPose3(pose_key(a), pose_key(b), float(d[b]),
                                   gtsam.noiseModel.Isotropic.Sigma(1, s_t)))


GAUGE_ROWS = 7
"""Rows of the working datum's gauge priors (a pose prior and a distance)."""


def _check_free(prob: _Problem, datum: str):
    """A free network must be one connected block (each part has a gauge of its own)."""
    labels = components(len(prob.photo_ids), prob.obs_photo, prob.obs_point,
                        len(prob.point_ids))
    n = int(labels.max()) + 1 if len(labels) else 0
    if n > 1:
        parts = [[p for p, lab in zip(prob.photo_ids, labels) if lab == c] for c in range(n)]
        named = "; ".join(listed(p, 5) for p in parts)
        raise DegenerateGeometryError(
            f"datum {datum}: the photos form {n} parts without a common point ({named}): "
            "each part has its own 7-parameter gauge; measure tie points between them or "
            "adjust them apart", code="datum.free_parts",
            photos=[p for part in parts[1:] for p in part], figures={"parts": n})
    return None


def _unused_control(block, prob: _Problem, datum: str) -> list[Diagnostic]:
    """A note when the datum leaves the block's control points out of it."""
    if datum == "control" or block.ground is None:
        return []
    ids = [p for p in prob.point_ids if block.point_role(p) in ("control", "horizontal",
                                                               "vertical")]
    if not ids:
        return []
    return [note("datum.control_not_used", f"datum {datum}: {len(ids)} control point(s) "
                 "adjusted as tie points (their known coordinates do not act on the block)",
                 points=ids)]


def _leave_out_behind(block, adj) -> list[Diagnostic]:
    """Observations whose point lies behind its camera in start values given in full
    (exterior.csv for every photo: an import) are left out before the adjustment, named.

    No collinearity solution has a point behind the photo that sees it; a bundle that
    keeps such a ray pulls the point through the camera (or, as Ceres through COLMAP,
    gives it zero residual).  Start values from chaining are the adjustment's own: there
    the verdict judges the result (``verdict.behind_camera``)."""
    prob = adj.prob
    if block.exterior is None or not set(prob.photo_ids) <= set(block.exterior.photo_ids):
        return []
    op, oq = prob.obs_photo, prob.obs_point
    v = photo_ray(prob.R0[op], prob.C0[op], prob.X0[oq])
    bad = np.flatnonzero(adj.active & ~(v[:, 2] < 0))
    if not bad.size:
        return []
    adj.active[bad] = False
    adj._drop_undetermined()
    named = [f"{prob.point_ids[oq[r]]} on {prob.photo_ids[op[r]]}" for r in bad]
    return [warning("adjust.behind_camera_start",
                    f"{bad.size} observation(s) whose point lies behind its camera in the "
                    "start values left out (no collinearity solution has them): "
                    + listed(named, 20),
                    points=sorted({prob.point_ids[oq[r]] for r in bad}),
                    photos=sorted({prob.photo_ids[op[r]] for r in bad}),
                    figures={"n_behind": int(bad.size)})]


def _to_inner_datum(adj, datum: str) -> list[Diagnostic]:
    """Take the adjusted free network to its minimum-norm datum: the similarity that fits
    the adjusted points (``free``) or projection centres (``free-centres``) best onto their
    start values (:func:`aerotri.adjust.datum.inner_similarity`), applied to every photo
    and point and to the solution's values (where the covariances are computed).

    The points of ``free``'s inner constraints (``adj.datum_points``) are the adjusted
    points whose active rays spread at least :data:`~aerotri.adjust.datum.WEAK_RAY_ANGLE_DEG`
    (all points where fewer than 3 do): a weak point may drift far along its rays, and a
    fit over it would move and scale the whole block.  Returns a note naming the weak
    points left out of the datum, if any."""
    prob, alive = adj.prob, adj.alive
    adj.datum_points = alive.copy()
    out = []
    if datum == "free":
        act = adj.active
        spread = ray_spread_deg(adj.C[prob.obs_photo[act]], adj.X[prob.obs_point[act]],
                                prob.obs_point[act], len(prob.point_ids))
        strong = alive & (spread >= WEAK_RAY_ANGLE_DEG)
        weak = np.flatnonzero(alive & ~strong)
        if weak.size and strong.sum() >= 3:
            adj.datum_points = strong
            out.append(note(
                "datum.free_weak_points", f"datum free: {weak.size} weak point(s) (rays "
                f"spread under {WEAK_RAY_ANGLE_DEG:g} degree: depth barely determined) left "
                f"out of the inner constraints, which are over the other "
                f"{int(strong.sum())} points", points=[prob.point_ids[j] for j in weak],
                figures={"n_weak": int(weak.size), "n_datum_points": int(strong.sum())}))
        use = adj.datum_points
        s, Rs, T = inner_similarity(adj.X[use], prob.X0[use])
    else:
        s, Rs, T = inner_similarity(adj.C, prob.C0)
    adj.X = T + s * adj.X @ Rs.T
    adj.C = T + s * adj.C @ Rs.T
    adj.R = Rs @ adj.R
    adj.values.update(_values(adj.R, adj.C, adj.X, alive))
    return out


def _free_keys(adj):
    """Every pose's and alive point's key, and the keys of the datum's points."""
    return ([pose_key(i) for i in range(len(adj.prob.photo_ids))],
            [point_key(j) for j in np.flatnonzero(adj.alive)],
            [point_key(j) for j in np.flatnonzero(adj.datum_points)])


def _free_point_sigmas(adj, cov_idx, cov, datum: str) -> np.ndarray:
    """Point sigmas (k, 3) of the free network's minimum-trace datum."""
    poses, points, datum_points = _free_keys(adj)
    pts, _ = free_covariances(
        adj.graph, adj.values, poses, points, [point_key(j) for j in cov_idx], cov,
        over="points" if datum == "free" else "centres", datum_point_keys=datum_points)
    return np.sqrt(np.clip(np.diagonal(pts, axis1=1, axis2=2), 0.0, None))


def _free_pose_covariances(adj, datum: str):
    """Pose covariances (n, 6, 6, gtsam tangent space) of the minimum-trace datum."""
    import gtsam

    keys, points, datum_points = _free_keys(adj)
    try:
        marg = gtsam.Marginals(adj.graph, adj.values)
        cov = np.array([marg.marginalCovariance(k) for k in keys])
    except RuntimeError:
        return None
    _, poses = free_covariances(
        adj.graph, adj.values, keys, points, [], np.zeros((0, 3, 3)), pose_blocks=cov,
        over="points" if datum == "free" else "centres", datum_point_keys=datum_points)
    return poses


def _problem_class(engine: str, gnss, cal, warnings, free=None):
    """The problem class of ``engine`` (:data:`aerotri.adjust.options.ENGINES`): the Schur
    engine's unless it cannot model the problem (GNSS/IMU, self-calibration, a free
    network's working datum: gtsam adjusts, with a note when the Schur engine was asked for
    by name)."""
    if engine == "gtsam":
        return _BundleProblem
    from aerotri.adjust.engine import engine_refusal
    from aerotri.adjust.schur_problem import SchurBundleProblem

    why = engine_refusal(gnss, cal, free)
    if why is None:
        return SchurBundleProblem
    if engine == "schur":
        warnings.append(note("adjust.engine_fallback", f"the Schur engine does not model "
                             f"{why}: gtsam adjusts this block"))
    return _BundleProblem


def _control_tests(adj, loop, threshold) -> tuple[ControlTest, ...]:
    """A :class:`ControlTest` for every control point given
    (:func:`aerotri.adjust.control.control_tests`)."""
    return control_tests(adj.prob.point_ids, adj.control0, adj.X, adj.rejected_axes,
                         adj.alive, loop, threshold)


def _sigma_warnings(prob: _Problem, loop, active) -> list[Diagnostic]:
    """Name the cameras (and the rays of control points) whose a-priori sigma the
    residuals show to be optimistic."""
    out, cams = [], []
    cam = np.array(prob.photo_cam)[prob.obs_photo]
    for cid in dict.fromkeys(prob.photo_cam):
        rows = np.flatnonzero(active & (cam == cid))
        if rows.size < 10 or not loop.sigma0_test > OPTIMISTIC_SIGMA0:
            continue
        s_mm = float(prob.photo_sigma[prob.obs_photo[rows[0]]])
        vw = loop.residuals.whitened[rows]
        s0 = robust_sigma0(vw, loop.redundancy[rows])
        if np.isfinite(s0) and s0 > OPTIMISTIC_SIGMA0:
            cams.append((cid, s_mm, s0))
    if len(cams) > MANY_CAMERAS:
        # one record for many cameras (a BAL import has one per photo)
        s_um = np.array([1000 * c[1] for c in cams])
        s0s = np.array([c[2] for c in cams])
        named = listed(c[0] for c in cams)
        out.append(warning(
            "adjust.camera_sigma_optimistic", f"{len(cams)} cameras ({named}): block.toml "
            f"sigma {np.min(s_um):.1f}-{np.max(s_um):.1f} um; the adjustment shows "
            f"{np.min(s_um * s0s):.1f}-{np.max(s_um * s0s):.1f} um (robust sigma0 "
            f"{np.min(s0s):.2f}-{np.max(s0s):.2f}): the tests use each camera's estimate",
            figures={"n_cameras": len(cams), "shown_um_min": float(np.min(s_um * s0s)),
                     "shown_um_max": float(np.max(s_um * s0s)),
                     "sigma0_min": float(np.min(s0s)), "sigma0_max": float(np.max(s0s))}))
    else:
        out += [warning(
            "adjust.camera_sigma_optimistic", f"camera {cid}: block.toml sigma "
            f"{1000 * s_mm:.1f} um; the adjustment shows {1000 * s_mm * s0:.1f} um "
            f"(robust sigma0 {s0:.2f}): the tests use the estimate",
            figures={"sigma_um": 1000 * s_mm, "shown_um": 1000 * s_mm * s0, "sigma0": s0})
            for cid, s_mm, s0 in cams]
    group = loop.residuals.group
    rows = np.flatnonzero(active & (group == 1)) if group is not None else []
    if len(rows) >= 10:
        s0 = robust_sigma0(loop.residuals.whitened[rows], loop.redundancy[rows])
        s_mm = float(np.median(prob.photo_sigma[prob.obs_photo[rows]]))
        if np.isfinite(s0) and s0 > OPTIMISTIC_SIGMA0 * max(1.0, loop.sigma0_test):
            out.append(warning(
                "adjust.control_ray_sigma_optimistic", "rays of control points: block.toml "
                f"sigma {1000 * s_mm:.1f} um; they show {1000 * s_mm * s0:.1f} um (robust "
                f"sigma0 {s0:.2f}, tie points {loop.sigma0_test:.2f}): they are tested "
                "against their own variance component, not the tie points'",
                figures={"sigma_um": 1000 * s_mm, "shown_um": 1000 * s_mm * s0, "sigma0": s0,
                         "sigma0_ties": loop.sigma0_test}))
    out += control_sigma_warnings(loop)
    return out


class _BundleProblem:
    """The bundle as an :class:`aerotri.adjust.loop.Problem`: the values of one round
    start the next one (less the points that left)."""

    def __init__(self, prob: _Problem, cpriors, centre_sigma_m, max_iter: int, warnings,
                 robust_rounds: str = "all", gnss=None, cal=None, gauge=()):
        self.prob, self.cpriors, self.centre_sigma_m = prob, cpriors, centre_sigma_m
        self.gnss, self.cal = gnss, cal
        self.gauge = tuple(gauge)       # a free network's working-datum priors
        # variables besides photos and points (GNSS corrections, boresight, additional
        # parameters): eliminated last with the photos, left out when unpacking
        self.extra_keys = ((gnss.extra_keys if gnss is not None else [])
                           + (list(cal.key.values()) if cal else []))
        # _ordering's extra argument, only when there are extra keys
        self.ordering_extra = (self.extra_keys,) if self.extra_keys else ()
        self.gnss_factors = []
        self.robust_rounds = robust_rounds
        self.max_iter, self.warnings = max_iter, warnings
        n_pt = len(prob.point_ids)
        self.n_unknowns = n_pt
        self.obs_unknown, self.obs_group = prob.obs_point, prob.obs_photo
        self.active = np.ones(len(prob.rows), bool)
        self.alive = np.ones(n_pt, bool)
        self.has_prior = np.zeros(n_pt, bool)
        self.has_prior[[c[0] for c in prob.control]] = True
        self.R, self.C, self.X = prob.R0, prob.C0, prob.X0
        self.values = self._start_values()
        if cal:
            cal.bind(prob.photo_ids, prob.photo_cam, prob.obs_photo, prob.obs_point,
                     prob.xy_mm, n_pt)
        self.graph = None
        self._graph_key = None
        self._ordering, self._ordering_alive = None, -1
        self.graph_rows = np.zeros(0, int)
        self._hat = None
        self.v = np.zeros((len(prob.rows), 2))
        self.control0 = list(prob.control)         # as given (prob.control loses rejections)
        self._jacobians = None          # point_jacobians of the current solution
        self._prior_info = None         # (control list, its prior_information)
        self.rejected_axes: dict[int, tuple[int, ...]] = {}

    def _start_values(self):
        """The gtsam Values of the start (photos, points, GNSS and calibration unknowns)."""
        values = _values(self.R, self.C, self.X, self.alive)
        if self.gnss is not None:
            gnss_obs.insert_initial(values, self.gnss)
        if self.cal:
            self.cal.insert_values(values)
        return values

    def _round_max_iter(self, kernel: str, max_iter: int | None) -> int:
        """Most iterations of a round: an exploratory round under a robust kernel
        (``robust_rounds="first"``) stops early."""
        max_iter = self.max_iter if max_iter is None else min(self.max_iter, max_iter)
        if kernel != "none" and self.robust_rounds == "first":
            # an exploratory round (least squares follows): LM under a kernel creeps to
            # its minimum (50 iterations at 1,000 photos); a few expose the blunders
            max_iter = min(max_iter, ROBUST_ROUND_MAX_ITER)
        return max_iter

    def factors_fast(self) -> bool:
        """gtsam's problem takes any block (the Schur problem's answer differs)."""
        return True

    def point_sigmas(self, idx):
        """Predicted sigmas (k, 3) and covariances (k, 3, 3) of points ``idx``: the check
        points' joint marginal, eliminating the rest points first (Schur complement)."""
        return marginal_sigmas(self.graph, self.values, [point_key(j) for j in idx],
                               ordering=self.ordering() if len(idx) else None)

    def photo_sigmas(self) -> np.ndarray:
        """Sigmas of every photo's exterior orientation (n, 6): X, Y, Z (m), omega, phi,
        kappa (rad)."""
        return photo_sigmas(self.graph, self.values,
                            [pose_key(i) for i in range(len(self.prob.photo_ids))],
                            frames.cam_to_photo_rotation)

    def optimise(self, kernel: str, max_iter: int | None = None) -> Solve:
        # the graph and its ordering are rebuilt only when the observations, the control
        # or the points in the adjustment changed (the loop's last round continues a
        # one-iteration step on the same graph)
        key = (kernel, int(self.active.sum()), tuple(c[1] for c in self.prob.control))
        if self.graph is None or key != self._graph_key:
            args = (self.prob, self.active, kernel, self.cpriors, self.centre_sigma_m)
            # the hooks only when asked (the plain call stays as it was)
            extra = {"cal": self.cal} if self.cal else {}
            if self.gauge:
                extra["gauge"] = self.gauge
            if self.gnss is None:
                self.graph = _build_graph(*args, **extra)
            else:
                self.graph, self.gnss_factors = _build_graph(*args, gnss=self.gnss, **extra)
            self.graph_rows = _graph_rows(self.prob, self.active)
            self._graph_key = key
        n_ph = len(self.prob.photo_ids)
        self._hat = None
        max_iter = self._round_max_iter(kernel, max_iter)
        self._jacobians = None
        # Python callbacks in the graph: LM driven from Python (no Values copy per call)
        custom = bool(self.cal) or (self.gnss is not None and self.gnss.has_custom_factors)
        # BAL's camera is Ceres' problem: Ceres' damping schedule (aerotri.adjust.lm)
        damping = "marquardt" if self.cal and self.cal.at_projection else "gtsam"
        self.values, iters, e0, e1 = _optimise(self.graph, self.values, n_ph, self.alive,
                                               max_iter, self.ordering(), python_lm=custom,
                                               damping=damping)
        self.R, self.C, self.X = _unpack(self.values, n_ph, self.alive, self.X,
                                         self.extra_keys)
        if self.cal:
            self.cal.update(self.values)
        return Solve(iters, e0, e1)

    def step(self) -> Solve:
        """One least-squares iteration from the current solution (see
        :func:`aerotri.adjust.loop.adjust_test_reject`)."""
        return self.optimise("none", max_iter=1)

    def ordering(self):
        """The points-first elimination ordering of the current graph."""
        if self._ordering is None or self._ordering_alive != int(self.alive.sum()):
            self._ordering = _ordering(self.graph, len(self.prob.photo_ids),
                                       *self.ordering_extra)
            self._ordering_alive = int(self.alive.sum())
        return self._ordering

    def residuals(self) -> Residuals:
        prob, op, oq = self.prob, self.prob.obs_photo, self.prob.obs_point
        self.v = prob.xy_mm - project_mm(self.R[op], self.C[op], self.X[oq], prob.photo_f[op])
        if self.cal:
            self.v = self.cal.image_residuals(self.v, prob.xy_mm, self.R[op], self.C[op],
                                              self.X[oq])
        vw = self.v / prob.photo_sigma[op][:, None]
        n_prior = noise.n_prior_components(prob.control) + 3 * len(self.cpriors)
        if self.gnss is not None:
            n_prior += self.gnss.redundancy_delta
        # a free network: the 7 gauge parameters are not determined by the observations
        redundancy = int(2 * self.active.sum() + n_prior - 6 * len(prob.photo_ids)
                         - 3 * self.alive.sum() + (GAUGE_ROWS if self.gauge else 0))
        # the rays of control points (measured by hand) have a variance component of
        # their own; the last ray of a control point is never rejected (its control
        # would no longer act on the block)
        ctrl = np.zeros(self.n_unknowns, bool)
        ctrl[[j for j, *_ in self.control0]] = True
        rays = np.bincount(oq[self.active], minlength=self.n_unknowns)
        last = self.active & ctrl[oq] & (rays[oq] == 1)
        return Residuals(vw, float(np.sum(vw[self.active] ** 2)), redundancy,
                         untestable=last, group=ctrl[oq].astype(int))

    def point_jacobians(self) -> np.ndarray:
        # one computation per solution: the redundancy numbers and the control tests of
        # a round both ask (the values change only in optimise)
        if self._jacobians is None:
            prob, op, oq = self.prob, self.prob.obs_photo, self.prob.obs_point
            self._jacobians = jacobian_point(
                self.R[op], self.C[op], self.X[oq], prob.photo_f[op]) \
                / prob.photo_sigma[op][:, None, None]
        return self._jacobians

    def prior_information(self) -> np.ndarray:
        # the control list is replaced (not changed) when a control point is rejected
        if self._prior_info is None or self._prior_info[0] is not self.prob.control:
            self._prior_info = (self.prob.control,
                                noise.prior_information(self.prob.control, self.n_unknowns))
        return self._prior_info[1]

    def _exact(self):
        """Exact redundancy numbers of the active rows and of the control priors from the
        dense linearised graph (None above :data:`EXACT_MAX_UNKNOWNS`); cached per
        adjustment."""
        if self._hat is not None:
            return self._hat if self._hat != () else None
        n_par = 6 * len(self.prob.photo_ids) + 3 * int(self.alive.sum())
        self._hat = ()
        if n_par > EXACT_MAX_UNKNOWNS:
            return None
        out = redundancy_numbers_dense(self.graph, self.values)
        n_act = len(self.graph_rows)
        n_ctrl = len(self.prob.control)
        n_extra = (self.gnss.n_rows if self.gnss is not None else 0) \
            + (self.cal.n_prior_rows if self.cal else 0) + (GAUGE_ROWS if self.gauge else 0)
        if out is None or len(out) != 2 * n_act + 3 * n_ctrl + 3 * len(self.cpriors) + n_extra:
            return None
        r_obs = np.full((len(self.prob.rows), 2), np.nan)
        r_obs[self.graph_rows] = out[:2 * n_act].reshape(-1, 2)
        r_pri = np.full((self.n_unknowns, 3), np.nan)
        blk = out[2 * n_act:2 * n_act + 3 * n_ctrl].reshape(-1, 3)
        for (j, role, _, _), r in zip(self.prob.control, blk):
            ax = list(noise.AXES_OF_ROLE[role])
            r_pri[j, ax] = r[ax]
        self._hat = (r_obs, r_pri)
        return self._hat

    def exact_redundancy(self):
        e = self._exact()
        return None if e is None else e[0]

    def exact_prior_redundancy(self):
        """Redundancy numbers of the control coordinates, exact: ``1 - Sigma_aa /
        sigma_a^2`` with ``Sigma`` the point's marginal covariance in the whole adjustment
        (a prior's design row is a unit row over its sigma).  The photos float with the
        control, so the local numbers (photos fixed) overstate them badly: a 2 m control
        blunder bends the block until its residual is a few decimetres."""
        e = self._exact()
        if e is not None:
            return e[1]
        ctrl = self.prob.control
        return prior_redundancy(self.graph, self.values, ctrl,
                                [point_key(j) for j, *_ in ctrl], self.n_unknowns,
                                self.ordering())

    def prior_whitened(self) -> np.ndarray:
        out = np.full((self.n_unknowns, 3), np.nan)
        for j, role, known, sigma in self.prob.control:
            ax = list(noise.AXES_OF_ROLE[role])
            out[j, ax] = (self.X[j, ax] - known[ax]) / sigma[ax]
        return out

    def reject_prior(self, j: int, axes) -> bool:
        rest, new_role = without_axes(self.prob.control, j, axes)
        gnss_datum = self.gnss is not None and self.gnss.mode == "none"
        if not fixes_datum(rest) and len(self.cpriors) < 3 and not gnss_datum:
            name = self.prob.point_ids[j]
            kept = control_kept_warning(name)
            if kept not in self.warnings:
                self.warnings.append(kept)
            return False
        self.prob.control = rest
        self.rejected_axes[j] = tuple(sorted(set(self.rejected_axes.get(j, ())) | set(axes)))
        self.has_prior[j] = new_role is not None
        if not self.has_prior[j]:
            self._drop_undetermined()
        return True

    def _drop_undetermined(self) -> np.ndarray:
        """Deactivate the rays of tie points left on one ray, erase points left with no
        observation or prior; returns the rows deactivated."""
        active, oq, n_pt = self.active, self.prob.obs_point, self.n_unknowns
        rays = np.bincount(oq[active], minlength=n_pt)
        lone = (rays == 1) & ~self.has_prior
        extra = np.flatnonzero(active & lone[oq])
        active[extra] = False
        still = (np.bincount(oq[active], minlength=n_pt) > 0) | self.has_prior
        for j in np.flatnonzero(self.alive & ~still) if self.values is not None else ():
            self.values.erase(point_key(j))
        self.alive = still
        return extra

    def restore(self, rows) -> None:
        """Put rejected observations ``rows`` back (their points are still adjusted:
        :func:`aerotri.adjust.loop.restorable`)."""
        self.active[rows] = True
        self.graph = None
        prob = self.prob
        said = [f"{prob.point_ids[prob.obs_point[r]]} on {prob.photo_ids[prob.obs_photo[r]]}"
                for r in rows]
        # one record for every pass's
        for i in [i for i, d in enumerate(self.warnings)
                  if d.code == "adjust.observations_restored"][::-1]:
            said = self.warnings.pop(i).message.split("put back: ", 1)[1].split(", ") + said
        self.warnings.append(note(
            "adjust.observations_restored", f"{len(said)} rejected observation(s) fit the "
            "final solution (predicted w under the threshold) and were put back: "
            + ", ".join(said), points=sorted({s.split(" on ")[0] for s in said})))

    def _pop_points(self, code: str) -> set:
        """The points of the records of ``code`` so far, the records taken out (one record
        for all rounds)."""
        out: set = set()
        for i in [i for i, d in enumerate(self.warnings) if d.code == code][::-1]:
            out |= set(self.warnings.pop(i).points)
        return out

    def reject(self, rows, w, round_: int) -> list[Rejection]:
        prob, active, oq = self.prob, self.active, self.prob.obs_point
        n_pt = self.n_unknowns
        active[rows] = False
        # a tie point left with one ray is undetermined: its blunder cannot be assigned to
        # a photo (two rays have a single redundancy), so the whole point goes
        rays = np.bincount(oq[active], minlength=n_pt)
        blind = [prob.point_ids[j] for j, *_ in self.control0 if rays[j] == 0
                 and np.any(oq[rows] == j)]
        if blind:
            self.warnings.append(warning(
                "adjust.control_without_rays", "control point(s) left without any ray by the "
                "rejection (their control no longer acts on the block): " + ", ".join(blind),
                points=blind))
        # several rays of one point at once: its failing ray could not be told from the
        # others (loop: robust.unlocalisable), the point goes whole
        gone = np.bincount(oq[rows], minlength=n_pt)
        tied = {prob.point_ids[j] for j in np.flatnonzero((gone >= 2) & (rays == 0))}
        if tied:
            tied = sorted(tied | self._pop_points("adjust.blunder_not_localised"))
            self.warnings.append(warning(
                "adjust.blunder_not_localised", "points removed whole (a blunder on one of "
                "their three rays that could not be told from the others: their normalised "
                "residuals were within 5 %): " + ", ".join(tied), points=tied))
        extra = self._drop_undetermined()
        if extra.size:
            whole = {prob.point_ids[oq[r]] for r in extra}
            # one record for every round's (it was repeated once per round)
            for i in [i for i, d in enumerate(self.warnings)
                      if d.code == "adjust.points_removed_whole"][::-1]:
                whole |= set(self.warnings.pop(i).points)
            whole = sorted(whole)
            self.warnings.append(warning(
                "adjust.points_removed_whole", "points removed whole (a blunder on a point "
                "with two rays cannot be assigned to one photo): " + ", ".join(whole),
                points=whole))
        return [Rejection(prob.photo_ids[prob.obs_photo[r]], prob.point_ids[oq[r]],
                          float(w[r]), round_)
                for r in np.sort(np.concatenate([rows, extra]))]


def strip_bundle(block, strip_id: str, initial: Network, options: AdjustOptions | None = None,
                 **changes) -> AdjustmentResult:
    """Bundle adjustment of one strip alone, to the control measured in it.

    Parameters
    ----------
    block : Block
    strip_id : str
    initial : Network
        Initial values of (at least) the strip's photos and points in the ground frame.
    options, **changes
        As :func:`adjust_bundle`.

    Raises
    ------
    DegenerateGeometryError
        When the strip has no control, or not enough to fix its datum (message names it).
    """
    strip = block.strip(strip_id)
    rows = np.concatenate([block.image.rows_of_photo(p) for p in strip.photos])
    pts = sorted({block.image.point_ids[q] for q in block.image.point_idx[rows]})
    if not noise.control_rows(block.ground, pts):
        raise DegenerateGeometryError(
            f"strip {strip_id} has no control point; a single strip needs its own control "
            "(at least 2 points in plan and 3 in height)", code="strip.no_control",
            strips=[strip_id])
    res = adjust_bundle(block, initial, options, photos=strip.photos, **changes)
    if res.rejected:
        said = note("strip.bundle_rejections", "rejected in the bundle: " + ", ".join(
            f"{r.point} on {r.photo} (w {r.w:.1f})" for r in res.rejected),
            points=dict.fromkeys(r.point for r in res.rejected),
            photos=dict.fromkeys(r.photo for r in res.rejected))
        res = replace(res, warnings=res.warnings + (said,))
    return res
