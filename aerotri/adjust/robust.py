"""Robust kernels and the adjust-then-reject rule (shared by both adjustment methods).

Two tools against blunders:

* an M-estimator on every observation factor (``noiseModel.Robust``): ``huber`` (quadratic
  inside k = 1.345, linear outside) or ``cauchy`` (k = 2.3849); both at 95 % efficiency for
  Gaussian data.  The kernel acts on the whitened residual, i.e. in units of sigma.
* an adjust-then-reject loop: after each adjustment the observation with the largest
  normalised residual ``w = |v| / (sigma sqrt(r))`` above ``threshold`` is removed, one per
  point and round, and the block is adjusted again.  ``r`` is the mean redundancy number
  (redundancy / number of observation components) -- the per-observation redundancy
  numbers would need the full covariance of the residuals, which gtsam does not give
  cheaply; the mean is exact for a homogeneous network and a fair approximation in a
  block, and it is stated in the report.
"""

from __future__ import annotations

import numpy as np

ROBUST_KERNELS = ("none", "huber", "cauchy")
KERNEL_K = {"huber": 1.345, "cauchy": 2.3849}


def robustify(noise, kind: str):
    """Wrap a gtsam noise model in the chosen M-estimator (``none`` returns it unchanged)."""
    if kind == "none":
        return noise
    import gtsam

    est = gtsam.noiseModel.mEstimator
    if kind == "huber":
        m = est.Huber.Create(KERNEL_K["huber"])
    elif kind == "cauchy":
        m = est.Cauchy.Create(KERNEL_K["cauchy"])
    else:
        raise ValueError(f"unknown robust kernel {kind!r}; valid: {', '.join(ROBUST_KERNELS)}")
    return gtsam.noiseModel.Robust.Create(m, noise)


def normalised_residuals(v_whitened, redundancy: int):
    """Normalised residual of each observation.

    Parameters
    ----------
    v_whitened : ndarray, shape (n, d)
        Residuals divided by their a-priori sigma (d components per observation).
    redundancy : int
        Degrees of freedom of the adjustment.

    Returns
    -------
    w : ndarray, shape (n,)
        ``max_d |v| / sqrt(r_mean)`` with ``r_mean = redundancy / (n d)``.
    """
    v = np.asarray(v_whitened, float)
    if v.ndim == 1:
        v = v[:, None]
    n_comp = v.size
    r_mean = redundancy / n_comp if n_comp and redundancy > 0 else 1.0
    r_mean = min(max(r_mean, 1e-3), 1.0)
    return np.max(np.abs(v), axis=1) / np.sqrt(r_mean)


def worst_per_point(w, point_idx, active, threshold: float):
    """Observations to reject this round: w above threshold, the largest of its point.

    Parameters
    ----------
    w : ndarray, shape (n,)
    point_idx : ndarray of int, shape (n,)
    active : ndarray of bool, shape (n,)
        Observations still in the adjustment.
    threshold : float

    Returns
    -------
    rows : ndarray of int
        Rows to reject (at most one per point).
    """
    w = np.where(active, w, -np.inf)
    cand = np.flatnonzero(w > threshold)
    if cand.size == 0:
        return cand
    order = cand[np.argsort(-w[cand], kind="stable")]
    _, first = np.unique(point_idx[order], return_index=True)
    return np.sort(order[first])
