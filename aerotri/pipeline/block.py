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
    FAR_CHECK_FACTOR,
    Accuracy,
    PointDifferences,
    accuracy,
    far_check_points,
    point_differences,
)
from aerotri.adjust.bundle import adjust_bundle
from aerotri.adjust.gnss import drift_test
from aerotri.adjust.independent import adjust_independent_models
from aerotri.adjust.result import AdjustmentResult
from aerotri.adjust.selfcal import SelfCalOptions, adjust_selfcal
from aerotri.block import GroundPoints
from aerotri.chaining import assemble_block_detailed, grow_block
from aerotri.chaining.gnss import navigation_start
from aerotri.crs import LocalFrame
from aerotri.errors import DegenerateGeometryError, NotConvergedError
from aerotri.model import form_models
from aerotri.network import Network
from aerotri.pipeline.frame import localize
from aerotri.relative import ROOptions
from aerotri.relative.block import orient_block
from aerotri.report.build import GroupDifferences, block_report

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
        :func:`aerotri.report.build.block_report`); ``block`` is the block as read."""
        return block_report(self, block, provenance=provenance)


@dataclass(frozen=True)
class StartValues:
    """Initial values of a block adjustment and how they were found.

    Attributes
    ----------
    network : Network
        Photos (rotations, centres) and points in the ground frame.
    warnings : tuple of str
        Of the relative orientation policy and of chaining.
    chaining_failure : str or None
        Where strip chaining broke (the first clause of its error) when block growing from
        the models gave the start instead; None when chaining (or exterior.csv, GNSS/IMU)
        gave it.
    """

    network: Network
    warnings: tuple[str, ...]
    chaining_failure: str | None = None


CHAINING_FAILURE_CHARS = 160
"""Longest chaining error quoted whole in the note (longer ones are cut)."""


def initial_network(block, ro_options=None, *, block_ro=None, models=None) -> StartValues:
    """Initial values of a block adjustment: the chained and oriented block network.

    ``block_ro`` and ``models``: the relative orientations and models when already
    solved (see :func:`aerotri.chaining.assemble_block_detailed`).

    Returns
    -------
    StartValues
        Errors of chaining (a strip without tie or control) that block growing cannot
        repair propagate as :class:`aerotri.errors.AerotriError` naming the strip.
    """
    if block.exterior is not None and set(block.photos) <= set(block.exterior.photo_ids):
        g = grow_block(block)
        return StartValues(g.network, ("start values from exterior.csv",) + g.warnings)
    nav = block.navigation
    if nav is not None and nav.imu is not None:
        # GNSS and IMU orient the photos directly: no relative orientation, no chaining
        g = navigation_start(block)
        return StartValues(g.network, g.warnings)
    if block_ro is None:
        block_ro = orient_block(block, ro_options)
    if models is None:
        models = form_models(block_ro)
    try:
        a = assemble_block_detailed(block, ro_options, block_ro=block_ro, models=models)
    except DegenerateGeometryError as e:
        if nav is not None:
            # sparse control (4 corners, none): the model pieces go on the GNSS centres
            g = navigation_start(block, models)
            return StartValues(g.network, tuple(block_ro.warnings) + g.warnings)
        g = _grow_from_chained(block, ro_options, block_ro, models)
        resected = sorted(p for p, h in g.how.items() if h.startswith("resection"))
        msg = str(e)
        why = (msg if len(msg) <= CHAINING_FAILURE_CHARS
               else msg[:CHAINING_FAILURE_CHARS - 3].rstrip() + "...")
        note = (f"strip chaining failed ({why}); start values by block growing from the "
                f"models that solved" + (f", photo(s) {', '.join(resected)} by resection"
                                         if resected else ""))
        # the chaining error names every strip: its first clause says where it broke
        where = msg.split(" (need")[0].split("; ")[0]
        return StartValues(g.network, tuple(block_ro.warnings) + (note,) + g.warnings, where)
    return StartValues(a.network, tuple(block_ro.warnings) + tuple(a.warnings))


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
              progress=None, gnss: str | None = "auto",
              calibrate: SelfCalOptions | None = None) -> BlockRun:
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
    gnss : {"auto", "none", "shift", "shift-drift"} or None
        Per-strip corrections of the GNSS antenna positions when the block has gnss.csv
        (bundle only; ignored without it).  ``auto`` (the default,
        :func:`resolve_gnss_mode`): ``shift`` when the control fixes a translation
        (``shift-drift`` when the drifts are significant and determined:
        :func:`_drift_if_the_data_drift`), ``none`` without control.  None: GNSS/IMU not
        used.
    calibrate : aerotri.adjust.selfcal.SelfCalOptions, optional
        Self-calibration of the bundle (additional parameters per camera, selected by
        their tests); None or spec ``none``: the plain bundle.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    if ro_options is None:
        ro_options = ROOptions()
    if robust is None:
        robust = DEFAULT_ROBUST[method]
    if calibrate is not None and calibrate.spec.strip().lower() in ("", "none"):
        calibrate = None
    if calibrate is not None and method != "bundle":
        raise ValueError("self-calibration (--calibrate) needs the bundle method")

    def stage(msg):
        # one channel per message: the caller's progress lines, or the log
        if progress is not None:
            progress(msg)
        else:
            log.info(msg)

    if block.ground is None and (block.navigation is None or gnss is None):
        raise DegenerateGeometryError(f"block {block.name} has no ground_points.csv: a block "
                                      "adjustment needs control")
    original = block
    # map coordinates are not Cartesian (earth curvature, projection scale): adjust in the
    # local topocentric frame, report in the CRS
    block, frame = localize(original, crs_override=crs)
    warnings: tuple = tuple(w for w in block.warnings if w not in original.warnings)
    block_ro = models = None
    direct = block.navigation is not None and block.navigation.imu is not None
    if (initial is None and not direct) or method == "independent-models":
        n = len(block.models)
        stage(f"relative orientation and model formation of {n} model{'' if n == 1 else 's'}")
        # one RO of every model: the initial values and the independent models share it
        block_ro = orient_block(block, ro_options)
        models = form_models(block_ro, covariance="none" if method == "bundle"
                             else model_covariance)
    chaining_failure = None
    if initial is None:
        stage("initial values: chaining of the models into strips and the block")
        start = initial_network(block, block_ro=block_ro, models=models)
        initial, chaining_failure = start.network, start.chaining_failure
        warnings = warnings + start.warnings
    stage(f"{method} adjustment of {len(initial.photo_ids)} photos, "
          f"{len(block.image)} observations")
    mode = resolve_gnss_mode(block, gnss) if method == "bundle" else None
    if block.navigation is None and gnss not in (None, "auto"):
        warnings = warnings + (f"--gnss {gnss} ignored: the block has no gnss.csv",)
    if method != "bundle" and block.navigation is not None and gnss is not None:
        warnings = warnings + ("gnss.csv is used by the bundle only; the independent-model "
                               "adjustment ignores it",)
    if method == "bundle":
        kw = dict(robust=robust, reject_threshold=reject_threshold, covariance=covariance,
                  centre_sigma_m=centre_sigma_m)
        if calibrate is not None:
            what = ("failing parameters dropped" if calibrate.select.value == "drop"
                    else "failing parameters flagged")
            stage(f"self-calibration {calibrate.spec} ({what})")
            if len(block.strips) == 1:
                warnings = warnings + (
                    "self-calibration of a single strip: the principal distance, "
                    "distortion and affinity are barely separable from the strip's exterior "
                    "orientation and its few control points, so parameters that pass the "
                    "tests may fit the control rather than the camera; compare the check "
                    "points with and without --calibrate, or calibrate on a block of "
                    "several strips",)

            def solve(m):
                return adjust_selfcal(block, initial, calibrate, gnss=m, **kw)
        else:
            def solve(m):
                return adjust_bundle(block, initial, gnss=m, **kw)
        res = solve(mode)
        if gnss == "auto" and mode == "shift":
            res, w_drift = _drift_if_the_data_drift(res, lambda: solve("shift-drift"))
            warnings = warnings + w_drift
        if gnss == "auto" and res.gnss is not None and res.gnss.mode == mode:
            why = ("and control" if mode == "shift"
                   else "and no control: the GNSS positions give the datum")
            warnings = warnings + (f"GNSS corrections: {mode} (the default with gnss.csv "
                                   f"{why}; --gnss chooses)",)
        if calibrate is None and res.sigma0 > SYSTEMATIC_HINT_SIGMA0:
            warnings = warnings + (
                f"sigma0 {res.sigma0:.2f}: where the image residuals are systematic (lens "
                "distortion, film affinity: the residual plot of --report shows them), a "
                "self-calibration may take them up, e.g. --calibrate brown:k1,b1 "
                "(docs/camera.md); a deformation of each film needs the fiducial interior "
                "orientation instead",)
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
    if method == "bundle":
        _refuse_implausible(block, res, chaining_failure)
    net = res.network
    ground = block.ground if block.ground is not None else _no_ground()
    check = point_differences(net.point_ids, net.XYZ_m, ground, roles=CHECK_ROLES)
    control = point_differences(net.point_ids, net.XYZ_m, ground, roles=CONTROL_ROLES)
    if original.ground is not None:
        check = frame.crs_point_differences(check, original.ground)
        control = frame.crs_point_differences(control, original.ground)
    warnings = tuple(warnings) + _far_check_warnings(check, res, method)
    return BlockRun(block.name, method, res, check, control, warnings, frame)


IMPLAUSIBLE_SIGMA_FACTOR = 100.0
"""An image residual RMS above this many a-priori sigmas ..."""
IMPLAUSIBLE_FORMAT_SHARE = 0.01
"""... and above this share of the larger format side is no solution (see
:func:`_refuse_implausible`)."""


def _refuse_implausible(block, res, chaining_failure: str | None) -> None:
    """Raise when the bundle ended far from any solution of the measurements.

    A wrong start (strip chaining failed and block growing assembled the models wrongly,
    measured: area5 with corners and height chains at 5 % x 0.5 mm blunders, start values
    1.5 km off) leaves Levenberg-Marquardt in a local minimum with image residuals of
    centimetres to decimetres: check errors of kilometres, exit 0, and a sigma0 hint at
    self-calibration.  Residuals of 1 % of the format and 100 sigmas are no camera or
    film error; an a-priori sigma typed too small (residuals of a few um against 0.1 um)
    does not reach the format share.  ``chaining_failure``: where strip chaining broke
    (:attr:`StartValues.chaining_failure`), named as the likely cause.
    """
    v = np.asarray(res.residuals, float).reshape(len(res.residuals), -1)
    v = v[np.all(np.isfinite(v), axis=1)]
    if not len(v):
        return
    rms_mm = float(np.sqrt(np.mean(v ** 2)))
    sigma_mm = float(np.median([c.sigma_mm for c in block.cameras.values()]))
    sides = [max(c.format_mm) for c in block.cameras.values() if c.format_mm is not None]
    side_mm = max(sides) if sides else 2.0 * float(np.max(np.abs(block.image.xy_mm)))
    if rms_mm <= max(IMPLAUSIBLE_SIGMA_FACTOR * sigma_mm, IMPLAUSIBLE_FORMAT_SHARE * side_mm):
        return
    raise NotConvergedError(
        f"{block.name}: the bundle ended far from any solution: image residual RMS "
        f"{rms_mm:.3f} mm ({rms_mm / sigma_mm:.0f} times the a-priori sigma {1000 * sigma_mm:.1f} "
        f"um, {100 * rms_mm / side_mm:.1f} % of the {side_mm:g} mm format), sigma0 "
        f"{res.sigma0:.1f}, {len(res.rejected)} observations rejected.  Likely cause: wrong "
        "start values"
        + (f" (strip chaining failed, {chaining_failure}, and block growing from the models "
           "gave them)" if chaining_failure else "")
        + ", or gross errors (image coordinates of the wrong points, a wrong camera).  Give "
        "approximate exterior orientations (exterior.csv or gnss.csv/imu.csv), more control (plan "
        "control at the strip ends lets each strip chain on its own), or look at the "
        "relative orientations with 'aerotri strip'")


FAR_CHECK_LISTED = 10
"""Most far check points named in the warning."""


def _far_check_warnings(check: PointDifferences, res, method: str) -> tuple[str, ...]:
    """Name the check points far off the others (:func:`aerotri.accuracy.far_check_points`)
    with their rays and the check RMS without them."""
    far = far_check_points(check)
    if far.index.size == 0:
        return ()
    pts = np.asarray(res.residual_point, dtype=object)
    kept = np.all(np.isfinite(np.asarray(res.residuals, float).reshape(len(pts), -1)), axis=1)
    unit = "ray" if method == "bundle" else "model"
    order = np.argsort(-np.nanmax(far.ratio, axis=1))
    parts = []
    for k in order[:FAR_CHECK_LISTED]:
        i = far.index[k]
        n = int(np.sum(kept & (pts == check.ids[i])))
        axes = [j for j in range(3) if far.ratio[k, j] >= FAR_CHECK_FACTOR]
        parts.append(f"{check.ids[i]} ({n} {unit}{'' if n == 1 else 's'}: "
                     + ", ".join(f"{'XYZ'[j]} {check.dXYZ_m[i, j]:+.3f} m, "
                                 f"{far.ratio[k, j]:.0f}x" for j in axes) + ")")
    more = far.index.size - FAR_CHECK_LISTED
    rest = accuracy(check.take(np.setdiff1d(np.arange(len(check)), far.index)))
    spread = " / ".join("-" if not np.isfinite(v) else f"{100 * v:.1f}" for v in far.spread_m)
    return (f"{far.index.size} check point(s) far off the others (over {FAR_CHECK_FACTOR:g}x "
            f"the check points' robust spread X / Y / Z {spread} cm): " + "; ".join(parts)
            + (f"; and {more} more" if more > 0 else "")
            + f".  Likely a blunder on their own {unit}s (on two rays one along the base "
            "cannot show) or a wrong known coordinate; they are in the check RMS, which "
            f"without them is m_x {100 * rest.m_x:.1f}, m_y {100 * rest.m_y:.1f}, m_z "
            f"{100 * rest.m_z:.1f} cm over {rest.n} points",)


def _no_ground():
    return GroundPoints((), (), np.zeros((0, 3)), np.zeros((0, 3)))


SYSTEMATIC_HINT_SIGMA0 = 1.4
"""sigma0 of a bundle without self-calibration above which the user is pointed to
``--calibrate`` (the sample areas, with undeclared distortion and film errors, show
1.29-1.84; a block whose a-priori sigma is right, 0.9-1.1)."""


def _drift_if_the_data_drift(res, solve_drift):
    """``--gnss auto`` with control: the ``shift`` solution ``res``, or the ``shift-drift``
    one (``solve_drift()``) when its drifts are significant (the F test of
    :func:`aerotri.adjust.gnss.drift_test`) and the control determines them (the drift
    solution warns of no weak correction).  Returns the result and the warnings that say
    which was chosen and why."""
    if res.gnss is None:
        return res, ()
    alt = solve_drift()
    test = drift_test(res, alt)
    figures = (f"F {test.F:.1f} on {test.q} and {test.redundancy} degrees of freedom, "
               f"p {test.p_value:.1e}; sigma0 {res.sigma0:.2f} with shift, "
               f"{alt.sigma0:.2f} with shift-drift")
    if not test.significant:
        return res, (f"GNSS: the per-strip drifts are not significant ({figures}): "
                     "shift kept",)
    weak = [w for w in (alt.gnss.warnings if alt.gnss is not None else ())
            if "weakly determined" in w or "indeterminate" in w]
    if weak:
        return res, (f"GNSS: the data drift ({figures}), but the control does not "
                     "determine the drifts (see the next warning), so the shift solution is "
                     "kept: its check points carry the drift",) + tuple(weak)
    return alt, (f"GNSS corrections: shift-drift chosen, the drifts are significant "
                 f"({figures})",)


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
