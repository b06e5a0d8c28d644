"""Independent reference computations shared by tests (never used by aerotri itself)."""

from __future__ import annotations

import numpy as np


def similarity_fit(src, dst):
    """Least-squares 3D similarity src -> dst with equal weights, by Umeyama's closed form.

    Parameters
    ----------
    src, dst : ndarray, shape (n, 3)

    Returns
    -------
    callable mapping points (k, 3) of the src frame into the dst frame.
    """
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(a))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / np.mean(np.sum(a ** 2, 1))
    return lambda p: md + s * (np.asarray(p) - ms) @ R.T
