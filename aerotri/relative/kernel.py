"""The compiled LPI kernel (``_lpi.c``): availability and the call.

The kernel solves a stack of LPI models one model at a time in C, with the sequence and
formulas of the numpy engine (:mod:`aerotri.relative.solve`, :mod:`aerotri.relative.fast`):
Gauss-Newton with the Dorozhinsky reset, the plausibility check of the first solution,
statistics, rejection and re-solution.  A model whose first solution failed or is
implausible comes back flagged ``suspect`` and the caller solves it again by the numpy
engine, which tries the other starts.

The extension is built at install time where a C compiler is present (``setup.py``); it is
optional.  ``AEROTRI_KERNEL=numpy`` in the environment, or :func:`use` here, switches to the
numpy engine (for comparison; the results agree to rounding, see
``tests/relative/test_kernel.py``).
"""

from __future__ import annotations

import math
import os

import numpy as np

try:
    from aerotri.relative import _lpi
except ImportError:              # built without a C compiler: the numpy engine only
    _lpi = None

_SYSTEM = {"independent": 0, "dependent": 1}
_WEIGHTS = {"equal": 0, "antipov": 1, "propagated": 2}
_REJECT = {"none": 0, "tolerance": 1, "snooping": 2}
_PICK = {"deletion": 0, "largest": 1}

_enabled = _lpi is not None and os.environ.get("AEROTRI_KERNEL", "c") != "numpy"


def available() -> bool:
    """Whether the compiled kernel was built."""
    return _lpi is not None


def use(enabled: bool) -> bool:
    """Switch the compiled kernel on or off (off: the numpy engine); returns the previous
    setting.  Switching it on where it was not built raises RuntimeError."""
    global _enabled
    if enabled and _lpi is None:
        raise RuntimeError("the compiled LPI kernel was not built (no C compiler at install)")
    previous, _enabled = _enabled, bool(enabled)
    return previous


def engine() -> str:
    """"c" or "numpy": which engine solves LPI relative orientations now."""
    return "c" if _enabled else "numpy"


def applies(opts) -> bool:
    """Whether the kernel solves models with these options (any LPI options)."""
    return _enabled and opts.method == "lpi"


def solve(X, f, mask, theta, opts, dorozhinsky, raw=False):
    """Solve the models and assemble their results.

    Parameters
    ----------
    X : (m, n, 4) float array, mm (x_l, y_l, x_r, y_r), C-contiguous; a masked point with
        a non-finite coordinate fails its model (reason code 1), padding may hold anything
    f : (m,) float array, mm
    mask : (m, n) bool array, C-contiguous, the measured points
    theta : (m, 5) float array, the initial elements
    opts : ROOptions
    dorozhinsky : bool, apply the Dorozhinsky reset after the first iteration
    raw : bool, return the kernel's arrays as they are (the list in the order of
        ``_NAMES``: fewer calls for one model)

    Returns
    -------
    dict of arrays with the fields of :class:`aerotri.relative.solve.BatchSolution`
    (``theta``, ``used``, ``first_iteration``, ``sigmas``, ``covariance``, ``correlation``,
    ``R_left``, ``R_right``, ``base_dir``, ``residuals_mm``, ``redundancy_numbers``,
    ``w``, ``mdb_mm``, ``sigma0_mm``, ``cond``, ``near_line``, ``max_corr``,
    ``reason_code``, ``iterations``, ``rounds``, ``ok``, ``converged``, ``reset``,
    ``nan_points``), and ``suspect`` (m,) bool, ``rejected`` (m, n) int (point indices
    in rejection order, -1 padded), ``n_rejected``, ``n_used``, ``n_mask`` (m,) int.
    The rows of suspect models are unset.
    """
    m, n = mask.shape
    if opts.tolerance_mm is not None:
        tol_mode, tol_value = 1, float(opts.tolerance_mm)
    elif opts.tolerance_k is not None:
        tol_mode, tol_value = 2, float(opts.tolerance_k)
    else:
        tol_mode, tol_value = 0, 0.0
    theta = np.array(theta, float, order="C")
    out = [np.empty((m, n), bool), theta, np.empty((m, n), bool), np.empty((m, 5)), np.empty((m, 5)), np.empty((m, 5, 5)),
           np.empty((m, 5, 5)), np.empty((m, 3, 3)), np.empty((m, 3, 3)), np.empty((m, 3)),
           np.empty((m, n)), np.empty((m, n)), np.empty((m, n)), np.empty((m, n)),
           np.empty((m, 4)), np.empty((m, n), np.int64), np.empty((m, 6), np.int64),
           np.empty((m, 4), bool)]
    _lpi.solve(m, n, _SYSTEM[opts.system], _WEIGHTS[opts.weights], _REJECT[opts.reject],
               _PICK[opts.tolerance_pick], tol_mode, int(opts.max_iter), int(dorozhinsky),
               tol_value, float(opts.sigma_mm), float(opts.tol),
               math.radians(opts.threshold_deg), np.ascontiguousarray(X, float),
               np.ascontiguousarray(f, float), np.ascontiguousarray(mask, bool), *out)
    if raw:
        return out
    res = dict(zip(_NAMES, out))
    s, ints, flags = res.pop("scalars"), res.pop("ints"), res.pop("flags")
    res["sigma0_mm"], res["cond"], res["near_line"], res["max_corr"] = s.T
    (res["reason_code"], res["iterations"], res["rounds"], res["n_rejected"],
     res["n_used"], res["n_mask"]) = ints.T
    res["ok"], res["converged"], res["reset"], res["suspect"] = flags.T
    return res


_NAMES = ("nan_points", "theta", "used", "first_iteration", "sigmas", "covariance", "correlation",
          "R_left", "R_right", "base_dir", "residuals_mm", "redundancy_numbers", "w",
          "mdb_mm", "scalars", "rejected", "ints", "flags")
