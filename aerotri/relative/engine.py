"""The batched numpy engine of relative orientation: every method, every option.

Sequence per model: initial values -> Gauss-Newton iterations (with the Dorozhinsky reset
after the first one if asked) -> plausibility of the first solution (other starts if it
failed or is implausible) -> statistics -> rejection of the worst point -> re-solve from
the current values, until no point is rejected.

The models are solved in chunks of :data:`CHUNK`: every iteration evaluates the condition
equations of all active models and points at once (the formula modules :mod:`.lpi`,
:mod:`.lobanov`, :mod:`.small_angle`), forms the 5 x 5 normal equations and solves them
by the Cholesky factorisation of :mod:`.common`, written over the model axis; converged
models drop out of the active set.  One model is a batch of one.  The compiled kernel
(:mod:`.kernel`) runs the same sequence for LPI in C.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aerotri.geometry.robust import sigma0
from aerotri.relative import initial as _initial
from aerotri.relative import lobanov, lpi, small_angle
from aerotri.relative.common import (
    coefficients,
    normal_columns,
    normal_inverse,
    ray_parameters,
    solve_columns,
    vectors,
    zero_unused,
)
from aerotri.relative.elements import ANGLE_MASK, geometry
from aerotri.relative.options import ROOptions
from aerotri.relative.rejection import (
    DELTA0,
    choose_rejection,
    residual_statistics,
    untestable,
)
from aerotri.relative.results import BatchSolution, Reason, Statistics
from aerotri.relative.weights import (
    antipov_weights,
    condition_sigma,
    propagated_weights,
    sum_squares,
)

_CONDITIONS = {"lpi": lpi, "lobanov": lobanov, "small-angle": small_angle}

DIVERGED_ANGLE_RAD = 1.5
"""An angle element beyond this (rad) means the iteration diverged."""
DIVERGED_BASE = 10.0
"""A base element (b_y, b_z as fractions of b_x) beyond this means it diverged."""
SUSPECT_COST = 25.0
"""A solution whose sum of squared y-parallaxes exceeds this many times its expectation
is suspect (a wrong local minimum)."""
BEHIND_PENALTY = 1e6
"""Score of each point whose rays meet behind a photo (orders the candidate starts)."""

CHUNK = 4096
"""Models solved together: every model is solved independently, and chunks of this size
keep the working arrays of an iteration in the processor's caches."""


def _weights(kind, method, system, theta, X, f, used, sigma_mm):
    if kind == "equal":
        p = np.ones(used.shape)
    elif kind == "antipov":
        p = antipov_weights(X, used)
    else:
        p = propagated_weights(_obs_q(method, theta, X, f, system), sigma_mm)
    return np.where(used, p, 0.0)


def _obs_q(method, theta, X, f, system):
    """Sum of the squared partials of each condition by the image coordinates (m, n)."""
    if method == "lobanov":
        return sum_squares(lobanov.obs_partials(theta, X, f, system))
    return lpi.obs_sum_squares(theta, X, f, system)     # lpi and small-angle: y-parallax


def _lpi_weights(q, th, X, f, used, opts):
    """Weights of the LPI conditions from the summed squared partials q (in place for the
    propagated weights), 0 for unused points."""
    if opts.weights == "propagated":
        q *= opts.sigma_mm ** 2
        p = np.divide(1.0, q, out=q)
    elif opts.weights == "equal":
        p = np.ones(used.shape, order="F")
    else:
        p = np.asfortranarray(antipov_weights(X, used))
    zero_unused([p], used)
    return p


def _lpi_normal(th, X, f, used, opts):
    """Normal equations of the LPI condition (:func:`aerotri.relative.lpi.terms`) in
    column form."""
    phi, cols, q = lpi.terms(th, X, f, opts.system, True, opts.weights == "propagated")
    p = _lpi_weights(q, th, X, f, used, opts)
    zero_unused([phi] + cols, used)
    return normal_columns(cols, p, phi)


def _gauss_newton(theta, X, f, used, opts, dorozhinsky):
    """Iterate the models in place.  Returns iterations, converged, diverged, first-iteration
    values and reset flags, all per model."""
    m = theta.shape[0]
    cond = _CONDITIONS[opts.method]
    update = getattr(cond, "update", None)
    iters = np.zeros(m, int)
    conv = np.zeros(m, bool)
    bad = np.zeros(m, bool)
    first = np.full_like(theta, np.nan)
    reset = np.zeros(m, bool)
    active = np.arange(m)
    big = np.where(ANGLE_MASK[opts.system], DIVERGED_ANGLE_RAD, DIVERGED_BASE)
    for it in range(1, opts.max_iter + 1):
        if active.size == 0:
            break
        if active.size == m:
            th, Xa, fa, ua = theta.copy(), X, f, used
        else:                      # keep the model axis contiguous (see common.py)
            th, Xa, fa = theta[active], _gather(X, active), f[active]
            ua = _gather(used, active)
        if opts.method == "lpi":
            delta = -solve_columns(*_lpi_normal(th, Xa, fa, ua, opts))
        else:
            phi, J = cond.residual_jacobian(th, Xa, fa, opts.system)
            p = _weights(opts.weights, opts.method, opts.system, th, Xa, fa, ua,
                         opts.sigma_mm)
            phi = np.where(ua, phi, 0.0)
            cols = [np.where(ua, J[..., i], 0.0) for i in range(5)]
            delta = -solve_columns(*normal_columns(cols, p, phi))
        th = update(th, delta, opts.system) if update is not None else th + delta
        iters[active] += 1
        if it == 1:
            first[active] = th
            if dorozhinsky:
                th, r = _initial.dorozhinsky_reset(
                    th, opts.system, np.deg2rad(opts.threshold_deg))
                reset[active] = r
        finite = np.all(np.isfinite(th), 1)
        div = ~finite | np.any(np.abs(th) > big, 1)         # NaN > big is False
        done = np.all(np.abs(delta) < opts.tol, 1) & ~div
        if dorozhinsky and it == 1:
            done &= ~reset[active]
        if active.size == m and finite.all():
            theta[...] = th
        else:
            theta[active] = np.where(finite[:, None], th, theta[active])
        conv[active] = done
        bad[active] = div
        active = active[~(done | div)]
    return iters, conv, bad, first, reset


def _statistics(theta, X, f, used, opts):
    """Final residuals, covariance and test statistics of every model."""
    cols = None
    if opts.method == "lpi":
        phi, cols, q = lpi.terms(theta, X, f, opts.system)
        v_mm = phi.copy()
        sig_cond = sig_q = np.sqrt(q) * opts.sigma_mm
        with np.errstate(invalid="ignore", divide="ignore"):
            p = _lpi_weights(q, theta, X, f, used, opts)
        v = phi
        zero_unused([v] + cols, used)
        N = normal_columns(cols, p, v)[0]
    else:
        cond = _CONDITIONS[opts.method]
        phi, J = cond.residual_jacobian(theta, X, f, opts.system)
        if opts.method == "lobanov":
            v_mm = lpi.residual(theta, X, f, opts.system)
        else:
            v_mm = phi
        q = _obs_q(opts.method, theta, X, f, opts.system)
        q_lpi = q if opts.method != "lobanov" else lpi.obs_sum_squares(theta, X, f,
                                                                       opts.system)
        sig_cond = condition_sigma(q, opts.sigma_mm)
        sig_q = condition_sigma(q_lpi, opts.sigma_mm)
        if opts.weights == "propagated":                 # the same partials as sig_cond
            with np.errstate(invalid="ignore", divide="ignore"):
                p = np.where(used, 1.0 / sig_cond ** 2, 0.0)
        else:
            p = _weights(opts.weights, opts.method, opts.system, theta, X, f, used,
                         opts.sigma_mm)
        v = np.where(used, phi, 0.0)
        A = np.where(used[..., None], J, 0.0)
        N = normal_columns([A[..., i] for i in range(5)], p, v)[0]
    n_used = used.sum(1)
    dof = n_used - 5
    with np.errstate(invalid="ignore", divide="ignore"):
        s2 = np.einsum("mn,mn,mn->m", p, v, v) / dof
        s2 = np.where(dof > 0, s2, np.nan)
    # inverse and 1-norm condition number of the Jacobi-scaled normal matrix
    Ninv, cond_num, invertible = normal_inverse(N)
    cov = s2[:, None, None] * Ninv
    if cols is not None and opts.weights == "propagated":
        r_num, sigma_v, w = _residual_statistics_cols(cols, p, v, sig_cond, used, Ninv)
    else:
        if cols is not None:
            A = np.stack(cols, -1)
        r_num, sigma_v, w = residual_statistics(A, p, v, sig_cond, used, Ninv,
                                                inverse_variance=opts.weights == "propagated")
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = sig_q / sig_cond           # y-parallax mm per condition unit
        mdb_mm = DELTA0 * sigma_v / r_num * scale
        # weights of the y-parallaxes, normalised to a mean of 1 over the used points
        if opts.weights == "equal":
            wq = np.ones_like(v_mm)
        elif opts.weights == "antipov":
            wq = antipov_weights(X, used)
        else:
            wq = 1.0 / sig_q ** 2
        wq = np.where(used, wq, 0.0)
        wq = wq / (wq.sum(1, keepdims=True) / np.maximum(n_used, 1)[:, None])
        vu = np.where(used, v_mm, 0.0)
        sigma0_mm = sigma0(np.einsum("mn,mn,mn->m", wq, vu, vu), dof)
    with np.errstate(invalid="ignore", divide="ignore"):
        gain = p * v * v / r_num
    untestable(r_num, w, mdb_mm, gain)
    return Statistics(v_mm=v_mm, gain=gain, cov=cov, cond=cond_num, invertible=invertible,
                      r=r_num, w=w, mdb_mm=mdb_mm, sigma0_mm=sigma0_mm, sig_q=sig_q,
                      dof=dof)


def _residual_statistics_cols(cols, p, v, sig, used, Ninv):
    """:func:`aerotri.relative.rejection.residual_statistics` for inverse-variance weights
    from Jacobian columns: ``r = 1 - p a^T N^-1 a`` as 15 products over the arrays."""
    k = len(cols)
    h = np.zeros(v.shape, order="F")
    for i in range(k):
        t = cols[i] * Ninv[:, i, i][:, None]
        for j in range(i + 1, k):
            t += cols[j] * (2.0 * Ninv[:, i, j])[:, None]
        t *= cols[i]
        h += t
    h *= p
    r = np.subtract(1.0, h, out=h)
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma_v = sig * np.sqrt(np.maximum(r, 0.0))
        w = v / sigma_v
    off = ~used
    for a in (r, sigma_v, w):
        np.copyto(a, np.nan, where=off)
    return r, sigma_v, w


def _plausibility(theta, X, f, used, opts):
    """Score of a solution (lower is better) and whether it is suspect, per model.

    Suspect: undefined, some used point whose rays meet behind a photo (for either sign
    of the base: the coplanarity and y-parallax conditions also hold for the mirror
    solutions), or a sum of squared y-parallaxes above :data:`SUSPECT_COST` times its
    expectation (a wrong local minimum).  The score orders candidates: defined first,
    then fewest points behind, then the smallest sum of squared y-parallaxes."""
    finite = np.all(np.isfinite(theta), 1)
    th = np.where(finite[:, None], theta, 0.0)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        v = lpi.residual(th, X, f, opts.system)
        R_l, R_r, b = geometry(th, opts.system)
        U_l = vectors(coefficients(R_l), X[..., 0], X[..., 1], f)
        U_r = vectors(coefficients(R_r), X[..., 2], X[..., 3], f)
        # the 1st system's base is e_x (the shorter form of the ray parameters)
        C_r = None if opts.system == "independent" else coefficients(b)
        cost = np.where(used, v * v, 0.0).sum(1)
        lam, mu = ray_parameters(U_l, U_r, C_r)
        # the mirror base -b negates both parameters exactly
        behind = np.minimum((used & ~((lam > 0) & (mu > 0))).sum(1),
                            (used & ~((lam < 0) & (mu < 0))).sum(1))
    dof = np.maximum(used.sum(1) - 5, 1)
    expected = dof * 2.0 * opts.sigma_mm ** 2
    with np.errstate(invalid="ignore"):
        suspect = ~finite | (behind > 0) | ~(cost <= SUSPECT_COST * expected)
        score = np.where(finite & np.isfinite(cost),
                         behind * BEHIND_PENALTY + cost / expected, np.inf)
    return score, suspect


def _fallback(th, it, cv, bd, X, f, used, opts):
    """Re-solve failed or suspect models from the other starts; keep the best (in place).

    The chosen start can lead Gauss-Newton astray: the Dorozhinsky reset can keep a
    spurious element (a first-iteration tilt, or swings overshot to 60 deg), the
    similarity start of the closed form has zero tilts, any start can fall into a mirror
    solution or another local minimum.  Returns which models took another start."""
    score, suspect = _plausibility(th, X, f, used, opts)
    suspect |= bd | ~cv
    out = np.zeros(len(th), bool)
    if not suspect.any():
        return out
    k = np.flatnonzero(suspect)
    Xk, fk, uk = _take(X, k), f[k], _take(used, k)
    best = np.where((bd | ~cv)[k], np.inf, score[k])
    for start in ("zero", "closed-form"):
        if start == opts.init:
            continue
        th0 = (np.zeros((k.size, 5)) if start == "zero"
               else _initial.closed_form(Xk, fk, uk, opts.system))
        th0[~np.all(np.isfinite(th0), 1)] = 0.0
        it2, cv2, bd2, _, _ = _gauss_newton(th0, Xk, fk, uk, opts, dorozhinsky=False)
        sc2 = np.where(cv2 & ~bd2, _plausibility(th0, Xk, fk, uk, opts)[0], np.inf)
        it[k] += it2                        # the work done counts
        with np.errstate(invalid="ignore"):
            margin = np.where(np.isfinite(best), best - 1e-9 * np.abs(best), np.inf)
        better = sc2 < margin
        kb = k[better]
        th[kb], cv[kb], bd[kb] = th0[better], cv2[better], bd2[better]
        best[better] = sc2[better]
        out[kb] = True
    return out


def _take(A, idx):
    """Rows ``idx`` of a bulk array, keeping the model axis contiguous (see common.py)."""
    idx = np.asarray(idx)
    if idx.dtype == bool:
        idx = np.flatnonzero(idx)
    rows = _rows(idx)
    if isinstance(rows, slice):
        if rows.start == 0 and rows.stop == A.shape[0]:
            return A
        return np.asfortranarray(A[rows])
    return _gather(A, idx)


def _gather(A, idx):
    """``A[idx]`` in Fortran order, gathered by ``np.take`` on the C-ordered transpose
    straight into the result (~2.5x cheaper than ``np.asfortranarray(A[idx])``)."""
    out = np.empty((idx.size,) + A.shape[1:], dtype=A.dtype, order="F")
    np.take(A.T, idx, axis=A.ndim - 1, out=out.T)
    return out


def _rows(idx):
    """``idx`` (an index array) as a slice where it is an ascending contiguous range (a
    slice copies rows without the gather of fancy indexing), else ``idx``."""
    if (idx.size and idx[-1] - idx[0] + 1 == idx.size
            and (idx.size == 1 or (np.diff(idx) > 0).all())):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


@dataclass(eq=False)
class _Progress:
    """Per-model state of a batch while the numpy engine solves it (arrays over all m
    models, updated in place chunk by chunk)."""

    used: np.ndarray
    few: np.ndarray
    nan_model: np.ndarray
    nan_points: np.ndarray
    final: Statistics
    theta: np.ndarray = field(init=False)
    iters: np.ndarray = field(init=False)
    conv: np.ndarray = field(init=False)
    bad: np.ndarray = field(init=False)
    first: np.ndarray = field(init=False)
    reset: np.ndarray = field(init=False)
    rounds: np.ndarray = field(init=False)
    restarted: np.ndarray = field(init=False)
    have: np.ndarray = field(init=False)
    rejected: list = field(init=False)

    def __post_init__(self):
        m = self.used.shape[0]
        self.theta = np.zeros((m, 5))
        self.iters = np.zeros(m, int)
        self.conv = np.zeros(m, bool)
        self.bad = np.zeros(m, bool)
        self.first = np.full((m, 5), np.nan)
        self.reset = np.zeros(m, bool)
        self.rounds = np.zeros(m, int)
        self.restarted = np.zeros(m, bool)
        self.have = np.zeros(m, bool)
        self.rejected = [[] for _ in range(m)]


def as_batch(xl, xr, f, mask):
    """The arrays of the numpy engine from validated inputs: X (m, n, 4) with the model
    axis contiguous (see common.py), f (m, 1), mask (m, n)."""
    m, n = mask.shape
    X = np.empty((m, n, 4), order="F")
    X[..., :2] = xl
    X[..., 2:] = xr
    return X, f.reshape(m, 1), mask


def solve(xl, xr, f, mask, opts: ROOptions) -> BatchSolution:
    """Solve a batch by the numpy engine.

    Parameters
    ----------
    xl, xr : ndarray, shape (m, n, 2), mm
        Validated image coordinates of both images (see :func:`.solve.solve_batch_arrays`).
    f : ndarray, shape (m,), mm
    mask : ndarray of bool, shape (m, n)
    opts : ROOptions

    The models are solved in chunks of :data:`CHUNK` (each by :func:`_solve_chunk` into the
    arrays of the whole batch, no concatenation), then assembled once.
    """
    X, f, mask = as_batch(xl, xr, f, mask)
    m, n = mask.shape
    finite = np.isfinite(X)
    nan_points = mask & ~np.all(finite, -1)
    nan_model = np.any(nan_points, 1)
    X = np.asfortranarray(X if finite.all() else np.where(finite, X, 0.0))
    used = np.array(mask, order="F", copy=True)
    few = used.sum(1) < 5
    skip = nan_model | few
    used[skip] = False
    p = _Progress(used=used, few=few, nan_model=nan_model, nan_points=nan_points,
                  final=Statistics.empty(m, n))
    for i in range(0, m, CHUNK):
        chunk = np.arange(i, min(i + CHUNK, m))
        _solve_chunk(X, f, opts, chunk, chunk[~skip[chunk]], p)
    return _assemble(opts, X, mask, p)


def _solve_chunk(X, f, opts, chunk, todo, p: _Progress):
    """Solve the models ``todo`` (ascending indices, those of ``chunk`` with enough finite
    points) in place in ``p``; the statistics of every model of ``chunk``."""
    theta, used = p.theta, p.used
    if opts.init == "closed-form" and todo.size:
        th0 = _initial.closed_form(_take(X, todo), f[todo], _take(used, todo), opts.system)
        th0[~np.all(np.isfinite(th0), 1)] = 0.0
        theta[todo] = th0
    first_round = True
    while todo.size:
        th = theta[todo].copy()
        Xt, ft, ut = _take(X, todo), f[todo], _take(used, todo)
        it, cv, bd, fi, rs = _gauss_newton(
            th, Xt, ft, ut, opts, dorozhinsky=opts.init == "dorozhinsky" and first_round)
        if first_round:
            p.restarted[todo] = _fallback(th, it, cv, bd, Xt, ft, ut, opts)
        theta[todo] = th
        p.iters[todo] += it
        p.conv[todo] = cv
        p.bad[todo] |= bd
        p.rounds[todo] += 1
        if first_round:
            p.first[todo] = fi
            p.reset[todo] = rs
        first_round = False
        if opts.reject == "none":
            break
        ok = cv & ~bd
        live = todo[ok]
        if live.size == 0:
            break
        if live.size == todo.size:
            Xl, fl, ul = Xt, ft, ut
        else:
            Xl, fl, ul = _take(Xt, ok), ft[ok], _take(ut, ok)
        st = _statistics(theta[live], Xl, fl, ul, opts)
        pick = choose_rejection(opts, ul, st)
        hit = pick >= 0
        st.store(_rows(live), p.final)       # final for the models without a rejection
        p.have[live[~hit]] = True
        for i, j in zip(live[hit].tolist(), pick[hit].tolist()):
            used[i, j] = False
            p.rejected[i].append(j)
        todo = live[hit]
    rest = chunk[~p.have[chunk]]
    if rest.size:
        st_rest = _statistics(theta[rest], _take(X, rest), f[rest], _take(used, rest), opts)
        st_rest.store(_rows(rest), p.final)


def _assemble(opts, X, mask, p: _Progress) -> BatchSolution:
    """Reason codes, NaN for failed models and the derived arrays -> BatchSolution."""
    st = p.final
    m = mask.shape[0]
    code = np.zeros(m, int)
    code[~p.conv] = Reason.NOT_CONVERGED
    code[p.bad] = Reason.DIVERGED
    code[~st.invertible] = Reason.SINGULAR
    code[p.few] = Reason.TOO_FEW_POINTS
    code[p.nan_model] = Reason.NAN_COORDINATES
    ok = code == Reason.OK
    theta = np.where(ok[:, None], p.theta, np.nan)
    cov = np.where(ok[:, None, None], st.cov, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        sig = np.sqrt(np.einsum("mii->mi", cov))
        corr = cov / (sig[:, :, None] * sig[:, None, :])
        off = np.abs(corr).reshape(m, 25)
        off[:, ::6] = 0.0                                   # the diagonal
        np.copyto(off, 0.0, where=~np.isfinite(off))
        max_corr = off.max(1, initial=0.0)
    R_l, R_r, b = geometry(np.where(ok[:, None], theta, 0.0), opts.system)
    nanm = ~ok
    R_l[nanm] = np.nan
    R_r[nanm] = np.nan
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    b[nanm] = np.nan
    fill = ~(mask & ok[:, None])
    return BatchSolution(
        opts=opts, theta=theta, sigmas=sig, covariance=cov, correlation=corr, R_left=R_l,
        R_right=R_r, base_dir=b, ok=ok, converged=p.conv, reason_code=code,
        iterations=p.iters, rounds=p.rounds, used=p.used, mask=mask,
        residuals_mm=np.where(fill, np.nan, st.v_mm),
        sigma0_mm=np.where(ok, st.sigma0_mm, np.nan),
        redundancy_numbers=np.where(fill, np.nan, st.r),
        w_statistics=np.where(fill, np.nan, st.w),
        mdb_mm=np.where(fill, np.nan, st.mdb_mm), first_iteration=p.first,
        reset=p.reset, restarted=p.restarted, rejected=p.rejected,
        nan_points=p.nan_points, cond=st.cond, near_line=_near_line(X, p.used),
        max_corr=max_corr)


def _near_line(X, used):
    """Ratio of the small to the large spread of the used left-image points, (m,): the
    square root of the ratio of the eigenvalues of their 2 x 2 covariance matrix, in
    closed form ``(a + c) / 2 -+ hypot((a - c) / 2, b)``."""
    w = used.astype(float)
    cnt = np.maximum(w.sum(1), 1.0)
    d = []
    for k in (0, 1):
        v = X[..., k]
        mean = (v * w).sum(1) / cnt
        d.append((v - mean[:, None]) * w)
    a = np.einsum("mn,mn->m", d[0], d[0]) / cnt
    b = np.einsum("mn,mn->m", d[0], d[1]) / cnt
    c = np.einsum("mn,mn->m", d[1], d[1]) / cnt
    h = np.hypot(0.5 * (a - c), b)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(np.maximum(0.5 * (a + c) - h, 0.0) / (0.5 * (a + c) + h))
