"""Relative orientation of stereo pairs: options, result, and the two engines.

Sequence per model: initial values -> Gauss-Newton iterations (with the Dorozhinsky reset
after the first one if asked) -> plausibility of the first solution (other starts if it
failed or is implausible) -> statistics -> rejection of the worst point -> re-solve from
the current values, until no point is rejected.

* The compiled LPI kernel (:mod:`.kernel`, ``_lpi.c``) runs that sequence model by model
  in C for every LPI option set (:func:`_solve_kernel`; :func:`_pair_kernel` for one
  pair); models whose first solution is suspect go to the numpy engine, which tries the
  other starts.
* The numpy engine (:func:`_solve_numpy`) solves the stack in chunks of :data:`CHUNK`:
  every iteration evaluates the condition equations of all active models and points at
  once (for lpi by the fused kernel of ``fast.py``), forms the 5 x 5 normal equations and
  solves them by a Cholesky factorisation written over the model axis; converged models
  drop out of the active set.  One LPI model takes its latency path (:func:`_solve_one`:
  the same sequence on (n,) arrays with Python scalars for the bookkeeping).  It serves
  the lobanov and small-angle conditions, and LPI where the kernel was not built.

Both are tested against each other (``tests/relative/test_kernel.py``) and against the
results saved from the engine before either (``tests/relative/test_fast_equivalence.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aerotri.relative import fast, kernel, lobanov, lpi, small_angle
from aerotri.relative import initial as _initial
from aerotri.relative.common import normal_equations, solve_normal
from aerotri.relative.elements import ANGLE_MASK, NAMES, check_system, geometry
from aerotri.relative.rejection import (
    DELTA0,
    MIN_POINTS,
    REJECTS,
    choose_rejection,
    residual_statistics,
    untestable,
)
from aerotri.relative.weights import WEIGHTS, antipov_weights, condition_sigma, propagated_weights

METHODS = ("lpi", "lobanov", "small-angle")
_CONDITIONS = {"lpi": lpi, "lobanov": lobanov, "small-angle": small_angle}
_OBS_PARTIALS = {"lpi": lpi.obs_partials, "lobanov": lobanov.obs_partials,
                 "small-angle": lpi.obs_partials}


@dataclass(frozen=True)
class ROOptions:
    """Options of a relative orientation.

    Attributes
    ----------
    method : "lpi" | "lobanov" | "small-angle"
    system : "independent" (1st) | "dependent" (2nd)
    weights : "equal" | "antipov" | "propagated"
    reject : "none" | "tolerance" | "snooping"
    tolerance_mm : float or None
        Rejection tolerance of a residual y-parallax, mm; None = 3 a-priori sigmas of
        each point's y-parallax (or ``tolerance_k * sigma0_mm`` when that is given).
    tolerance_k : float or None
        Tolerance as a multiple of the a-posteriori sigma0 (used when tolerance_mm is None).
    init : "zero" | "dorozhinsky" | "closed-form"
    threshold_deg : float
        Threshold of the Dorozhinsky strategy, degrees.
    tolerance_pick : "deletion" | "largest"
        Which point the tolerance scheme rejects: the one whose deletion lowers the
        weighted sum of squares most (default) or the largest residual (literal rule).
    sigma_mm : float
        Precision of one measured image coordinate, mm.
    max_iter : int
    tol : float
        Convergence: every correction below ``tol`` (radians; fractions of b_x).
    """

    method: str = "lpi"
    system: str = "independent"
    weights: str = "propagated"
    reject: str = "tolerance"
    tolerance_mm: float | None = None
    init: str = "dorozhinsky"
    sigma_mm: float = 0.005
    max_iter: int = 30
    tol: float = 1e-10
    tolerance_k: float | None = None
    threshold_deg: float = _initial.THRESHOLD_DEG
    tolerance_pick: str = "deletion"

    def __post_init__(self):
        for name, valid in (("method", METHODS), ("weights", WEIGHTS), ("reject", REJECTS),
                            ("init", _initial.INITS)):
            if getattr(self, name) not in valid:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; "
                                 f"valid: {', '.join(valid)}")
        check_system(self.system)
        if self.tolerance_pick not in ("deletion", "largest"):
            raise ValueError(f"unknown tolerance_pick {self.tolerance_pick!r}; "
                             f"valid: deletion, largest")
        if not (self.sigma_mm > 0 and math.isfinite(self.sigma_mm)):
            raise ValueError(f"sigma_mm must be finite and > 0, got {self.sigma_mm}")
        if self.tolerance_mm is not None and not self.tolerance_mm > 0:
            raise ValueError(f"tolerance_mm must be > 0, got {self.tolerance_mm}")
        if self.max_iter < 1:
            raise ValueError("max_iter must be >= 1")


@dataclass
class ROResult:
    """Relative orientation of one model (see ``notes/ro_api.md``).

    Angles in radians, b_y and b_z as fractions of b_x, residuals in mm (y-parallax).
    """

    ok: bool
    reason: str
    method: str
    system: str
    elements: dict
    sigmas: dict
    covariance: np.ndarray
    correlation: np.ndarray
    R_left: np.ndarray
    R_right: np.ndarray
    base_mm_dir: np.ndarray
    used: np.ndarray
    rejected: list
    residuals_mm: np.ndarray
    sigma0_mm: float
    iterations: int
    converged: bool
    redundancy: int
    warnings: list = field(default_factory=list)
    point_ids: tuple = ()
    theta: np.ndarray | None = None
    """Element vector in the order of ``aerotri.relative.elements.NAMES[system]``."""
    rejected_residuals_mm: dict = field(default_factory=dict)
    """Residual y-parallax of each rejected point (at the final solution), mm."""
    redundancy_numbers: np.ndarray | None = None
    w_statistics: np.ndarray | None = None
    mdb_mm: np.ndarray | None = None
    """Minimal detectable blunder of each used point's y-parallax (Baarda, alpha_0 = 0.001,
    power 0.80), mm; NaN for rejected points."""
    first_iteration: dict = field(default_factory=dict)
    """Elements after the first iteration (before any Dorozhinsky reset)."""
    reset: bool = False
    """True when the Dorozhinsky strategy reset the first-iteration values."""
    rounds: int = 1

    def __bool__(self):
        return bool(self.ok)


# ---------------------------------------------------------------------------------------
def _weights(kind, method, system, theta, X, f, used, sigma_mm):
    if kind == "equal":
        p = np.ones(used.shape)
    elif kind == "antipov":
        p = antipov_weights(X, used)
    else:
        p = propagated_weights(_OBS_PARTIALS[method](theta, X, f, system), sigma_mm)
    return np.where(used, p, 0.0)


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
    fast.zero_unused([p], used)
    return p


def _lpi_normal(th, X, f, used, opts):
    """Normal equations of the LPI condition by the fused kernel (:mod:`.fast`)."""
    phi, cols, q = fast.residual_jacobian_q(th, X, f, opts.system, True,
                                            opts.weights == "propagated")
    p = _lpi_weights(q, th, X, f, used, opts)
    fast.zero_unused([phi] + cols, used)
    return fast.normal_columns(cols, p, phi)


def _rays_one(X, f):
    """Photo rays (x, y, -f) of both images of one model, (2, n, 3), and f as a float."""
    fv = float(f[0, 0])
    P = np.empty((2, X.shape[1], 3))
    P[0, :, 0], P[0, :, 1], P[1, :, 0], P[1, :, 1] = (X[0, :, k] for k in range(4))
    P[..., 2] = -fv
    return P, fv


def _lean(theta, opts):
    """Whether the one-model (latency) path applies."""
    return theta.shape[0] == 1 and opts.method == "lpi" and opts.weights != "antipov"


def _statistics_one(theta, X, f, used, opts):
    """:func:`_statistics` of one LPI model (the same formulas on (n,) arrays)."""
    u = used[0]
    off = ~u
    P, fv = _rays_one(X, f)
    phi, J, q = fast.one_model_terms(theta[0].tolist(), P, fv, opts.system, True)
    v_mm = phi.copy()
    sig = np.sqrt(q) * opts.sigma_mm
    propagated = opts.weights == "propagated"
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        p = 1.0 / (q * opts.sigma_mm ** 2) if propagated else np.ones(u.size)
    p[off] = 0.0
    v = phi
    v[off] = 0.0
    A = J
    A[off] = 0.0
    N = (A * p[:, None]).T @ A
    n_used = int(u.sum())
    dof = n_used - 5
    nan = math.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        s2 = float(p @ (v * v)) / dof if dof > 0 else nan
    Ninv, cond_num, invertible = fast.inverse_one(N)
    cov = s2 * Ninv
    if propagated:
        r = 1.0 - p * np.einsum("ni,ij,nj->n", A, Ninv, A)
        with np.errstate(invalid="ignore", divide="ignore"):
            sigma_v = sig * np.sqrt(np.maximum(r, 0.0))
            w = v / sigma_v
        r[off] = sigma_v[off] = w[off] = nan
    else:
        r, sigma_v, w = (a[0] for a in residual_statistics(
            A[None], p[None], v[None], sig[None], used, Ninv[None]))
    with np.errstate(invalid="ignore", divide="ignore"):
        mdb_mm = DELTA0 * sigma_v / r * (sig / sig)
        wq = 1.0 / sig ** 2 if propagated else np.ones(u.size)
        wq[off] = 0.0
        wq = wq / (wq.sum() / max(n_used, 1))
        vu = np.where(u, v_mm, 0.0)
        sigma0_mm = math.sqrt(float(wq @ (vu * vu)) / dof) if dof > 0 else nan
        gain = p * v * v / r
    untestable(r, w, mdb_mm, gain)
    return {"v_mm": v_mm[None], "gain": gain[None], "cov": cov[None],
            "cond": np.array([cond_num]), "invertible": np.array([invertible]),
            "r": r[None], "w": w[None], "mdb_mm": mdb_mm[None],
            "sigma0_mm": np.array([sigma0_mm]), "sig_q": sig[None], "dof": np.array([dof])}


def _plausibility_one(theta, X, f, used, opts):
    """:func:`_plausibility` of one model in the 1st system (the ideal frame is the model
    frame, the base is e_x)."""
    th = theta[0].tolist()
    finite = all(math.isfinite(t) for t in th)
    if not finite:
        th = [0.0] * 5
    P, fv = _rays_one(X, f)
    M = fast.one_model_frames(th, "independent")
    U = P @ M[:, :, :3].transpose(0, 2, 1)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        yt = (-fv / U[..., 2]) * U[..., 1]
        v = yt[0] - yt[1]
        u = used[0]
        cost = float(np.where(u, v * v, 0.0).sum())
        Ul, Ur = U[0], U[1]
        a = (Ul * Ul).sum(1)
        b = (Ul * Ur).sum(1)
        c = (Ur * Ur).sum(1)
        d, e = Ul[:, 0], Ur[:, 0]
        den = a * c - b * b
        lam = (d * c - b * e) / den
        mu = (b * d - a * e) / den
        behind = min(int((u & ~((lam > 0) & (mu > 0))).sum()),
                     int((u & ~((lam < 0) & (mu < 0))).sum()))
    dof = max(int(u.sum()) - 5, 1)
    expected = dof * 2.0 * opts.sigma_mm ** 2
    suspect = not finite or behind > 0 or not cost <= 25.0 * expected
    score = behind * 1e6 + cost / expected if finite and math.isfinite(cost) else math.inf
    return np.array([score]), np.array([suspect])


def _dorozhinsky_one(theta, system, threshold_rad):
    """:func:`aerotri.relative.initial.dorozhinsky_reset` of one model (list of floats)."""
    a = [abs(t) for t in theta]
    if system == "dependent":
        a[3], a[4] = abs(math.atan(theta[3])), abs(math.atan(theta[4]))
    if any(math.isnan(v) for v in a) or not max(a) > threshold_rad:
        return theta, False                  # (numpy's max propagates NaN: no reset)
    pair = (1, 4) if system == "independent" else (2, 3)
    p_big, p_small = max(a[pair[0]], a[pair[1]]), min(a[pair[0]], a[pair[1]])
    rest = max(a[i] for i in range(5) if i not in pair)
    keep = pair if (p_small >= 0.5 * p_big and p_small > 2.0 * rest) else (a.index(max(a)),)
    return [t if i in keep else 0.0 for i, t in enumerate(theta)], True


def _gauss_newton_one(theta, X, f, used, opts, dorozhinsky):
    """:func:`_gauss_newton` of one LPI model (m = 1) with the fewest numpy calls: the
    photo rays are formed once, the terms by :func:`fast.one_model_terms`, the 5 x 5
    system by :func:`fast.solve_one`; the bookkeeping in Python scalars."""
    u = used[0]
    P, fv = _rays_one(X, f)
    all_used = bool(u.all())
    propagated = opts.weights == "propagated"
    if not propagated:
        p_fixed = _weights(opts.weights, "lpi", opts.system, theta, X, f, used,
                           opts.sigma_mm)[0]
    s2 = opts.sigma_mm ** 2
    big = [1.5 if a else 10.0 for a in ANGLE_MASK[opts.system]]
    th = theta[0].tolist()
    iters, conv, bad, reset = 0, False, False, False
    first = [math.nan] * 5
    for it in range(1, opts.max_iter + 1):
        phi, J, q = fast.one_model_terms(th, P, fv, opts.system, propagated)
        if propagated:
            q *= s2
            p = 1.0 / q
        else:
            p = p_fixed.copy()
        if not all_used:
            p[~u] = 0.0
            phi[~u] = 0.0
            J[~u] = 0.0
        Jp = J * p[:, None]
        delta = fast.solve_one(Jp.T @ J, Jp.T @ phi)
        new = [th[i] - delta[i] for i in range(5)]
        iters += 1
        if it == 1:
            first = new
            if dorozhinsky:
                new, reset = _dorozhinsky_one(new, opts.system,
                                              math.radians(opts.threshold_deg))
        finite = all(math.isfinite(v) for v in new)
        div = not finite or any(abs(v) > b for v, b in zip(new, big))
        done = all(abs(d) < opts.tol for d in delta) and not div
        if dorozhinsky and it == 1:
            done = done and not reset
        if finite:
            th = new
        conv, bad = done, div
        if done or div:
            break
    theta[0] = th
    return (np.array([iters]), np.array([conv]), np.array([bad]), np.array([first]),
            np.array([reset]))


def _gauss_newton(theta, X, f, used, opts, dorozhinsky):
    """Iterate the models in place.  Returns iterations, converged, diverged, first-iteration
    values and reset flags, all per model."""
    m = theta.shape[0]
    if _lean(theta, opts):
        return _gauss_newton_one(theta, X, f, used, opts, dorozhinsky)
    cond = _CONDITIONS[opts.method]
    update = getattr(cond, "update", None)
    iters = np.zeros(m, int)
    conv = np.zeros(m, bool)
    bad = np.zeros(m, bool)
    first = np.full_like(theta, np.nan)
    reset = np.zeros(m, bool)
    active = np.arange(m)
    big = np.where(ANGLE_MASK[opts.system], 1.5, 10.0)     # divergence limits
    for it in range(1, opts.max_iter + 1):
        if active.size == 0:
            break
        if active.size == m:
            th, Xa, fa, ua = theta.copy(), X, f, used
        else:                      # keep the model axis contiguous (see common.py)
            th, Xa, fa = theta[active], _gather(X, active), f[active]
            ua = _gather(used, active)
        if opts.method == "lpi":
            delta = -fast.solve_columns(*_lpi_normal(th, Xa, fa, ua, opts))
        else:
            phi, J = cond.residual_jacobian(th, Xa, fa, opts.system)
            p = _weights(opts.weights, opts.method, opts.system, th, Xa, fa, ua,
                         opts.sigma_mm)
            phi = np.where(ua, phi, 0.0)
            J = np.where(ua[..., None], J, 0.0)
            N, g = normal_equations(J, p, phi)
            delta = -solve_normal(N, g)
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
    if _lean(theta, opts):
        return _statistics_one(theta, X, f, used, opts)
    cols = None
    if opts.method == "lpi":
        phi, cols, q = fast.residual_jacobian_q(theta, X, f, opts.system)
        v_mm = phi.copy()
        sig_cond = sig_q = np.sqrt(q) * opts.sigma_mm
        with np.errstate(invalid="ignore", divide="ignore"):
            p = _lpi_weights(q, theta, X, f, used, opts)
        v = phi
        fast.zero_unused([v] + cols, used)
        N = fast.normal_columns(cols, p, v)[0]
    else:
        cond = _CONDITIONS[opts.method]
        phi, J = cond.residual_jacobian(theta, X, f, opts.system)
        if opts.method == "lobanov":
            v_mm = lpi.residual(theta, X, f, opts.system)
        else:
            v_mm = phi
        D = _OBS_PARTIALS[opts.method](theta, X, f, opts.system)
        D_lpi = D if opts.method != "lobanov" else lpi.obs_partials(theta, X, f, opts.system)
        sig_cond = condition_sigma(D, opts.sigma_mm)
        sig_q = condition_sigma(D_lpi, opts.sigma_mm)
        if opts.weights == "propagated":                 # the same partials as sig_cond
            with np.errstate(invalid="ignore", divide="ignore"):
                p = np.where(used, 1.0 / sig_cond ** 2, 0.0)
        else:
            p = _weights(opts.weights, opts.method, opts.system, theta, X, f, used,
                         opts.sigma_mm)
        v = np.where(used, phi, 0.0)
        A = np.where(used[..., None], J, 0.0)
        N = normal_equations(A, p, v)[0]
    n_used = used.sum(1)
    dof = n_used - 5
    with np.errstate(invalid="ignore", divide="ignore"):
        s2 = np.einsum("mn,mn,mn->m", p, v, v) / dof
        s2 = np.where(dof > 0, s2, np.nan)
    # inverse and 1-norm condition number of the Jacobi-scaled normal matrix
    Ninv, cond_num, invertible = fast.normal_inverse(N)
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
        sigma0_mm = np.sqrt(np.einsum("mn,mn,mn->m", wq, vu, vu) / dof)
        sigma0_mm = np.where(dof > 0, sigma0_mm, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        gain = p * v * v / r_num
    untestable(r_num, w, mdb_mm, gain)
    return {"v_mm": v_mm, "gain": gain, "cov": cov, "cond": cond_num,
            "invertible": invertible, "r": r_num, "w": w, "mdb_mm": mdb_mm,
            "sigma0_mm": sigma0_mm, "sig_q": sig_q, "dof": dof}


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
    solutions), or a sum of squared y-parallaxes above 25 times its expectation (a wrong
    local minimum).  The score orders candidates: defined first, then fewest points
    behind, then the smallest sum of squared y-parallaxes."""
    if theta.shape[0] == 1 and opts.system == "independent":
        return _plausibility_one(theta, X, f, used, opts)
    finite = np.all(np.isfinite(theta), 1)
    th = np.where(finite[:, None], theta, 0.0)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        if opts.system == "independent":      # the model frame is the ideal frame
            R_l, R_r = fast.ideal_coefficients(th, opts.system)[:2]
            C_r = None                        # the base e_x
            U_l = fast.vectors(R_l, X[..., 0], X[..., 1], f)
            U_r = fast.vectors(R_r, X[..., 2], X[..., 3], f)
            v = U_l[1] / U_l[2]
            v -= U_r[1] / U_r[2]
            v *= -f
        else:
            v = fast.residual_jacobian_q(th, X, f, opts.system, False, False)[0]
            R_l, R_r, b = geometry(th, opts.system)
            U_l = fast.vectors(fast.coefficients(R_l), X[..., 0], X[..., 1], f)
            U_r = fast.vectors(fast.coefficients(R_r), X[..., 2], X[..., 3], f)
            C_r = fast.coefficients(b)
        cost = np.where(used, v * v, 0.0).sum(1)
        lam, mu = fast.ray_parameters(U_l, U_r, C_r)
        # the mirror base -b negates both parameters exactly
        behind = np.minimum((used & ~((lam > 0) & (mu > 0))).sum(1),
                            (used & ~((lam < 0) & (mu < 0))).sum(1))
    dof = np.maximum(used.sum(1) - 5, 1)
    expected = dof * 2.0 * opts.sigma_mm ** 2
    with np.errstate(invalid="ignore"):
        suspect = ~finite | (behind > 0) | ~(cost <= 25.0 * expected)
        score = np.where(finite & np.isfinite(cost), behind * 1e6 + cost / expected, np.inf)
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


def _store(final, idx, st, m):
    """Copy the statistics ``st`` of the models ``idx`` (ascending) into ``final`` (arrays
    over all m models).  Models stored here and later re-solved are stored again."""
    rows = _rows(idx)
    for k, v in st.items():
        if k not in final:
            fill = False if v.dtype == bool else (np.nan if v.dtype.kind == "f" else 0)
            final[k] = np.full((m,) + v.shape[1:], fill, dtype=v.dtype)
        final[k][rows] = v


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


def _inputs(xy_left_mm, xy_right_mm, f_mm, mask):
    """Validated inputs of a batch: xl, xr (m, n, 2) float, f (m,) float, mask (m, n) bool
    (C-contiguous)."""
    xl = np.asarray(xy_left_mm, float)
    xr = np.asarray(xy_right_mm, float)
    if xl.ndim != 3 or xl.shape[-1] != 2 or xl.shape != xr.shape:
        raise ValueError(f"xy_left_mm and xy_right_mm must both have shape (m, n, 2), got "
                         f"{xl.shape} and {xr.shape}")
    m, n = xl.shape[:2]
    f = np.array(np.broadcast_to(np.asarray(f_mm, float), (m,)))
    if not np.all(np.isfinite(f) & (f > 0)):
        raise ValueError("the camera constant f_mm must be finite and > 0")
    mask = np.ones((m, n), bool) if mask is None else np.array(mask, bool, order="C")
    if mask.shape != (m, n):
        raise ValueError(f"mask must have shape {(m, n)}, got {mask.shape}")
    return xl, xr, f, mask


def _as_batch(xl, xr, f, mask):
    """The arrays of the numpy engine: X (m, n, 4) with the model axis contiguous (see
    common.py), f (m, 1), mask."""
    m, n = mask.shape
    X = np.empty((m, n, 4), order="F")
    X[..., :2] = xl
    X[..., 2:] = xr
    return X, f.reshape(m, 1), mask


@dataclass
class BatchSolution:
    """Array form of a batch of relative orientations (no per-model objects).

    Shapes: m models, n (padded) points.  ``theta`` (m, 5) in the order of
    ``NAMES[system]`` (NaN for failed models), ``sigmas`` (m, 5), ``covariance`` and
    ``correlation`` (m, 5, 5), ``R_left``/``R_right`` (m, 3, 3), ``base_dir`` (m, 3),
    ``ok``/``converged`` (m,), ``reason_code`` (m,) (0 ok; see ``REASONS``),
    ``iterations`` (m,), ``used``/``mask`` (m, n), ``residuals_mm`` (m, n),
    ``sigma0_mm`` (m,), ``redundancy_numbers``/``w``/``mdb_mm`` (m, n),
    ``rejected`` (list of m lists of point indices, in rejection order).
    :meth:`result` builds the :class:`ROResult` of one model.
    """

    opts: ROOptions
    theta: np.ndarray
    sigmas: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    R_left: np.ndarray
    R_right: np.ndarray
    base_dir: np.ndarray
    ok: np.ndarray
    converged: np.ndarray
    reason_code: np.ndarray
    iterations: np.ndarray
    rounds: np.ndarray
    used: np.ndarray
    mask: np.ndarray
    residuals_mm: np.ndarray
    sigma0_mm: np.ndarray
    redundancy_numbers: np.ndarray
    w: np.ndarray
    mdb_mm: np.ndarray
    first_iteration: np.ndarray
    reset: np.ndarray
    restarted: np.ndarray
    rejected: list
    nan_points: np.ndarray
    cond: np.ndarray
    near_line: np.ndarray
    max_corr: np.ndarray

    def __len__(self):
        return len(self.theta)

    def _scalars(self):
        """Per-model Python scalars, computed once (indexing numpy arrays element by
        element would cost more than building the results)."""
        if getattr(self, "_py", None) is None:
            self._py = {
                "code": self.reason_code.tolist(), "n_used": self.used.sum(1).tolist(),
                "n_mask": self.mask.sum(1).tolist(), "near_line": self.near_line.tolist(),
                "cond": self.cond.tolist(), "max_corr": self.max_corr.tolist(),
                "restarted": self.restarted.tolist(), "iterations": self.iterations.tolist(),
                "sigma0": self.sigma0_mm.tolist(), "converged": self.converged.tolist(),
                "reset": self.reset.tolist(), "rounds": self.rounds.tolist(),
                "theta": self.theta.tolist(), "sigmas": self.sigmas.tolist(),
                "first": self.first_iteration.tolist(),
                "ids": tuple(map(str, range(self.mask.shape[1]))),
            }
            # row views of the bulk arrays, made in one call each (copies where the
            # result owns its array)
            for name in ("covariance", "correlation", "R_left", "R_right", "base_dir",
                         "residuals_mm", "redundancy_numbers", "w", "mdb_mm"):
                self._py["row_" + name] = list(getattr(self, name))
            self._py["row_used"] = list(self.used.copy())
            self._py["row_theta"] = list(self.theta.copy())
            # models that may carry a warning (the tests of _warnings, vectorised)
            n_used = self.used.sum(1)
            with np.errstate(invalid="ignore"):
                self._py["flag"] = ((n_used < MIN_POINTS + 1) | (self.near_line < 0.1)
                                    | (self.cond > 1e6) | (self.max_corr > 0.99)
                                    | self.restarted | (self.iterations > 15)).tolist()
        return self._py

    def result(self, i: int, point_ids=None) -> ROResult:
        """The ROResult of model i; ``point_ids`` as in :func:`solve_batch`."""
        return self.results(point_ids, [i])[0]

    def results(self, point_ids=None, indices=None) -> list[ROResult]:
        """The ROResult of every model (or of ``indices``), built in one loop with the
        per-batch lookups hoisted out of it."""
        opts = self.opts
        py = self._scalars()
        n = self.mask.shape[1]
        code_l, n_used_l, theta_l, sigmas_l, first_l = (
            py["code"], py["n_used"], py["theta"], py["sigmas"], py["first"])
        sigma0_l, iter_l, conv_l, reset_l, rounds_l = (
            py["sigma0"], py["iterations"], py["converged"], py["reset"], py["rounds"])
        rows = [py["row_" + k] for k in ("covariance", "correlation", "R_left", "R_right",
                                         "base_dir", "used", "residuals_mm", "theta",
                                         "redundancy_numbers", "w", "mdb_mm")]
        cov_r, corr_r, Rl_r, Rr_r, b_r, used_r, v_r, th_r, red_r, w_r, mdb_r = rows
        flag = py["flag"]
        rejected = self.rejected
        out = []
        for i in (range(len(code_l)) if indices is None else indices):
            ids = py["ids"] if point_ids is None else _ids_of(point_ids, i, n)
            code = code_l[i]
            n_used = n_used_l[i]
            reason = REASONS[code] if code in (0, 3, 4) else self._reason(i, code, ids)
            warnings = self._warnings(i, n_used) if code == 0 and flag[i] else []
            out.append(_make_result(
                opts, ids, code, reason, warnings, n_used, theta_l[i], sigmas_l[i],
                first_l[i], sigma0_l[i], iter_l[i], conv_l[i], reset_l[i], rounds_l[i],
                rejected[i], (cov_r[i], corr_r[i], Rl_r[i], Rr_r[i], b_r[i], used_r[i],
                              v_r[i], th_r[i], red_r[i], w_r[i], mdb_r[i])))
        return out

    def _reason(self, i, code, ids):
        return _reason_text(code, ids, self.nan_points[i], self._scalars()["n_mask"][i],
                            self.opts.max_iter)

    def _warnings(self, i, n_used):
        py = self._scalars()
        return _warning_list(n_used, py["near_line"][i], py["cond"][i], py["max_corr"][i],
                             py["restarted"][i], py["iterations"][i])


def _make_result(opts, ids, code, reason, warnings, n_used, theta, sigmas, first, sigma0,
                 iterations, converged, reset, rounds, rejected, rows) -> ROResult:
    """The ROResult of one model from its Python scalars and lists and its ``rows``: the
    arrays (covariance, correlation, R_left, R_right, base_dir, used, residuals_mm, theta,
    redundancy_numbers, w, mdb_mm) of the model."""
    names = NAMES[opts.system]
    cov, corr, R_l, R_r, b, used, v_mm, theta_row, red, w, mdb = rows
    return ROResult(
        ok=code == 0, reason=reason, method=opts.method, system=opts.system,
        elements=dict(zip(names, theta)), sigmas=dict(zip(names, sigmas)),
        covariance=cov, correlation=corr, R_left=R_l, R_right=R_r, base_mm_dir=b,
        used=used, rejected=[ids[j] for j in rejected], residuals_mm=v_mm, sigma0_mm=sigma0,
        iterations=iterations, converged=converged, redundancy=max(n_used - 5, 0),
        warnings=warnings, point_ids=ids, theta=theta_row,
        rejected_residuals_mm={ids[j]: float(v_mm[j]) for j in rejected},
        redundancy_numbers=red, w_statistics=w, mdb_mm=mdb,
        first_iteration=dict(zip(names, first)), reset=reset, rounds=rounds)


def _reason_text(code, ids, nan_points, n_mask, max_iter):
    """Why a model failed (reason code -> text naming the points or counts)."""
    if code == 1:
        bad_ids = [ids[j] for j in np.flatnonzero(nan_points)]
        return f"NaN in the image coordinates of point(s) {', '.join(bad_ids)}"
    if code == 2:
        return (f"only {n_mask} common points: relative orientation "
                f"needs at least 5 (6 for any check)")
    if code == 5:
        return f"did not converge in {max_iter} iterations"
    return REASONS[code]


def _warning_list(n_used, near_line, cond, max_corr, restarted, iterations):
    """Warnings of a solved model, from its Python scalars."""
    warnings = []
    if n_used == 5:
        warnings.append("only 5 points: no redundancy, no sigma0 and no blunder check")
    elif n_used < MIN_POINTS + 1:
        warnings.append(f"only {n_used} points: weak redundancy")
    if near_line < 0.1:
        warnings.append(f"points near a line (spread ratio {near_line:.3f})")
    if cond > 1e6:
        warnings.append(f"weak geometry: condition number of the normal equations "
                        f"{cond:.1e} (near-critical configuration)")
    if max_corr > 0.99:
        warnings.append("elements nearly dependent (a correlation above 0.99)")
    if restarted:
        warnings.append("the chosen start failed or gave an implausible solution "
                        "(points behind the photos or large residuals); solved "
                        "again from another start")
    if iterations > 15:
        warnings.append(f"slow convergence ({iterations} iterations)")
    return warnings


REASONS = {
    0: "",
    1: "NaN in the image coordinates",
    2: "fewer than 5 common points",
    3: ("degenerate geometry: singular normal equations (points on a line, too few points "
        "or a critical configuration)"),
    4: "the iteration diverged (elements became unreasonably large or undefined)",
    5: "did not converge",
}


CHUNK = 4096
"""Models solved together: every model is solved independently, and chunks of this size
keep the working arrays of an iteration in the processor's caches."""


def solve_batch_arrays(xy_left_mm, xy_right_mm, f_mm, opts: ROOptions | None = None,
                       mask=None) -> BatchSolution:
    """:func:`solve_batch` without building per-model objects (for throughput)."""
    opts = ROOptions() if opts is None else opts
    inputs = _inputs(xy_left_mm, xy_right_mm, f_mm, mask)
    if kernel.applies(opts):
        return _solve_kernel(*inputs, opts)
    return _solve_numpy(*inputs, opts)


def _solve_numpy(xl, xr, f, mask, opts):
    """:func:`solve_batch_arrays` by the numpy engine on validated inputs (:func:`_inputs`),
    whatever the kernel setting: the latency path for one model where it applies."""
    X, f, mask = _as_batch(xl, xr, f, mask)
    if mask.shape[0] == 1:
        sol = _solve_one(X, f, mask, opts)
        if sol is not None:
            return sol
    return _solve_arrays(X, f, mask, opts)


def _solve_arrays(X, f, mask, opts):
    """The batch solver on prepared arrays (see :func:`_as_batch`): the models in chunks
    of :data:`CHUNK` (each solved by :func:`_solve_chunk` into the arrays of the whole
    batch, no concatenation), then one :func:`_assemble`."""
    m = mask.shape[0]
    finite = np.isfinite(X)
    nan_points = mask & ~np.all(finite, -1)
    nan_model = np.any(nan_points, 1)
    X = np.asfortranarray(X if finite.all() else np.where(finite, X, 0.0))
    used = np.array(mask, order="F", copy=True)
    few = used.sum(1) < 5
    skip = nan_model | few
    used[skip] = False
    out = {
        "theta": np.zeros((m, 5)), "iters": np.zeros(m, int), "conv": np.zeros(m, bool),
        "bad": np.zeros(m, bool), "first": np.full((m, 5), np.nan),
        "reset": np.zeros(m, bool), "rounds": np.zeros(m, int),
        "restarted": np.zeros(m, bool), "final": {}, "have": np.zeros(m, bool),
        "rejected": [[] for _ in range(m)]}
    for i in range(0, m, CHUNK):
        chunk = np.arange(i, min(i + CHUNK, m))
        _solve_chunk(X, f, used, opts, chunk, chunk[~skip[chunk]], out)
    if m == 0:                                     # no chunk: empty statistics
        n = mask.shape[1]
        out["final"] = {"v_mm": np.zeros((0, n)), "cov": np.zeros((0, 5, 5)),
                        "cond": np.zeros(0), "invertible": np.zeros(0, bool),
                        "r": np.zeros((0, n)), "w": np.zeros((0, n)),
                        "mdb_mm": np.zeros((0, n)), "sigma0_mm": np.zeros(0)}
    return _assemble(opts, X, mask, used, out["theta"], out["final"], out["conv"],
                     out["bad"], few, nan_model, out["iters"], out["rounds"], out["first"],
                     out["reset"], out["restarted"], out["rejected"], nan_points)


def _solve_kernel(xl, xr, f, mask, opts):
    """:func:`solve_batch_arrays` by the compiled kernel (:mod:`.kernel`) on validated
    inputs (:func:`_inputs`).  The models it flags suspect (a failed or implausible first
    solution) are solved again by the numpy engine, which tries the other starts, and
    spliced in."""
    m = mask.shape[0]
    X = np.concatenate((xl, xr), axis=-1)          # (m, n, 4), C order: model by model
    theta = np.zeros((m, 5))
    if opts.init == "closed-form":
        finite = np.isfinite(X)
        todo = np.flatnonzero((mask.sum(1) >= 5) & ~np.any(mask & ~np.all(finite, -1), 1))
        Xt = np.asfortranarray(np.where(finite[todo], X[todo], 0.0))
        th0 = _initial.closed_form(Xt, f[todo, None], np.asfortranarray(mask[todo]),
                                   opts.system)
        th0[~np.all(np.isfinite(th0), 1)] = 0.0
        theta[todo] = th0
    k = kernel.solve(X, f, mask, theta, opts, opts.init == "dorozhinsky")
    rejected = [[] for _ in range(m)]
    rej = k.pop("rejected")
    for i in np.flatnonzero(k.pop("n_rejected")).tolist():
        row = rej[i]
        rejected[i] = row[row >= 0].tolist()
    sus = np.flatnonzero(k.pop("suspect"))
    del k["n_used"], k["n_mask"]
    sol = BatchSolution(opts=opts, mask=mask, restarted=np.zeros(m, bool),
                        rejected=rejected, **k)
    if sus.size:
        sub = _solve_numpy(xl[sus], xr[sus], f[sus], mask[sus], opts)
        for name in BatchSolution.__dataclass_fields__:
            value = getattr(sol, name)
            if name == "rejected":
                for j, i in enumerate(sus.tolist()):
                    value[i] = sub.rejected[j]
            elif isinstance(value, np.ndarray):
                value[sus] = getattr(sub, name)
    return sol


def _solve_chunk(X, f, used, opts, chunk, todo, out):
    """Solve the models ``todo`` (ascending indices, those of ``chunk`` with enough finite
    points) in place in ``out`` (the per-model arrays of :func:`_solve_arrays`) and in
    ``used``; the statistics of every model of ``chunk``."""
    m = used.shape[0]
    theta, iters, conv, bad = out["theta"], out["iters"], out["conv"], out["bad"]
    final, have, rejected = out["final"], out["have"], out["rejected"]
    if opts.init == "closed-form" and todo.size:
        theta[todo] = _initial.closed_form(_take(X, todo), f[todo], _take(used, todo),
                                           opts.system)
        th0 = theta[todo]
        th0[~np.all(np.isfinite(th0), 1)] = 0.0
        theta[todo] = th0
    first_round = True
    while todo.size:
        th = theta[todo].copy()
        Xt, ft, ut = _take(X, todo), f[todo], _take(used, todo)
        it, cv, bd, fi, rs = _gauss_newton(
            th, Xt, ft, ut, opts, dorozhinsky=opts.init == "dorozhinsky" and first_round)
        if first_round:
            out["restarted"][todo] = _fallback(th, it, cv, bd, Xt, ft, ut, opts)
        theta[todo] = th
        iters[todo] += it
        conv[todo] = cv
        bad[todo] |= bd
        out["rounds"][todo] += 1
        if first_round:
            out["first"][todo] = fi
            out["reset"][todo] = rs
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
        pick = choose_rejection(opts.reject, ul, st["v_mm"], st["w"],
                                st["sig_q"], st["sigma0_mm"], opts.tolerance_mm,
                                opts.tolerance_k, gain=st["gain"], pick=opts.tolerance_pick)
        hit = pick >= 0
        _store(final, live, st, m)          # final for the models without a rejection
        have[live[~hit]] = True
        for i, j in zip(live[hit].tolist(), pick[hit].tolist()):
            used[i, j] = False
            rejected[i].append(j)
        todo = live[hit]
    rest = chunk[~have[chunk]]
    if rest.size:
        st_rest = _statistics(theta[rest], _take(X, rest), f[rest], _take(used, rest), opts)
        _store(final, rest, st_rest, m)


def _solve_one(X, f, mask, opts):
    """:func:`_solve_arrays` of one model on the latency path (the same sequence with
    Python scalars for the bookkeeping), or None where the general path is needed
    (another method, Antipov weights, the closed-form start, NaN or too few points)."""
    if (opts.method != "lpi" or opts.weights == "antipov" or opts.init == "closed-form"
            or not np.isfinite(X).all() or mask.sum() < 5):
        return None
    used = mask.copy()
    theta = np.zeros((1, 5))
    it, cv, bd, first, reset = _gauss_newton_one(theta, X, f, used, opts,
                                                 opts.init == "dorozhinsky")
    restarted = _fallback(theta, it, cv, bd, X, f, used, opts)
    iters, conv, bad = int(it[0]), bool(cv[0]), bool(bd[0])
    rounds, rejected, st = 1, [], None
    while opts.reject != "none" and conv and not bad:
        st = _statistics_one(theta, X, f, used, opts)
        pick = int(choose_rejection(opts.reject, used, st["v_mm"], st["w"], st["sig_q"],
                                    st["sigma0_mm"], opts.tolerance_mm, opts.tolerance_k,
                                    gain=st["gain"], pick=opts.tolerance_pick)[0])
        if pick < 0:
            break
        used[0, pick] = False
        rejected.append(pick)
        st = None
        it, cv, bd, _, _ = _gauss_newton_one(theta, X, f, used, opts, False)
        iters += int(it[0])
        conv = bool(cv[0])
        bad |= bool(bd[0])
        rounds += 1
    if st is None:
        st = _statistics_one(theta, X, f, used, opts)
    no = np.zeros(1, bool)
    return _assemble(opts, X, mask, used, theta, st, np.array([conv]), np.array([bad]),
                     no, no, np.array([iters]), np.array([rounds]), first, reset,
                     restarted, [rejected], np.zeros(mask.shape, bool))


def _assemble(opts, X, mask, used, theta, st, conv, bad, few, nan_model, iters, rounds,
              first, reset, restarted, rejected, nan_points):
    """Reason codes, NaN for failed models and the derived arrays -> BatchSolution."""
    m = mask.shape[0]
    code = np.zeros(m, int)
    code[~conv] = 5
    code[bad] = 4
    code[~st["invertible"]] = 3
    code[few] = 2
    code[nan_model] = 1
    ok = code == 0
    theta = np.where(ok[:, None], theta, np.nan)
    cov = np.where(ok[:, None, None], st["cov"], np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        sig = np.sqrt(np.einsum("mii->mi", cov))
        corr = cov / (sig[:, :, None] * sig[:, None, :])
        off = np.abs(corr).reshape(m, 25)
        off[:, ::6] = 0.0                                   # the diagonal
        np.copyto(off, 0.0, where=~np.isfinite(off))
        max_corr = off.max(1)
    if m == 1 and opts.system == "independent":        # the latency path
        th = theta[0].tolist() if ok[0] else [0.0] * 5
        R_l = np.array([fast._soviet_rows(th[0], 0.0, th[1])[0]])
        R_r = np.array([fast._soviet_rows(th[2], th[3], th[4])[0]])
        b = np.array([[1.0, 0.0, 0.0]])
    else:
        R_l, R_r, b = geometry(np.where(ok[:, None], theta, 0.0), opts.system)
    nanm = ~ok
    R_l[nanm] = np.nan
    R_r[nanm] = np.nan
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    b[nanm] = np.nan
    fill = ~(mask & ok[:, None])
    v_mm = np.where(fill, np.nan, st["v_mm"])
    return BatchSolution(
        opts=opts, theta=theta, sigmas=sig, covariance=cov, correlation=corr, R_left=R_l,
        R_right=R_r, base_dir=b, ok=ok, converged=conv, reason_code=code, iterations=iters,
        rounds=rounds, used=used, mask=mask, residuals_mm=v_mm,
        sigma0_mm=np.where(ok, st["sigma0_mm"], np.nan),
        redundancy_numbers=np.where(fill, np.nan, st["r"]),
        w=np.where(fill, np.nan, st["w"]), mdb_mm=np.where(fill, np.nan, st["mdb_mm"]),
        first_iteration=first, reset=reset, restarted=restarted, rejected=rejected,
        nan_points=nan_points,
        cond=st["cond"], near_line=_near_line(X, used), max_corr=max_corr)


def solve_batch(xy_left_mm, xy_right_mm, f_mm, opts: ROOptions | None = None, mask=None,
                point_ids=None) -> list[ROResult]:
    """Relative orientation of a stack of models.

    Parameters
    ----------
    xy_left_mm, xy_right_mm : array_like, shape (m, n, 2), mm
        Image coordinates of the n (padded) common points, reduced to the principal point.
    f_mm : float or array_like, shape (m,)
    opts : ROOptions
    mask : array_like of bool, shape (m, n), optional
        False for padding (those rows may hold anything, NaN included).
    point_ids : sequence of str (n,) or sequence of m such sequences, optional

    Returns
    -------
    list of ROResult, one per model.  A model with NaN in a used coordinate, fewer than 5
    points, a singular normal matrix or no convergence comes back with ``ok = False`` and
    the reason.  :func:`solve_batch_arrays` gives the same as arrays.
    """
    sol = solve_batch_arrays(xy_left_mm, xy_right_mm, f_mm, opts, mask)
    return sol.results(point_ids)


def _ids_of(point_ids, i, n):
    if point_ids is None:
        return tuple(map(str, range(n)))
    if len(point_ids) and not isinstance(point_ids[0], str) and hasattr(point_ids[0], "__len__"):
        ids = tuple(str(p) for p in point_ids[i])
    else:
        ids = tuple(str(p) for p in point_ids)
    if len(ids) < n:
        ids = ids + tuple(str(j) for j in range(len(ids), n))
    return ids


def solve_pair(xy_left_mm, xy_right_mm, f_mm, opts: ROOptions | None = None,
               point_ids=None) -> ROResult:
    """Relative orientation of one stereo pair (the batch code with m = 1).

    Parameters
    ----------
    xy_left_mm, xy_right_mm : array_like, shape (n, 2), mm
        Common points, reduced to the principal point, in the same order.
    f_mm : float
    opts : ROOptions
    point_ids : sequence of str, shape (n,), optional
    """
    xl = np.asarray(xy_left_mm, float)
    xr = np.asarray(xy_right_mm, float)
    if xl.ndim != 2 or xl.shape[-1] != 2 or xl.shape != xr.shape:
        raise ValueError(f"xy_left_mm and xy_right_mm must both have shape (n, 2), got "
                         f"{xl.shape} and {xr.shape}")
    if point_ids is not None and len(point_ids) != len(xl):
        raise ValueError(f"{len(point_ids)} point ids for {len(xl)} points")
    opts = ROOptions() if opts is None else opts
    if kernel.applies(opts) and opts.init != "closed-form":
        res = _pair_kernel(xl, xr, f_mm, opts, point_ids)
        if res is not None:
            return res
    return solve_batch(xl[None], xr[None], f_mm, opts, point_ids=point_ids)[0]


def _pair_kernel(xl, xr, f_mm, opts, point_ids):
    """:func:`solve_pair` by the compiled kernel with the fewest calls (the latency path),
    or None where the first solution was suspect (then the batch path, which tries the
    other starts)."""
    f = float(f_mm)
    if not (f > 0 and math.isfinite(f)):
        raise ValueError("the camera constant f_mm must be finite and > 0")
    n = xl.shape[0]
    (nan_points, theta, used, first, sigmas, cov, corr, R_l, R_r, b, v_mm, red, w, mdb,
     scalars, rejected, ints, flags) = kernel.solve(
        np.concatenate((xl, xr), axis=1)[None], np.array([f]), np.ones((1, n), bool),
        np.zeros((1, 5)), opts, opts.init == "dorozhinsky", raw=True)
    code, iterations, rounds, n_rejected, n_used, n_mask = ints[0].tolist()
    ok, converged, reset, suspect = flags[0].tolist()
    if suspect:
        return None
    sigma0, cond, near_line, max_corr = scalars[0].tolist()
    ids = tuple(map(str, range(n))) if point_ids is None else tuple(map(str, point_ids))
    if code in (0, 3, 4):
        reason = REASONS[code]
    else:
        reason = _reason_text(code, ids, nan_points[0], n_mask, opts.max_iter)
    warnings = (_warning_list(n_used, near_line, cond, max_corr, False, iterations)
                if ok else [])
    th = theta[0]
    return _make_result(opts, ids, code, reason, warnings, n_used, th.tolist(),
                        sigmas[0].tolist(), first[0].tolist(), sigma0, iterations,
                        converged, reset, rounds, rejected[0, :n_rejected].tolist(),
                        (cov[0], corr[0], R_l[0], R_r[0], b[0], used[0], v_mm[0], th,
                         red[0], w[0], mdb[0]))
