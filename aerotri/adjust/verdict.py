"""The verdict on an adjustment beside its result: a solution far from the measurements is
refused, check points far off the others are named, a sigma0 that points to systematic
image errors says where to look.

Called by the pipeline after every block adjustment; each function names what it found as
:class:`aerotri.diagnostics.Diagnostic` records or refuses with a coded error.
"""

from __future__ import annotations

import numpy as np

from aerotri.accuracy import FAR_CHECK_FACTOR, accuracy, far_check_points
from aerotri.diagnostics import warning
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


def systematic_hint(res, calibrate) -> tuple:
    """A bundle without self-calibration whose sigma0 exceeds :data:`SYSTEMATIC_HINT_SIGMA0`:
    where the image residuals are systematic, a self-calibration may take them up."""
    if calibrate is not None or not res.sigma0 > SYSTEMATIC_HINT_SIGMA0:
        return ()
    return (warning("bundle.sigma0_systematic_hint",
                    f"sigma0 {res.sigma0:.2f}: where the image residuals are systematic (lens "
                    "distortion, film affinity: the mean residual field of --report shows "
                    "them, image_residual_field.png in report.html), a "
                    "self-calibration may take them up, e.g. --calibrate brown:k1,b1 "
                    "(docs/camera.md); a deformation of each film needs the fiducial interior "
                    "orientation instead", figures={"sigma0": res.sigma0}),)


def single_strip_calibration(block, calibrate) -> tuple:
    """Self-calibration of one strip: its parameters are barely separable from the strip's
    exterior orientation."""
    if calibrate is None or len(block.strips) != 1:
        return ()
    return (warning("selfcal.single_strip",
                    "self-calibration of a single strip: the principal distance, distortion "
                    "and affinity are barely separable from the strip's exterior orientation "
                    "and its few control points, so parameters that pass the tests may fit "
                    "the control rather than the camera; compare the check points with and "
                    "without --calibrate, or calibrate on a block of several strips",
                    strips=[s.id for s in block.strips]),)
