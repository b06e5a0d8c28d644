"""Levenberg-Marquardt driven from Python, for factor graphs of ``gtsam.CustomFactor``s.

gtsam's own optimisers evaluate the graph on Values they hold in C++; every
``CustomFactor`` callback then receives a *copy* of the whole Values (pybind11 copies a
``const Values&`` it has no Python object for), so one evaluation of n factors over m
variables costs O(n m): 0.25 s per iteration for the 1,000 model points and 575
variables of sample area4, of which the callbacks themselves take 10 ms (measured with
``perf``: ``gtsam::Values::Values`` under ``CustomFactor::unwhitenedError``).  Called from
Python, ``graph.linearize(values)`` and ``graph.error(values)`` hand the callbacks the
Values Python already owns, without a copy.  This module runs gtsam's Levenberg-Marquardt
iteration with those calls: the linear systems are gtsam's (``GaussianFactorGraph``
eliminated multifrontally in the given ordering), the damping, the step acceptance and
the stopping rule gtsam's defaults (``LevenbergMarquardtParams``: lambda starts at 1e-5,
factor 10, upper bound 1e5, a step is taken when its model fidelity exceeds 1e-3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LAMBDA_INITIAL = 1e-5
LAMBDA_FACTOR = 10.0
LAMBDA_UPPER = 1e5
MIN_MODEL_FIDELITY = 1e-3
DAMPINGS = ("gtsam", "marquardt")
"""``gtsam``: ``lambda I`` with lambda divided or multiplied by 10 (gtsam's defaults).
``marquardt``: ``lambda diag(A^T A)`` (the diagonal clamped to [1e-6, 1e32], as Ceres'
``min/max_lm_diagonal``) with Nielsen's update (on a step, lambda times ``max(1/3,
1 - (2 rho - 1)^3)``, rho the gain ratio; on a failure times nu, nu doubled): Ceres'
Levenberg-Marquardt, starting at lambda 1e-4 (its trust radius 1e4).  Measured on BAL's
Ladybug with BAL's camera free (--calibrate bal): gtsam's schedule steps a point through
two cameras at iteration 4 and stops at 15,450 px^2 (18.7 % above Ceres); Marquardt's
diagonal with factors of 10 creeps (13,487 px^2 after 50 iterations); this one reaches
Ceres' 13,014 px^2 to 1e-6 and converges in 92 iterations (docs/adjustment.md)."""
MARQUARDT_LAMBDA_INITIAL = 1e-4
DIAGONAL_CLAMP = (1e-6, 1e32)


@dataclass(frozen=True)
class LMRun:
    """The outcome: ``values`` (gtsam.Values), ``iterations``, error before and after."""

    values: object
    iterations: int
    initial_error: float
    final_error: float


def _hessian_diagonal(lin, dims) -> dict:
    """Diagonal of ``A^T A`` of the linearised graph, per key (from its sparse Jacobian,
    whose columns follow the sorted keys)."""
    i_j_v = lin.sparseJacobian_()
    j, v = i_j_v[1].astype(np.int64) - 1, i_j_v[2]
    keys = sorted(dims)
    start = np.concatenate([[0], np.cumsum([dims[k] for k in keys])])
    n = int(start[-1])
    m = j < n                                     # the last column is the right-hand side
    diag = np.clip(np.bincount(j[m], v[m] ** 2, minlength=n), *DIAGONAL_CLAMP)
    return {k: diag[start[a]:start[a + 1]] for a, k in enumerate(keys)}


def levenberg_marquardt(graph, values, ordering, *, max_iter: int = 50,
                        rel_tol: float = 1e-10, abs_tol: float = 1e-12,
                        damping: str = "gtsam") -> LMRun:
    """Minimise ``graph.error`` from ``values`` (gtsam's LM iteration, driven from Python).

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph
    values : gtsam.Values
        Start values (not modified).
    ordering : gtsam.Ordering
        Elimination ordering of the linear systems.
    max_iter : int
        Most iterations; ``iterations == max_iter`` means it stopped there unconverged.
        As in gtsam, an iteration counts when it takes a step.
    rel_tol, abs_tol : float
        Stop when an iteration lowers the error by less than ``rel_tol`` relative or
        ``abs_tol`` absolute (gtsam's ``checkConvergence``).
    damping : {"gtsam", "marquardt"}
        The damping and its schedule (:data:`DAMPINGS`).

    Returns
    -------
    LMRun
    """
    import gtsam

    zero = values.zeroVectors()
    dims = {int(k): len(zero.at(k)) for k in values.keys()}
    unit = {d: gtsam.noiseModel.Unit.Create(d) for d in set(dims.values())}
    eye = {d: np.eye(d) for d in unit}
    if damping not in DAMPINGS:
        raise ValueError(f"damping {damping!r}; valid: {', '.join(DAMPINGS)}")
    marquardt = damping == "marquardt"
    err0 = err = float(graph.error(values))
    lam = MARQUARDT_LAMBDA_INITIAL if marquardt else LAMBDA_INITIAL
    nu = 2.0
    it = 0
    while it < max_iter and err > 0.0:
        lin = graph.linearize(values)
        lin_err0 = float(lin.error(zero))       # 0.5 |b|^2 of the whitened system
        scale = _hessian_diagonal(lin, dims) if marquardt else None
        new, new_err = values, err
        while True:
            damped = lin.clone()
            root = np.sqrt(lam)
            for k, d in dims.items():
                # the damping 0.5 lambda |D delta|^2: a unit-noise row block per key
                rows = root * (np.diag(np.sqrt(scale[k])) if marquardt else eye[d])
                damped.add(k, rows, np.zeros(d), unit[d])
            try:
                delta = damped.optimize(ordering)
            except RuntimeError:                  # indeterminate: damp more
                delta = None
            lin_change = -1.0 if delta is None else lin_err0 - float(lin.error(delta))
            if lin_change >= 0:
                trial = values.retract(delta)
                trial_err = float(graph.error(trial))
                change = err - trial_err
                # a step counts when the linear cost decreases and the nonlinear one
                # follows it (model fidelity); otherwise damp more, or stop when the
                # change is below the relative tolerance (gtsam's tryLambda)
                if (lin_change > np.finfo(float).eps * lin_err0 and np.isfinite(trial_err)
                        and change / lin_change > MIN_MODEL_FIDELITY):
                    new, new_err = trial, trial_err
                    if marquardt:               # Nielsen: by the gain ratio
                        lam *= max(1.0 / 3.0, 1.0 - (2.0 * change / lin_change - 1.0) ** 3)
                        nu = 2.0
                    else:
                        lam /= LAMBDA_FACTOR
                    break
                if abs(change) < rel_tol * err:
                    break
            if marquardt:
                lam *= nu
                nu *= 2.0
            else:
                lam *= LAMBDA_FACTOR
            if lam >= LAMBDA_UPPER:
                break                             # no step lowers the error
        if new is values:
            break              # no step taken (gtsam does not count such an iteration)
        it += 1
        decrease = err - new_err
        values, err, prev = new, new_err, err
        if decrease <= abs_tol or decrease <= rel_tol * prev:
            break
    return LMRun(values, it, err0, err)
