"""Independent-model block adjustment with gtsam.

Each stereo model (relative orientation + space intersection, :mod:`aerotri.model`) is a
rigid set of model coordinates in its own frame and scale.  The block adjustment finds a
seven-parameter similarity per model and ground coordinates of every point:

* variables: a ``Similarity3`` per model (key ``s<m>``), mapping ground to model
  coordinates, ``m = s (R X + t)`` (gtsam's ``transformFrom``); a ``Point3`` per point
  (key ``l<j>``) and per projection centre (key ``c<i>``), ground metres;
* one custom factor per model point and per projection centre of the model ("the
  similarity maps the ground point to the model point"), error
  ``e = S.transformFrom(X) - m`` in model units, with the point's model covariance from
  space intersection (:func:`aerotri.model.intersection_covariance`) -- projection centres are tie
  points between successive models of a strip;
* control priors by role (:mod:`aerotri.adjust.noise`), which fix the datum.

The factor's analytic Jacobians (:func:`similarity_point_error`) are those of gtsam's
right-multiplicative retraction of ``Similarity3`` (tangent (omega, u, lambda)):
``S (+) xi = S Exp(xi)`` gives ``de/dxi = s R [-[X]x, I, X]`` and ``de/dX = s R``.

Speed: the point factors share one numpy batch per linearisation (:class:`_PointRows`, an
:class:`aerotri.adjust.apfactor.RowCache`), and the adjustment runs gtsam's
Levenberg-Marquardt iteration from Python (:mod:`aerotri.adjust.lm`: inside gtsam's
optimiser every callback would receive a copy of the whole Values).  The control
coordinates are tested and rejected as observations, as in the bundle
(:mod:`aerotri.adjust.control`).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, replace

import numpy as np

from aerotri.adjust import noise
from aerotri.adjust.apfactor import RowCache
from aerotri.adjust.control import (
    control_kept_warning,
    control_sigma_warnings,
    control_tests,
    control_warnings,
    fixes_datum,
    iteration_limit_warning,
    prior_redundancy,
    without_axes,
)
from aerotri.adjust.covariance import marginal_sigmas, points_for_covariance
from aerotri.adjust.datum import check_control_geometry
from aerotri.adjust.lm import levenberg_marquardt
from aerotri.adjust.loop import OPTIMISTIC_SIGMA0, Residuals, Solve, adjust_test_reject
from aerotri.adjust.options import AdjustOptions
from aerotri.adjust.result import AdjustmentResult, Rejection, check_datum
from aerotri.adjust.robust import robustify
from aerotri.diagnostics import Diagnostic, listed, warning
from aerotri.errors import DegenerateGeometryError
from aerotri.geometry.robust import sigma0 as sigma0_of
from aerotri.geometry.rotations import skew
from aerotri.geometry.similarity import umeyama
from aerotri.network import Network

_S = ord("s") << 56
_L = ord("l") << 56
_C = ord("c") << 56


def similarity_point_error(R, t, s, X, m):
    """Error and analytic Jacobians of the "similarity maps ground point to model point"
    factor (batched: any leading shape ``...``; one point is a batch without one).

    Parameters
    ----------
    R : ndarray, shape (..., 3, 3); t : ndarray, shape (..., 3); s : float or (...)
        The similarity ``X -> s (R X + t)`` (gtsam ``Similarity3(R, t, s)``).
    X : ndarray, shape (..., 3)
        Ground point.
    m : ndarray, shape (..., 3)
        Measured model point.

    Returns
    -------
    e : ndarray, shape (..., 3)
        ``s (R X + t) - m``.
    J_S : ndarray, shape (..., 3, 7)
        Derivative with respect to the tangent (omega, u, lambda) of gtsam's retraction
        ``S Exp(xi)``: ``s R [-[X]x, I, X]`` (first-order ``Exp(xi) X = X + omega x X + u
        + lambda X``).
    J_X : ndarray, shape (..., 3, 3)
        ``s R``.
    """
    R, t, X = (np.asarray(a, float) for a in (R, t, X))
    s = np.asarray(s, float)
    sR = s[..., None, None] * R
    sRX = np.einsum("...ij,...j->...i", sR, X)
    e = sRX + s[..., None] * t - m
    J_S = np.concatenate([-sR @ skew(X), sR, sRX[..., None]],
                         axis=-1)
    return e, J_S, sR


class _PointRows(RowCache):
    """The point factors of an independent-model adjustment, evaluated for every model
    point at once (:class:`aerotri.adjust.apfactor.RowCache`).

    Row ``k`` (the k-th active observation): similarity ``sim_keys[model[k]]`` maps point
    ``point_keys[k]`` to the model point ``m[k]`` (k, 3), model units.  The values hold
    the similarities and Point3s only.
    """

    def __init__(self, sim_keys, model, point_keys, m):
        self.sim_keys = [int(k) for k in sim_keys]
        self.model = np.asarray(model, int)
        self.point_keys = np.asarray(point_keys, np.uint64)
        self.m = np.asarray(m, float).reshape(-1, 3)
        self.snap_S = None

    def evaluate(self, values) -> None:
        import gtsam

        S = [values.atSimilarity3(k) for k in self.sim_keys]
        R = np.array([x.rotation().matrix() for x in S]).reshape(-1, 3, 3)
        t = np.array([x.translation() for x in S], float).reshape(-1, 3)
        s = np.array([x.scale() for x in S], float)
        # every Point3 of the values (all but the similarities), in key order: gtsam's
        # Values are sorted by key
        keys = np.array(list(values.keys()), np.uint64)
        P = gtsam.utilities.extractPoint3(values).reshape(-1, 3)
        pkeys = np.sort(keys[~np.isin(keys, np.array(self.sim_keys, np.uint64))])
        X = P[np.searchsorted(pkeys, self.point_keys)] if len(P) == len(pkeys) else \
            np.array([values.atPoint3(int(k)) for k in self.point_keys]).reshape(-1, 3)
        k = self.model
        self.e, self.J_S, self.J_X = similarity_point_error(R[k], t[k], s[k], X, self.m)
        # what the factors compare their variables with (the bytes gtsam hands them)
        self.snap_S = [x.matrix().tobytes() for x in S]
        self.snap_X = [np.ascontiguousarray(x).tobytes() for x in X]

    def fresh(self, k: int, values, keys) -> bool:
        if self.snap_S is None:
            return False
        return (self.snap_X[k] == values.atPoint3(keys[1]).tobytes()
                and self.snap_S[self.model[k]] == values.atSimilarity3(keys[0]).matrix()
                .tobytes())

    def row(self, k: int):
        return self.e[k], (self.J_S[k], self.J_X[k])


def _factor_error(m, this, values, jacobians):
    k = this.keys()
    S = values.atSimilarity3(k[0])
    X = np.asarray(values.atPoint3(k[1]), float)
    e, JS, JX = similarity_point_error(S.rotation().matrix(), np.asarray(S.translation()),
                                       S.scale(), X, m)
    if jacobians is not None:
        jacobians[0] = JS
        jacobians[1] = JX
    return e


def similarity_factor(sim_key: int, point_key: int, m, noise_model):
    """gtsam ``CustomFactor``: the similarity ``sim_key`` maps ground point ``point_key``
    to the model point ``m`` (3,)."""
    import gtsam

    return gtsam.CustomFactor(noise_model, [sim_key, point_key],
                              functools.partial(_factor_error, np.asarray(m, float).copy()))


def _model_error(m_stack, this, values, jacobians):
    k = this.keys()
    S = values.atSimilarity3(k[0])
    R, t, s = S.rotation().matrix(), np.asarray(S.translation(), float), S.scale()
    X = np.array([values.atPoint3(key) for key in k[1:]], float).reshape(-1, 3)
    sR = s * R
    sRX = X @ sR.T
    e = sRX + s * t - m_stack
    if jacobians is not None:
        n = len(X)
        JS = np.zeros((n, 3, 7))
        # d(sRX)/d(omega) = -sR [X]x = [sRX]x sR... written per point as -sR skew(X)
        JS[:, :, :3] = -np.einsum("ij,njk->nik", sR, skew(X))
        JS[:, :, 3:6] = sR
        JS[:, :, 6] = sRX
        jacobians[0] = JS.reshape(3 * n, 7)
        for i in range(n):
            Ji = np.zeros((3 * n, 3))
            Ji[3 * i:3 * i + 3] = sR
            jacobians[i + 1] = Ji
    return e.ravel()


def model_factor(sim_key: int, point_keys, m_stack, cov):
    """gtsam ``CustomFactor`` of a whole model: the similarity maps every ground point to
    its model point (the per-point error of :func:`similarity_point_error`, stacked), with
    the model's joint covariance ``cov`` (3 n, 3 n)."""
    import gtsam

    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(cov),
                              [sim_key] + list(point_keys),
                              functools.partial(_model_error,
                                                np.asarray(m_stack, float).reshape(-1, 3).copy()))


JOINT_CENTRE_EPS = 1e-2
"""Variance added to the joint model covariance, relative to its mean point variance.
The projection centres are exact in their model (they define its datum: zero variance);
the regulariser keeps the information finite and the normal equations solvable.  Smaller
values make the system too stiff for gtsam (1e-4 already stalls Levenberg-Marquardt and
makes the marginals indeterminate on the sample blocks); 1e-2 gives a centre sigma of
about 10 % of a mean point sigma.  An approximation, stated in docs/adjustment.md."""


def _joint_cov(full, slots):
    idx = (3 * np.asarray(slots, int)[:, None] + np.arange(3)).ravel()
    C = np.array(full[np.ix_(idx, idx)], float)
    d = np.diag(full)
    scale = float(np.mean(d[d > 0])) if np.any(d > 0) else 1.0
    return C + np.eye(len(idx)) * JOINT_CENTRE_EPS * scale


def _joint_statistics(models, obs_model, obs_slot, active, v, sR):
    """chi2, per-point conditional standardised residuals and whitened Jacobians of the
    joint-covariance models.

    For point i of a model with information W = cov^-1 and residual e, the statistic is
    ``t_i = L_i^-1 (W e)_i`` with ``W_ii = L_i L_i^T`` (the residual of the point given
    the others, as in the w-test of correlated observations), and its whitened Jacobian
    ``L_i^T sR`` carries the information ``(sR)^T W_ii sR`` the model gives the point.
    """
    t = np.zeros_like(v)
    A = np.zeros_like(sR)
    chi2 = 0.0
    for k, mc in enumerate(models):
        rows = np.flatnonzero(active & (obs_model == k))
        if rows.size == 0:
            continue
        W = np.linalg.inv(_joint_cov(mc.full_cov, obs_slot[rows]))
        e = v[rows].ravel()
        g = (W @ e).reshape(-1, 3)
        chi2 += float(e @ W @ e)
        for q, r in enumerate(rows):
            Wii = W[3 * q:3 * q + 3, 3 * q:3 * q + 3]
            L = np.linalg.cholesky(Wii)
            t[r] = np.linalg.solve(L, g[q])
            A[r] = L.T @ sR[r]
    return chi2, t, A


def _chol_whiten(cov, r):
    L = np.linalg.cholesky(cov)
    return np.linalg.solve(L, r[..., None])[..., 0]


def adjust_independent_models(block, models, initial: Network,
                              options: AdjustOptions | None = None,
                              **changes) -> AdjustmentResult:
    """Independent-model adjustment of a block to its ground control.

    Parameters
    ----------
    block : Block
        For the ground control, strip names and covariance selection.
    models : sequence of StereoModel
        From :func:`aerotri.model.form_models` with ``covariance="intersection"`` (or
        ``"propagated"``): every model needs ``cov``.
    initial : Network
        Initial ground coordinates of the points (and projection centres) from chaining;
        each model's initial similarity is fitted to them.
    options : AdjustOptions, optional
        Robust kernel, rejection threshold, covariance, centre priors (acting on the centre
        points ``c<i>``), iteration limits; default ``AdjustOptions()`` with ``changes``
        (:meth:`AdjustOptions.of`).  The method is independent models whatever
        ``options.method`` says (so the robust kernel defaults to none).

    Returns
    -------
    AdjustmentResult
        ``residuals`` are model residuals ``S(X) - m`` (model units), shape (n, 3), rows
        of model points then projection centres, ``residual_photo`` the model names.
    """
    t0 = time.perf_counter()
    o = replace(AdjustOptions.of(options, **changes), method="independent-models")
    robust, reject_threshold, covariance = o.robust_kernel, o.reject_threshold, o.covariance
    centre_sigma_m, max_iter = o.centre_sigma_m, o.max_iter
    max_reject_rounds = o.max_reject_rounds
    warnings: list[Diagnostic] = []
    models = list(models)
    if not models:
        raise DegenerateGeometryError("no model to adjust", code="adjust.no_model")
    obs = _Observations.of(block, models, initial, warnings)
    # joint model covariances (RO propagated) when every model has one; a robust kernel
    # needs one factor per point, so it keeps the per-point covariances
    joint = robust == "none" and all(mc.full_cov is not None for mc in models)
    if not joint and any(mc.full_cov is not None for mc in models):
        warnings.append(warning("adjust.joint_covariance_unused", "joint model covariances "
                                "not used (robust kernel or missing for a model): per-point "
                                "intersection covariances instead"))
    # a local origin: ground coordinates of 1e6 m (UTM) make the rotation of the ground-to-
    # model similarity lever on its translation, and Levenberg-Marquardt crawls
    origin = _origin(initial)
    initial = _shifted(initial, -origin)
    priors = [(j, role, np.asarray(known, float) - origin, sigma)
              for j, role, known, sigma in _priors(block, obs, centre_sigma_m)]
    check_datum([mc.name for mc in models], [mc.strip for mc in models], obs.model,
                obs.unknown, list(obs.point_ids) + [f"centre {p}" for p in obs.photo_ids],
                priors)
    sims, U = _initial_unknowns(models, obs, initial)
    # the geometry of the control, as the bundle checks it: ground control against the
    # extent of the initial points, known projection centres as a height datum of their own
    n_pt = len(obs.point_ids)
    warnings += check_control_geometry(obs.point_ids, [r for r in priors if r[0] < n_pt],
                                       U[:n_pt], [r[2] for r in priors if r[0] >= n_pt])
    adj = _ModelProblem(models, obs, priors, joint, sims, U, max_iter)
    loop = adjust_test_reject(adj, robust, reject_threshold, max_reject_rounds)
    res = loop.residuals
    tests = control_tests(obs.point_ids, adj.control0, adj.U[:n_pt],
                          adj.rejected_axes, np.ones(n_pt, bool), loop, reject_threshold)
    warnings += (adj.warnings + control_warnings(tests) + _model_sigma_warnings(loop, joint)
                 + control_sigma_warnings(loop, "model"))
    chi2 = res.chi2 + float(np.sum(noise.prior_residuals(adj.U, adj.priors) ** 2))
    sigma0 = sigma0_of(chi2, res.redundancy)
    last = loop.last
    converged = last.iterations < max_iter
    if not converged:
        warnings.append(iteration_limit_warning(max_iter))
    cov_idx = points_for_covariance(covariance, obs.point_ids, block)
    sig, _ = marginal_sigmas(adj.graph, adj.values, [_L + j for j in cov_idx])
    net = Network(obs.photo_ids, _photo_rotations(models, adj.Rs, obs),
                  adj.U[n_pt:] + origin, obs.point_ids, adj.U[:n_pt] + origin, frame="ground")
    return AdjustmentResult(
        method="independent-models", network=net, iterations=last.iterations,
        initial_error=last.initial_error, final_error=last.final_error, sigma0=sigma0,
        redundancy=res.redundancy, n_observations=int(adj.active.sum()),
        converged=converged, robust=robust, rejected=loop.rejected,
        predicted_ids=tuple(obs.point_ids[j] for j in cov_idx), predicted_sigma_m=sig,
        residuals=np.where(adj.active[:, None], adj.v, np.nan),
        residual_photo=tuple(models[k].name for k in obs.model),
        residual_point=tuple(obs.unknown_name(u) for u in obs.unknown),
        redundancy_numbers=np.sum(loop.redundancy, axis=1), w=loop.w,
        control_tests=tests, sigma0_test=loop.sigma0_test,
        iterations_total=loop.iterations_total, warnings=tuple(warnings),
        elapsed_s=time.perf_counter() - t0)


def _model_sigma_warnings(loop, joint: bool) -> list[Diagnostic]:
    """The model coordinates' residuals against the sigmas propagated to them from the
    image sigma (the independent-model analogue of the bundle's camera warning).  With
    per-point intersection covariances (``joint`` False) the likeliest cause is named
    first: they leave out the errors of each model's relative orientation."""
    s0 = loop.sigma0_test
    if not (np.isfinite(s0) and s0 > OPTIMISTIC_SIGMA0):
        return []
    why = ("the per-point intersection covariances, which leave out the errors of each "
           "model's relative orientation (--model-covariance propagated carries them), "
           "systematic errors of the models (film deformation, lens distortion) or an "
           "optimistic image sigma" if not joint else
           "systematic errors of the models (film deformation, lens distortion: the "
           "bundle's --calibrate models some) or an optimistic image sigma")
    return [warning("adjust.model_sigma_optimistic", f"model coordinates: their residuals are "
                    f"{s0:.2f}x the sigmas propagated from the image sigma of block.toml "
                    f"(robust sigma0): {why}; the tests use the estimate",
                    figures={"sigma0": s0, "joint_covariance": joint})]


def _origin(net: Network) -> np.ndarray:
    """A round local origin near the network's points, metres (3,)."""
    X = net.XYZ_m[np.all(np.isfinite(net.XYZ_m), axis=1)]
    if not len(X):
        return np.zeros(3)
    return np.round(np.median(X, axis=0), -3)


def _shifted(net: Network, d) -> Network:
    """``net`` with every point and centre moved by ``d`` (3,)."""
    return Network(net.photo_ids, net.R_photo_to_frame, net.C_m + d, net.point_ids,
                   net.XYZ_m + d, frame=net.frame)


@dataclass(frozen=True, eq=False)
class _Observations:
    """The flat observation table of an independent-model adjustment.

    Unknowns are the points (``0 .. n_pt - 1``) then the projection centres; one row per
    model point and per projection centre of a model: model ``model``, unknown
    ``unknown``, model coordinates ``m`` (n, 3) with covariance ``cov`` (n, 3, 3), and the
    ``slot`` of the row in its model's joint covariance (points, C_left, C_right).
    """

    point_ids: tuple[str, ...]
    photo_ids: tuple[str, ...]
    model: np.ndarray
    unknown: np.ndarray
    m: np.ndarray
    cov: np.ndarray
    slot: np.ndarray

    @property
    def is_centre(self) -> np.ndarray:
        return self.unknown >= len(self.point_ids)

    def unknown_name(self, u: int) -> str:
        n_pt = len(self.point_ids)
        return self.point_ids[u] if u < n_pt else f"centre {self.photo_ids[u - n_pt]}"

    @classmethod
    def of(cls, block, models, initial: Network, warnings: list) -> _Observations:
        init_pts = set(initial.point_ids)
        # points: ids seen in a model and present in the initial values
        all_ids = list(dict.fromkeys(p for mc in models for p in mc.point_ids
                                     if p in init_pts))
        pindex = {p: j for j, p in enumerate(all_ids)}
        n_in_models = np.zeros(len(all_ids), int)
        for mc in models:
            for p in mc.point_ids:
                if p in pindex:
                    n_in_models[pindex[p]] += 1
        photo_ids = list(dict.fromkeys(p for mc in models for p in (mc.left, mc.right)))
        ctrl_all = noise.control_rows(block.ground, all_ids)
        has_prior = np.zeros(len(all_ids), bool)
        has_prior[[r[0] for r in ctrl_all]] = True
        # a point in one model only is determined (no redundancy): kept, check points need it
        keep_pt = (n_in_models >= 1) | has_prior
        dropped = [p for p, k in zip(all_ids, keep_pt) if not k]
        if dropped:
            warnings.append(warning(
                "adjust.points_in_no_model", f"{len(dropped)} point(s) in no model left out: "
                + listed(dropped, 10),
                points=dropped))
        point_ids = [p for p, k in zip(all_ids, keep_pt) if k]
        pindex = {p: j for j, p in enumerate(point_ids)}
        cindex = {p: i for i, p in enumerate(photo_ids)}
        n_pt = len(point_ids)
        model, unknown, m, cov, slot = [], [], [], [], []
        for k, mc in enumerate(models):
            for q, (p, xyz, cv) in enumerate(zip(mc.point_ids, mc.XYZ, mc.cov)):
                j = pindex.get(p)
                if j is not None:
                    model.append(k), unknown.append(j), m.append(xyz), cov.append(cv)
                    slot.append(q)
            for q, (ph, Cm) in enumerate(((mc.left, mc.C_left), (mc.right, mc.C_right))):
                model.append(k), unknown.append(n_pt + cindex[ph]), m.append(Cm)
                # projection centre in its model: isotropic, the model's planimetric sigma
                cov.append(np.eye(3) * mc.centre_sigma ** 2)
                slot.append(len(mc.point_ids) + q)
        return cls(tuple(point_ids), tuple(photo_ids), np.array(model, int),
                   np.array(unknown, int), np.array(m, float).reshape(-1, 3),
                   np.array(cov, float).reshape(-1, 3, 3), np.array(slot, int))


def _priors(block, obs: _Observations, centre_sigma_m: float | None) -> list:
    """Priors over all unknown points: control, then known projection centres
    (exterior.csv), as (unknown, role, known, sigma) rows of :func:`noise.control_rows`."""
    priors = list(noise.control_rows(block.ground, obs.point_ids))
    if centre_sigma_m is not None and block.exterior is not None:
        n_pt = len(obs.point_ids)
        for i, ph in enumerate(obs.photo_ids):
            e = block.exterior.get(ph)
            if e is not None:
                priors.append((n_pt + i, "control", np.asarray(block.exterior.XYZ_m[e], float),
                               np.full(3, float(centre_sigma_m))))
    return priors


def _initial_unknowns(models, obs: _Observations, initial: Network):
    """Initial values: ground points and centres from the chaining network; similarities
    fitted to them model by model.  Returns (sims, U): per model (R, t, s), and every
    unknown point (n_pt + n_c, 3)."""
    X = np.array([initial.XYZ_m[initial.point_index(p)] for p in obs.point_ids]).reshape(-1, 3)
    have_c = set(initial.photo_ids)
    Cg = np.array([initial.C_m[initial.photo_index(p)] if p in have_c else np.full(3, np.nan)
                   for p in obs.photo_ids]).reshape(-1, 3)
    U = np.vstack([X, Cg])
    sims = []
    for k, mc in enumerate(models):
        rows = np.flatnonzero(obs.model == k)
        ok = np.all(np.isfinite(U[obs.unknown[rows]]), axis=1)
        if ok.sum() < 3:
            raise DegenerateGeometryError(f"model {mc.name}: fewer than 3 points with initial "
                                          "values; cannot start the adjustment",
                                          code="adjust.model_without_start")
        s, R, t = umeyama(U[obs.unknown[rows[ok]]], obs.m[rows[ok]])
        sims.append((R, t / s, float(s)))
    # centres without initial values: from their first model's similarity
    n_pt = len(obs.point_ids)
    for i in np.flatnonzero(~np.all(np.isfinite(Cg), axis=1)):
        r = np.flatnonzero(obs.unknown == n_pt + i)[0]
        R, t, s = sims[obs.model[r]]
        U[n_pt + i] = R.T @ (obs.m[r] / s - t)
    return sims, U


def _photo_rotations(models, Rs, obs: _Observations) -> np.ndarray:
    """Photo rotations, (n_c, 3, 3): model-to-ground is R_S^T; from the first model holding
    the photo."""
    cindex = {p: i for i, p in enumerate(obs.photo_ids)}
    R_ph = np.empty((len(obs.photo_ids), 3, 3))
    done = np.zeros(len(obs.photo_ids), bool)
    for k, mc in enumerate(models):
        for ph, Rm in ((mc.left, mc.R_left), (mc.right, mc.R_right)):
            i = cindex[ph]
            if not done[i]:
                R_ph[i], done[i] = Rs[k].T @ Rm, True
    return R_ph


class _ModelProblem:
    """The independent-model adjustment as an :class:`aerotri.adjust.loop.Problem`: the
    similarities and unknown points of one round start the next one."""

    def __init__(self, models, obs: _Observations, priors, joint: bool, sims, U,
                 max_iter: int):
        self.models, self.obs, self.priors, self.joint = models, obs, priors, joint
        self.sims, self.U, self.max_iter = sims, U, max_iter
        self.n_unknowns = len(obs.point_ids) + len(obs.photo_ids)
        self.obs_unknown, self.obs_group = obs.unknown, obs.model
        self.active = np.ones(len(obs.m), bool)
        self.graph = self.values = None
        self.Rs = np.zeros((len(models), 3, 3))
        self.v = np.zeros_like(obs.m)
        self._A = None
        n_pt = len(obs.point_ids)
        # the control of points as given (self.priors loses rejected coordinates) and the
        # projection-centre priors (never tested: they are not measured coordinates)
        self.control0 = [p for p in priors if p[0] < n_pt]
        self.centre_priors = [p for p in priors if p[0] >= n_pt]
        self.rejected_axes: dict[int, tuple[int, ...]] = {}
        self.warnings: list[Diagnostic] = []
        self._order = None
        self._r_prior = None

    def _key(self, u: int) -> int:
        n_pt = len(self.obs.point_ids)
        return _L + u if u < n_pt else _C + (u - n_pt)

    def _graph(self, kernel: str):
        import gtsam

        obs, graph = self.obs, gtsam.NonlinearFactorGraph()
        if self.joint:
            for k in range(len(self.models)):
                rows = np.flatnonzero(self.active & (obs.model == k))
                # the whole model at once: its joint covariance (model units squared)
                graph.add(model_factor(_S + k, [self._key(int(u)) for u in obs.unknown[rows]],
                                       obs.m[rows], _joint_cov(self.models[k].full_cov,
                                                               obs.slot[rows])))
        else:
            rows = np.flatnonzero(self.active)
            keys = [self._key(int(u)) for u in obs.unknown[rows]]
            # the errors and Jacobians of all model points in one numpy batch per
            # linearisation; each factor's callback copies its row
            batch = _PointRows([_S + k for k in range(len(self.models))], obs.model[rows],
                               keys, obs.m[rows])
            for q, (r, key) in enumerate(zip(rows, keys)):
                # model point: its intersection covariance (model units squared)
                nm = robustify(gtsam.noiseModel.Gaussian.Covariance(obs.cov[r]), kernel)
                graph.add(batch.custom_factor(q, [_S + int(obs.model[r]), key], nm))
        for j, role, known, sigma in self.priors:
            # control (and centre) priors fix the datum of the block
            graph.add(noise.control_prior(self._key(j), role, known, sigma))
        return graph

    def optimise(self, kernel: str) -> Solve:
        import gtsam

        graph = self._graph(kernel)
        values = gtsam.Values()
        for k, (R, t, s) in enumerate(self.sims):
            values.insert(_S + k, gtsam.Similarity3(gtsam.Rot3(R), t, s))
        for u in range(self.n_unknowns):
            values.insertPoint3(self._key(u), self.U[u])
        o = gtsam.Ordering()
        # points first (each touches only its models), then the similarities
        for u in range(self.n_unknowns):
            o.push_back(self._key(u))
        for k in range(len(self.models)):
            o.push_back(_S + k)
        self._order, self._r_prior = o, None
        if self.joint:
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(int(self.max_iter))
            params.setRelativeErrorTol(1e-10)
            params.setAbsoluteErrorTol(1e-12)
            # the stiff centre directions of joint models need Marquardt's scaled damping
            params.setDiagonalDamping(True)
            # a joint model factor ties all its points: eliminating them first merges the
            # models of a strip into one dense front; COLAMD's ordering halves the time
            # (area1 --model-covariance propagated: 14.8 -> 7.0 s)
            self._order = None
            opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
            e0 = float(graph.error(values))
            values = opt.optimize()
            run = Solve(int(opt.iterations()), e0, float(graph.error(values)))
        else:
            # one factor per model point: gtsam's optimiser would copy the Values into
            # every callback (aerotri.adjust.lm); the same iteration driven from Python
            lm = levenberg_marquardt(graph, values, o, max_iter=int(self.max_iter),
                                     rel_tol=1e-10, abs_tol=1e-12)
            values = lm.values
            run = Solve(lm.iterations, lm.initial_error, lm.final_error)
        self.graph, self.values = graph, values
        self.sims = []
        for k in range(len(self.models)):
            S = values.atSimilarity3(_S + k)
            self.sims.append((S.rotation().matrix(), np.asarray(S.translation(), float),
                              S.scale()))
        self.U = np.array([values.atPoint3(self._key(u)) for u in range(self.n_unknowns)])
        return run

    def residuals(self) -> Residuals:
        obs = self.obs
        self.Rs = np.array([s[0] for s in self.sims])
        ts = np.array([s[1] for s in self.sims])
        ss = np.array([s[2] for s in self.sims])
        self.v = (ss[obs.model, None] * (np.einsum("nij,nj->ni", self.Rs[obs.model],
                                                   self.U[obs.unknown]) + ts[obs.model])
                  - obs.m)
        redundancy = int(3 * self.active.sum() + noise.n_prior_components(self.priors)
                         - 7 * len(self.models) - 3 * self.n_unknowns)
        sR = ss[obs.model, None, None] * self.Rs[obs.model]
        if self.joint:
            chi2, t, self._A = _joint_statistics(self.models, obs.model, obs.slot,
                                                 self.active, self.v, sR)
        else:
            t = _chol_whiten(obs.cov, self.v)
            chi2 = float(np.sum(t[self.active] ** 2))
            self._A = np.linalg.solve(np.linalg.cholesky(obs.cov), sR)
        # the model points of control points (measured by hand, on the rays with the
        # largest parallaxes on real blocks) have a variance component of their own, as
        # the bundle's control rays; the last model point of a control point is never
        # rejected (its control would no longer act on the block), and projection centres
        # are exact in their joint model (its datum)
        ctrl = np.zeros(self.n_unknowns, bool)
        ctrl[[p[0] for p in self.control0]] = True
        oc = ctrl[obs.unknown]
        left = np.bincount(obs.unknown[self.active], minlength=self.n_unknowns)
        untestable = self.active & oc & (left[obs.unknown] == 1)
        if self.joint:
            untestable = untestable | obs.is_centre
        return Residuals(t, chi2, redundancy, untestable, group=oc.astype(int))

    def point_jacobians(self) -> np.ndarray:
        return self._A

    def prior_information(self) -> np.ndarray:
        return noise.prior_information(self.priors, self.n_unknowns)

    def prior_whitened(self) -> np.ndarray:
        """(adjusted - known) / sigma of the control coordinates, (n_unknowns, 3), NaN
        where none."""
        out = np.full((self.n_unknowns, 3), np.nan)
        for j, role, known, sigma in self.priors[:len(self.priors) - len(self.centre_priors)]:
            ax = list(noise.AXES_OF_ROLE[role])
            out[j, ax] = (self.U[j, ax] - known[ax]) / sigma[ax]
        return out

    def exact_prior_redundancy(self):
        """Redundancy numbers ``1 - Sigma_aa / sigma_a^2`` of the control coordinates from
        the points' joint marginal covariance in the whole adjustment (the similarities
        float with the control: numbers with the models held fixed would overstate them,
        as the bundle's with the photos fixed); None above :data:`JOINT_MAX` points."""
        if self._r_prior is not None:
            return self._r_prior if len(self._r_prior) else None
        self._r_prior = np.zeros(0)
        ctrl = self.priors[:len(self.priors) - len(self.centre_priors)]
        if self.graph is None:
            return None
        r = prior_redundancy(self.graph, self.values, ctrl, [_L + j for j, *_ in ctrl],
                             self.n_unknowns, self._order)
        if r is not None:
            self._r_prior = r
        return r

    def reject_prior(self, j: int, axes) -> bool:
        """Take control coordinates ``axes`` of point ``j`` out (it stays a tie point of
        its models); False, with a warning, when the rest would not fix the datum."""
        point_rows = self.priors[:len(self.priors) - len(self.centre_priors)]
        rest, _ = without_axes(point_rows, j, axes)
        if not fixes_datum(rest) and len(self.centre_priors) < 3:
            kept = control_kept_warning(self.obs.point_ids[j])
            if kept not in self.warnings:
                self.warnings.append(kept)
            return False
        # control rows first, then the centre priors (prior_whitened relies on it)
        self.priors = rest + self.centre_priors
        self.rejected_axes[j] = tuple(sorted(set(self.rejected_axes.get(j, ())) | set(axes)))
        return True

    def reject(self, rows, w, round_: int) -> list[Rejection]:
        self.active[rows] = False
        return [Rejection(self.models[self.obs.model[r]].name,
                          self.obs.unknown_name(self.obs.unknown[r]), float(w[r]), round_)
                for r in rows]
