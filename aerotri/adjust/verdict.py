"""The verdict on an adjustment beside its result: a solution far from the measurements is
refused, a result that is not acceptable (not converged, an absurd sigma0, photos their
rays do not fix, rays behind their camera, mass rejection) is judged failed
(:func:`judge`, a :class:`Verdict`), check points far off the others are named, a sigma0
that points to systematic image errors says where to look.

Called by the pipeline after every block adjustment; each function names what it found as
:class:`aerotri.diagnostics.Diagnostic` records or refuses with a coded error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aerotri.accuracy import FAR_CHECK_FACTOR, accuracy, far_check_points
from aerotri.adjust.determinacy import (
    MIN_POINTS,
    RESECTION_SIGMA_FACTOR,
    behind_camera,
    photo_strength,
)
from aerotri.adjust.evidence import CANDIDATES, systematic_tests
from aerotri.diagnostics import MANY_CAMERAS, as_records, failure, listed, warning
from aerotri.errors import NotConvergedError

IMPLAUSIBLE_SIGMA_FACTOR = 100.0
"""An image residual RMS above this many a-priori sigmas ..."""
IMPLAUSIBLE_FORMAT_SHARE = 0.01
"""... and above this share of the larger format side is no solution (see
:func:`refuse_implausible`)."""


def refuse_implausible(block, res, chaining_failure=None) -> None:
    """Raise when the bundle ended far from any solution of the measurements.

    A wrong start (strip chaining failed and block growing assembled the models wrongly,
    measured: area5 with corners and height chains at 5 % x 0.5 mm blunders, start values
    1.5 km off) leaves Levenberg-Marquardt in a local minimum with image residuals of
    centimetres to decimetres: check errors of kilometres, exit 0, and a sigma0 hint at
    self-calibration.  Residuals of 1 % of the format and 100 sigmas are no camera or
    film error; an a-priori sigma typed too small (residuals of a few um against 0.1 um)
    does not reach the format share.  ``chaining_failure``: why strip chaining broke
    (:attr:`aerotri.chaining.start.StartValues.chaining_failure`, a Diagnostic naming its
    strips), named as the likely cause.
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
    where = ""
    if chaining_failure is not None:
        strips = ", ".join(chaining_failure.strips)
        where = (f" (strip chaining failed{' at strip(s) ' + strips if strips else ''}, and "
                 "block growing from the models gave them)")
    raise NotConvergedError(
        f"{block.name}: the bundle ended far from any solution: image residual RMS "
        f"{rms_mm:.3f} mm ({rms_mm / sigma_mm:.0f} times the a-priori sigma {1000 * sigma_mm:.1f} "
        f"um, {100 * rms_mm / side_mm:.1f} % of the {side_mm:g} mm format), sigma0 "
        f"{res.sigma0:.1f}, {len(res.rejected)} observations rejected.  Likely cause: wrong "
        "start values" + where
        + ", or gross errors (image coordinates of the wrong points, a wrong camera).  Give "
        "approximate exterior orientations (exterior.csv or gnss.csv/imu.csv), more control (plan "
        "control at the strip ends lets each strip chain on its own), or look at the "
        "relative orientations with 'aerotri strip'", code="solution.implausible",
        strips=chaining_failure.strips if chaining_failure is not None else (),
        figures={"residual_rms_mm": rms_mm, "sigma0": res.sigma0,
                 "rejected": len(res.rejected)})


FAR_CHECK_LISTED = 10
"""Most far check points named in the warning."""


def far_check_warnings(check, res, method: str) -> tuple:
    """Name the check points far off the others (:func:`aerotri.accuracy.far_check_points`)
    with their rays and the check RMS without them."""
    far = far_check_points(check)
    if far.index.size == 0:
        return ()
    pts = np.asarray(res.residual_point, dtype=object)
    kept = np.all(np.isfinite(np.asarray(res.residuals, float).reshape(len(pts), -1)), axis=1)
    unit = "ray" if method == "bundle" else "model"
    order = np.argsort(-np.nanmax(far.ratio, axis=1))
    parts, named = [], []
    for k in order[:FAR_CHECK_LISTED]:
        i = far.index[k]
        n = int(np.sum(kept & (pts == check.ids[i])))
        axes = [j for j in range(3) if far.ratio[k, j] >= FAR_CHECK_FACTOR]
        named.append(check.ids[i])
        parts.append(f"{check.ids[i]} ({n} {unit}{'' if n == 1 else 's'}: "
                     + ", ".join(f"{'XYZ'[j]} {check.dXYZ_m[i, j]:+.3f} m, "
                                 f"{far.ratio[k, j]:.0f}x" for j in axes) + ")")
    more = far.index.size - FAR_CHECK_LISTED
    rest = accuracy(check.take(np.setdiff1d(np.arange(len(check)), far.index)))
    spread = " / ".join("-" if not np.isfinite(v) else f"{100 * v:.1f}" for v in far.spread_m)
    return (warning(
            "accuracy.far_check_points",
            f"{far.index.size} check point(s) far off the others (over {FAR_CHECK_FACTOR:g}x "
            f"the check points' robust spread X / Y / Z {spread} cm): " + "; ".join(parts)
            + (f"; and {more} more" if more > 0 else "")
            + f".  Likely a blunder on their own {unit}s (on two rays one along the base "
            "cannot show) or a wrong known coordinate; they are in the check RMS, which "
            f"without them is m_x {100 * rest.m_x:.1f}, m_y {100 * rest.m_y:.1f}, m_z "
            f"{100 * rest.m_z:.1f} cm over {rest.n} points",
            points=[check.ids[i] for i in far.index],
            figures={"n_far": int(far.index.size), "m_x_m_without": rest.m_x,
                     "m_y_m_without": rest.m_y, "m_z_m_without": rest.m_z}),)


SYSTEMATIC_HINT_SIGMA0 = 1.4
"""sigma0 of a bundle without self-calibration above which the user is pointed to
``--calibrate`` (the sample areas, with undeclared distortion and film errors, show
1.29-1.84; a block whose a-priori sigma is right, 0.9-1.1)."""


def model_warnings(block_ro, models, model_covariance) -> tuple:
    """One record per model the independent-model adjustment leaves out or weakens."""
    out = [warning("independent.model_left_out", f"model {m.strip}:{m.index} ({m.left}-"
                   f"{m.right}): relative orientation failed ({m.result.reason}), left out",
                   models=[f"{m.strip}:{m.index}"], photos=[m.left, m.right], strips=[m.strip])
           for m in block_ro.failed]
    if model_covariance == "propagated":
        out += [warning("independent.model_covariance_intersection",
                        f"model {m.name} ({m.left}-{m.right}): covariance propagation through "
                        "the RO failed; intersection covariance used", models=[m.name],
                        photos=[m.left, m.right]) for m in models if m.full_cov is None]
    return tuple(out)


def systematic_hint(block, res, calibrate) -> tuple:
    """A bundle without self-calibration whose sigma0 exceeds :data:`SYSTEMATIC_HINT_SIGMA0`:
    what its residuals show (:func:`aerotri.adjust.evidence.systematic_tests`).  A
    self-calibration is suggested only with the parameters the test finds significant, and
    the record says what the test showed; where none is, the record says so and points to
    the a-priori sigma (and, for a film camera, to the fiducial interior orientation)."""
    if not res.sigma0 > SYSTEMATIC_HINT_SIGMA0:
        return ()
    out = []
    for t in systematic_tests(block, res):
        figures = {"sigma0": res.sigma0, "share": t.share, "share_all": t.share_all,
                   "share_photo": t.share_photo, "f_photo": t.f_photo,
                   "n_observations": t.n_observations}
        if calibrate is None:
            out.append((t, _hint_of(t, res.sigma0, block.cameras[t.camera], figures)))
        elif t.supports_photo_affinity:
            # self-calibrated: what is left may be each photo's own
            out.append((t, warning("bundle.sigma0_photo_affinity",
                                   f"sigma0 {res.sigma0:.2f} after self-calibration"
                                   + _film(t), figures=figures)))
    return _merged_hints(block, res.sigma0, out)


def _merged_hints(block, sigma0: float, hints) -> tuple:
    """The records of ``hints`` ((test, record) pairs), the self-calibration hints of more
    than :data:`aerotri.diagnostics.MANY_CAMERAS` cameras merged into one (21 lines of
    advice on a BAL import of Trafalgar)."""
    cal = [(t, r) for t, r in hints if r.code == "bundle.sigma0_systematic_hint"]
    if len(cal) <= MANY_CAMERAS:
        return tuple(r for _, r in hints)
    order = CANDIDATES.split(":")[1].split(",")
    count = {n: 0 for n in order}
    for t, _ in cal:
        for n, _v in t.significant:
            count[n] += 1
    names = [n for n in order if count[n]]
    often = ", ".join(f"{n} ({count[n]})" for n in sorted(names, key=lambda n: -count[n]))
    cams = [t.camera for t, _ in cal]
    shown = listed(repr(c) for c in cams)
    per_photo = len(block.cameras) == len(block.photos)
    bal = (" or, as each camera has one photo (a BAL problem), BAL's own camera: "
           "--calibrate bal (f, k1, k2 per camera)" if per_photo else "")
    merged = warning(
        "bundle.sigma0_systematic_hint",
        f"sigma0 {sigma0:.2f}: the residuals of {len(cal)} cameras ({shown}) show systematic "
        "image errors: fitted to them with each photo's orientation held free, Brown's "
        f"parameters are significant on each; how many cameras each is significant on: "
        f"{often}; try --calibrate brown:{','.join(names)}{bal} (docs/camera.md; --report "
        f"draws the residuals over the format: {RESIDUAL_PICTURE})",
        figures={"sigma0": sigma0, "n_cameras": len(cal),
                 **{f"n_cameras_{n}": count[n] for n in names}})
    rest = [r for _, r in hints if r.code != "bundle.sigma0_systematic_hint"]
    return (merged, *rest)


RESIDUAL_PICTURE = "image_residual_field.png"
"""The picture of --report where systematic image residuals show (the mean residual field
of each camera over the format)."""


def _film(t) -> str:
    return (f"; each photo's own affinity takes up a further "
            f"{100 * (t.share_photo - t.share_all):.0f} % of the residuals' sum of squares (F "
            f"{t.f_photo:.2f}, p {t.p_photo:.1g}): a deformation of each image -- of a film or its "
            "scan, which the fiducial interior orientation removes (fiducials.csv, "
            "docs/camera.md), or of a digital camera's sensor or focus from photo to photo; "
            "--report draws each photo's residuals: image_residuals.png"
            ) if t.supports_photo_affinity else ""


def _hint_of(t, sigma0: float, camera, figures):
    """The record of one camera's :class:`aerotri.adjust.evidence.SystematicTest`."""
    sig = ", ".join(f"{n} (t {v:.1f})" for n, v in t.significant)
    held = "fitted to them with each photo's orientation held free"
    film = _film(t)
    if t.supports_calibration:
        return warning("bundle.sigma0_systematic_hint",
                       f"sigma0 {sigma0:.2f}: the residuals of camera {t.camera!r} show "
                       f"systematic image errors: {held}, Brown's parameters {sig} are "
                       f"significant and take up at least {100 * t.share:.0f} % of their sum "
                       f"of squares; try --calibrate {t.spec()} (docs/camera.md; --report draws "
                       f"the residuals over the format: {RESIDUAL_PICTURE})",
                       figures=figures)
    camera_part = (f"the residuals of camera {t.camera!r} show no lens or sensor pattern a "
                   f"self-calibration could take up (Brown's parameters, {held}, take up "
                   f"{100 * t.share_all:.1f} % of their sum of squares"
                   + (f"; significant but small: {sig}" if sig else ", none significant")
                   + ")")
    if film:
        return warning("bundle.sigma0_photo_affinity",
                       f"sigma0 {sigma0:.2f}: {camera_part}{film}", figures=figures)
    return warning("bundle.sigma0_no_systematic_pattern",
                   f"sigma0 {sigma0:.2f}: {camera_part}, nor one of each photo's own "
                   f"(F {t.f_photo:.2f}): the a-priori image sigma "
                   f"({1000 * camera.sigma_mm:.2g} um in block.toml) is likely optimistic "
                   f"(--report draws the residuals over the format: {RESIDUAL_PICTURE})",
                   figures=figures)


CONVERGENT_DEG = 20.0
"""Largest angle (degrees) between a photo's optical axis and the block's mean axis above
which one "strip" is a convergent close-range block, not a strip (a strip's photos look
within a few degrees of one direction: the real film strips within 3; the DBAT
calibration project's convergent photos 40 and more)."""


def is_convergent(initial) -> bool:
    """Whether the photos of ``initial`` (a Network) look in directions more than
    :data:`CONVERGENT_DEG` apart from their mean: a close-range block, not a strip."""
    if initial is None or len(initial.photo_ids) < 2:
        return False
    axes = -np.asarray(initial.R_photo_to_frame, float)[:, :, 2]      # the viewing direction
    mean = axes.sum(axis=0)
    if not np.linalg.norm(mean) > 0:
        return True
    mean /= np.linalg.norm(mean)
    return bool(np.degrees(np.arccos(np.clip(axes @ mean, -1, 1))).max() > CONVERGENT_DEG)


def single_strip_calibration(block, calibrate, initial=None) -> tuple:
    """Self-calibration of one strip: its parameters are barely separable from the strip's
    exterior orientation.  Not for a convergent close-range block given as one "strip"
    (:func:`is_convergent` of the start values ``initial``): its convergent rays are what
    separates the calibration from the orientation."""
    if calibrate is None or len(block.strips) != 1 or is_convergent(initial):
        return ()
    return (warning("selfcal.single_strip",
                    "self-calibration of a single strip: the principal distance, distortion "
                    "and affinity are barely separable from the strip's exterior orientation "
                    "and its few control points, so parameters that pass the tests may fit "
                    "the control rather than the camera; compare the check points with and "
                    "without --calibrate, or calibrate on a block of several strips",
                    strips=[s.id for s in block.strips]),)


SIGMA0_ABSURD = 10.0
"""sigma0 above which a result fails: the image residuals are an order of magnitude larger
than the block declares (the a-priori sigma is wrong, or the model is: uncorrected lens
distortion, gross errors, a wrong start; measured: the sample areas 0.9-1.9, the real
film blocks 0.9-4.4, the DBAT close-range calibration project without self-calibration
16.3, with it 1.6)."""
MASS_REJECTION_SHARE = 0.10
"""Share of the observations rejected above which a result fails (measured with the
defaults: sample areas 0-0.3 %, the LPS strip 1 %, DBAT without self-calibration 6 %)."""
LISTED = 8
"""Most photos or observations a failure names in its message (all are in its record)."""


@dataclass(frozen=True)
class Verdict:
    """Whether a computed result is acceptable, and why not.

    Attributes
    ----------
    failures : tuple of Diagnostic
        Severity ``failure``; empty for an accepted result.
    """

    failures: tuple = ()

    @property
    def ok(self) -> bool:
        return not self.failures

    @property
    def codes(self) -> tuple[str, ...]:
        return tuple(f.code for f in self.failures)

    def as_dict(self) -> dict:
        """The ``verdict`` section of the JSON reports."""
        return {"status": "accepted" if self.ok else "failed",
                "failures": as_records(self.failures)}

    def headline(self) -> str:
        """One line for the top of a report: ``accepted`` or what failed."""
        return "accepted" if self.ok else "FAILED (" + ", ".join(self.codes) + ")"


def judge(block, res, options, chaining_failure=None) -> Verdict:
    """The verdict on adjustment ``res`` of ``block`` (in the frame of the adjustment)
    with ``options`` (:class:`aerotri.adjust.options.AdjustOptions`); ``chaining_failure``
    (a Diagnostic naming the strips whose chaining broke) is named as the likely cause of
    a non-convergence."""
    out = _convergence(res, chaining_failure) + _sigma0(block, res) + _rejection(res)
    if res.method == "bundle":
        act = _active(res)
        out += _undetermined(block, res, act) + _behind(res, act)
    return Verdict(tuple(out))


def _active(res) -> np.ndarray:
    v = np.asarray(res.residuals, float).reshape(len(res.residual_photo), -1)
    return np.all(np.isfinite(v), axis=1)


def _convergence(res, chaining_failure=None) -> tuple:
    if res.converged:
        return ()
    max_iter = int(res.iterations)
    strips = tuple(chaining_failure.strips) if chaining_failure is not None else ()
    start = ("wrong start values (strip chaining failed"
             + (" at strip(s) " + ", ".join(strips) if strips else "")
             + ", and block growing from the models gave them)"
             if chaining_failure is not None else "wrong start values")
    return (failure("verdict.not_converged",
                    f"not converged: Levenberg-Marquardt stopped at its limit of {max_iter} "
                    f"iterations (cost {res.initial_error:.6g} -> {res.final_error:.6g}, sigma0 "
                    f"{res.sigma0:.2f}); the numbers are those of the last iteration, not a "
                    f"solution.  Likely cause: {start} or gross errors; give "
                    "approximate exterior orientations, check the rejected observations, or "
                    "adjust without the robust kernel (--robust none) to see whether it "
                    "converges", strips=strips,
                    figures={"iterations": res.iterations, "max_iter": max_iter,
                             "sigma0": res.sigma0}),)


def _sigma0(block, res) -> tuple:
    if not res.sigma0 > SIGMA0_ABSURD:
        return ()
    sigma_um = 1000 * float(np.median([c.sigma_mm for c in block.cameras.values()]))
    return (failure("verdict.sigma0_absurd",
                    f"sigma0 {res.sigma0:.2f} exceeds {SIGMA0_ABSURD:g}: the residuals are "
                    f"{res.sigma0:.0f} times the a-priori image sigma ({sigma_um:.2g} um), so "
                    "neither the sigmas nor the tests of this result mean anything.  Either "
                    "the a-priori sigma is wrong (set [camera] sigma in block.toml to what the "
                    "measurements reach), or the model is (uncorrected lens distortion: "
                    "--calibrate; gross errors; a wrong camera)",
                    figures={"sigma0": res.sigma0, "sigma_apriori_um": sigma_um}),)


def _rejection(res) -> tuple:
    n = len(res.rejected)
    total = n + int(res.n_observations)
    if total == 0 or not n > MASS_REJECTION_SHARE * total:
        return ()
    return (failure("verdict.mass_rejection",
                    f"{n} of {total} observations rejected ({100 * n / total:.0f} %, over "
                    f"{100 * MASS_REJECTION_SHARE:.0f} %): the data snooping took out what the "
                    "model does not explain, not a few blunders.  Likely cause: systematic "
                    "errors (lens distortion: --calibrate), a wrong a-priori sigma, or wrong "
                    "start values; the rejections by photo and point show where",
                    figures={"rejected": n, "observations": total}),)


def _undetermined(block, res, act) -> tuple:
    ph, pt = res.residual_photo, res.residual_point
    cams = [block.camera_of(p) for p in ph]
    s = photo_strength(res.network, ph, pt, act, [c.f_mm for c in cams],
                       [c.sigma_mm for c in cams])
    bad = s.undetermined()
    if not bad.size:
        return ()
    ratio = s.ratio
    parts = []
    for i in bad[:LISTED]:
        why = (f"{int(s.n_points[i])} point{'' if s.n_points[i] == 1 else 's'}"
               if s.n_points[i] < MIN_POINTS else
               "its points do not fix it (on one line, or at one image position)"
               if not np.isfinite(ratio[i]) else
               f"resection sigma {ratio[i]:.0f} times the footprint of one image sigma")
        parts.append(f"{s.photo_ids[i]}: {why}")
    more = f"; and {bad.size - LISTED} more" if bad.size > LISTED else ""
    return (failure("verdict.photo_undetermined",
                    f"{bad.size} photo(s) not determined by their own rays: "
                    + "; ".join(parts) + more + f".  A photo needs {MIN_POINTS} or more "
                    "well-spread active points, not on one line (here a resection sigma "
                    f"over {RESECTION_SIGMA_FACTOR:g} times the ground footprint of one "
                    "image sigma); its orientation is the start value or arbitrary.  Measure "
                    "more points on it, or leave it out of the block",
                    photos=[s.photo_ids[i] for i in bad],
                    figures={"n_undetermined": int(bad.size)}),)


def _behind(res, act) -> tuple:
    ph, pt = res.residual_photo, res.residual_point
    k = behind_camera(res.network, ph, pt, act)
    if not k.size:
        return ()
    named = ", ".join(f"{pt[i]} on {ph[i]}" for i in k[:LISTED])
    more = f" and {k.size - LISTED} more" if k.size > LISTED else ""
    return (failure("verdict.behind_camera",
                    f"{k.size} active observation(s) whose adjusted point lies behind its "
                    f"camera: {named}{more}.  No collinearity solution puts a point behind "
                    "the photo that sees it: wrong start values, a wrong point number, or a "
                    "mirrored axis (pixel_axes in block.toml)",
                    photos=sorted({ph[i] for i in k}), points=sorted({pt[i] for i in k}),
                    figures={"n_behind": int(k.size)}),)
