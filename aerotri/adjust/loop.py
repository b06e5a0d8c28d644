"""The adjust-test-reject loop of both adjustments (bundle and independent models).

An adjustment is a :class:`Problem`: it owns its factor graph, its values and which
observations are still in (``active``); the loop only decides.  Each round:

1. adjust (Levenberg-Marquardt, under the robust kernel asked for);
2. test: the normalised residual ``w = |v| / (sigma sqrt(r_i))`` of every active
   observation (:mod:`aerotri.adjust.robust`), divided by the estimated sigma0 when that
   exceeds 1 (Pope's tau: an optimistic a-priori sigma or unmodelled systematic errors
   must not turn every large residual into a blunder).  sigma0 is estimated robustly,
   ``1.4826 median |v_c| / (sigma sqrt(r_c))`` over the observation components
   (:func:`robust_sigma0`): the least-squares ``sqrt(chi2 / redundancy)`` grows with the
   blunders it should find, which hid them at a few per cent of blunders;
3. test the control coordinates the same way when the problem has control priors
   (``prior_whitened``): a control coordinate's residual over its sigma and the square root
   of its redundancy number.  A failing control point is rejected before any image
   observation (its rays only follow it): its failing coordinates leave, it stays a tie
   point;
4. else reject the worst observations above the threshold, at most one per point and per
   photo (or model) (:func:`aerotri.adjust.robust.worst_per_point`), and adjust again.  A
   point of three rays whose second-largest w is within 5 % of its largest goes whole
   (:func:`aerotri.adjust.robust.unlocalisable`): its failing ray cannot be told apart,
   and a good ray taken in its place left the blunder on two rays that cannot show it;
5. when nothing fails, test the rejected observations against the final solution (their
   predicted residuals, :func:`restorable`) and put back those that fit, then adjust and
   test again (at most :data:`MAX_RESTORE_PASSES` times; a row comes back once).

With Cauchy (or any kernel in every round) a least-squares adjustment comes first: far
from the solution every residual looks like a blunder and Cauchy's cost is not convex.
``robust_rounds="first"`` uses the kernel in the first test round only (to expose the
blunders; only those above :data:`ROBUST_ROUND_FACTOR` times the threshold go there) and
adjusts the following rounds, and the last, by least squares (data snooping).  This is the
default: measured on simulated blocks with 0-5 % blunders it kept the check RMS nearest
the clean block's and rejected no more good observations than plain snooping
(docs/reliability.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from aerotri.adjust.result import Rejection
from aerotri.adjust.robust import (
    _sum_per_point,
    local_redundancy,
    normalised_residuals,
    unlocalisable,
    worst_per_point,
)
from aerotri.geometry.robust import robust_scale
from aerotri.progress import report

ROBUST_ROUND_FACTOR = 2.0
"""Threshold factor of the rounds under a robust kernel (2: w above 8 for threshold 4)."""


AMBIGUOUS_RATIO = 0.95
"""A point's second-largest w at this fraction of its largest or more: the failing ray
cannot be told from another one (:func:`aerotri.adjust.robust.unlocalisable`)."""
AMBIGUOUS_MAX_RAYS = 3
"""Most active rays of a point taken out whole when its failing ray cannot be told apart
(three rays of one strip have a single redundancy along the base)."""

GROUP_MIN_REDUNDANCY = 5.0
"""Least summed redundancy of an observation group for a variance component of its own."""
CONTROL_R_MIN = 0.01
"""Control coordinates with a smaller redundancy number are not tested (w = 0): their
residual says nothing of a blunder, and 1 / sqrt(r) would blow it up."""


@dataclass(frozen=True)
class Solve:
    """One Levenberg-Marquardt run: iterations, gtsam graph error before and after."""

    iterations: int
    initial_error: float
    final_error: float


@dataclass(frozen=True, eq=False)
class Residuals:
    """The observations' residuals at the current solution.

    Attributes
    ----------
    whitened : ndarray, shape (n, d)
        Residuals in units of their a-priori sigma (rows of every observation; the loop
        reads the active ones).
    chi2 : float
        Sum of squared whitened residuals of the active observations.
    redundancy : int
        Observation components minus unknowns (priors counted as observations).
    untestable : ndarray of bool, shape (n,), or None
        Observations never to reject (their ``w`` is set to 0).
    group : ndarray of int, shape (n,), or None
        Observation groups with a variance component of their own (e.g. the rays of
        control points, measured by hand, beside automatic tie points).
    """

    whitened: np.ndarray
    chi2: float
    redundancy: int
    untestable: np.ndarray | None = None
    group: np.ndarray | None = None


class Problem(Protocol):
    """What the loop needs of an adjustment.

    Attributes
    ----------
    obs_unknown : ndarray of int, shape (n,)
        Unknown point of each observation (the rows of the redundancy numbers).
    obs_group : ndarray of int, shape (n,)
        Photo (bundle) or model (independent models) of each observation.
    active : ndarray of bool, shape (n,)
        Observations still in the adjustment (the problem updates it in ``reject``).
    n_unknowns : int
        Number of unknown points.
    """

    obs_unknown: np.ndarray
    obs_group: np.ndarray
    active: np.ndarray
    n_unknowns: int

    def optimise(self, kernel: str) -> Solve:
        """Build the graph of the active observations under ``kernel`` and adjust."""

    def residuals(self) -> Residuals:
        """Residuals at the solution of the last :meth:`optimise`."""

    def point_jacobians(self) -> np.ndarray:
        """Whitened Jacobians of the observations by their unknown point, (n, d, 3)."""

    def prior_information(self) -> np.ndarray:
        """Information of the priors on the unknown points, (n_unknowns, 3, 3)."""

    def reject(self, rows: np.ndarray, w: np.ndarray, round_: int) -> list[Rejection]:
        """Take observations ``rows`` out (and whatever that leaves undetermined); the
        records in row order."""

    # Optional (the loop asks with getattr; a problem without them is tested on its
    # observations only, with the local redundancy numbers):
    #   exact_redundancy() -> (n, d) array or None: exact redundancy numbers of the rows;
    #   prior_whitened() -> (n_unknowns, 3): (adjusted - known) / sigma of the control
    #       priors, NaN where none;
    #   exact_prior_redundancy() -> (n_unknowns, 3) or None: their redundancy numbers;
    #   reject_prior(unknown, axes) -> bool: take those control coordinates out (False
    #       when the datum would not hold without them);
    #   restore(rows): put rejected observations back (their points still adjusted).


@dataclass(frozen=True, eq=False)
class ControlTests:
    """The control coordinates as the last test saw them.

    Attributes
    ----------
    unknown : ndarray of int, shape (k,)
        Unknown point of each control point.
    whitened : ndarray, shape (k, 3)
        (adjusted - known) / sigma of each coordinate, NaN where the role (or a rejection)
        leaves it free.
    redundancy : ndarray, shape (k, 3)
        Redundancy numbers of the coordinates (NaN where free).
    w : ndarray, shape (k, 3)
        Normalised residuals (divided by ``sigma0`` when that exceeds 1).
    sigma0 : ndarray, shape (3,)
        The variance components the X, Y, Z coordinates were tested against
        (:func:`_control_sigma0`; plan and height apart).
    own_sigma0 : ndarray of bool, shape (3,)
        Where ``sigma0`` is the control coordinates' own (enough redundancy), not the
        image observations'.
    w_image : ndarray, shape (k, 3)
        The normalised residuals against the image observations' sigma0 (what decides
        between a control point's coordinates and its rays, see :func:`_decide`).
    """

    unknown: np.ndarray
    whitened: np.ndarray
    redundancy: np.ndarray
    w: np.ndarray
    sigma0: np.ndarray | None = None
    own_sigma0: np.ndarray | None = None
    w_image: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class LoopResult:
    """What :func:`adjust_test_reject` leaves: the last adjustment and its residuals.

    ``w`` (n,) and ``redundancy`` (n, d) are those of the last test (NaN for rejected
    rows); ``sigma0_test`` the robust sigma0 it used; ``control`` the control tests (None
    when the problem has no control priors); ``rejected_control`` tuples (unknown, axes,
    w (3,), redundancy (3,), round) of the control coordinates rejected.
    """

    last: Solve
    iterations_total: int
    rejected: tuple[Rejection, ...]
    residuals: Residuals
    w: np.ndarray
    redundancy: np.ndarray
    sigma0_test: float
    control: ControlTests | None = None
    rejected_control: tuple = ()


OPTIMISTIC_SIGMA0 = 1.5
"""Robust sigma0 above which an observation group's a-priori sigma is reported as
optimistic (both adjustments' warnings)."""


def robust_sigma0(v_whitened, r) -> float:
    """Robust estimate of sigma0 from normalised residual components.

    ``v_c / sqrt(r_c)`` of a component is normal with standard deviation sigma0 when the
    model holds; the median of their absolute values over 0.6745 is sigma0 as long as
    fewer than half the components are blunders.

    Parameters
    ----------
    v_whitened, r : ndarray, shape (n, d)
        Whitened residuals and redundancy numbers of the observations tested.
    """
    r = np.asarray(r, float)
    ok = r > 1e-3
    if not np.any(ok):
        return float("nan")
    return robust_scale(np.asarray(v_whitened, float)[ok] / np.sqrt(r[ok]), center=False)


def _redundancy(problem, res: Residuals, act) -> np.ndarray:
    exact = getattr(problem, "exact_redundancy", None)
    r = exact() if exact is not None else None
    if r is not None:
        return np.clip(r[act], 0.0, 1.0)
    return local_redundancy(problem.point_jacobians()[act], problem.obs_unknown[act],
                            problem.n_unknowns, res.redundancy, problem.prior_information())


def _control_sigma0(vw, r, s0: float) -> tuple[np.ndarray, np.ndarray]:
    """The variance components the control coordinates are tested against, plan (X, Y)
    and height (Z) apart: their own robust sigma0 where their redundancy numbers sum to
    :data:`GROUP_MIN_REDUNDANCY` or more and it exceeds the image observations' ``s0``,
    else ``s0``.

    Control residuals show the block's systematic errors (an unmodelled film deformation
    bends a strip by decimetres in plan at the control) and the control's own accuracy,
    neither of which the image sigma0 measures: tested against the image sigma0, every good
    control point at a strip end failed on such a block (sample area1: four of them in Y at
    w 4.0-4.6).  Plan and height apart: the plan residuals there must not hide a height
    blunder (a 2 m height error bent into a few decimetres).  The median-based estimate is
    not moved by a few blunders among the coordinates.  Never below ``s0``: the control
    residuals carry the block's image-driven errors, and a smaller estimate (27 points give
    it a sampling error of about 15 %) made the independent models' control tests name
    good points beside a blunder (area1, 01013 and 13001 beside 01017).

    Returns
    -------
    sigma0 : ndarray, shape (3,)
        Per coordinate (X, Y, Z).
    own : ndarray of bool, shape (3,)
        Where ``sigma0`` is the control's own (larger than ``s0``).
    """
    out, own = np.full(3, float(s0)), np.zeros(3, bool)
    for axes in ((0, 1), (2,)):
        v, rr = vw[:, axes], r[:, axes]
        ok = np.isfinite(v) & np.isfinite(rr) & (rr >= CONTROL_R_MIN)
        if np.sum(rr[ok]) < GROUP_MIN_REDUNDANCY:
            continue
        sc = robust_sigma0(v[ok], rr[ok])
        if np.isfinite(sc) and sc > s0:
            out[list(axes)], own[list(axes)] = sc, True
    return out, own


def _control_tests(problem, act, s0: float) -> ControlTests | None:
    get = getattr(problem, "prior_whitened", None)
    if get is None:
        return None
    vw = get()                                   # (n_unknowns, 3), NaN where no prior
    has = np.flatnonzero(np.any(np.isfinite(vw), axis=1))
    if has.size == 0:
        return None
    exact = getattr(problem, "exact_prior_redundancy", None)
    r = exact() if exact is not None else None
    if r is None:
        # the point's own normal equations (photos fixed): prior + its active rays
        info = problem.prior_information()
        A = problem.point_jacobians()[act]
        N = np.array(info, float, copy=True)
        np.add.at(N, problem.obs_unknown[act], np.einsum("nki,nkj->nij", A, A))
        N = N[has]
        Ninv = np.linalg.pinv(N)
        S = np.sqrt(np.clip(np.diagonal(info[has], axis1=1, axis2=2), 0.0, None))
        r = 1.0 - S ** 2 * np.diagonal(Ninv, axis1=1, axis2=2)
    else:
        r = r[has]
    r = np.where(np.isfinite(vw[has]), np.clip(r, 0.0, 1.0), np.nan)
    s0_c, own = _control_sigma0(vw[has], r, s0)
    w_unit = np.abs(vw[has]) / np.sqrt(np.clip(r, 1e-3, 1.0))
    # a coordinate the rays hardly check (it fixes the datum alone) cannot be tested
    w_unit = np.where(r < CONTROL_R_MIN, 0.0, w_unit)
    return ControlTests(has, vw[has], r, w_unit / np.maximum(1.0, s0_c), s0_c, own,
                        w_unit / max(1.0, s0))


def adjust_test_reject(problem: Problem, robust: str, reject_threshold: float | None,
                       max_rounds: int, robust_rounds: str = "first") -> LoopResult:
    """Adjust, test, reject and re-adjust until no observation fails the test; then test
    the rejected observations against the final solution and put back those that fit
    (:func:`restorable`), and adjust and test again, until nothing changes.

    Parameters
    ----------
    problem : Problem
    robust : {"none", "huber", "cauchy"}
    reject_threshold : float or None
        Normalised-residual threshold (None: adjust once, reject nothing; the residuals
        are still tested, for the result's ``w``).
    max_rounds : int
        Most rejection rounds (of each pass; a pass after a restoration has as many).
    robust_rounds : {"first", "all"}
        Rounds adjusted under the robust kernel: the first only (least squares after it,
        and always a least-squares adjustment last), or all.
    """
    if robust_rounds not in ("all", "first"):
        raise ValueError(f"unknown robust_rounds {robust_rounds!r}; valid: all, first")
    total = 0
    if robust == "cauchy" or (robust != "none" and robust_rounds == "all"):
        # Cauchy's cost is not convex: start it at the least-squares minimum (Huber's is
        # convex, and an exploratory Huber round needs no better start)
        total += problem.optimise("none").iterations
    st = _LoopState(problem, robust, reject_threshold, robust_rounds)
    rounds = max_rounds if reject_threshold is not None else 0
    restore = getattr(problem, "restore", None)
    for pass_ in range(MAX_RESTORE_PASSES + 1):
        run, complete = _snoop(st, rounds, first_pass=pass_ == 0)
        if restore is None or not complete or pass_ == MAX_RESTORE_PASSES:
            break
        back = restorable(problem, st.res, st.s0_row, reject_threshold, st.rejected_rows,
                          st.restored)
        if back.size == 0:
            break
        report(f"  {back.size} rejected observation(s) fit the solution: put back, "
               "adjusting again")
        problem.restore(back)
        st.restore(back)
    total += st.iterations
    return LoopResult(run, total, tuple(st.rejected), st.res,
                      np.where(problem.active, st.w, np.nan),
                      np.where(problem.active[:, None], st.r, np.nan), st.s0, st.control,
                      tuple(st.rejected_control))


MAX_RESTORE_PASSES = 3
"""Most restorations of rejected observations that fit the final solution (each followed
by a pass of adjusting and testing)."""


class _LoopState:
    """What the passes of :func:`adjust_test_reject` share: the rejections so far (with
    their rows), the rows put back, and the last test."""

    def __init__(self, problem, robust, reject_threshold, robust_rounds):
        self.problem, self.robust = problem, robust
        self.reject_threshold, self.robust_rounds = reject_threshold, robust_rounds
        self.rejected: list[Rejection] = []
        self.rejected_rows: list[int] = []
        self.rejected_control: list = []
        self.restored = np.zeros(len(problem.active), bool)
        self.iterations = 0
        self.round = 0
        self.res = self.r = self.w = self.control = self.s0_row = None
        self.s0 = 1.0

    def test(self):
        (self.res, self.act, self.r, self.s0, self.w, self.control,
         self.s0_row) = _test(self.problem)

    def reject(self, rows, round_):
        before = self.problem.active.copy()
        recs = self.problem.reject(rows, self.w, round_)
        out = np.flatnonzero(before & ~self.problem.active)
        self.rejected += recs
        # the records are those of the rows taken out, in row order (both problems)
        self.rejected_rows += out.tolist() if len(out) == len(recs) else [-1] * len(recs)

    def restore(self, rows):
        self.restored[rows] = True
        back = set(np.asarray(rows).tolist())
        keep = [k for k, row in enumerate(self.rejected_rows) if row not in back]
        self.rejected = [self.rejected[k] for k in keep]
        self.rejected_rows = [self.rejected_rows[k] for k in keep]


def _snoop(st: _LoopState, rounds: int, first_pass: bool):
    """One pass of adjusting, testing and rejecting: (the last Solve, whether it ended
    because nothing failed the test)."""
    problem, robust, robust_rounds = st.problem, st.robust, st.robust_rounds
    reject_threshold = st.reject_threshold
    # a least-squares round after a rejection starts at the last solution, a small step
    # from its own minimum: one iteration (``problem.step``) is enough to test it; the
    # round is run to convergence only when its test rejects nothing (it is the last)
    step = getattr(problem, "step", None)
    for rnd in range(rounds + 1):
        robust_round = first_pass and rnd == 0 or robust_rounds == "all"
        kernel = robust if robust_round else "none"
        quick = step is not None and kernel == "none" and 0 < rnd < rounds
        run = step() if quick else problem.optimise(kernel)
        st.iterations += run.iterations
        while True:
            st.test()
            if rnd == rounds:
                action = "stop"
                break
            # under the kernel only the gross blunders go: its heavier tails put good
            # observations near systematic errors above the least-squares threshold
            thr = reject_threshold * (ROBUST_ROUND_FACTOR if kernel != "none" else 1.0)
            tie = None if st.res.group is None else st.res.group == 0
            action, arg = _decide(problem, st.w, st.act, st.control, reject_threshold,
                                  thr, tie)
            if action != "stop" or not quick:
                break
            more = problem.optimise("none")          # converge the last round
            st.iterations += more.iterations
            run = Solve(run.iterations + more.iterations, run.initial_error, more.final_error)
            quick = False
        said = {"stop": "no observation fails the test", "control": "a control point "
                "fails its test"}.get(action) or f"{np.size(arg)} observation(s) fail it: rejected"
        report(f"  round {st.round + rnd + 1}" + (f" ({kernel})" if kernel != "none" else "")
               + f": {run.iterations} iteration(s), robust sigma0 {st.s0:.3f}; {said}")
        if action == "stop" and rnd == rounds:
            st.round += rnd + 1
            return run, False
        round_ = st.round + rnd + 1
        if action == "control":
            k, axes, w_k = arg
            st.rejected_control.append((int(st.control.unknown[k]), axes, w_k,
                                        st.control.redundancy[k], round_))
            continue
        if action == "stop":
            if kernel != "none" and robust_rounds == "first":
                continue                 # the final adjustment and test by least squares
            st.round += rnd + 1
            return run, True
        st.reject(arg, round_)
    return run, False


def restorable(problem, res: Residuals, s0_row, threshold: float | None, rows,
               restored) -> np.ndarray:
    """Rejected observations that fit the final solution: the rows of ``rows`` whose
    predicted normalised residual is under ``threshold``.

    A rejected observation is out of the adjustment, so its residual ``v`` at the final
    solution is a prediction with covariance ``sigma^2 (I + A Q A^T)``, ``Q`` the
    covariance of its point; ``w = |v_c| / (sigma sqrt(1 + h_c))`` (divided by the
    group's sigma0 where that exceeds 1) is the normalised residual it would have once put
    back (``v_in = r v``, ``r = 1 / (1 + h)``).  ``h`` comes from the point's normal
    equations with the photos (models) held fixed, which leaves out their share: the test
    is strict, it puts back fewer than an exact one would.  Rows not testable: those of
    points with fewer than two active rays and no prior (removed whole), rows already put
    back once (every restoration is final: the loop ends), and untestable rows.

    Returns
    -------
    ndarray of int
        Rows to put back (ascending).
    """
    rows = np.asarray([r for r in rows if r >= 0], np.int64)
    if threshold is None or rows.size == 0:
        return np.zeros(0, np.int64)
    act, oq = problem.active, problem.obs_unknown
    rows = rows[~act[rows] & ~restored[rows]]
    if res.untestable is not None:
        rows = rows[~res.untestable[rows]]
    info = problem.prior_information()
    has_prior = np.trace(info, axis1=1, axis2=2) > 0
    rays = np.bincount(oq[act], minlength=problem.n_unknowns)
    rows = rows[(rays[oq[rows]] >= 2) | has_prior[oq[rows]]]
    if rows.size == 0:
        return rows
    A = problem.point_jacobians()
    N = _sum_per_point(np.asarray(info, float), oq[act],
                       np.einsum("nki,nkj->nij", A[act], A[act]))
    j = oq[rows]
    Ninv = np.linalg.pinv(N[j])
    h = np.einsum("nki,nij,nkj->nk", A[rows], Ninv, A[rows])
    v = res.whitened[rows]
    w = np.max(np.abs(v) / np.sqrt(1.0 + np.clip(h, 0.0, None)), axis=1) \
        / np.maximum(1.0, s0_row[rows])
    return np.sort(rows[w < threshold])


def _test(problem):
    """Residuals, redundancy numbers, robust sigma0, w and control tests at the current
    solution: (res, active rows, r (n, d), sigma0, w (n,), ControlTests or None, the
    sigma0 each row is tested against (n,))."""
    res = problem.residuals()
    act = problem.active.copy()
    testable = act if res.untestable is None else act & ~res.untestable
    r = np.full(res.whitened.shape, np.nan)
    r[act] = _redundancy(problem, res, act)
    s0 = robust_sigma0(res.whitened[testable], r[testable])
    s0 = s0 if np.isfinite(s0) else 1.0
    s0_row = np.full(len(res.whitened), s0)
    if res.group is not None:
        # a variance component per group, where the group has enough redundancy
        for gr in np.unique(res.group[testable]):
            rows = testable & (res.group == gr)
            if np.nansum(r[rows]) >= GROUP_MIN_REDUNDANCY:
                sg = robust_sigma0(res.whitened[rows], r[rows])
                s0_row[res.group == gr] = sg if np.isfinite(sg) else s0
    w = np.full(len(res.whitened), np.nan)
    # a component with r near 0 is untestable: its w stays bounded
    w[act] = normalised_residuals(res.whitened[act], np.clip(r[act], 1e-3, 1.0)) \
        / np.maximum(1.0, s0_row[act])
    if res.untestable is not None:
        w[res.untestable & act] = 0.0
    return res, act, r, s0, w, _control_tests(problem, act, s0), s0_row


def _decide(problem, w, act, control, reject_threshold, thr, tie=None):
    """What the round's test leads to: ("control", (k, axes, w (3,) it failed with))
    after the problem took those control coordinates out, ("reject", rows) of the image
    observations to take out, or ("stop", None)."""
    w_img = np.where(act, np.nan_to_num(w, nan=0.0), 0.0)
    # a control coordinate before the image observations when it fails by more
    # (each against its own threshold): its rays only follow it
    if control is not None and np.nanmax(control.w) > reject_threshold \
            and np.nanmax(control.w) / reject_threshold >= w_img.max() / thr:
        k, _ = np.unravel_index(np.nanargmax(control.w), control.w.shape)
        if _reject_control(problem, control, k, control.w[k]):
            return "control", (int(k), _worst_axes(control.w[k]), control.w[k])
    bad = worst_per_point(np.nan_to_num(w, nan=-np.inf), problem.obs_unknown, act,
                          thr, problem.obs_group)
    if bad.size:
        # a point whose failing rays cannot be told apart goes whole (robust.unlocalisable)
        bad = np.union1d(bad, unlocalisable(bad, w, problem.obs_unknown, act,
                                            problem.n_unknowns, AMBIGUOUS_RATIO,
                                            AMBIGUOUS_MAX_RAYS, tie))
    k = _control_behind_rays(problem, control, bad, act, reject_threshold)
    if k is not None and _reject_control(problem, control, k, control.w_image[k]):
        return "control", (int(k), _worst_axes(control.w_image[k]), control.w_image[k])
    return ("reject", bad) if bad.size else ("stop", None)


def _reject_control(problem, control, k, w_k) -> bool:
    """Take the worse-failing coordinates (:func:`_worst_axes` of ``w_k``) of control point
    ``k`` out; False when the problem keeps them (the datum needs them)."""
    return problem.reject_prior(int(control.unknown[k]), _worst_axes(w_k))


def _worst_axes(w) -> tuple[int, ...]:
    """The coordinates of a failing control point to reject: plan (0, 1) or height (2),
    whichever fails by more; the other is tested again in the next round.  A 2 m height
    error bends the block until the plan coordinates fail too (w just over 4): rejected
    together, the point lost good plan control."""
    w = np.nan_to_num(np.asarray(w, float), nan=0.0)
    return (0, 1) if w[:2].max() >= w[2] else (2,)


def _control_behind_rays(problem, control, bad, act, reject_threshold) -> int | None:
    """The control point (index into ``control``) whose coordinates to reject instead of
    its rays among ``bad``, or None.

    A wrong control coordinate pulls every ray of its point; where the control test's own
    variance component (inflated by the block's systematic errors) keeps its w under the
    threshold, the snooping would strip the point of its rays one round after another
    (area1, a 2 m plan error: three of four rays, the error left in the block).  So when a
    ray to be rejected belongs to a control point that has lost a ray in an earlier round
    already and whose coordinates fail the test against the image observations' sigma0,
    the coordinates go (the worst such point); the point stays a tie point and keeps its
    other rays.  A blunder of one ray fails once: its rejection leaves the others fitting
    (one failing ray, or two of a point where the blunder smears, is not evidence against
    the coordinates: at 5 % image blunders that rule took good control).
    """
    if control is None or control.w_image is None or bad.size == 0:
        return None
    wc = np.nan_to_num(control.w_image, nan=0.0).max(axis=1)
    lost = problem.obs_unknown[~act]
    cand = np.flatnonzero(np.isin(control.unknown, problem.obs_unknown[bad])
                          & np.isin(control.unknown, lost) & (wc > reject_threshold))
    if cand.size == 0:
        return None
    return int(cand[np.argmax(wc[cand])])
