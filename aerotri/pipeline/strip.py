"""Load -> compute -> result objects, for whole blocks (no click, no printing).

:func:`run_strips` is ``aerotri strip``: every strip (or those named) built by relative
orientation and successive connection of its models, oriented on its own control as a
single network, and compared with its check points.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np

from aerotri.accuracy import (
    CHECK_ROLES,
    CONTROL_ROLES,
    Accuracy,
    PointDifferences,
    accuracy,
    concat,
    point_differences,
)
from aerotri.adjust import strip_bundle
from aerotri.adjust.datum import check_control_geometry, line_spread
from aerotri.adjust.noise import control_rows
from aerotri.adjust.options import AdjustOptions
from aerotri.adjust.verdict import Verdict, judge
from aerotri.chaining.orient import orient_strip
from aerotri.chaining.strip import connect_models, strip_models
from aerotri.diagnostics import Diagnostic, as_records
from aerotri.errors import AerotriError, DegenerateGeometryError
from aerotri.network import Network
from aerotri.pipeline.frame import localize
from aerotri.pipeline.ro import ro_options_for
from aerotri.relative import ROOptions
from aerotri.relative.block import orient_block
from aerotri.report.build import GroupDifferences, differences_report

STRIP_METHODS = ("similarity", "polynomial2", "polynomial3", "bundle")

STRIP_BUNDLE = AdjustOptions(robust="none", gnss=None, covariance="check")
"""The adjustment of ``aerotri strip --method bundle``: least squares with data snooping at
the default threshold (the strip's few control points carry no robust first round), without
GNSS (a single network on its own control)."""


@dataclass(frozen=True, eq=False)
class StripRun:
    """One strip of ``aerotri strip``.

    Attributes
    ----------
    strip : str
    models : int
    rejected : tuple of (int, str)
        (model number 1-based, point) rejected in relative orientation.
    connection_rms : tuple of float
        RMS residual of each model connection, strip units (base of the first model = 1).
    method : str
    network : Network or None
        The strip in the ground frame (None when it failed); with a ground CRS, in the
        block's local topocentric frame (:func:`aerotri.pipeline.frame.localize`), while ``check``
        and ``control`` are in the CRS.
    check, control : PointDifferences
        Adjusted minus known.
    error : str
        Why the strip failed ("" when it did not).
    failure : Diagnostic or None
        The refusal that failed it (its code and the objects it names).
    warnings : tuple of str
    model_details : tuple of dict
        Per model: photos, points used, points rejected in RO, RO sigma0 (mm), RMS
        residual y-parallax of the used points (mm), and the RMS residual and the points
        of its connection to the previous model (strip units; None for the first).
    """

    strip: str
    models: int
    rejected: tuple[tuple[int, str], ...]
    connection_rms: tuple[float, ...]
    method: str
    network: Network | None
    check: PointDifferences
    control: PointDifferences
    error: str = ""
    warnings: tuple = ()
    model_details: tuple[dict, ...] = ()
    failure: Diagnostic | None = None

    def __repr__(self) -> str:
        if self.error:
            return f"StripRun({self.strip!r}, FAILED: {self.error[:80]})"
        return (f"StripRun({self.strip!r}, {self.models} models, {len(self.check)} check "
                f"points, {len(self.rejected)} rejected in RO)")

    @property
    def ok(self) -> bool:
        return not self.error

    @property
    def accuracy(self) -> Accuracy:
        """Check-point accuracy of the strip (m_x, m_y, m_z in metres)."""
        return accuracy(self.check)

    def group(self) -> GroupDifferences:
        extra = {"models": self.models, "method": self.method,
                 "rejected": [f"{m}:{p}" for m, p in self.rejected],
                 "connection_rms": list(self.connection_rms),
                 "model_details": [dict(d) for d in self.model_details]}
        if self.error:
            extra["error"] = self.error
        if self.failure is not None:
            extra["failure"] = self.failure.as_dict()
        if self.warnings:
            extra["warnings"] = as_records(self.warnings)
        return GroupDifferences(self.strip, self.check, self.control, extra)


@dataclass(frozen=True, eq=False)
class StripsResult:
    """All strips of a block as single networks.

    Attributes
    ----------
    block : str
        The block's name.
    method : str
        How each strip was oriented on its control.
    runs : tuple of StripRun
        One per strip asked for, failed ones included (with their error).
    ro_options : ROOptions
        The relative-orientation options of the first strip (the camera's precision).
    """

    block: str
    method: str
    runs: tuple[StripRun, ...]
    ro_options: ROOptions = field(default_factory=ROOptions)

    def __repr__(self) -> str:
        return (f"StripsResult({self.block!r}, {self.method}, {len(self.runs)} strips, "
                f"{len(self.failed)} failed)")

    @property
    def accuracy(self) -> Accuracy:
        """Check-point accuracy pooled over the strips that succeeded (a check point seen
        in two strips counts twice, as in the paper's Table 4)."""
        return accuracy(concat([r.check for r in self.runs if r.ok]))

    @property
    def failed(self) -> tuple[StripRun, ...]:
        return tuple(r for r in self.runs if not r.ok)

    def groups(self) -> list[GroupDifferences]:
        return [r.group() for r in self.runs]

    def report(self) -> dict:
        """The JSON layout of issue 4 (see :mod:`aerotri.report.build`)."""
        return differences_report(self.groups(), extra={
            "block": self.block, "method": self.method, "ro_options": asdict(self.ro_options)})


def _empty():
    e = np.zeros((0, 3))
    return PointDifferences((), (), e, e, e)


def run_strip(block, strip_id: str, method: str = "similarity",
              ro: ROOptions | None = None) -> StripRun:
    """Build one strip, orient it on its own control and compare its check points.

    ``ro``: the relative orientation options (default :func:`ro_options_for` of the strip).

    Raises
    ------
    AerotriError
        When the strip cannot be built or oriented (message names strip and models).
    """
    if method not in STRIP_METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {', '.join(STRIP_METHODS)}")
    if len(block.strip(strip_id).photos) < 2:
        raise DegenerateGeometryError(f"strip {strip_id}: fewer than two photos, no model",
                                      code="chaining.too_few_photos", strips=[strip_id])
    block_ro = orient_block(block, ro if ro is not None else ro_options_for(block, strip_id),
                            strip=strip_id)
    sn = connect_models(strip_id, strip_models(block_ro, strip_id))
    oriented = orient_strip(sn, block.ground, "similarity" if method == "bundle" else method)
    net = oriented.network
    warnings = tuple(sn.warnings)
    if method != "bundle":
        # the control must fix the strip by its geometry, as the bundle's must (on one
        # line the strip may roll about it; the fit's residuals would not show it)
        warnings += tuple(check_control_geometry(
            net.point_ids, control_rows(block.ground, net.point_ids), net.XYZ_m,
            width_m=line_spread(net.XYZ_m[:, :2])[0]))
    verdict = Verdict()
    if method == "bundle":
        res = strip_bundle(block, strip_id, net, STRIP_BUNDLE)
        net = res.network
        warnings += tuple(res.warnings)
        verdict = judge(block, res, STRIP_BUNDLE)
    return StripRun(strip_id, len(sn.models), tuple((m + 1, p) for m, p in sn.rejected),
                    tuple(c.rms for c in sn.connections), method, net,
                    point_differences(net.point_ids, net.XYZ_m, block.ground, CHECK_ROLES),
                    point_differences(net.point_ids, net.XYZ_m, block.ground, CONTROL_ROLES),
                    error="; ".join(f.message for f in verdict.failures),
                    failure=verdict.failures[0] if verdict.failures else None,
                    warnings=warnings, model_details=_model_details(sn))


def _model_details(sn) -> tuple[dict, ...]:
    conn = {c.index: c for c in sn.connections}
    out = []
    for m in sn.models:
        c = conn.get(m.index)
        yp = np.asarray(m.y_parallax_mm, float)
        out.append({"model": m.index + 1, "left": m.left, "right": m.right,
                    "points": len(m.point_ids), "rejected": list(m.rejected),
                    "sigma0_mm": float(m.sigma0_mm),
                    "y_parallax_rms_mm": float(np.sqrt(np.mean(yp ** 2))) if yp.size else None,
                    "connection_rms": None if c is None else c.rms,
                    "connection_points": None if c is None else list(c.points)})
    return tuple(out)


def run_strips(block, strip_ids=None, method: str = "similarity", *,
               ro: ROOptions | None = None, crs=None, **changes) -> StripsResult:
    """Every strip (or those named) as a single network on its own control.

    A strip that fails is kept in the result with its error (the others carry on).

    Parameters
    ----------
    block : Block
    strip_ids : sequence of str, optional
    method : {"similarity", "polynomial2", "polynomial3", "bundle"}
    ro : ROOptions, optional
        Relative orientation options, with ``changes`` to its fields; default
        :func:`ro_options_for` of each strip (its camera's image precision).
    crs : str, optional
        Overrides ``block.crs`` (the ``--crs`` option).
    """
    ids = [s.id for s in block.strips] if not strip_ids else list(dict.fromkeys(strip_ids))
    bad = [s for s in ids if s not in {s.id for s in block.strips}]
    if bad:
        raise AerotriError(f"no strip {', '.join(bad)} in block {block.name}; strips: "
                           f"{', '.join(s.id for s in block.strips)}",
                           code="block.unknown_strip", strips=bad)
    if block.ground is None:
        raise AerotriError(f"block {block.name} has no ground_points.csv: strips cannot be "
                           "oriented without control", code="datum.no_control")
    # map coordinates are not Cartesian (earth curvature, projection scale): compute in
    # the local topocentric frame, report in the CRS
    local, frame = localize(block, crs_override=crs)
    runs = []
    for sid in ids:
        try:
            run = run_strip(local, sid, method, ro_options_for(block, sid, ro, **changes))
            if not frame.is_identity:
                run = replace(run, check=frame.crs_point_differences(run.check, block.ground),
                              control=frame.crs_point_differences(run.control, block.ground))
            runs.append(run)
        except AerotriError as e:
            runs.append(StripRun(sid, len(block.strip(sid).models), (), (), method, None,
                                 _empty(), _empty(), error=str(e),
                                 failure=e.diagnostic()))
    return StripsResult(block.name, method, tuple(runs),
                        ro_options_for(block, ids[0], ro, **changes))


__all__ = ["STRIP_BUNDLE", "STRIP_METHODS", "StripRun", "StripsResult", "run_strip",
           "run_strips"]
