"""Initial values of the elements.

* ``zero``: all elements 0.
* ``dorozhinsky`` (the author's strategy): start from zero, do one iteration; if no
  element exceeds the threshold (5 deg; b_y, b_z count as the angles atan(b)) go on;
  otherwise set every element to zero except the largest one, or except the two swings
  together when both are comparable (the smaller >= half the larger) and both exceed
  twice every other element, and iterate on from there.  The "two swings" are
  (kappa_l, kappa_r) in the 1st system and (kappa_r, b_y) in the 2nd, where the left
  swing shows as the base direction b_y = -tan(kappa_l).  Applied in
  :func:`aerotri.relative.solve.solve_batch` after the first iteration
  (:func:`dorozhinsky_reset`).
* ``closed-form`` (beyond the paper): two direct estimates, of which the one with the
  smaller sum of squared y-parallaxes is kept:
  (a) the essential matrix from the linear 8-point algorithm on the rays (x/f, y/f, -1)
      (needs >= 8 points and relief: a flat scene makes it degenerate), singular values
      forced to (1, 1, 0), decomposed into the rotation and base whose rays intersect in
      front of both photos (most points), with the base sign b_x > 0;
  (b) a 2-D similarity z_l = a z_r + t between the two images (complex coordinates),
      exact for vertical photos of flat ground: kappa_r - kappa_l = arg(a),
      kappa_l = -arg(t), tilts 0.  This is the fallback below 8 points.
  Both are converted to the chosen system (:mod:`aerotri.relative.elements`), and each is
  also refined by one linear least-squares solve of the small-angle equation (11) on the
  images rectified with it (:func:`linear_refinement`: the tilts left once the swings
  are known are small, so (11) is then a direct linear estimate); of these four
  candidates the one with the smallest sum of squared y-parallaxes is the start.  The
  iteration counts reported are those of the chosen method after this start.
"""

from __future__ import annotations

import numpy as np

from aerotri.geometry.rotations import matrix_to_soviet
from aerotri.relative import lpi, small_angle
from aerotri.relative.common import normal_columns, solve_columns
from aerotri.relative.elements import convert

INITS = ("zero", "dorozhinsky", "closed-form")
THRESHOLD_DEG = 5.0
RESET_PAIR_RATIO = 0.5
"""The reset keeps the pair of swings (kappa_l, kappa_r; in the 2nd system kappa_r and
b_y) when the smaller is at least this fraction of the larger ..."""
RESET_PAIR_DOMINANCE = 2.0
"""... and more than this many times every other element; else only the largest."""


def angle_equivalents(theta, system):
    """Elements as angles (radians): b_y, b_z -> atan(b)."""
    a = np.array(theta, float)
    if system == "dependent":
        a[..., 3:] = np.arctan(a[..., 3:])
    return a


def dorozhinsky_reset(theta, system, threshold_rad=THRESHOLD_DEG * np.pi / 180.0):
    """The author's rule applied to first-iteration values theta (m, 5).

    Returns the new starting values (m, 5) and which models were reset (m,).
    """
    a = np.abs(angle_equivalents(theta, system))
    reset = np.max(a, axis=1) > threshold_rad
    pair = (1, 4) if system == "independent" else (2, 3)
    others = [i for i in range(5) if i not in pair]
    p_big = np.maximum(a[:, pair[0]], a[:, pair[1]])
    p_small = np.minimum(a[:, pair[0]], a[:, pair[1]])
    rest = np.max(a[:, others], axis=1)
    keep_pair = (p_small >= RESET_PAIR_RATIO * p_big) & (p_small > RESET_PAIR_DOMINANCE * rest)
    keep = np.zeros_like(a, bool)
    keep[np.arange(len(a)), np.argmax(a, axis=1)] = True
    keep[keep_pair] = False
    keep[np.ix_(keep_pair, pair)] = True
    new = np.where(keep, theta, 0.0)
    return np.where(reset[:, None], new, theta), reset


def similarity_estimate(X, used):
    """1st-system elements (m, 5) from a 2-D similarity between the images."""
    w = used.astype(float)
    cnt = np.maximum(w.sum(1), 1.0)
    zl = X[..., 0] + 1j * X[..., 1]
    zr = X[..., 2] + 1j * X[..., 3]
    zl = np.where(used, zl, 0.0)
    zr = np.where(used, zr, 0.0)
    ml = (w * zl).sum(1) / cnt
    mr = (w * zr).sum(1) / cnt
    dl = (zl - ml[:, None]) * w
    dr = (zr - mr[:, None]) * w
    a = (dl * np.conj(dr)).sum(1) / np.maximum((np.abs(dr) ** 2).sum(1), 1e-300)
    t = ml - a * mr
    kappa_l = -np.angle(t)
    kappa_r = kappa_l + np.angle(a)
    z = np.zeros_like(kappa_l)
    return np.stack([z, kappa_l, z, z, np.angle(np.exp(1j * kappa_r))], -1)


def essential_estimate(X, f, used):
    """Dependent-system elements (m, 5) from the normalised 8-point essential matrix, and
    a flag of the models where the estimate exists (>= 8 points, a valid decomposition).

    The rays (-x/f, -y/f, 1) of each image are centred and scaled to a mean distance of
    sqrt(2) (Hartley's normalisation) before the linear solve, and transformed back."""
    m, n = used.shape
    w = used.astype(float)
    cnt = np.maximum(w.sum(1), 1.0)[:, None]

    def normaliser(x, y):
        mx = (x * w).sum(1, keepdims=True) / cnt
        my = (y * w).sum(1, keepdims=True) / cnt
        d = (np.sqrt((x - mx) ** 2 + (y - my) ** 2) * w).sum(1, keepdims=True) / cnt
        s = np.sqrt(2.0) / np.maximum(d, 1e-300)
        Tn = np.zeros((m, 3, 3))
        Tn[:, 0, 0] = Tn[:, 1, 1] = s[:, 0]
        Tn[:, 0, 2] = -s[:, 0] * mx[:, 0]
        Tn[:, 1, 2] = -s[:, 0] * my[:, 0]
        Tn[:, 2, 2] = 1.0
        return Tn, np.stack([(x - mx) * s, (y - my) * s, np.ones_like(x)], -1)

    # homogeneous image rays h = (-x/f, -y/f, 1) = -(x, y, -f)/f: same epipolar constraint
    Tl, hl = normaliser(-X[..., 0] / f, -X[..., 1] / f)
    Tr, hr = normaliser(-X[..., 2] / f, -X[..., 3] / f)
    D = (hl[..., :, None] * hr[..., None, :]).reshape(m, n, 9) * used[..., None]
    ok = used.sum(1) >= 8
    # null vector of D = eigenvector of the smallest eigenvalue of D^T D (9 x 9; the
    # normalisation keeps its conditioning acceptable), by shifted inverse iteration
    # (batched solves are much faster than batched eigh)
    A = np.swapaxes(D, 1, 2) @ D
    tr = np.einsum("mii->m", A)
    A = A + (1e-12 * np.maximum(tr, 1e-300))[:, None, None] * np.eye(9)
    e = np.full((m, 9), 1.0 / 3.0)
    try:
        for _ in range(4):
            e = np.linalg.solve(A, e[..., None])[..., 0]
            e = e / np.linalg.norm(e, axis=1, keepdims=True)
    except np.linalg.LinAlgError:
        e = np.linalg.eigh(A)[1][:, :, 0]
    En = e.reshape(m, 3, 3)
    E = np.swapaxes(Tl, -1, -2) @ En @ Tr
    rl = np.stack([X[..., 0] / f, X[..., 1] / f, -np.ones_like(X[..., 0])], -1)
    rr = np.stack([X[..., 2] / f, X[..., 3] / f, -np.ones_like(X[..., 0])], -1)
    U, _, Vt = np.linalg.svd(E)
    U = U * np.sign(np.linalg.det(U))[:, None, None]
    Vt = Vt * np.sign(np.linalg.det(Vt))[:, None, None]
    W = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    # E ~ [b]x R with rl^T E rr = 0: b ~ +-U[:, :, 2] (b_x > 0 chosen), R = U W Vt or
    # U W^T Vt, whichever puts most points in front of both photos
    b = U[:, :, 2] * np.where(U[:, 0, 2] < 0, -1.0, 1.0)[:, None]
    best = np.full(m, -1)
    best_count = np.full(m, -1)
    cands = []
    for k, Wk in enumerate((W, W.T)):
        R = U @ Wk @ Vt
        ur = np.einsum("mij,mnj->mni", R, rr)
        c = np.cross(rl, ur)
        cc = np.maximum(np.einsum("mni,mni->mn", c, c), 1e-300)
        lam = np.einsum("mni,mni->mn", np.cross(b[:, None, :], ur), c) / cc
        mu = np.einsum("mni,mni->mn", np.cross(b[:, None, :], rl), c) / cc
        count = ((lam > 0) & (mu > 0) & used).sum(1)
        better = count > best_count
        best[better] = k
        best_count[better] = count[better]
        cands.append(R)
    R = np.where((best == 0)[:, None, None], cands[0], cands[1])
    awk = matrix_to_soviet(R)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta2 = np.column_stack([awk, b[:, 1] / b[:, 0], b[:, 2] / b[:, 0]])
    ok &= (best_count > used.sum(1) / 2) & np.all(np.isfinite(theta2), 1) & (b[:, 0] > 0.1)
    return np.where(ok[:, None], theta2, 0.0), ok


def linear_refinement(theta, X, f, used, system):
    """One linear least-squares solve of the small-angle equation (11) on the images
    rectified with ``theta`` (equal weights): the direct estimate of the remaining small
    tilts once the large swings are known."""
    phi, J = small_angle.residual_jacobian(theta, X, f, system)
    phi = np.where(used, phi, 0.0)
    cols = [np.where(used, J[..., i], 0.0) for i in range(5)]
    delta = -solve_columns(*normal_columns(cols, 1.0, phi))
    delta[~np.all(np.isfinite(delta), 1)] = 0.0
    return small_angle.update(theta, delta, system)


def closed_form(X, f, used, system):
    """Closed-form initial values (m, 5) in ``system``; see the module docstring."""
    sim1 = similarity_estimate(X, used)
    sim = convert(sim1, "independent", system) if system == "dependent" else sim1
    ess2, ok = essential_estimate(X, f, used)
    ess = convert(ess2, "dependent", system) if system == "independent" else ess2
    ess = np.where(ok[:, None] & np.isfinite(ess), ess, sim)

    def cost(theta):
        phi = lpi.residual(theta, X, f, system)
        return np.where(used & np.isfinite(phi), phi * phi, 0.0).sum(1) + np.where(
            np.all(np.isfinite(theta), 1), 0.0, np.inf)

    cands = [sim, ess, linear_refinement(sim, X, f, used, system),
             linear_refinement(ess, X, f, used, system)]
    costs = np.stack([cost(c) for c in cands], 0)
    best = np.argmin(np.where(np.isfinite(costs), costs, np.inf), 0)
    return np.stack(cands, 0)[best, np.arange(len(best))]
