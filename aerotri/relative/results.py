"""Results of relative orientation: :class:`ROResult` (one model), :class:`BatchSolution`
(a batch as arrays), the failure :class:`Reason`, the :class:`Statistics` of a solution and
the texts of reasons and warnings.

Both engines (:mod:`.engine`, :mod:`.kernel`) fill a :class:`BatchSolution`;
:meth:`BatchSolution.results` builds the per-model :class:`ROResult` objects.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np

from aerotri.diagnostics import Diagnostic, warning
from aerotri.relative.elements import NAMES
from aerotri.relative.options import ROOptions
from aerotri.relative.rejection import MIN_POINTS


class Reason(enum.IntEnum):
    """Why a model failed (0: it did not).  The values are the ``reason_code`` of a
    :class:`BatchSolution` and of the compiled kernel."""

    OK = 0
    NAN_COORDINATES = 1
    TOO_FEW_POINTS = 2
    SINGULAR = 3
    DIVERGED = 4
    NOT_CONVERGED = 5

    @property
    def text(self) -> str:
        """The generic message of the reason ("" for OK)."""
        return _REASON_TEXT[self]


_REASON_TEXT = {
    Reason.OK: "",
    Reason.NAN_COORDINATES: "NaN in the image coordinates",
    Reason.TOO_FEW_POINTS: "fewer than 5 common points",
    Reason.SINGULAR: ("degenerate geometry: singular normal equations (points on a line, "
                      "too few points or a critical configuration)"),
    Reason.DIVERGED: ("the iteration diverged (elements became unreasonably large or "
                      "undefined)"),
    Reason.NOT_CONVERGED: "did not converge",
}

_BY_CODE = tuple(Reason)

# the reasons whose message names no point or count
_GENERIC = frozenset((Reason.OK, Reason.SINGULAR, Reason.DIVERGED))


@dataclass(frozen=True, eq=False)
class ROResult:
    """Relative orientation of one model.

    Angles in radians, b_y and b_z as fractions of b_x, residuals in mm (y-parallax);
    per-point arrays have shape (n,) in the order of ``point_ids``.

    Attributes
    ----------
    ok : bool
    reason : str
        Why the model failed ("" when ok).
    reason_code : Reason
    method, system : str
    elements, sigmas : dict
        Element name -> value (and its a-posteriori sigma), names of ``NAMES[system]``.
    covariance, correlation : ndarray, shape (5, 5)
    R_left, R_right : ndarray, shape (3, 3)
        Photo ray (x, y, -f) -> model frame.
    base_dir : ndarray, shape (3,)
        Unit direction of the base in the model frame.
    used : ndarray of bool, shape (n,)
        The points of the final solution.
    rejected : list of str
        Ids of the rejected points, in rejection order.
    residuals_mm : ndarray, shape (n,)
        Residual y-parallax of every measured point (used or rejected), mm.
    sigma0_mm : float
        A-posteriori sigma of unit weight, as a y-parallax, mm.
    iterations : int
    converged : bool
    redundancy : int
        Used points minus 5.
    warnings : list of aerotri.diagnostics.Diagnostic
    point_ids : tuple of str
    theta : ndarray, shape (5,)
        Element vector in the order of ``NAMES[system]``.
    rejected_residuals_mm : dict
        Residual y-parallax of each rejected point (at the final solution), mm.
    redundancy_numbers, w_statistics : ndarray, shape (n,)
        Baarda's redundancy numbers and w statistics (NaN for unused points).
    mdb_mm : ndarray, shape (n,)
        Minimal detectable blunder of each used point's y-parallax (Baarda,
        alpha_0 = 0.001, power 0.80), mm; NaN for rejected points.
    first_iteration : dict
        Elements after the first iteration (before any Dorozhinsky reset).
    reset : bool
        True when the Dorozhinsky strategy reset the first-iteration values.
    rounds : int
        Solutions computed (1 + rejected points).
    """

    ok: bool
    reason: str
    method: str
    system: str
    elements: dict
    sigmas: dict
    covariance: np.ndarray
    correlation: np.ndarray
    R_left: np.ndarray
    R_right: np.ndarray
    base_dir: np.ndarray
    used: np.ndarray
    rejected: list
    residuals_mm: np.ndarray
    sigma0_mm: float
    iterations: int
    converged: bool
    redundancy: int
    warnings: list = field(default_factory=list)
    point_ids: tuple = ()
    theta: np.ndarray | None = None
    rejected_residuals_mm: dict = field(default_factory=dict)
    redundancy_numbers: np.ndarray | None = None
    w_statistics: np.ndarray | None = None
    mdb_mm: np.ndarray | None = None
    first_iteration: dict = field(default_factory=dict)
    reset: bool = False
    rounds: int = 1
    reason_code: Reason = Reason.OK

    def __bool__(self):
        return bool(self.ok)

    def __repr__(self):
        state = "ok" if self.ok else f"failed: {self.reason}"
        return (f"ROResult({self.method}, {self.system}, {state}, "
                f"{int(np.count_nonzero(self.used))} points used, "
                f"{len(self.rejected)} rejected, sigma0_mm={self.sigma0_mm:.4g})")

    def trimmed(self, n: int) -> ROResult:
        """The result of the first ``n`` points only (drops the padding rows of a batch)."""
        cut = {name: getattr(self, name)[:n]
               for name in ("used", "residuals_mm", "redundancy_numbers", "w_statistics",
                            "mdb_mm")
               if getattr(self, name) is not None}
        return dataclasses.replace(self, point_ids=self.point_ids[:n], **cut)


@dataclass(frozen=True, eq=False)
class Statistics:
    """Statistics of the solutions of m models (n padded points), from the numpy engine.

    Attributes
    ----------
    v_mm : (m, n) residual y-parallaxes, mm
    gain : (m, n) decrease of the weighted sum of squares on deleting each point
    cov : (m, 5, 5) covariance of the elements
    cond : (m,) 1-norm condition number of the Jacobi-scaled normal matrix
    invertible : (m,) bool
    r, w : (m, n) redundancy numbers and w statistics
    mdb_mm : (m, n) minimal detectable blunders, mm
    sigma0_mm : (m,) a-posteriori sigma of unit weight as a y-parallax, mm
    sig_q : (m, n) a-priori sigma of each y-parallax, mm
    dof : (m,) int, used points minus 5
    """

    v_mm: np.ndarray
    gain: np.ndarray
    cov: np.ndarray
    cond: np.ndarray
    invertible: np.ndarray
    r: np.ndarray
    w: np.ndarray
    mdb_mm: np.ndarray
    sigma0_mm: np.ndarray
    sig_q: np.ndarray
    dof: np.ndarray

    @classmethod
    def empty(cls, m: int, n: int) -> Statistics:
        """Statistics of m unsolved models (NaN, not invertible)."""
        def nan(*shape):
            return np.full(shape, np.nan)
        return cls(v_mm=nan(m, n), gain=nan(m, n), cov=nan(m, 5, 5), cond=nan(m),
                   invertible=np.zeros(m, bool), r=nan(m, n), w=nan(m, n),
                   mdb_mm=nan(m, n), sigma0_mm=nan(m), sig_q=nan(m, n),
                   dof=np.zeros(m, int))

    def store(self, rows, into: Statistics) -> None:
        """Copy these statistics into rows ``rows`` (a slice or index array) of ``into``."""
        for f in dataclasses.fields(self):
            getattr(into, f.name)[rows] = getattr(self, f.name)


class _Scalars(NamedTuple):
    """Per-model Python values of one :class:`ROResult` (from lists made once a batch)."""

    n_used: int
    theta: list
    sigmas: list
    first: list
    sigma0: float
    iterations: int
    converged: bool
    reset: bool
    rounds: int
    rejected: list


class _Rows(NamedTuple):
    """Per-model arrays of one :class:`ROResult`."""

    covariance: np.ndarray
    correlation: np.ndarray
    R_left: np.ndarray
    R_right: np.ndarray
    base_dir: np.ndarray
    used: np.ndarray
    residuals_mm: np.ndarray
    theta: np.ndarray
    redundancy_numbers: np.ndarray
    w_statistics: np.ndarray
    mdb_mm: np.ndarray


_ROW_FIELDS = _Rows._fields


@dataclass(frozen=True)
class _Lists:
    """The per-model values of a batch as Python lists, made in one call each (indexing
    numpy arrays element by element would cost more than building the results)."""

    code: list
    n_used: list
    n_mask: list
    near_line: list
    cond: list
    max_corr: list
    restarted: list
    iterations: list
    sigma0: list
    converged: list
    reset: list
    rounds: list
    theta: list
    sigmas: list
    first: list
    ids: tuple
    rows: dict
    flag: list


@dataclass(frozen=True, eq=False)
class BatchSolution:
    """Array form of a batch of relative orientations (no per-model objects).

    Shapes: m models, n (padded) points.  ``theta`` (m, 5) in the order of
    ``NAMES[system]`` (NaN for failed models), ``sigmas`` (m, 5), ``covariance`` and
    ``correlation`` (m, 5, 5), ``R_left``/``R_right`` (m, 3, 3), ``base_dir`` (m, 3),
    ``ok``/``converged`` (m,), ``reason_code`` (m,) int (the values of :class:`Reason`),
    ``iterations`` (m,), ``used``/``mask`` (m, n), ``residuals_mm`` (m, n),
    ``sigma0_mm`` (m,), ``redundancy_numbers``/``w_statistics``/``mdb_mm`` (m, n),
    ``rejected`` (list of m lists of point indices, in rejection order).
    :meth:`result` builds the :class:`ROResult` of one model.
    """

    opts: ROOptions
    theta: np.ndarray
    sigmas: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    R_left: np.ndarray
    R_right: np.ndarray
    base_dir: np.ndarray
    ok: np.ndarray
    converged: np.ndarray
    reason_code: np.ndarray
    iterations: np.ndarray
    rounds: np.ndarray
    used: np.ndarray
    mask: np.ndarray
    residuals_mm: np.ndarray
    sigma0_mm: np.ndarray
    redundancy_numbers: np.ndarray
    w_statistics: np.ndarray
    mdb_mm: np.ndarray
    first_iteration: np.ndarray
    reset: np.ndarray
    restarted: np.ndarray
    rejected: list
    nan_points: np.ndarray
    cond: np.ndarray
    near_line: np.ndarray
    max_corr: np.ndarray

    def __len__(self):
        return len(self.theta)

    def __repr__(self):
        m, n = self.mask.shape
        return (f"BatchSolution({self.opts.method}, {self.opts.system}, {m} models of "
                f"{n} points, {int(np.count_nonzero(self.ok))} ok)")

    @cached_property
    def _lists(self) -> _Lists:
        rows = {name: list(getattr(self, name)) for name in _ROW_FIELDS
                if name not in ("used", "theta")}
        # copies where the result owns its array
        rows["used"] = list(self.used.copy())
        rows["theta"] = list(self.theta.copy())
        n_used = self.used.sum(1)
        with np.errstate(invalid="ignore"):       # the tests of _warning_list, vectorised
            flag = ((n_used < MIN_POINTS + 1) | (self.near_line < 0.1) | (self.cond > 1e6)
                    | (self.max_corr > 0.99) | self.restarted | (self.iterations > 15))
        return _Lists(
            code=self.reason_code.tolist(), n_used=n_used.tolist(),
            n_mask=self.mask.sum(1).tolist(), near_line=self.near_line.tolist(),
            cond=self.cond.tolist(), max_corr=self.max_corr.tolist(),
            restarted=self.restarted.tolist(), iterations=self.iterations.tolist(),
            sigma0=self.sigma0_mm.tolist(), converged=self.converged.tolist(),
            reset=self.reset.tolist(), rounds=self.rounds.tolist(),
            theta=self.theta.tolist(), sigmas=self.sigmas.tolist(),
            first=self.first_iteration.tolist(),
            ids=tuple(map(str, range(self.mask.shape[1]))), rows=rows, flag=flag.tolist())

    def result(self, i: int, point_ids=None) -> ROResult:
        """The ROResult of model i; ``point_ids`` as in :func:`.solve.solve_batch`."""
        return self.results(point_ids, [i])[0]

    def results(self, point_ids=None, indices=None) -> list[ROResult]:
        """The ROResult of every model (or of ``indices``), built in one loop with the
        per-batch lookups hoisted out of it."""
        opts = self.opts
        py = self._lists
        n = self.mask.shape[1]
        if indices is None:
            idx = range(len(py.code))
            def pick(values):
                return values
        else:
            idx = list(indices)
            def pick(values):
                return [values[i] for i in idx]
        # the per-model tuples made by map over the lists (no Python loop per field)
        scalars = map(_Scalars, pick(py.n_used), pick(py.theta), pick(py.sigmas),
                      pick(py.first), pick(py.sigma0), pick(py.iterations),
                      pick(py.converged), pick(py.reset), pick(py.rounds),
                      pick(self.rejected))
        rows = map(_Rows, *(pick(py.rows[k]) for k in _ROW_FIELDS))
        code_l, flag_l = py.code, py.flag
        out = []
        for i, s, r in zip(idx, scalars, rows):
            ids = py.ids if point_ids is None else ids_of(point_ids, i, n)
            code = code_l[i]
            if code in _GENERIC:
                reason = _REASON_TEXT[code]
            else:
                reason = reason_text(code, ids, self.nan_points[i], py.n_mask[i],
                                     opts.max_iter)
            warnings = (warning_list(s.n_used, py.near_line[i], py.cond[i], py.max_corr[i],
                                     py.restarted[i], s.iterations)
                        if code == 0 and flag_l[i] else [])
            out.append(make_result(opts, ids, code, reason, warnings, s, r))
        return out


def make_result(opts: ROOptions, ids: tuple, code: int, reason: str, warnings: list,
                s: _Scalars, rows: _Rows) -> ROResult:
    """The ROResult of one model from its Python values ``s`` and its arrays ``rows``."""
    names = NAMES[opts.system]
    v_mm = rows.residuals_mm
    values = dict(
        ok=code == 0, reason=reason, method=opts.method, system=opts.system,
        elements=dict(zip(names, s.theta)), sigmas=dict(zip(names, s.sigmas)),
        covariance=rows.covariance, correlation=rows.correlation, R_left=rows.R_left,
        R_right=rows.R_right, base_dir=rows.base_dir, used=rows.used,
        rejected=[ids[j] for j in s.rejected], residuals_mm=v_mm, sigma0_mm=s.sigma0,
        iterations=s.iterations, converged=s.converged, redundancy=max(s.n_used - 5, 0),
        warnings=warnings, point_ids=ids, theta=rows.theta,
        rejected_residuals_mm={ids[j]: float(v_mm[j]) for j in s.rejected},
        redundancy_numbers=rows.redundancy_numbers, w_statistics=rows.w_statistics,
        mdb_mm=rows.mdb_mm, first_iteration=dict(zip(names, s.first)), reset=s.reset,
        rounds=s.rounds, reason_code=_BY_CODE[code])
    # every field given: set them at once (the frozen __init__ sets 29 fields one
    # object.__setattr__ at a time, ~12 us a result, half the cost of a list of results)
    res = object.__new__(ROResult)
    res.__dict__.update(values)
    return res


def reason_text(code: int, ids: tuple, nan_points: np.ndarray, n_mask: int,
                max_iter: int) -> str:
    """Why a model failed (reason code -> text naming the points or counts)."""
    if code == Reason.NAN_COORDINATES:
        bad_ids = [ids[j] for j in np.flatnonzero(nan_points)]
        return f"NaN in the image coordinates of point(s) {', '.join(bad_ids)}"
    if code == Reason.TOO_FEW_POINTS:
        return (f"only {n_mask} common points: relative orientation "
                f"needs at least 5 (6 for any check)")
    if code == Reason.NOT_CONVERGED:
        return f"did not converge in {max_iter} iterations"
    return _REASON_TEXT[code]


def warning_list(n_used: int, near_line: float, cond: float, max_corr: float,
                 restarted: bool, iterations: int) -> list[Diagnostic]:
    """Warnings of a solved model, from its Python scalars."""
    warnings = []
    if n_used == 5:
        warnings.append(warning("ro.no_redundancy", "only 5 points: no redundancy, no sigma0 "
                                "and no blunder check", figures={"n_points": 5}))
    elif n_used < MIN_POINTS + 1:
        warnings.append(warning("ro.weak_redundancy", f"only {n_used} points: weak redundancy",
                                figures={"n_points": n_used}))
    if near_line < 0.1:
        warnings.append(warning("ro.points_near_line", "points near a line (spread ratio "
                                f"{near_line:.3f})", figures={"spread_ratio": near_line}))
    if cond > 1e6:
        warnings.append(warning("ro.ill_conditioned", "weak geometry: condition number of the "
                                f"normal equations {cond:.1e} (near-critical configuration)",
                                figures={"condition": cond}))
    if max_corr > 0.99:
        warnings.append(warning("ro.dependent_elements", "elements nearly dependent (a "
                                "correlation above 0.99)", figures={"max_correlation": max_corr}))
    if restarted:
        warnings.append(warning("ro.restarted", "the chosen start failed or gave an "
                                "implausible solution (points behind the photos or large "
                                "residuals); solved again from another start"))
    if iterations > 15:
        warnings.append(warning("ro.slow_convergence", f"slow convergence ({iterations} "
                                "iterations)", figures={"iterations": iterations}))
    return warnings


def ids_of(point_ids, i: int, n: int) -> tuple:
    """The n point ids of model i: ``point_ids`` is one sequence for every model or one
    sequence per model; missing ids are the point indices."""
    if point_ids is None:
        return tuple(map(str, range(n)))
    if len(point_ids) and not isinstance(point_ids[0], str) and hasattr(point_ids[0], "__len__"):
        ids = tuple(str(p) for p in point_ids[i])
    else:
        ids = tuple(str(p) for p in point_ids)
    if len(ids) < n:
        ids = ids + tuple(str(j) for j in range(len(ids), n))
    return ids
