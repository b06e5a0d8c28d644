"""One block adjustment from a Block to its result (orchestration; no file access).

``aerotri block`` reads the block, calls :func:`run_block` and writes what it returns;
``aerotri report table4``, batch and Monte Carlo call it once per configuration.  The
stages: localize -> relative orientation and models (where the start or the method needs
them) -> start values -> adjustment -> verdict -> comparison with the check points.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from aerotri.accuracy import (
    CHECK_ROLES,
    CONTROL_ROLES,
    Accuracy,
    PointDifferences,
    accuracy,
    point_differences,
)
from aerotri.adjust.bundle import adjust_bundle
from aerotri.adjust.datum import choose_datum
from aerotri.adjust.gnss_mode import choose_gnss_solution, gnss_notes
from aerotri.adjust.independent import adjust_independent_models
from aerotri.adjust.options import FREE_DATUMS, AdjustOptions
from aerotri.adjust.result import AdjustmentResult
from aerotri.adjust.selfcal import adjust_selfcal, resolve_calibration
from aerotri.adjust.verdict import (
    Verdict,
    far_check_warnings,
    judge,
    model_warnings,
    refuse_implausible,
    single_strip_calibration,
    systematic_hint,
)
from aerotri.block import GroundPoints
from aerotri.chaining.start import StartValues, initial_network, needs_models
from aerotri.crs import LocalFrame
from aerotri.errors import DegenerateGeometryError, ResultFailedError
from aerotri.model import form_models
from aerotri.network import Network
from aerotri.pipeline.frame import localize
from aerotri.pipeline.ro import ro_options_for
from aerotri.progress import reporting
from aerotri.relative import ROOptions
from aerotri.relative.block import orient_block
from aerotri.report.build import GroupDifferences, block_report

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class BlockRun:
    """A block adjustment and its accuracy.

    Attributes
    ----------
    block_name : str
    method : str
    result : AdjustmentResult
    check, control : aerotri.accuracy.PointDifferences
        Adjusted minus known, check points and control points.
    initial_warnings : tuple of Diagnostic
        Warnings and notes of the start values, model formation and the pipeline's choices.
    frame : aerotri.crs.LocalFrame or None
        The local frame of the adjustment; the network in ``result`` is in it, ``check``
        and ``control`` are in the block's CRS.
    options : AdjustOptions
        The options the block was adjusted with (``calibrate`` resolved for the block:
        never ``auto``, :func:`aerotri.adjust.selfcal.resolve_calibration`).
    verdict : aerotri.adjust.verdict.Verdict
        Whether the result is acceptable (:func:`aerotri.adjust.verdict.judge`); a failed
        one is still returned, for the report, and the CLI exits 3.
    """

    block_name: str
    method: str
    result: AdjustmentResult
    check: PointDifferences
    control: PointDifferences
    initial_warnings: tuple = ()
    frame: LocalFrame | None = None
    options: AdjustOptions | None = None
    verdict: Verdict = Verdict()

    def __repr__(self) -> str:
        return (f"BlockRun({self.block_name!r}, {self.method}, {len(self.check)} check points, "
                f"sigma0 {self.result.sigma0:.3f}, {len(self.result.rejected)} rejected"
                f"{'' if self.verdict.ok else ', ' + self.verdict.headline()})")

    @property
    def accuracy(self) -> Accuracy:
        """Check-point accuracy (m_x, m_y, m_z in metres)."""
        return accuracy(self.check)

    def accepted(self) -> BlockRun:
        """This run, or :class:`aerotri.errors.ResultFailedError` (its failures as records)
        when it failed its verdict: the cells of batch, study and Monte Carlo tables are
        marked failed instead of tabulated."""
        if not self.verdict.ok:
            raise ResultFailedError(
                f"{self.block_name}: failed its verdict: "
                + "; ".join(f"{f.code}: {f.message}" for f in self.verdict.failures),
                code=self.verdict.codes[0], failures=self.verdict.failures)
        return self

    def group(self) -> GroupDifferences:
        rejected = [f"{r.point}@{r.photo}" for r in self.result.rejected]
        return GroupDifferences(self.block_name, self.check, self.control,
                                {"method": self.method, "rejected": rejected})

    def report(self, block, *, provenance: dict | None = None) -> dict:
        """The complete JSON-ready report (schema ``aerotri.block/2``, see
        :func:`aerotri.report.build.block_report`); ``block`` is the block as read."""
        return block_report(self, block, provenance=provenance)


def start_values(block, ro: ROOptions | None = None) -> StartValues:
    """The start values of ``block`` as :func:`run_block` finds them: relative orientation
    and models where they are needed, then :func:`aerotri.chaining.start.initial_network`
    (``block`` in the frame of the adjustment)."""
    if not needs_models(block):
        return initial_network(block)
    block_ro = orient_block(block, ro if ro is not None else ro_options_for(block))
    return initial_network(block, block_ro, form_models(block_ro))


def run_block(block, options: AdjustOptions | None = None, *, ro: ROOptions | None = None,
              initial: Network | None = None, progress=None, **changes) -> BlockRun:
    """Adjust a block and compare it with its check and control points.

    Parameters
    ----------
    block : Block
    options : AdjustOptions, optional
        Method, robust kernel, rejection, covariances, GNSS, self-calibration, CRS; default
        ``AdjustOptions()``, with ``changes`` to its fields (:meth:`AdjustOptions.of`).
    ro : aerotri.relative.ROOptions, optional
        Relative orientation options (initial values; the models of the independent-model
        method); default :func:`aerotri.pipeline.ro_options_for` of the block.
    initial : Network, optional
        Initial values; default :func:`aerotri.chaining.start.initial_network`.  With a CRS
        (``options.crs`` or the block's) it must be in the local frame of
        :func:`aerotri.pipeline.frame.localize`.
    progress : callable, optional
        Called with a short message as each stage starts (else the messages are logged).
    """
    o = AdjustOptions.of(options, **changes)
    # --calibrate auto: the cameras the block marks uncalibrated, or none at all
    calibrate, calibrate_notes = resolve_calibration(block, o.calibrate, o.method)
    o = replace(o, calibrate=calibrate)
    ro = ro if ro is not None else ro_options_for(block)
    stage = progress if progress is not None else log.info
    o, datum_note = _resolve_datum(block, o)
    # map coordinates are not Cartesian (earth curvature, projection scale): adjust in the
    # local topocentric frame, report in the CRS
    local, frame = localize(block, crs_override=o.crs)
    notes = tuple(w for w in local.warnings if w not in block.warnings) + calibrate_notes
    notes += (datum_note,) if datum_note is not None else ()
    models = block_ro = None
    if (initial is None and needs_models(local)) or o.method == "independent-models":
        stage(f"relative orientation and model formation of {len(local.models)} "
              f"model{'' if len(local.models) == 1 else 's'}")
        block_ro = orient_block(local, ro)
        models = form_models(block_ro, covariance="none" if o.method == "bundle"
                             else o.model_covariance)
    failure = None
    if initial is None:
        stage("initial values: " + ("chaining of the models into strips and the block"
                                    if needs_models(local) else "from exterior.csv or GNSS/IMU"))
        start = initial_network(local, block_ro, models, free=o.datum in FREE_DATUMS)
        initial, failure, notes = start.network, start.chaining_failure, notes + start.warnings
    stage(f"{o.method} adjustment of {len(initial.photo_ids)} photos, "
          f"{len(local.image)} observations")
    with reporting(stage):
        res, more = _adjust(local, initial, o, block_ro, models, stage)
    _log_result(o.method, res)
    if o.method == "bundle":
        refuse_implausible(local, res, failure)
    check, control = _compare(local, block, res.network, frame)
    notes = notes + more + far_check_warnings(check, res, o.method)
    return BlockRun(local.name, o.method, res, check, control, notes, frame, o,
                    judge(local, res, o, failure))


def _resolve_datum(block, o: AdjustOptions):
    """The options with the datum chosen on the block as given (the local block has no
    CRS; :func:`aerotri.adjust.datum.choose_datum`) and the note of the choice; a
    control datum without ground_points.csv (nor GNSS) is refused, naming the others."""
    datum, datum_note = (choose_datum(block, o.datum, o.centre_sigma_m, o.gnss)
                         if o.method == "bundle" else ("control", None))
    if datum == "control" and block.ground is None and (block.navigation is None
                                                       or o.gnss is None):
        raise DegenerateGeometryError(
            f"block {block.name} has no ground_points.csv: a block adjustment needs control "
            "(or --datum centres with --centre-sigma, or --datum free: a free network)",
            code="datum.no_control")
    return (AdjustOptions.of(o, datum=datum) if o.method == "bundle" else o), datum_note


def _adjust(block, initial, o: AdjustOptions, block_ro, models, stage):
    """The adjustment of ``o.method`` and the notes of its choices."""
    notes = gnss_notes(block, o.gnss, o.method)
    if o.method == "independent-models":
        notes += model_warnings(block_ro, models, o.model_covariance)
        return adjust_independent_models(block, models, initial, o), notes
    if o.calibrate is not None:
        c = o.calibrate
        stage(f"self-calibration {c.spec} (failing parameters "
              f"{'dropped' if c.select.value == 'drop' else 'flagged'})")
        notes += single_strip_calibration(block, c, initial)
    fit = adjust_selfcal if o.calibrate is not None else adjust_bundle
    res, gnss_choice = choose_gnss_solution(
        block, o.gnss, lambda mode: fit(block, initial, o, gnss=mode))
    return res, notes + gnss_choice + systematic_hint(block, res, o.calibrate)


def _log_result(method: str, res) -> None:
    log.info("%s adjustment: sigma0 %.3f, redundancy %d, %d rejected, %d iterations",
             method, res.sigma0, res.redundancy, len(res.rejected), res.iterations)
    log.info("gtsam cost (0.5 sum of squared whitened residuals; an optimiser figure) "
             "%.6g -> %.6g", res.initial_error, res.final_error)
    for rj in res.rejected:
        log.debug("rejected point %s on %s (w = %.1f, round %d)", rj.point, rj.photo, rj.w,
                  rj.round)


def _compare(local, original, net: Network, frame: LocalFrame):
    """Adjusted minus known at the check and control points, in the block's CRS."""
    ground = local.ground if local.ground is not None else _no_ground()
    check = point_differences(net.point_ids, net.XYZ_m, ground, roles=CHECK_ROLES)
    control = point_differences(net.point_ids, net.XYZ_m, ground, roles=CONTROL_ROLES)
    if original.ground is not None:
        check = frame.crs_point_differences(check, original.ground)
        control = frame.crs_point_differences(control, original.ground)
    return check, control


def _no_ground():
    return GroundPoints((), (), np.zeros((0, 3)), np.zeros((0, 3)))
