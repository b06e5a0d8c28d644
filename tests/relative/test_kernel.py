"""The compiled LPI kernel (``_lpi.c`` through :mod:`aerotri.relative.kernel`) against the
numpy engine of :mod:`aerotri.relative.engine`, on the same inputs.

Every field of the :class:`BatchSolution` (and of the :class:`ROResult` of ``solve_pair``)
is compared: elements, rotation matrices and base directions to 1e-12 (rad, fractions of
b_x), statistics to a relative 1e-9 (other but equivalent formulas: rounding only; the
kernel's 1st-system partials are the c-vector form of (7)-(9)), ``w`` to 1e-9 absolute (w = v /
sigma(v) with sigma(v) ~ 5 um: a residual difference of 5e-12 mm), the discrete outcomes
(ok, reason, used and rejected points, rounds, resets, restarts) exactly, and the
iteration counts within one (a last correction within rounding of the stopping tolerance).
Above a condition number of the normal matrix of 1e3 the numeric tolerances grow with it
(:func:`_conditioning`); the statistics that divide by a redundancy number near 0 carry
its rounding (:func:`_by_redundancy`); covariances are held to what the sigmas are
(:func:`_covariance_tol`).  Four disagreements this file found were fixed in the engines
and are pinned by their tests: m = 0 (the numpy engine raised), w and mdb_mm of points
without redundancy (rounding noise divided by ~0 in both engines; now NaN, see
``rejection.R_MIN``), tolerance_k on noise-free pairs (rejections were decided by rounding;
now ``rejection.TOLERANCE_FLOOR_MM``) and the closed-form start (its rounding depended on
the memory layout of the mask the two paths gave it).

Each comparison also checks that the kernel really solved the batch (``kernel.solve`` is
wrapped to count its calls), so that a broken switch cannot make the engines agree by
running the numpy engine twice.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from aerotri.diagnostics import codes
from aerotri.relative import ROOptions, kernel, solve_batch_arrays, solve_pair
from aerotri.relative.rejection import DELTA0

from .synth import make_pair, random_theta1, stack_pairs, standard_points

if not kernel.available():
    pytest.skip("the compiled LPI kernel was not built (no C compiler at install)",
                allow_module_level=True)

F = 100.0

ELEMENTS = ("theta", "first_iteration", "R_left", "R_right", "base_dir")
STATISTICS = ("sigmas", "correlation", "residuals_mm", "sigma0_mm", "redundancy_numbers",
              "mdb_mm", "cond", "near_line", "max_corr")
EXACT = ("ok", "converged", "reason_code", "rounds", "used", "mask", "reset", "restarted",
         "nan_points")


class _Calls:
    """What the wrapped ``kernel.solve`` saw: the number of calls and the suspect flags
    (the models handed back to the numpy engine) of each call."""

    def __init__(self):
        self.count = 0
        self.suspect = []


@pytest.fixture(autouse=True)
def calls(monkeypatch):
    """Restore the engine setting after each test and count the kernel's calls."""
    previous = kernel.use(True)
    record = _Calls()
    solve = kernel.solve

    def counted(*args, **kwargs):
        out = solve(*args, **kwargs)
        record.count += 1
        raw = not isinstance(out, dict)             # the pair path's list of arrays
        record.suspect.append((out[-1][:, 3] if raw else out["suspect"]).astype(bool))
        return out

    monkeypatch.setattr(kernel, "solve", counted)
    yield record
    kernel.use(previous)


def _both(calls, fn, *args, **kwargs):
    """``fn(*args)`` by the kernel, then by the numpy engine (inputs copied, and checked
    unchanged)."""
    before = [np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in args]
    kernel.use(True)
    start = calls.count
    c = fn(*args, **kwargs)
    assert calls.count > start, "the kernel did not solve the batch"
    start = calls.count
    kernel.use(False)
    n = fn(*args, **kwargs)
    assert calls.count == start, "the kernel ran with the numpy engine selected"
    kernel.use(True)
    for a, b in zip(args, before):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
    return c, n


def _close(a, b, atol, rtol=0.0, name=""):
    """a == b to ``atol + rtol |b|`` (scalars or arrays broadcast to b), NaN and inf in
    the same places (same shape)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, name
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=f"{name}: NaN")
    np.testing.assert_array_equal(np.isposinf(a), np.isposinf(b), err_msg=f"{name}: +inf")
    np.testing.assert_array_equal(np.isneginf(a), np.isneginf(b), err_msg=f"{name}: -inf")
    ok = np.isfinite(b)
    tol = np.broadcast_to(atol + rtol * np.abs(np.where(ok, b, 0.0)), b.shape)[ok]
    a, b = a[ok], b[ok]
    bad = ~(np.abs(a - b) <= tol)
    if bad.any():
        k = np.flatnonzero(bad)[:5]
        raise AssertionError(f"{name}: {bad.sum()} of {bad.size} differ, e.g. {a[k]} "
                             f"(kernel) vs {b[k]} (numpy), tolerance {tol[k]}")


def _conditioning(cond):
    """Factor of the tolerances per model, (m,): 1 up to a condition number of the normal
    matrix of 1e3 (all the standard layouts), then cond / 1e3: the rounding errors of the
    inverse, and of everything computed from it, grow in proportion to the condition
    number (random layouts of 6 points reach 1e4-1e6: redundancy numbers then differ by
    ~2.5e-16 cond)."""
    cond = np.asarray(cond, float)
    return np.where(np.isfinite(cond), np.maximum(cond / 1e3, 1.0), 1.0)


def _per_model(k, shape):
    """k (m,) broadcast over the trailing axes of an array of ``shape``."""
    return np.reshape(k, (-1,) + (1,) * (len(shape) - 1))


def _by_redundancy(tol, value, r, k, mdb_mm=None):
    """Tolerance of a statistic divided by the redundancy number r (mdb) or by
    sigma(v) ~ sqrt(r) (w = v / sigma(v); sigma(v) = mdb r / delta_0): r and v are
    compared to 1e-12 k absolute, so a point that is almost not checked (r ~ 1e-5, a
    6-point model) carries the relative error 1e-12 k / r and the error 1e-12 k /
    sigma(v) into them."""
    with np.errstate(invalid="ignore", divide="ignore"):
        extra = np.abs(value) * 1e-12 * k / np.abs(r)
        if mdb_mm is not None:
            extra = extra + 1e-12 * k * DELTA0 / np.abs(mdb_mm * r)
    return tol * k + np.where(np.isfinite(extra), extra, 0.0)


def _unchecked(r_c, r_n, k):
    """Points without redundancy: both redundancy numbers 0 up to rounding (below 1e-9
    k; NaN for unused points is not); asserts that neither engine sees redundancy where
    the other sees none."""
    with np.errstate(invalid="ignore"):
        zero_c, zero_n = np.abs(r_c) < 1e-9 * k, np.abs(r_n) < 1e-9 * k
    np.testing.assert_array_equal(zero_c, zero_n, err_msg="points without redundancy")
    return zero_n


def _covariance_tol(sigmas, k):
    """Tolerance of covariances, (..., 5, 5): the one the sigmas s are held to (1e-12 k
    absolute + 1e-9 k relative) carried over to s_i s_j.  The entries span many decades,
    and a model with one redundant point whose residuals are small by chance has a
    sigma0, and so covariances, whose relative rounding is far above 1e-9."""
    s = np.nan_to_num(sigmas)
    k = np.asarray(k)[..., None, None]
    si, sj = s[..., :, None], s[..., None, :]
    return 1e-9 * k * si * sj + 1e-12 * k * (si + sj) + (1e-12 * k) ** 2


def _assert_same(c, n, first_atol=1e-12):
    """Two BatchSolutions of the same inputs agree field by field (the first-iteration
    values to ``first_atol``).

    The tolerances of the module docstring, times :func:`_conditioning` per model.
    Points without redundancy (:func:`_unchecked`) have no test: their w and mdb_mm must
    be NaN in both engines (``test_no_redundancy_statistics``).  The first-iteration
    values of 5-point models are compared to 100
    times the tolerance: the exactly determined model amplifies the rounding of the
    closed-form start (``test_closed_form_start_layout``).
    """
    assert c.opts == n.opts
    assert len(c) == len(n)
    for name in EXACT:
        a, b = getattr(c, name), getattr(n, name)
        assert a.dtype.kind == b.dtype.kind, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert [[int(j) for j in r] for r in c.rejected] == [[int(j) for j in r]
                                                         for r in n.rejected]
    five = n.ok & (n.used.sum(1) == 5)
    k = _conditioning(n.cond)
    for name in ELEMENTS:
        a, b = getattr(c, name), getattr(n, name)
        if name == "first_iteration":
            atol = max(first_atol, 1e-12) * _per_model(np.where(five, 100.0, 1.0) * k, b.shape)
        else:
            atol = 1e-12 * _per_model(k, b.shape)
        _close(a, b, atol, 0.0, name)
    # the condition number of a model that failed in or after the iteration (codes 3-5)
    # is that of its last iterate, where a diverging or oscillating iteration amplifies
    # rounding without bound: only ok models and those never iterated (inf) are compared
    late = n.reason_code >= 3
    _close(c.cond[~late], n.cond[~late], 1e-12 * k[~late], 1e-9 * k[~late], "cond")
    stats = [name for name in STATISTICS if name != "cond"]
    _same_statistics({**{f: getattr(c, f) for f in stats}, "w": c.w_statistics},
                     {**{f: getattr(n, f) for f in stats}, "w": n.w_statistics},
                     lambda shape: _per_model(k, shape))
    _close(c.covariance, n.covariance, _covariance_tol(n.sigmas, k), 0.0, "covariance")
    assert c.iterations.dtype.kind == n.iterations.dtype.kind == "i"
    if len(c):
        assert np.abs(c.iterations - n.iterations).max() <= 1


def _same_statistics(a, b, k_of):
    """The statistics ``a`` and ``b`` (dicts of arrays by field name, ``w`` among them)
    agree; ``k_of(shape)`` gives the factor of :func:`_conditioning` broadcast to a
    field's shape.  Points without redundancy (r = 0 up to rounding: every point of a
    5-point model, an unchecked point of a larger one): r only checked to be 0 in both,
    and w and mdb_mm NaN in both (no test there)."""
    a = {f: np.asarray(v, float) for f, v in a.items()}
    b = {f: np.asarray(v, float) for f, v in b.items()}
    r_b = b["redundancy_numbers"]
    unchecked = _unchecked(a["redundancy_numbers"], r_b, k_of(r_b.shape))
    for d in (a, b):
        assert np.isnan(d["w"][unchecked]).all() and np.isnan(d["mdb_mm"][unchecked]).all()
    for name in b:
        va, vb = a[name], b[name]
        kk = k_of(vb.shape)
        if name == "redundancy_numbers":
            va, vb = np.where(unchecked, np.nan, va), np.where(unchecked, np.nan, vb)
        if name == "w":
            _close(va, vb, _by_redundancy(1e-9, vb, r_b, kk, b["mdb_mm"]), 0.0, "w")
            continue
        atol = _by_redundancy(1e-12, vb, r_b, kk) if name == "mdb_mm" else 1e-12 * kk
        _close(va, vb, atol, 1e-9 * kk, name)


def _assert_same_result(a, b, k=1.0):
    """Two ROResults of the same pair agree field by field (see :func:`_assert_same`;
    ``k``: the factor of :func:`_conditioning`)."""
    for name in ("ok", "reason", "method", "system", "converged", "redundancy",
                 "point_ids", "reset", "rounds", "rejected"):
        assert getattr(a, name) == getattr(b, name), name
    # the same warnings, as the user reads them (their figures unrounded may differ by the
    # engines' rounding)
    assert [(w.code, w.message) for w in a.warnings] == [(w.code, w.message)
                                                         for w in b.warnings]
    assert abs(a.iterations - b.iterations) <= 1
    np.testing.assert_array_equal(a.used, b.used)
    five = b.ok and int(b.used.sum()) == 5
    for name in ("elements", "sigmas", "first_iteration"):
        da, db = getattr(a, name), getattr(b, name)
        assert list(da) == list(db), name
        atol = (100.0 if five and name == "first_iteration" else 1.0) * 1e-12 * k
        rtol = 1e-9 * k if name == "sigmas" else 0.0
        _close(list(da.values()), list(db.values()), atol, rtol, name)
    for name in ("theta", "R_left", "R_right", "base_dir"):
        _close(getattr(a, name), getattr(b, name), 1e-12 * k, 0.0, name)
    stats = ("correlation", "residuals_mm", "sigma0_mm", "redundancy_numbers", "mdb_mm")
    _same_statistics({**{f: getattr(a, f) for f in stats}, "w": a.w_statistics},
                     {**{f: getattr(b, f) for f in stats}, "w": b.w_statistics},
                     lambda shape: k)
    _close(a.covariance, b.covariance,
           _covariance_tol(np.array(list(b.sigmas.values())), k), 0.0, "covariance")
    assert list(a.rejected_residuals_mm) == list(b.rejected_residuals_mm)
    _close(list(a.rejected_residuals_mm.values()), list(b.rejected_residuals_mm.values()),
           1e-12 * k, 1e-9 * k, "rejected_residuals_mm")


# --------------------------------------------------------------------------- data sets
def _blunders(L, R, rng, models, k, size_mm=(0.05, 0.12)):
    """Add k blunders of ``size_mm`` to the y coordinates of each of ``models``."""
    n = L.shape[1]
    for i in models:
        for j in rng.choice(n, k, replace=False):
            (L if rng.random() < 0.5 else R)[i, j, 1] += rng.uniform(*size_mm)


def _noisy_blunders():
    """40 pairs of 12 points (tilts <= 3 deg, kappa <= 10 deg, 5 um noise); models 0-11
    without blunders, then one, two and three blunders of 50-120 um."""
    rng = np.random.default_rng(20261213)
    TH = np.array([random_theta1(rng, 3.0, 10.0) for _ in range(40)])
    L, R = stack_pairs(TH, 12, rng, 0.005)
    _blunders(L, R, rng, range(12, 22), 1)
    _blunders(L, R, rng, range(22, 32), 2)
    _blunders(L, R, rng, range(32, 40), 3)
    return L, R


def _large_angles(m, tilt_deg, kappa_deg, seed, n=9):
    """Pairs with |kappa| in kappa_deg (both images), tilts up to tilt_deg, 5 um noise."""
    rng = np.random.default_rng(seed)
    t = np.deg2rad(tilt_deg)
    TH = []
    for _ in range(m):
        k = np.deg2rad(rng.uniform(*kappa_deg, 2)) * rng.choice([-1, 1], 2)
        TH.append([rng.uniform(-t, t), k[0], rng.uniform(-t, t), rng.uniform(-t, t), k[1]])
    return stack_pairs(np.array(TH), n, rng, 0.005)


NOISY = _noisy_blunders()

GRID = [{"system": s, "weights": w, "reject": r, "init": i}
        for s in ("independent", "dependent")
        for w in ("equal", "antipov", "propagated")
        for r in ("none", "tolerance", "snooping")
        for i in ("zero", "dorozhinsky", "closed-form")]

TOLERANCES = [{"tolerance_mm": 0.02}, {"tolerance_mm": 0.04, "tolerance_pick": "largest"},
              {"tolerance_k": 1.5}, {"tolerance_k": 1.8, "tolerance_pick": "largest"},
              {"tolerance_pick": "largest"}, {"tolerance_pick": "deletion"},
              {"system": "dependent", "weights": "equal", "tolerance_k": 1.5},
              {"system": "dependent", "weights": "antipov", "tolerance_mm": 0.03,
               "tolerance_pick": "largest"}]


def _name(kw):
    return ",".join(f"{k}={v}" for k, v in kw.items()) or "default"


# --------------------------------------------------------------------------- engine switch
def test_use_round_trips_and_engine_reports():
    """use() returns the previous setting, engine() and resolve() follow it; the kernel
    applies to LPI on the C engine only."""
    assert kernel.available()
    assert kernel.use(True) is True                   # the fixture switched it on
    assert kernel.engine() == "c"
    assert kernel.use(False) is True
    assert kernel.engine() == "numpy"
    assert kernel.resolve(None) == "numpy" and kernel.resolve("c") == "c"
    assert not kernel.applies(ROOptions(), kernel.resolve(None))
    assert kernel.use(False) is False
    assert kernel.use(True) is False
    assert kernel.engine() == "c"
    assert kernel.resolve(None) == "c"
    assert kernel.applies(ROOptions(), "c") and not kernel.applies(ROOptions(), "numpy")
    assert not kernel.applies(ROOptions(method="lobanov"), "c")
    with pytest.raises(ValueError, match="valid: c, numpy"):
        kernel.resolve("fortran")


def test_use_without_the_extension_raises():
    """Where the extension was not built, switching the kernel on raises."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(kernel, "_lpi", None)
        assert not kernel.available()
        with pytest.raises(RuntimeError, match="not built"):
            kernel.use(True)
        assert kernel.use(False) is True              # switching off always works
        assert kernel.engine() == "numpy"
        with pytest.raises(RuntimeError, match="not built"):
            kernel.resolve("c")
    assert kernel.available()


def test_environment_disables_the_kernel_at_import():
    """AEROTRI_KERNEL=numpy selects the numpy engine at import (the kernel stays built)."""
    code = "from aerotri.relative import kernel; print(kernel.engine(), kernel.available())"
    env = dict(os.environ, AEROTRI_KERNEL="numpy")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["numpy", "True"]


# --------------------------------------------------------------------------- batches
@pytest.mark.parametrize("kw", GRID, ids=_name)
def test_option_grid(calls, kw):
    """Every system, weighting, rejection and start on noisy pairs with 0-3 blunders."""
    L, R = NOISY
    c, n = _both(calls, solve_batch_arrays, L, R, F, ROOptions(**kw))
    _assert_same(c, n)
    assert c.ok.all()
    if kw["reject"] != "none":
        assert c.rounds.max() >= 3          # several rejection rounds are compared
    if kw["init"] == "dorozhinsky":
        assert c.reset.any()


@pytest.mark.parametrize("kw", TOLERANCES, ids=_name)
def test_tolerance_variants(calls, kw):
    """The tolerance scheme with tolerance_mm, tolerance_k or 3 sigma; both picks."""
    L, R = NOISY
    c, n = _both(calls, solve_batch_arrays, L, R, F, ROOptions(reject="tolerance", **kw))
    _assert_same(c, n)
    assert sum(map(len, c.rejected)) >= 10


@pytest.mark.parametrize("max_iter", [1, 2, 3])
@pytest.mark.parametrize("kw", [{}, {"init": "zero"}, {"init": "closed-form"},
                                {"system": "dependent", "weights": "equal"}], ids=_name)
def test_few_iterations(calls, kw, max_iter):
    """A small max_iter: models that do not converge (code 5) are re-solved by the numpy
    engine from the other starts, and spliced in."""
    L, R = _large_angles(30, 5.0, (20, 30), seed=5)
    c, n = _both(calls, solve_batch_arrays, L, R, F, ROOptions(max_iter=max_iter, **kw))
    _assert_same(c, n)
    if max_iter < 3:
        assert (c.reason_code == 5).any() and calls.suspect[-1].any()
    if max_iter > 1 and kw.get("init") != "closed-form":
        assert c.restarted.any()


@pytest.mark.parametrize("system", ["independent", "dependent"])
@pytest.mark.parametrize("init", ["zero", "dorozhinsky", "closed-form"])
def test_large_angles(calls, system, init):
    """kappa 20-30 deg, tilts up to 5 deg: the Dorozhinsky reset fires in every model."""
    L, R = _large_angles(40, 5.0, (20, 30), seed=6)
    c, n = _both(calls, solve_batch_arrays, L, R, F, ROOptions(system=system, init=init))
    _assert_same(c, n)
    assert c.ok.all()
    if init == "dorozhinsky":
        assert c.reset.all()


@pytest.mark.parametrize("system", ["independent", "dependent"])
@pytest.mark.parametrize("init", ["zero", "dorozhinsky"])
def test_suspect_first_solutions(calls, system, init):
    """kappa 30-60 deg, tilts up to 15 deg: some first solutions are implausible, the
    numpy engine re-solves them from another start (restarted), and the spliced batch
    equals the numpy engine's."""
    L, R = _large_angles(40, 15.0, (30, 60), seed=7)
    c, n = _both(calls, solve_batch_arrays, L, R, F,
                 ROOptions(system=system, init=init, reject="snooping"))
    _assert_same(c, n)
    assert calls.suspect[-1].any() and not calls.suspect[-1].all()
    assert c.restarted.any()
    assert (c.restarted <= calls.suspect[-1]).all()   # only suspect models restart


def test_gross_blunder_is_suspect(calls):
    """A 1 mm blunder makes the first solution implausible (large residuals); no other
    start is better, so the numpy engine's result is spliced in without a restart."""
    rng = np.random.default_rng(8)
    TH = np.array([random_theta1(rng, 2.0, 5.0) for _ in range(6)])
    L, R = stack_pairs(TH, 12, rng, 0.005)
    L[[1, 4], 3, 1] += 1.0
    c, n = _both(calls, solve_batch_arrays, L, R, F, ROOptions())
    _assert_same(c, n)
    np.testing.assert_array_equal(calls.suspect[-1], [0, 1, 0, 0, 1, 0])
    assert not c.restarted.any() and c.ok.all()
    assert c.rejected == [[], [3], [], [], [3], []]


def _padded():
    """40 models of up to 16 points with 0-16 masked points each (no model of exactly 5),
    junk (NaN, +-inf, 1e6) in the padding, NaN / inf in a masked point of models 10 and
    11, blunders in every other model from 12 on."""
    rng = np.random.default_rng(9)
    m, n = 40, 16
    TH = np.array([random_theta1(rng, 3.0, 10.0) for _ in range(m)])
    L, R = stack_pairs(TH, n, rng, 0.005)
    counts = rng.choice([6, 7, 8, 9, 11, 13, 14, 15, 16], m)
    counts[:6] = [4, 3, 0, 6, 7, 16]
    mask = np.ones((m, n), bool)
    for i in range(m):
        off = rng.permutation(n)[: n - counts[i]]
        mask[i, off] = False
        for A in (L, R):
            A[i, off] = rng.choice([np.nan, np.inf, -np.inf, 1e6], (off.size, 2))
    L[10, np.flatnonzero(mask[10])[0], 0] = np.nan
    R[11, np.flatnonzero(mask[11])[1], 1] = np.inf
    for i in range(12, m, 2):
        j = rng.choice(np.flatnonzero(mask[i]))
        (L if i % 4 else R)[i, j, 1] += 0.1
    return L, R, mask


PADDED_OPTIONS = [{}, {"reject": "snooping"}, {"tolerance_mm": 0.02},
                  {"weights": "equal", "tolerance_k": 2.0, "tolerance_pick": "largest"},
                  {"weights": "antipov", "reject": "snooping", "init": "closed-form"},
                  {"system": "dependent", "init": "closed-form"},
                  {"system": "dependent", "weights": "antipov", "init": "zero"},
                  {"reject": "none", "init": "zero"}]


@pytest.mark.parametrize("kw", PADDED_OPTIONS, ids=_name)
def test_padding_and_failed_models(calls, kw):
    """Varying masks, junk in the padding (ignored), a NaN in a masked point (code 1),
    fewer than 5 masked points (code 2), 6-point models (never below 6)."""
    L, R, mask = _padded()
    c, n = _both(calls, solve_batch_arrays, L, R, F, ROOptions(**kw), mask)
    _assert_same(c, n)
    np.testing.assert_array_equal(c.reason_code[:3], [2, 2, 2])
    np.testing.assert_array_equal(c.reason_code[10:12], [1, 1])
    assert c.nan_points[10].sum() == 1 and c.nan_points[11].sum() == 1
    assert not c.nan_points[~np.isin(np.arange(len(c)), [10, 11])].any()
    assert (c.used.sum(1)[c.ok] >= 6).all()
    assert (c.used <= c.mask).all()
    if kw.get("reject", "tolerance") != "none":
        assert any(c.rejected)
    # the padding is ignored: junk replaced by zeros gives the same solution
    clean = [np.where(mask[..., None], A, 0.0) for A in (L, R)]
    z, _ = _both(calls, solve_batch_arrays, *clean, F, ROOptions(**kw), mask)
    _assert_same(z, n)


def _six_points():
    """20 pairs of 6 points, a blunder of 50-100 um in every other one (0, 2, ...)."""
    rng = np.random.default_rng(10)
    TH = np.array([random_theta1(rng, 3.0, 10.0) for _ in range(20)])
    L, R = stack_pairs(TH, 6, rng, 0.005)
    _blunders(L, R, rng, range(0, 20, 2), 1, (0.05, 0.1))
    return L, R


def test_six_point_models(calls):
    """6-point models with a blunder: nothing can be rejected below 6 points."""
    L, R = _six_points()
    for kw in ({}, {"reject": "snooping"}, {"tolerance_mm": 0.01, "weights": "equal"}):
        c, n = _both(calls, solve_batch_arrays, L, R, F, ROOptions(**kw))
        _assert_same(c, n)
        assert c.ok.all() and c.used.all() and not any(c.rejected)
        assert (c.rounds == 1).all()


def _five_points():
    rng = np.random.default_rng(11)
    TH = np.array([random_theta1(rng, 3.0, 10.0) for _ in range(10)])
    L, R = stack_pairs(TH, 6, rng, 0.005)
    return L[:, :5].copy(), R[:, :5].copy()


@pytest.mark.parametrize("kw", [{}, {"weights": "equal", "init": "closed-form"},
                                {"system": "dependent", "reject": "snooping"}], ids=_name)
def test_five_point_models(calls, kw):
    """5 points: no redundancy (no sigma0, no sigmas), nothing rejected."""
    L, R = _five_points()
    c, n = _both(calls, solve_batch_arrays, L, R, F, ROOptions(**kw))
    _assert_same(c, n)
    assert c.ok.all() and (c.rounds == 1).all() and not any(c.rejected)
    assert np.isnan(c.sigma0_mm).all() and np.isnan(c.sigmas).all()
    assert (np.abs(c.redundancy_numbers) < 1e-9).all()


def test_no_redundancy_statistics(calls):
    """A 5-point model has no redundancy: no w statistic and no MDB (NaN) in either
    engine, whatever rounding leaves in the redundancy numbers."""
    rng = np.random.default_rng(0)
    xl, xr, _ = make_pair([0.01, 0.02, -0.01, 0.015, 0.03], n=6, rng=rng)
    c, n = _both(calls, solve_batch_arrays, xl[None, :5], xr[None, :5], F, ROOptions())
    for sol in (c, n):
        assert sol.ok[0] and np.abs(sol.redundancy_numbers).max() < 1e-8
        assert np.isnan(sol.w_statistics).all() and np.isnan(sol.mdb_mm).all()


def test_relative_tolerance_on_noise_free_pairs(calls):
    """tolerance_k on noise-free pairs: k sigma0 is rounding noise, the tolerance floor
    (rejection.TOLERANCE_FLOOR_MM) keeps rounding from rejecting points."""
    rng = np.random.default_rng(0)
    TH = np.array([random_theta1(rng, 2.0, 5.0) for _ in range(10)])
    L, R = stack_pairs(TH, 12, rng)
    c, n = _both(calls, solve_batch_arrays, L, R, F, ROOptions(tolerance_k=1.5))
    assert c.rejected == n.rejected == [[] for _ in range(10)]   # no blunder, no rejection
    assert (np.nanmax(c.sigma0_mm) < 1e-12) and (np.nanmax(n.sigma0_mm) < 1e-12)


# --------------------------------------------------------------------------- one model
SINGLE_OPTIONS = [{}, {"reject": "snooping", "init": "closed-form"},
                  {"system": "dependent"}, {"weights": "equal", "reject": "none", "init": "zero"},
                  {"weights": "antipov", "tolerance_pick": "largest"},
                  {"tolerance_mm": 0.02, "init": "zero"}, {"tolerance_k": 1.5},
                  {"max_iter": 2, "init": "zero"}]


def _single_cases():
    """Pairs (xl, xr, mask) of one model: noisy, two blunders (a suspect first solution,
    and one the kernel keeps), large kappa (reset), a suspect first solution (restart), 6
    and 5 points, points near a line, a NaN, too few points, padding."""
    L, R = NOISY
    La, Ra = _large_angles(2, 15.0, (30, 60), seed=7)
    Lk, Rk = _large_angles(1, 5.0, (20, 30), seed=6)
    Lf, Rf = _five_points()
    Ls, Rs = _six_points()
    nan_l = L[0].copy()
    nan_l[4, 1] = np.nan
    pad_l, pad_r = L[25].copy(), R[25].copy()
    pad = np.ones(12, bool)
    pad[[2, 7, 9]] = False
    pad_l[~pad] = np.inf
    pad_r[2] = np.nan
    rng = np.random.default_rng(12)
    XY = standard_points(12, rng=rng) * [1.0, 0.02]          # a strip 3 mm wide
    line_l, line_r, _ = make_pair(random_theta1(rng, 2.0, 5.0), n=12, rng=rng, XY=XY)
    line_l, line_r = (a + rng.normal(0, 0.005, a.shape) for a in (line_l, line_r))
    rng = np.random.default_rng(13)
    TH = np.array([random_theta1(rng, 3.0, 10.0) for _ in range(3)])
    Lb, Rb = stack_pairs(TH, 16, rng, 0.005)                # two 45 um blunders, small
    Lb[:, 5, 1] += 0.045                                     # enough for the kernel to
    Rb[:, 10, 1] -= 0.045                                    # keep the first solution
    return {
        "noisy": (L[0], R[0], None), "blunders": (L[25], R[25], None),
        "large_kappa": (Lk[0], Rk[0], None), "suspect": (La[1], Ra[1], None),
        "six": (Ls[0], Rs[0], None), "five": (Lf[0], Rf[0], None),
        "two_blunders": (Lb[2], Rb[2], None),
        "line": (line_l, line_r, None), "nan": (nan_l, R[0], None),
        "four": (L[1, :4], R[1, :4], None), "padded": (pad_l, pad_r, pad),
    }


SINGLE = _single_cases()


@pytest.mark.parametrize("kw", SINGLE_OPTIONS, ids=_name)
@pytest.mark.parametrize("case", list(SINGLE))
def test_one_model_batch(calls, case, kw):
    """m = 1 through solve_batch_arrays (the numpy engine's latency path where it
    applies)."""
    xl, xr, mask = SINGLE[case]
    c, n = _both(calls, solve_batch_arrays, xl[None], xr[None], F, ROOptions(**kw),
                 None if mask is None else mask[None])
    _assert_same(c, n)


@pytest.mark.parametrize("kw", SINGLE_OPTIONS, ids=_name)
@pytest.mark.parametrize("case", [c for c in SINGLE if c != "padded"])
def test_solve_pair(calls, case, kw):
    """solve_pair both ways: every ROResult field, the reason text and the warnings."""
    xl, xr, _ = SINGLE[case]
    ids = [f"p{j}" for j in range(len(xl))]
    c, n = _both(calls, solve_pair, xl, xr, F, ROOptions(**kw), point_ids=ids)
    kernel.use(False)
    cond = solve_batch_arrays(xl[None], xr[None], F, ROOptions(**kw)).cond
    _assert_same_result(c, n, _conditioning(cond)[0])


def test_solve_pair_outcomes(calls):
    """The single cases reach the outcomes they are meant to test (reasons, warnings)."""
    res = {k: solve_pair(xl, xr, F) for k, (xl, xr, mask) in SINGLE.items() if mask is None}
    assert res["nan"].reason.startswith("NaN in the image coordinates of point(s) 4")
    assert res["four"].reason.startswith("only 4 common points")
    assert res["five"].ok and "ro.no_redundancy" in codes(res["five"].warnings)
    assert res["six"].ok and "ro.weak_redundancy" in codes(res["six"].warnings)
    assert res["large_kappa"].ok and res["large_kappa"].reset
    assert res["suspect"].ok and "ro.restarted" in codes(res["suspect"].warnings)
    assert len(res["blunders"].rejected) == 2
    assert res["two_blunders"].rejected == ["10", "5"]
    assert codes(res["line"].warnings) == ("ro.points_near_line", "ro.dependent_elements")
    slow = solve_pair(*SINGLE["noisy"][:2], F, ROOptions(max_iter=2, init="zero"))
    assert not slow.ok and slow.reason == "did not converge in 2 iterations"


# --------------------------------------------------------------------------- edge sizes
def test_empty_batch(calls):
    """m = 0: an empty solution from both engines."""
    L = np.zeros((0, 9, 2))
    c, n = _both(calls, solve_batch_arrays, L, L, F, ROOptions())
    _assert_same(c, n)
    assert c.results() == n.results() == []


def test_empty_batch_by_the_kernel():
    """The kernel's half of ``test_empty_batch``: m = 0 gives an empty solution."""
    sol = solve_batch_arrays(np.zeros((0, 9, 2)), np.zeros((0, 9, 2)), F)
    assert len(sol) == 0 and sol.theta.shape == (0, 5) and sol.used.shape == (0, 9)
    assert sol.results() == []


def test_models_without_points(calls):
    """n = 0: every model fails with code 2, in both engines."""
    L = np.zeros((3, 0, 2))
    c, n = _both(calls, solve_batch_arrays, L, L, F, ROOptions())
    _assert_same(c, n)
    np.testing.assert_array_equal(c.reason_code, [2, 2, 2])


# --------------------------------------------------------------------------- property
def _random_models(seed, m, n, jitter, drop, tilt, kappa, noise, blunder):
    """m pairs of n points: standard positions jittered by ``jitter`` mm in a random
    order, elements up to ``tilt`` / ``kappa`` deg, ``noise`` mm, a blunder of
    ``blunder`` mm in one y coordinate of each model, 0 to ``drop`` points masked per
    model with junk behind the mask.  Returns L, R, mask."""
    rng = np.random.default_rng(seed)
    L, R = [], []
    for th in (random_theta1(rng, tilt, kappa) for _ in range(m)):
        XY = standard_points(n, rng=rng, jitter=jitter)[rng.permutation(n)]
        xl, xr, _ = make_pair(th, n=n, rng=rng, XY=XY)
        L.append(xl)
        R.append(xr)
    L = np.array(L) + rng.normal(0, noise, (m, n, 2))
    R = np.array(R) + rng.normal(0, noise, (m, n, 2))
    L[np.arange(m), rng.integers(0, n, m), 1] += blunder
    mask = np.ones((m, n), bool)
    for i in range(m):
        mask[i, rng.choice(n, rng.integers(0, drop + 1), replace=False)] = False
    L[~mask] = rng.choice([np.nan, np.inf, 1e6])
    return L, R, mask


def test_closed_form_start_layout(calls):
    """A degenerate closed-form start (8 points near a plane) is the same on both paths:
    the kernel path hands closed_form the same memory layout as the numpy engine."""
    L, R, mask = _random_models(3, 3, 9, 0.03125, 2, 7.0, 0.0, 0.0, 0.15)
    opts = ROOptions(system="dependent", init="closed-form")
    c, n = _both(calls, solve_batch_arrays, L[1:], R[1:], F, opts, mask[1:])
    _close(c.theta, n.theta, 1e-12, 0.0, "theta")      # the final elements agree
    _close(c.first_iteration, n.first_iteration, 1e-12, 0.0, "first_iteration")


@settings(max_examples=12, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 5),
       n=st.sampled_from([6, 9, 12, 16]), jitter=st.floats(0.0, 10.0),
       drop=st.integers(0, 3), tilt=st.floats(0.0, 10.0), kappa=st.floats(0.0, 40.0),
       noise=st.sampled_from([0.0, 0.002, 0.005, 0.01]),
       blunder=st.sampled_from([0.0, 0.05, 0.15]),
       system=st.sampled_from(["independent", "dependent"]),
       weights=st.sampled_from(["equal", "antipov", "propagated"]),
       reject=st.sampled_from(["none", "tolerance", "snooping"]),
       init=st.sampled_from(["zero", "dorozhinsky", "closed-form"]),
       tolerance=st.sampled_from([{}, {"tolerance_mm": 0.02}, {"tolerance_k": 1.5}]),
       pick=st.sampled_from(["deletion", "largest"]), max_iter=st.sampled_from([3, 30]))
def test_engines_agree_on_random_models(calls, seed, m, n, jitter, drop, tilt, kappa, noise,
                                        blunder, system, weights, reject, init, tolerance,
                                        pick, max_iter):
    """Random elements, point layouts (:func:`_random_models`), noise, a blunder and
    options: both engines agree.  Layouts near a critical configuration are left out:
    there the rounding of both engines grows with the condition number, which the
    tolerances follow only for the final solution, not for the first iteration from a
    start far away.  For the same reason the first iteration from the closed-form start
    is compared to 1e-9 (``test_closed_form_start_layout``).  Noise-free pairs with
    tolerance_k are left out (``test_relative_tolerance_on_noise_free_pairs``)."""
    assume(noise > 0 or reject != "tolerance" or "tolerance_k" not in tolerance)
    L, R, mask = _random_models(seed, m, n, jitter, drop, tilt, kappa, noise, blunder)
    opts = ROOptions(system=system, weights=weights, reject=reject, init=init,
                     tolerance_pick=pick, max_iter=max_iter, **tolerance)
    c, p = _both(calls, solve_batch_arrays, L, R, F, opts, mask)
    _assert_same(c, p, first_atol=1e-9 if init == "closed-form" else 1e-12)


def test_kernel_rejects_arrays_of_the_wrong_size():
    """The C kernel checks the size of every buffer: a wrong shape is a ValueError naming
    the array, never a read or write past its end."""
    X = np.zeros((3, 12, 4))
    f = np.full(3, 100.0)
    with pytest.raises(ValueError, match="X must hold"):
        kernel.solve(X[:, :9], f, np.ones((3, 12), bool), np.zeros((3, 5)), ROOptions(), True)
    with pytest.raises(ValueError, match="f must hold"):
        kernel.solve(X, f[:2], np.ones((3, 12), bool), np.zeros((3, 5)), ROOptions(), True)
    with pytest.raises(ValueError, match="theta must hold"):
        kernel.solve(X, f, np.ones((3, 12), bool), np.zeros((2, 5)), ROOptions(), True)


def test_constants_come_from_python(calls, monkeypatch):
    """The kernel reads the method's constants from ``kernel.CONSTANTS`` (built from the
    Python modules that own them): a critical value of w too large to exceed stops the
    data snooping in the kernel as in the numpy engine."""
    from aerotri.relative import rejection
    rng = np.random.default_rng(41)
    TH = np.array([random_theta1(rng, 2.0, 5.0) for _ in range(8)])
    L, R = stack_pairs(TH, 12, rng, 0.005)
    L[:, 5, 1] += 0.05                                   # a 50 um blunder in every model
    opts = ROOptions(reject="snooping")
    c, n = _both(calls, solve_batch_arrays, L, R, F, opts)
    assert all(r == [5] for r in c.rejected) and all(r == [5] for r in n.rejected)
    np.testing.assert_array_equal(kernel.CONSTANTS[[3, 4]],
                                  [rejection.DELTA0, rejection.W_CRIT])
    high = kernel.CONSTANTS.copy()
    high[4] = 1e9
    monkeypatch.setattr(kernel, "CONSTANTS", high)
    monkeypatch.setattr(rejection, "W_CRIT", 1e9)
    c, n = _both(calls, solve_batch_arrays, L, R, F, opts)
    assert not any(c.rejected) and not any(n.rejected)
