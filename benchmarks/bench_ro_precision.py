"""Relative orientation: empirical RMSE of aerotri's lpi against the Cramer-Rao bound.

The bound is computed for every pair from the Fisher information of the image
observations: the four coordinates (x_l, y_l, x_r, y_r) of every point, each with sigma,
as functions of the five 1st-system elements (alpha_l, kappa_l, alpha_r, omega_r,
kappa_r) and of the point's model coordinates (nuisance, eliminated by the Schur
complement):

    I = sum_j  A_j^T A_j - A_j^T B_j (B_j^T B_j)^-1 B_j^T A_j,   over sigma^2,

with A_j (4, 5) and B_j (4, 3) the Jacobians of the projections (central differences) at
the true elements and true model points; the bound is I^-1.  As a check the script also
computes the propagated-weight normal matrix of the coplanarity condition (one condition
per point, weight 1 / (sigma^2 |dF/dobs|^2)), which must be the same matrix, and prints the
largest relative difference.

The truth in element form comes from the true rotations and base through aerotri's
conversion functions (``matrix_to_soviet``, ``dependent_to_independent``), not from the
solver.  The empirical RMSE is that of ``solve_batch`` (lpi, propagated weights, tolerance
rejection) over the noisy pairs; the same pairs are solved with rejection off as well, to
separate the estimator from the rejection.  ratio = RMSE / sqrt(mean CRB); norm = RMS of
error / own-pair bound (1 at the bound).  With N pairs the 95 % band of a ratio that is 1
is about 1 +- 1.96 / sqrt(2 N) (4.4 % at N = 1000).

Run:  python benchmarks/bench_ro_precision.py [--pairs 1000]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from common import header, table, time_runs

ARCSEC = np.degrees(1.0) * 3600.0


def true_elements(R_rel, b_left):
    """1st-system elements (m, 5) of the true relative orientation.

    R_rel : (m, 3, 3) right photo -> left photo frame; b_left : (m, 3) base in the left
    photo frame."""
    from aerotri.relative import dependent_to_independent, matrix_to_soviet

    awk = matrix_to_soviet(R_rel)
    th2 = np.column_stack([awk, b_left[:, 1] / b_left[:, 0], b_left[:, 2] / b_left[:, 0]])
    return dependent_to_independent(th2)


def _project(theta, X, f):
    """Image coordinates (m, n, 4) = (x_l, y_l, x_r, y_r) of model points X (m, n, 3)
    under 1st-system elements theta (m, 5); base (1, 0, 0)."""
    from aerotri.relative.elements import geometry

    R_l, R_r, b = geometry(theta, "independent")
    vl = np.einsum("mji,mnj->mni", R_l, X)
    vr = np.einsum("mji,mnj->mni", R_r, X - b[:, None, :])
    return np.concatenate([-f * vl[..., :2] / vl[..., 2:], -f * vr[..., :2] / vr[..., 2:]], -1)


def model_points(theta, xl, xr, f):
    """True model points (m, n, 3) by intersecting the noise-free rays (mid-point of the
    shortest segment between the two rays; exact when the rays meet)."""
    from aerotri.relative.elements import geometry

    R_l, R_r, b = geometry(theta, "independent")
    ones = np.full(xl.shape[:-1] + (1,), -f)
    dl = np.einsum("mij,mnj->mni", R_l, np.concatenate([xl, ones], -1))
    dr = np.einsum("mij,mnj->mni", R_r, np.concatenate([xr, ones], -1))
    # solve s dl - t dr = b for s, t (least squares)
    a11 = np.sum(dl * dl, -1)
    a12 = -np.sum(dl * dr, -1)
    a22 = np.sum(dr * dr, -1)
    r1 = np.einsum("mni,mi->mn", dl, b)
    r2 = -np.einsum("mni,mi->mn", dr, b)
    det = a11 * a22 - a12 * a12
    s = (a22 * r1 - a12 * r2) / det
    t = (a11 * r2 - a12 * r1) / det
    return 0.5 * (s[..., None] * dl + (b[:, None, :] + t[..., None] * dr))


def fisher_bound(theta, X, f, sigma_mm, h=1e-6):
    """CRB covariance (m, 5, 5) of the elements, points as nuisance (see module doc)."""
    m, n, _ = X.shape
    A = np.empty((m, n, 4, 5))
    B = np.empty((m, n, 4, 3))
    for k in range(5):
        d = np.zeros(5)
        d[k] = h
        A[..., k] = (_project(theta + d, X, f) - _project(theta - d, X, f)) / (2 * h)
    scale = np.linalg.norm(X, axis=-1, keepdims=True)
    for k in range(3):
        d = np.zeros(3)
        d[k] = 1.0
        dX = h * scale * d
        B[..., k] = ((_project(theta, X + dX, f) - _project(theta, X - dX, f))
                     / (2 * h * scale))
    AtA = np.einsum("mnki,mnkj->mij", A, A)
    BtB = np.einsum("mnki,mnkj->mnij", B, B)
    BtA = np.einsum("mnki,mnkj->mnij", B, A)
    S = np.einsum("mnki,mnkl,mnlj->mij", BtA, np.linalg.inv(BtB), BtA)
    info = (AtA - S) / sigma_mm ** 2
    return np.linalg.inv(info)


def _coplanarity(theta, obs, f):
    """det[b; R_l v_l; R_r v_r] (m, n) for obs (m, n, 4), b = (1, 0, 0)."""
    from aerotri.relative.elements import geometry

    R_l, R_r, b = geometry(theta, "independent")
    ones = np.full(obs.shape[:-1] + (1,), -f)
    ul = np.einsum("mij,mnj->mni", R_l, np.concatenate([obs[..., :2], ones], -1))
    ur = np.einsum("mij,mnj->mni", R_r, np.concatenate([obs[..., 2:], ones], -1))
    return np.einsum("mi,mni->mn", b, np.cross(ul, ur))


def coplanarity_bound(theta, obs, f, sigma_mm, h=1e-6):
    """Inverse of the propagated-weight normal matrix of the coplanarity condition."""
    m, n, _ = obs.shape
    a = np.empty((m, n, 5))
    c = np.empty((m, n, 4))
    for k in range(5):
        d = np.zeros(5)
        d[k] = h
        a[..., k] = (_coplanarity(theta + d, obs, f) - _coplanarity(theta - d, obs, f)) / (2 * h)
    for k in range(4):
        d = np.zeros(4)
        d[k] = 1e-4
        c[..., k] = (_coplanarity(theta, obs + d, f) - _coplanarity(theta, obs - d, f)) / 2e-4
    p = 1.0 / (sigma_mm ** 2 * np.sum(c * c, -1))
    return np.linalg.inv(np.einsum("mni,mn,mnj->mij", a, p, a))


def run(n_pairs, n_points, seed, sigma_mm):
    from bench_ro_peers import pairs

    from aerotri.relative import ROOptions, solve_batch

    xl, xr, f, R_rel, b, ps = pairs(n_pairs, n_points, seed=seed, sigma_mm=sigma_mm)
    idx = ps.subsets[n_points]
    xl0, xr0 = ps.xy_left_true_mm[:, idx], ps.xy_right_true_mm[:, idx]
    theta = true_elements(R_rel, b)
    X = model_points(theta, xl0, xr0, f)
    reproj = np.abs(_project(theta, X, f) - np.concatenate([xl0, xr0], -1)).max()
    crb = fisher_bound(theta, X, f, sigma_mm)
    crb2 = coplanarity_bound(theta, np.concatenate([xl0, xr0], -1), f, sigma_mm)
    d1 = np.sqrt(np.einsum("mii->mi", crb))
    d2 = np.sqrt(np.einsum("mii->mi", crb2))
    check = float(np.max(np.abs(d1 / d2 - 1.0)))
    out = {"reproj_mm": float(reproj), "check": check,
           "crb_rms": np.sqrt(crb.diagonal(0, 1, 2).mean(0))}
    for reject in ("tolerance", "none"):
        opts = ROOptions(method="lpi", system="independent", weights="propagated",
                         reject=reject, sigma_mm=sigma_mm)
        t, res = time_runs(lambda o=opts: solve_batch(xl, xr, f, o), repeat=1, warmup=0)
        ok = np.array([r.ok for r in res])
        est = np.array([r.theta if r.ok else np.full(5, np.nan) for r in res])
        e = (est - theta + np.pi) % (2 * np.pi) - np.pi
        e = e[ok]
        rmse = np.sqrt(np.mean(e ** 2, 0))
        norm = np.sqrt(np.mean((e / d1[ok]) ** 2, 0))
        n_rej = int(sum(len(r.rejected) > 0 for r in res))
        out[reject] = {"fail": int((~ok).sum()), "rmse": rmse, "norm": norm,
                       "n_rej": n_rej, "seconds": t.median, "n_ok": int(ok.sum())}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--sigma-mm", type=float, default=0.005)
    a = ap.parse_args(argv)
    header("relative orientation precision vs the Cramer-Rao bound")
    from aerotri.relative import NAMES

    names = NAMES["independent"]
    band = 1.96 / np.sqrt(2 * a.pairs)
    for n_points in (12, 6):
        o = run(a.pairs, n_points, a.seed + n_points, a.sigma_mm)
        print()
        print(f"{n_points} points, {a.pairs} pairs, sigma {a.sigma_mm * 1e3:g} um: true model "
              f"points reproject to {o['reproj_mm']:.1e} mm; Fisher vs coplanarity-normal "
              f"bound: largest relative difference of a sigma {o['check']:.1e}")
        rows = [("CRB sqrt(mean var), arcsec", "-", "-",
                 *(f"{v * ARCSEC:.2f}" for v in o["crb_rms"]))]
        for reject in ("tolerance", "none"):
            r = o[reject]
            rows.append((f"lpi reject={reject}: RMSE, arcsec", r["fail"], r["n_rej"],
                         *(f"{v * ARCSEC:.2f}" for v in r["rmse"])))
            rows.append((f"lpi reject={reject}: ratio RMSE/CRB", "", "",
                         *(f"{v:.4f}" for v in r["rmse"] / o["crb_rms"])))
            rows.append((f"lpi reject={reject}: norm (RMS e/own CRB)", "", "",
                         *(f"{v:.4f}" for v in r["norm"])))
        print(table(rows, ("", "fail", "models w/ rejection", *names)))
        print(f"95 % sampling band of a ratio at the bound: 1 +- {band:.3f}; "
              f"solve time (tolerance) {o['tolerance']['seconds']:.2f} s for {a.pairs} pairs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
