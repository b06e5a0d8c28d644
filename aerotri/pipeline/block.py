"""One block adjustment from a Block to a report dict (orchestration; no file access).

``aerotri block`` reads the block, calls :func:`run_block` and writes what it returns;
``aerotri report table4`` calls it once per configuration.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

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
from aerotri.adjust.independent import adjust_independent_models
from aerotri.adjust.result import AdjustmentResult
from aerotri.chaining import assemble_block_detailed, grow_block
from aerotri.crs import LocalFrame
from aerotri.errors import DegenerateGeometryError
from aerotri.io.report import GroupDifferences, block_report
from aerotri.model import form_models
from aerotri.network import Network
from aerotri.pipeline.frame import localize
from aerotri.relative import ROOptions
from aerotri.relative.block import orient_block

METHODS = ("bundle", "independent-models")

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
    initial_warnings : tuple of str
        Warnings of the initial values (chaining) and of model formation.
    frame : aerotri.crs.LocalFrame or None
        The local frame of the adjustment; the network in ``result`` is in it, ``check``
        and ``control`` are in the block's CRS.
    """

    block_name: str
    method: str
    result: AdjustmentResult
    check: PointDifferences
    control: PointDifferences
    initial_warnings: tuple[str, ...] = ()
    frame: LocalFrame | None = None

    def __repr__(self) -> str:
        return (f"BlockRun({self.block_name!r}, {self.method}, {len(self.check)} check points, "
                f"sigma0 {self.result.sigma0:.3f}, {len(self.result.rejected)} rejected)")

    @property
    def accuracy(self) -> Accuracy:
        """Check-point accuracy (m_x, m_y, m_z in metres)."""
        return accuracy(self.check)

    def group(self) -> GroupDifferences:
        rejected = [f"{r.point}@{r.photo}" for r in self.result.rejected]
        return GroupDifferences(self.block_name, self.check, self.control,
                                {"method": self.method, "rejected": rejected})

    def report(self, block, *, provenance: dict | None = None) -> dict:
        """The complete JSON-ready report (schema ``aerotri.block/2``, see
        :func:`aerotri.io.report.block_report`); ``block`` is the block as read."""
        return block_report(self, block, provenance=provenance)


def initial_network(block, ro_options=None, *, block_ro=None, models=None):
    """Initial values of a block adjustment: the chained and oriented block network.

    ``block_ro`` and ``models``: the relative orientations and models when already
    solved (see :func:`aerotri.chaining.assemble_block_detailed`).

    Returns (Network, warnings of the relative orientation policy and of chaining).  Errors
    of chaining (a strip without tie or control) propagate as
    :class:`aerotri.errors.AerotriError` naming the strip.
    """
    if block.exterior is not None and set(block.photos) <= set(block.exterior.photo_ids):
        g = grow_block(block)
        return g.network, ("start values from exterior.csv",) + g.warnings
    if block_ro is None:
        block_ro = orient_block(block, ro_options)
    if models is None:
        models = form_models(block_ro)
    try:
        a = assemble_block_detailed(block, ro_options, block_ro=block_ro, models=models)
    except DegenerateGeometryError as e:
        g = _grow_from_chained(block, ro_options, block_ro, models)
        resected = sorted(p for p, h in g.how.items() if h.startswith("resection"))
        # the chaining error names every strip: its first clause says enough here
        why = str(e) if len(str(e)) <= 160 else str(e)[:157].rstrip() + "..."
        note = (f"strip chaining failed ({why}); start values by block growing from the "
                f"models that solved" + (f", photo(s) {', '.join(resected)} by resection"
                                         if resected else ""))
        return g.network, tuple(block_ro.warnings) + (note,) + g.warnings
    return a.network, tuple(block_ro.warnings) + tuple(a.warnings)


def _grow_from_chained(block, ro_options, block_ro, models):
    """Block growing seeded with the strips that chain and orient: their photos keep
    their chained poses, the others are resected photo by photo from the points those
    photos intersect.  Merging every model into pieces instead accumulates the models'
    errors over the whole block (kilometres at 1,000 photos, clean or not) and is
    quadratic in the models; it stays the way when no strip chains."""
    try:
        part = assemble_block_detailed(block, ro_options, block_ro=block_ro, models=models,
                                       partial=True)
    except DegenerateGeometryError:
        return grow_block(block, models)
    left_out = {sid for sid, how in part.attached.items() if how.startswith("left out")}
    return grow_block(block, [m for m in models if m.strip in left_out],
                      seeds=(part.network,))


DEFAULT_ROBUST = {"bundle": "huber", "independent-models": "none"}
"""Default robust kernel by method: the bundle's first round under Huber, then data
snooping (measured best, docs/reliability.md); independent models without (a kernel would
need one factor per point and drop the joint model covariances)."""


def run_block(block, method: str = "bundle", ro_options=None, *, robust: str | None = None,
              reject_threshold: float | None = 4.0, covariance="check",
              centre_sigma_m: float | None = None, initial: Network | None = None,
              model_covariance: str = "intersection", crs=None,
              progress=None) -> BlockRun:
    """Adjust a block by ``method`` and compare with its check and control points.

    Parameters
    ----------
    block : Block
    method : {"bundle", "independent-models"}
    ro_options : aerotri.relative.ROOptions, optional
        Relative orientation options (initial values; the models of the
        independent-model method).  Default ``ROOptions()``.
    robust : {"none", "huber", "cauchy"}, optional
        Default :data:`DEFAULT_ROBUST` of the method.
    reject_threshold, covariance, centre_sigma_m
        See :func:`aerotri.adjust.bundle.adjust_bundle`.
    initial : Network, optional
        Initial values; default :func:`initial_network`.
    model_covariance : {"intersection", "propagated"}
        Independent models only: per-point intersection covariances, or each model's joint
        covariance propagated through its relative orientation.
    crs : str, optional
        Overrides ``block.crs``.  With a CRS the whole computation (chaining and the
        adjustment) runs in the local topocentric frame of
        :func:`aerotri.pipeline.frame.localize` and the differences are restated in the CRS's
        axes (metres); ``initial`` must then be in that local frame.
    progress : callable, optional
        Called with a short message as each stage starts (the CLI prints them to stderr).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    if ro_options is None:
        ro_options = ROOptions()
    if robust is None:
        robust = DEFAULT_ROBUST[method]

    def stage(msg):
        # one channel per message: the caller's progress lines, or the log
        if progress is not None:
            progress(msg)
        else:
            log.info(msg)

    if block.ground is None:
        raise DegenerateGeometryError(f"block {block.name} has no ground_points.csv: a block "
                                      "adjustment needs control")
    original = block
    # map coordinates are not Cartesian (earth curvature, projection scale): adjust in the
    # local topocentric frame, report in the CRS
    block, frame = localize(original, crs_override=crs)
    warnings: tuple = tuple(w for w in block.warnings if w not in original.warnings)
    block_ro = models = None
    if initial is None or method == "independent-models":
        n = len(block.models)
        stage(f"relative orientation and model formation of {n} model{'' if n == 1 else 's'}")
        # one RO of every model: the initial values and the independent models share it
        block_ro = orient_block(block, ro_options)
        models = form_models(block_ro, covariance="none" if method == "bundle"
                             else model_covariance)
    if initial is None:
        stage("initial values: chaining of the models into strips and the block")
        initial, w0 = initial_network(block, block_ro=block_ro, models=models)
        warnings = warnings + tuple(w0)
    stage(f"{method} adjustment of {len(initial.photo_ids)} photos, "
          f"{len(block.image)} observations")
    if method == "bundle":
        res = adjust_bundle(block, initial, robust=robust, reject_threshold=reject_threshold,
                            covariance=covariance, centre_sigma_m=centre_sigma_m)
    else:
        warnings = tuple(warnings) + _model_warnings(block_ro, models, model_covariance)
        res = adjust_independent_models(block, models, initial, robust=robust,
                                        reject_threshold=reject_threshold,
                                        covariance=covariance, centre_sigma_m=centre_sigma_m)
    log.info("%s adjustment: sigma0 %.3f, redundancy %d, %d rejected, %d iterations",
             method, res.sigma0, res.redundancy, len(res.rejected), res.iterations)
    log.info("gtsam cost (0.5 sum of squared whitened residuals; an optimiser figure) "
             "%.6g -> %.6g", res.initial_error, res.final_error)
    for rj in res.rejected:
        log.debug("rejected point %s on %s (w = %.1f, round %d)", rj.point, rj.photo, rj.w,
                  rj.round)
    net = res.network
    check = point_differences(net.point_ids, net.XYZ_m, block.ground, roles=CHECK_ROLES)
    control = point_differences(net.point_ids, net.XYZ_m, block.ground, roles=CONTROL_ROLES)
    check = frame.crs_point_differences(check, original.ground)
    control = frame.crs_point_differences(control, original.ground)
    return BlockRun(block.name, method, res, check, control, tuple(warnings), frame)


def _model_warnings(block_ro, models, model_covariance) -> tuple[str, ...]:
    """One line per model the independent-model adjustment leaves out or weakens."""
    out = [f"model {m.strip}:{m.index} ({m.left}-{m.right}): relative orientation failed "
           f"({m.result.reason}), left out" for m in block_ro.failed]
    if model_covariance == "propagated":
        out += [f"model {m.name} ({m.left}-{m.right}): covariance propagation through the "
                "RO failed; intersection covariance used" for m in models if m.full_cov is None]
    return tuple(out)


def footprints(block, net, Z_m: float | None = None, frame=None):
    """Ground outline of every adjusted photo (frame corners projected to height Z).

    Returns
    -------
    photo_ids : tuple of str
    corners : ndarray, shape (n, 4, 2)
        X, Y of the four frame corners, metres (format from the camera, 180 mm if absent);
        in the CRS when ``frame`` (the local frame of ``net``) is given.
    """
    if Z_m is None:
        Z_m = float(np.nanmedian(net.XYZ_m[:, 2])) if len(net.point_ids) else 0.0
    out = []
    for p, R, C in zip(net.photo_ids, net.R_photo_to_frame, net.C_m):
        cam = block.camera_of(p)
        w, h = cam.format_mm or (180.0, 180.0)
        rays = np.array([[sx * w / 2, sy * h / 2, -cam.f_mm]
                         for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]) @ R.T
        lam = (Z_m - C[2]) / rays[:, 2]
        out.append(C[:2] + lam[:, None] * rays[:, :2])
    corners = np.array(out).reshape(-1, 4, 2)
    if frame is not None and not frame.is_identity and len(corners):
        flat = np.column_stack([corners.reshape(-1, 2), np.full(corners.size // 2, Z_m)])
        corners = frame.to_crs(flat)[:, :2].reshape(-1, 4, 2)
    return net.photo_ids, corners
