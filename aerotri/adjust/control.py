"""The control coordinates as observations, for both adjustments (bundle and independent
models): what the rejection of some coordinates leaves, whether that still fixes the
datum, and the :class:`ControlTest` of every control point with the warnings naming the
suspects (docs/reliability.md, "Control coordinates are observations").

Control rows are those of :func:`aerotri.adjust.noise.control_rows`: ``(j, role, known
(3,), sigma (3,))`` with ``j`` the point's index among the adjustment's unknowns.
"""

from __future__ import annotations

import numpy as np

from aerotri.adjust import noise
from aerotri.adjust.covariance import JOINT_MAX, marginal_sigmas
from aerotri.adjust.loop import OPTIMISTIC_SIGMA0
from aerotri.adjust.result import ControlTest
from aerotri.diagnostics import Diagnostic, warning

AXIS_NAMES = {(0, 1): "XY", (2,): "Z", (0, 1, 2): "XYZ"}
"""Names of the coordinate groups a control test rejects."""
_ROLE_OF_AXES = {(0, 1, 2): "control", (0, 1): "horizontal", (2,): "vertical"}


def prior_redundancy(graph, values, rows, keys, n_unknowns: int, ordering):
    """Redundancy numbers ``1 - Sigma_aa / sigma_a^2`` of the control coordinates from the
    points' joint marginal covariance in the whole adjustment.

    Parameters
    ----------
    graph, values
        The adjustment's gtsam graph and solution.
    rows : list
        Control rows ``(j, role, known, sigma)``.
    keys : list of int
        The gtsam key of each row's point.
    n_unknowns : int
        Points of the adjustment (rows of the result).
    ordering
        Elimination ordering for the marginal.

    Returns
    -------
    ndarray, shape (n_unknowns, 3), or None
        NaN where a point has no control coordinate; None above :data:`JOINT_MAX` rows or
        when the marginal is not finite.
    """
    if not rows or len(rows) > JOINT_MAX:
        return None
    _, cov = marginal_sigmas(graph, values, keys, ordering=ordering, method="joint")
    if not np.all(np.isfinite(cov)):
        return None
    r = np.full((n_unknowns, 3), np.nan)
    for (j, role, _, sigma), c in zip(rows, cov):
        ax = list(noise.AXES_OF_ROLE[role])
        r[j, ax] = 1.0 - np.diagonal(c)[ax] / sigma[ax] ** 2
    return r


def without_axes(rows, j: int, axes) -> tuple[list, str | None]:
    """The control rows with coordinates ``axes`` of point ``j`` taken out.

    Returns
    -------
    rows : list
        Point ``j`` with the role of the coordinates left, or without a row when none is.
    role : str or None
        That role (None: the point is a tie point now).
    """
    k = next(k for k, c in enumerate(rows) if c[0] == j)
    _, role, known, sigma = rows[k]
    left = tuple(a for a in noise.AXES_OF_ROLE[role] if a not in axes)
    new_role = _ROLE_OF_AXES.get(left)
    rest = list(rows[:k]) + ([(j, new_role, known, sigma)] if new_role else []) \
        + list(rows[k + 1:])
    return rest, new_role


def fixes_datum(rows) -> bool:
    """Whether control rows hold the datum alone: 2 points known in plan, 3 in height."""
    plan = sum(r in ("control", "horizontal") for _, r, _, _ in rows)
    height = sum(r in ("control", "vertical") for _, r, _, _ in rows)
    return plan >= 2 and height >= 3


def control_tests(point_ids, control0, XYZ_m, rejected_axes: dict, alive, loop,
                  threshold: float | None) -> tuple[ControlTest, ...]:
    """A :class:`ControlTest` for every control point given (its rejected coordinates with
    the test values at their rejection).

    Parameters
    ----------
    point_ids : sequence of str
        Names of the unknowns ``j``.
    control0 : list
        Control rows as given (before any rejection).
    XYZ_m : ndarray, shape (n, 3)
        Adjusted coordinates of the unknowns, in the frame of the rows' ``known``.
    rejected_axes : dict
        ``j -> axes`` taken out by the loop.
    alive : ndarray of bool, shape (n,)
        Unknowns in the adjusted network.
    loop : aerotri.adjust.loop.LoopResult
    threshold : float or None
        The loop's rejection threshold (None: nothing fails).
    """
    last = {}
    if loop.control is not None:
        last = {int(u): k for k, u in enumerate(loop.control.unknown)}
    at_rejection = {}
    for u, axes, w, r, _ in loop.rejected_control:
        for a in axes:
            at_rejection[(u, a)] = (w[a], r[a])
    out = []
    for j, role, known, _ in control0:
        w = np.full(3, np.nan)
        r = np.full(3, np.nan)
        if j in last:
            k = last[j]
            w, r = loop.control.w[k].copy(), loop.control.redundancy[k].copy()
        for a in range(3):
            if (j, a) in at_rejection:
                w[a], r[a] = at_rejection[(j, a)]
        ax = list(noise.AXES_OF_ROLE[role])
        resid = np.full(3, np.nan)
        resid[ax] = XYZ_m[j, ax] - known[ax]
        rej = AXIS_NAMES.get(rejected_axes.get(j, ()), "")
        fails = threshold is not None and bool(np.nanmax(np.r_[w, 0.0]) > threshold)
        out.append(ControlTest(point_ids[j], role, resid, w, r,
                               suspect=bool(rej) or fails, rejected=rej,
                               kept=bool(alive[j])))
    return tuple(out)


def control_kept_warning(point: str) -> Diagnostic:
    """The warning of both adjustments when a failing control point stays (the rest would
    not fix the datum)."""
    return warning("adjust.control_kept", f"control point {point} fails the test but is "
                   "kept: without it the control would not fix the datum", points=[point])


def iteration_limit_warning(max_iter: int) -> Diagnostic:
    """The warning of both adjustments when Levenberg-Marquardt ran out of iterations."""
    return warning("adjust.iteration_limit", "Levenberg-Marquardt stopped at the iteration "
                   f"limit ({max_iter})", figures={"max_iter": max_iter})


def control_warnings(tests) -> list[Diagnostic]:
    """One warning per suspect control point: its residuals, w and r, and its fate."""
    out = []
    for t in tests:
        if not t.suspect:
            continue
        what = ", ".join(f"{'XYZ'[a]} {t.residual_m[a]:+.3f} m (w {t.w[a]:.1f}, r "
                         f"{t.redundancy[a]:.2f})" for a in range(3) if np.isfinite(t.w[a]))
        if t.rejected:
            fate = ("the point kept as a tie point" if t.kept else
                    "the point left the adjustment (fewer than two rays)")
            out.append(warning(
                "adjust.control_rejected", f"control point {t.point} ({t.role}) fails the "
                f"test: {what}; its {t.rejected} rejected, {fate}", points=[t.point],
                figures={"w_max": float(np.nanmax(np.r_[t.w, 0.0])), "kept_as_tie": t.kept}))
        else:
            out.append(warning(
                "adjust.control_suspect", f"control point {t.point} ({t.role}) fails the "
                f"test: {what}; suspected blunder in its coordinates", points=[t.point],
                figures={"w_max": float(np.nanmax(np.r_[t.w, 0.0]))}))
    return out


def control_sigma_warnings(loop, observations: str = "image") -> list[Diagnostic]:
    """Name the control plan or height coordinates whose residuals show their a-priori
    sigmas to be optimistic: those tested against a variance component of their own
    (``loop.control.own_sigma0``) that is more than :data:`OPTIMISTIC_SIGMA0` times the
    image (or model) observations' robust sigma0.

    Parameters
    ----------
    loop : aerotri.adjust.loop.LoopResult
    observations : str
        What the adjustment's other observations are (``"image"``, ``"model"``), named in
        the message.
    """
    out = []
    c = loop.control
    for axis, name, code in ((0, "plan", "adjust.control_plan_sigma_optimistic"),
                             (2, "height", "adjust.control_height_sigma_optimistic")):
        if (c is None or c.own_sigma0 is None or not c.own_sigma0[axis]
                or not c.sigma0[axis] > OPTIMISTIC_SIGMA0 * max(1.0, loop.sigma0_test)):
            continue
        n = int(np.sum(np.isfinite(c.whitened[:, axis])))
        out.append(warning(
            code, f"control {name} coordinates: their "
            f"residuals are {c.sigma0[axis]:.1f}x their a-priori sigmas (robust sigma0 over "
            f"{n} control points; that of the {observations} observations "
            f"{loop.sigma0_test:.2f}): systematic errors of the block (film deformation, "
            "distortion: see --calibrate) or optimistic control sigmas; they are tested "
            "against their own variance component, not the image observations'",
            figures={"sigma0": float(c.sigma0[axis]), "n_points": n,
                                          "sigma0_observations": float(loop.sigma0_test)}))
    return out
