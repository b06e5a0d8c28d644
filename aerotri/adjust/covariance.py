"""Predicted precision from gtsam's marginal covariances.

``gtsam.Marginals`` factors the information matrix of the graph linearised at the solution
(once, a Bayes tree) and answers each marginal from it.  The noise models are a-priori, so
the sigmas are a-priori predictions (sigma0 = 1); a robust kernel enters with its weights at
the solution.  The datum is defined by the control priors, so the covariances are those of
the ground coordinates under that datum (no free-network gauge).
"""

from __future__ import annotations

import numpy as np


def marginal_sigmas(graph, values, keys):
    """Standard deviations of ``Point3`` variables, shape (k, 3), metres.

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph
    values : gtsam.Values
        The solution.
    keys : sequence of int
        Point3 keys.

    Returns
    -------
    sigma : ndarray, shape (k, 3)
        sqrt of the diagonal of each 3x3 marginal covariance; NaN for all when gtsam cannot
        factor the system (indeterminate).
    cov : ndarray, shape (k, 3, 3)
    """
    import gtsam

    keys = list(keys)
    cov = np.full((len(keys), 3, 3), np.nan)
    if not keys:
        return np.zeros((0, 3)), cov
    try:
        marg = gtsam.Marginals(graph, values)
    except RuntimeError:
        return np.full((len(keys), 3), np.nan), cov
    for i, k in enumerate(keys):
        cov[i] = marg.marginalCovariance(k)
    sig = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0.0, None))
    return sig, cov
