"""Robust kernels and the adjust-then-reject rule (shared by both adjustment methods).

Two tools against blunders:

* an M-estimator on every observation factor (``noiseModel.Robust``): ``huber`` (quadratic
  inside k = 1.345, linear outside) or ``cauchy`` (k = 2.3849); both at 95 % efficiency for
  Gaussian data.  The kernel acts on the whitened residual, i.e. in units of sigma.
* an adjust-then-reject loop: after each adjustment the observation with the largest
  normalised residual ``w = |v| / (sigma sqrt(r_i))`` above ``threshold`` is removed, one per
  point and round, and the block is adjusted again (Pope's tau: w is divided by the
  a-posteriori sigma0 when that exceeds 1).  ``r_i`` is the redundancy number of
  the component.  The exact ones need the full covariance of the residuals, which gtsam
  does not give cheaply; :func:`local_redundancy` computes them from the point's own
  normal equations (photos or models held fixed: the hat matrix of the point's
  intersection), then scales them so that they sum to the redundancy of the whole
  adjustment.  This is what tells a blunder along the base (absorbed in part by the
  point's height) from the good rays of the same point.
"""

from __future__ import annotations

import numpy as np

from aerotri.geometry.robust import HUBER_K_EFFICIENT

ROBUST_KERNELS = ("none", "huber", "cauchy")
KERNEL_K = {"huber": HUBER_K_EFFICIENT, "cauchy": 2.3849}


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


def local_redundancy(A_whitened, point_idx, n_points: int, redundancy: int,
                     prior_information=None):
    """Redundancy numbers of the observation components, point by point.

    Parameters
    ----------
    A_whitened : ndarray, shape (n, d, 3)
        Whitened Jacobian of each observation (d components) with respect to its point.
    point_idx : ndarray of int, shape (n,)
    n_points : int
    redundancy : int
        Redundancy of the whole adjustment (the local numbers are scaled to sum to it).
    prior_information : ndarray, shape (n_points, 3, 3), optional
        Information of control priors on the points.

    Returns
    -------
    r : ndarray, shape (n, d), in (0, 1]
        ``1 - diag(A (N_j)^-1 A^T)`` with ``N_j`` the point's normal matrix.
    """
    A = np.asarray(A_whitened, float)
    P = np.zeros((n_points, 3, 3)) if prior_information is None else \
        np.asarray(prior_information, float)
    N = _sum_per_point(P, point_idx, np.einsum("nki,nkj->nij", A, A))
    N += np.eye(3) * 1e-12 * np.trace(N, axis1=1, axis2=2)[:, None, None].clip(1e-30)
    Ninv = np.linalg.inv(N)
    h = np.einsum("nki,nij,nkj->nk", A, Ninv[point_idx], A)
    r = np.clip(1.0 - h, 0.0, 1.0)
    total = r.sum()
    if total > 0 and redundancy > 0:
        r = r * min(redundancy / total, 1.0)
    return np.clip(r, 1e-3, 1.0)


def _sum_per_point(start, point_idx, terms):
    """``np.add.at(start.copy(), point_idx, terms)`` for (m, 3, 3) ``start`` and (n, 3, 3)
    ``terms`` by one ``bincount`` per entry: each bin adds its weights in array order from
    zero, so putting ``start`` first gives the same sums, bit for bit, as ``add.at``'s
    sequential updates (which take ~0.25 s per call at 570,000 observations)."""
    m = len(start)
    idx = np.concatenate([np.arange(m), np.asarray(point_idx, np.int64)])
    w = np.concatenate([start.reshape(m, 9), terms.reshape(-1, 9)])
    out = np.empty((m, 9))
    for e in range(9):
        out[:, e] = np.bincount(idx, weights=w[:, e], minlength=m)
    return out.reshape(m, 3, 3)


def normalised_residuals(v_whitened, r):
    """Normalised residual of each observation, ``max_d |v| / sqrt(r)``, shape (n,).

    Parameters
    ----------
    v_whitened : ndarray, shape (n, d)
        Residuals divided by their a-priori sigma.
    r : ndarray, shape (n, d)
        Redundancy numbers (:func:`local_redundancy`).
    """
    v = np.asarray(v_whitened, float)
    return np.max(np.abs(v) / np.sqrt(np.asarray(r, float)), axis=1)


def worst_per_point(w, point_idx, active, threshold: float, group_idx=None,
                    ratio: float = 0.5):
    """Observations to reject this round.

    A blunder pulls the photo (or model) it is on, so its neighbours' residuals grow too.
    Rejecting only the largest is safe but slow when there are many blunders; we reject,
    per round, the observations whose ``w`` exceeds ``threshold`` and ``ratio`` times the
    largest ``w``, at most one per point and one per photo (or model).

    Parameters
    ----------
    w : ndarray, shape (n,)
    point_idx : ndarray of int, shape (n,)
    active : ndarray of bool, shape (n,)
        Observations still in the adjustment.
    threshold : float
    group_idx : ndarray of int, shape (n,), optional
        Photo (or model) of each observation.
    ratio : float

    Returns
    -------
    rows : ndarray of int
        Rows to reject, ascending.
    """
    w = np.where(active, w, -np.inf)
    if not np.any(np.isfinite(w)):
        return np.zeros(0, int)
    cut = max(threshold, ratio * float(np.max(w)))
    cand = np.flatnonzero(w > cut)
    if cand.size == 0:
        return cand
    order = cand[np.argsort(-w[cand], kind="stable")]
    _, first = np.unique(point_idx[order], return_index=True)
    order = order[np.sort(first)]
    if group_idx is not None:
        _, first = np.unique(np.asarray(group_idx)[order], return_index=True)
        order = order[np.sort(first)]
    return np.sort(order)



def second_largest_per_point(w, point_idx, active, n_points: int):
    """Largest and second-largest ``w`` of the active observations of every point.

    Returns
    -------
    first, second : ndarray, shape (n_points,)
        ``-inf`` where a point has fewer active observations.
    """
    w = np.where(active, np.nan_to_num(w, nan=-np.inf), -np.inf)
    idx = np.asarray(point_idx, np.int64)
    order = np.lexsort((-w, idx))
    srt_idx, srt_w = idx[order], w[order]
    start = np.searchsorted(srt_idx, np.arange(n_points))
    end = np.searchsorted(srt_idx, np.arange(n_points), side="right")
    first = np.full(n_points, -np.inf)
    second = np.full(n_points, -np.inf)
    has1, has2 = end > start, end > start + 1
    first[has1] = srt_w[start[has1]]
    second[has2] = srt_w[start[has2] + 1]
    return first, second


def unlocalisable(rows, w, point_idx, active, n_points: int, ratio: float,
                  max_rays: int = 3, eligible=None):
    """Rows of the points whose blunder cannot be assigned to one ray: of ``rows`` (one
    per point, to be rejected), those on a point with at most ``max_rays`` active rays
    whose second-largest ``w`` reaches ``ratio`` times the largest.

    A point on three rays of one strip has a single redundancy along the base: a blunder
    in x shows with the same ``w`` on all three rays, and the snooping picks one by the
    noise; when it picks a good one the blunder stays, on two rays that cannot show it
    (issue 23: the masking of a 3-ray point at 3 % blunders).  Such a point is taken out
    whole, as a point on two rays is.

    Returns
    -------
    ndarray of int
        Every active row of those points (ascending).
    """
    rows = np.asarray(rows, np.int64)
    if rows.size == 0:
        return rows
    idx = np.asarray(point_idx, np.int64)
    first, second = second_largest_per_point(w, idx, active, n_points)
    nrays = np.bincount(idx[active], minlength=n_points)
    j = idx[rows]
    amb = (nrays[j] <= max_rays) & (nrays[j] >= 3) & np.isfinite(second[j]) \
        & (second[j] >= ratio * first[j])
    if eligible is not None:
        amb &= np.asarray(eligible, bool)[rows]
    pts = np.zeros(n_points, bool)
    pts[j[amb]] = True
    return np.flatnonzero(active & pts[idx])
