"""Reference computations and helpers shared by tests (never used by aerotri itself)."""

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


# -- simulated blocks ----------------------------------------------------------------------

EXACT = {"sigma_mm": 0.0, "k1_per_mm2": 0.0, "film_affinity": 0.0, "film_shear": 0.0,
         "film_sigma": 0.0, "blunder_rate": 0.0}
"""SimulationConfig overrides that make a simulated block error-free."""


def files_of(d):
    """Relative paths of every file below a directory, sorted."""
    from pathlib import Path

    d = Path(d)
    return sorted(p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file())


def same_bytes(a, b) -> bool:
    """Two directories hold the same files with the same bytes."""
    import filecmp
    from pathlib import Path

    a, b = Path(a), Path(b)
    fa, fb = files_of(a), files_of(b)
    return fa == fb and all(filecmp.cmp(a / f, b / f, shallow=False) for f in fa)
