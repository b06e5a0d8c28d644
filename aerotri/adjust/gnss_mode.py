"""Which GNSS correction model a bundle uses: ``--gnss auto`` resolved from the control, and
the drift F test that upgrades ``shift`` to ``shift-drift`` when the data drift.

:func:`resolve_gnss_mode` is what :func:`aerotri.adjust.bundle.adjust_bundle` does with
``options.gnss``; :func:`choose_gnss_solution` is the ``auto`` policy of a whole block
adjustment (solve with a shift, test the drifts, keep the better-founded solution) and says
why in its notes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from aerotri.adjust.gnss import drift_test
from aerotri.diagnostics import Diagnostic, note, warning, with_code
from aerotri.errors import DegenerateGeometryError

WEAK_CORRECTION_CODES = ("gnss.weak_correction", "gnss.indeterminate_correction")
"""Codes of the warnings that a GNSS correction is weakly determined or indeterminate."""


def resolve_gnss_mode(block, gnss: str | None) -> str | None:
    """The GNSS correction model an adjustment uses: None without gnss.csv (or when
    ``gnss`` is None), ``gnss`` as given, or for ``auto``: ``shift`` when the control
    knows a point in plan and one in height (the per-strip datum offsets of GNSS are the
    error production AT always corrects; a drift needs height control at the strip ends or
    cross strips to be determined, so it is asked for, not assumed), else ``none`` (the
    GNSS alone gives the datum)."""
    if block.navigation is None or gnss is None:
        return None
    if gnss != "auto":
        return gnss
    used = block.ground.used_mask() if block.ground is not None else np.zeros((0, 3), bool)
    roles = np.array(block.ground.roles if block.ground is not None else (), dtype=object)
    ctrl = np.isin(roles, ("control", "horizontal", "vertical"))
    plan = int(np.sum(ctrl & used[:, 0])) if len(roles) else 0
    height = int(np.sum(ctrl & used[:, 2])) if len(roles) else 0
    return "shift" if plan >= 1 and height >= 1 else "none"


def gnss_notes(block, gnss: str | None, method: str) -> tuple[Diagnostic, ...]:
    """What the options say about GNSS that the block cannot do: a correction asked for
    without gnss.csv, gnss.csv given to the independent models."""
    if block.navigation is None and gnss not in (None, "auto"):
        return (warning("gnss.ignored_no_gnss_csv",
                        f"--gnss {gnss} ignored: the block has no gnss.csv"),)
    if method != "bundle" and block.navigation is not None and gnss is not None:
        return (warning("gnss.ignored_by_method",
                        "gnss.csv is used by the bundle only; the independent-model "
                        "adjustment ignores it"),)
    return ()


def choose_gnss_solution(block, gnss: str | None, solve: Callable[[str | None], object]):
    """Solve the bundle with the GNSS model of ``gnss`` (``solve(mode)`` -> result) and,
    for ``auto`` with control, test whether the strips drift.

    Returns
    -------
    result, notes : AdjustmentResult, tuple of Diagnostic
        The ``shift`` solution, or the ``shift-drift`` one when its drifts are significant
        (the F test of :func:`aerotri.adjust.gnss.drift_test`) and the control determines
        them (no weak-correction warning); the notes say which was chosen and why.
    """
    mode = resolve_gnss_mode(block, gnss)
    res = solve(mode)
    notes: tuple = ()
    if gnss == "auto" and mode == "shift" and res.gnss is not None:
        res, notes = _drift_if_the_data_drift(res, lambda: solve("shift-drift"))
    if gnss == "auto" and res.gnss is not None and res.gnss.mode == mode:
        why = ("and control" if mode == "shift"
               else "and no control: the GNSS positions give the datum")
        notes += (note("gnss.mode_chosen", f"GNSS corrections: {mode} (the default with "
                       f"gnss.csv {why}; --gnss chooses)", figures={"mode": mode}),)
    return res, notes


def _drift_if_the_data_drift(res, solve_drift):
    try:
        alt = solve_drift()
    except DegenerateGeometryError as e:
        # the control cannot carry a drift per strip (one control point): shift it is
        return res, (note("gnss.drift_not_posable", "GNSS: shift kept; a drift per strip "
                          f"cannot be determined with this control ({e.code})",
                          figures={"refusal": e.code}),)
    test = drift_test(res, alt)
    figures = (f"F {test.F:.1f} on {test.q} and {test.redundancy} degrees of freedom, "
               f"p {test.p_value:.1e}; sigma0 {res.sigma0:.2f} with shift, "
               f"{alt.sigma0:.2f} with shift-drift")
    figs = {"F": test.F, "q": test.q, "redundancy": test.redundancy, "p_value": test.p_value,
            "sigma0_shift": res.sigma0, "sigma0_shift_drift": alt.sigma0}
    if not test.significant:
        return res, (note("gnss.drift_not_significant", "GNSS: the per-strip drifts are not "
                          f"significant ({figures}): shift kept", figures=figs),)
    weak = with_code(alt.gnss.warnings if alt.gnss is not None else (), *WEAK_CORRECTION_CODES)
    if weak:
        return res, (warning("gnss.drift_undetermined",
                             f"GNSS: the data drift ({figures}), but the control does not "
                             "determine the drifts (see the next warning), so the shift "
                             "solution is kept: its check points carry the drift",
                             figures=figs),) + weak
    return alt, (note("gnss.drift_chosen", "GNSS corrections: shift-drift chosen, the drifts "
                      f"are significant ({figures})", figures=figs),)
