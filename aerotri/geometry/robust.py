"""Robust scale, Huber's weight and the standard error of unit weight, once each.

* :func:`robust_scale`: ``1.4826 median |x - median x|`` (the median absolute deviation,
  scaled to be the standard deviation of a normal sample); with ``center=False`` the
  median of ``|x|`` itself, for quantities whose expectation is zero (residuals) or that
  are already absolute values (residual norms).
* :func:`huber_weight`: the reweighting factor of Huber's M-estimator, ``min(1, k / |t|)``
  of standardised residuals ``t``, with the tuning constant ``k`` a parameter: the
  adjustment's gtsam kernel uses :data:`HUBER_K_EFFICIENT` (1.345), the start-value fits
  (similarities of chaining and growing, resection) use :data:`HUBER_K_START` (2.0).
* :func:`sigma0`: ``sqrt(v' P v / r)``, NaN without redundancy.
"""

from __future__ import annotations

import numpy as np

MAD_TO_SIGMA = 1.4826
"""1 / Phi^-1(3/4): the median absolute deviation of a normal sample times this is its
standard deviation."""

HUBER_K_EFFICIENT = 1.345
"""Huber's k for 95 % efficiency under normal errors (Huber 1981): the adjustment's
M-estimator (:data:`aerotri.adjust.robust.KERNEL_K`), where the estimate is the result."""

HUBER_K_START = 2.0
"""Huber's k of the fits that only make start values (similarities of chaining and block
growing, resection): they down-weight clear outliers only and keep more of the good
points at full weight; the bundle that follows does the efficient estimate."""


def robust_scale(x, axis=None, *, center: bool = True):
    """Median-based standard deviation of a sample.

    Parameters
    ----------
    x : array_like
        Sample values (any unit; the result has the same unit).  No NaN: select the
        valid entries first.
    axis : int, optional
        Axis along which the median is taken (default: the whole array).
    center : bool
        True: ``1.4826 median |x - median x|`` (median absolute deviation).  False:
        ``1.4826 median |x|`` (deviations from a known zero, e.g. residuals).

    Returns
    -------
    float or ndarray
        A float when ``axis`` is None.
    """
    x = np.asarray(x, float)
    if center:
        x = x - np.median(x, axis=axis, keepdims=True)
    s = MAD_TO_SIGMA * np.median(np.abs(x), axis=axis)
    return float(s) if axis is None else s


def huber_weight(t, k: float):
    """Huber's reweighting factor of standardised residuals.

    Parameters
    ----------
    t : array_like, shape (...)
        Residuals divided by their scale (unitless).
    k : float
        Tuning constant, in units of the scale (:data:`HUBER_K_EFFICIENT`,
        :data:`HUBER_K_START`).

    Returns
    -------
    w : ndarray, shape (...)
        1 where ``|t| <= k``, ``k / |t|`` beyond: the weight times the residual's square is
        Huber's loss, linear in ``|t|`` outside ``k``.
    """
    a = np.abs(np.asarray(t, float))
    return np.where(a > k, k / np.maximum(a, 1e-300), 1.0)


def sigma0(vtpv, redundancy):
    """A-posteriori standard error of unit weight, ``sqrt(v' P v / r)``.

    Parameters
    ----------
    vtpv : array_like, shape (...)
        Weighted sum of squared residuals (chi-square), unitless when the weights are
        inverse variances.
    redundancy : array_like, shape (...)
        Number of observations minus unknowns.

    Returns
    -------
    float or ndarray, shape (...)
        NaN where the redundancy is not positive; a float for scalar input.
    """
    vtpv = np.asarray(vtpv, float)
    r = np.asarray(redundancy, float)
    pos = r > 0
    s = np.where(pos, np.sqrt(vtpv / np.where(pos, r, 1.0)), np.nan)
    return float(s) if s.ndim == 0 else s
