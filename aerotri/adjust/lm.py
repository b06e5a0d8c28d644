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


@dataclass(frozen=True)
class LMRun:
    """The outcome: ``values`` (gtsam.Values), ``iterations``, error before and after."""

    values: object
    iterations: int
    initial_error: float
    final_error: float


def levenberg_marquardt(graph, values, ordering, *, max_iter: int = 50,
                        rel_tol: float = 1e-10, abs_tol: float = 1e-12) -> LMRun:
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

    Returns
    -------
    LMRun
    """
    import gtsam

    zero = values.zeroVectors()
    dims = {int(k): len(zero.at(k)) for k in values.keys()}
    unit = {d: gtsam.noiseModel.Unit.Create(d) for d in set(dims.values())}
    eye = {d: np.eye(d) for d in unit}
    err0 = err = float(graph.error(values))
    lam = LAMBDA_INITIAL
    it = 0
    while it < max_iter and err > 0.0:
        lin = graph.linearize(values)
        lin_err0 = float(lin.error(zero))       # 0.5 |b|^2 of the whitened system
        new, new_err = values, err
        while True:
            damped = lin.clone()
            root = np.sqrt(lam)
            for k, d in dims.items():
                # Marquardt's damping 0.5 lambda |delta|^2: a unit-noise row block per key
                damped.add(k, root * eye[d], np.zeros(d), unit[d])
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
                    lam /= LAMBDA_FACTOR
                    break
                if abs(change) < rel_tol * err:
                    break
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
