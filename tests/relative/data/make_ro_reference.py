"""Make ``ro_reference.npz``: results of the RO engine on a fixed set of pairs, saved
from the engine as it was before the fast-path rewrite (commit ed68896), so that
``tests/relative/test_fast_equivalence.py`` pins every later version to them.

Cases (seeded, independent of the engine): 12-point pairs with 5 um noise (tilts <= 2 deg,
swings <= 5 deg), the same with one blunder of 0.08 mm, 6-point pairs, large swings
(20-25 deg), each solved with the default options and a few others.

    python tests/relative/data/make_ro_reference.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

from aerotri.relative import ROOptions, solve_batch_arrays
from tests.relative.synth import random_theta1, stack_pairs

OPTIONS = {
    "default": {},
    "snooping_closed": {"reject": "snooping", "init": "closed-form"},
    "dependent": {"system": "dependent"},
    "equal_none_zero": {"weights": "equal", "reject": "none", "init": "zero"},
    "antipov_largest": {"weights": "antipov", "tolerance_pick": "largest"},
    "lobanov": {"method": "lobanov"},
}


def cases():
    """Dict name -> (L, R, mask) of the test pairs."""
    rng = np.random.default_rng(20261213)
    out = {}

    def stack(thetas, n, noise):
        return stack_pairs(thetas, n, rng, noise)

    TH = np.array([random_theta1(rng, 2.0, 5.0) for _ in range(150)])
    L, R = stack(TH, 12, 0.005)
    out["n12"] = (L, R)
    Lb, Rb = L.copy(), R.copy()
    pos = rng.integers(0, 12, len(L))
    for i in range(len(L)):
        (Lb if i % 2 else Rb)[i, pos[i], i % 2] += 0.08
    out["n12_blunder"] = (Lb, Rb)
    TH = np.array([random_theta1(rng, 2.0, 5.0) for _ in range(100)])
    out["n6"] = stack(TH, 6, 0.005)
    t = np.deg2rad(2.0)
    TH = []
    for _ in range(50):
        k = np.deg2rad(rng.uniform(20, 25, 2)) * rng.choice([-1, 1], 2)
        TH.append([rng.uniform(-t, t), k[0], rng.uniform(-t, t), rng.uniform(-t, t), k[1]])
    out["n9_swing"] = stack(np.array(TH), 9, 0.005)
    return out


FIELDS = ("theta", "sigmas", "ok", "reason_code", "iterations", "rounds", "used",
          "residuals_mm", "sigma0_mm", "redundancy_numbers", "w", "mdb_mm",
          "first_iteration", "reset", "restarted", "cond")


def main():
    arrays = {}
    for cname, (L, R) in cases().items():
        arrays[f"{cname}/L"] = L
        arrays[f"{cname}/R"] = R
        for oname, kw in OPTIONS.items():
            if cname != "n12" and oname not in ("default", "snooping_closed"):
                continue
            sol = solve_batch_arrays(L, R, 100.0, ROOptions(**kw))
            for fld in FIELDS:
                arrays[f"{cname}/{oname}/{fld}"] = getattr(sol, fld)
            rej = np.full((len(L), L.shape[1]), -1)
            for i, r in enumerate(sol.rejected):
                rej[i, :len(r)] = r
            arrays[f"{cname}/{oname}/rejected"] = rej
    path = Path(__file__).with_name("ro_reference.npz")
    np.savez_compressed(path, **arrays)
    print(f"wrote {path} ({path.stat().st_size} bytes, {len(arrays)} arrays)")


if __name__ == "__main__":
    main()
