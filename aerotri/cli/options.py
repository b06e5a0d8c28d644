"""Options shared by several commands (after rasterio's ``rio`` options module)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click

from aerotri.adjust.calibration import CalibrationSpecError, parse_calibrate
from aerotri.adjust.options import (
    COVARIANCES,
    DATUMS,
    DEFAULT_ROBUST,
    ENGINES,
    GNSS_MODES,
    MODEL_COVARIANCES,
    AdjustOptions,
)
from aerotri.adjust.options import METHODS as ADJUST_METHODS
from aerotri.adjust.robust import ROBUST_KERNELS
from aerotri.adjust.selfcal import AUTO, AUTO_SPEC, PRIOR_MM, SelfCalOptions
from aerotri.errors import OutputPathError
from aerotri.io.atomic import check_not_input, check_output_path, replace_problem
from aerotri.io.reader import read_block
from aerotri.pipeline.report import ALL_POINTS_MAX
from aerotri.pipeline.ro import ro_options_for
from aerotri.relative import ROOptions
from aerotri.relative.elements import SYSTEMS
from aerotri.relative.initial import INITS
from aerotri.relative.options import METHODS as RO_METHODS
from aerotri.relative.rejection import REJECTS
from aerotri.relative.weights import WEIGHTS

block_arg = click.argument("block", type=click.Path(exists=True, file_okay=False))


def output_path_callback(ctx, param, value):
    """Check an output path when the options are parsed, before any work: a directory
    given for a file, a missing parent are bad options (exit 2), not a traceback after
    the adjustment."""
    if value is None:
        return None
    try:
        check_output_path(value, param.opts[0], directory=param.name.endswith("_dir"))
    except OutputPathError as e:
        raise click.BadParameter(str(e)) from None
    return value


def check_outputs(inputs: dict, outputs: dict, whole=(), replaced=()) -> None:
    """Refuse, before any work, outputs that would write over what the command reads
    (exit 2, naming both paths; :func:`aerotri.io.atomic.check_not_input`), and a
    directory to be replaced that is not an old report (``replace_problem``).

    Parameters
    ----------
    inputs : dict
        Label (``"BLOCK"``, ``"--dem"``) -> the path read, or a list of paths, or None.
    outputs : dict
        Label (``"--json"``, ``"OUT"``) -> the path written, or None.
    whole : iterable of str
        The labels of ``outputs`` that are directories written as a whole (an imported
        block): they must not contain an input either.
    replaced : iterable of str, or dict of str to str
        The labels of directories replaced as a whole (``--report``: ``atomic_dir``); a
        dict gives each label's kind (:data:`aerotri.io.atomic.REPLACEABLE_KINDS`, default
        ``"report"``).
    """
    kinds = dict(replaced) if isinstance(replaced, dict) else dict.fromkeys(replaced, "report")
    pairs = [(k, p) for k, v in inputs.items()
             for p in (v if isinstance(v, (list, tuple)) else [v])]
    for label, path in outputs.items():
        try:
            check_not_input(path, label, pairs, whole=label in whole or label in replaced)
        except OutputPathError as e:
            msg = str(e).removeprefix(f"{label} ")  # click names the option itself
            raise click.BadParameter(msg, param_hint=label) from None
        problem = (replace_problem(path, kinds[label]) if path is not None and label in kinds
                   else None)
        if problem:
            raise click.BadParameter(f"{path}: {problem}", param_hint=label)
    for rep in replaced:
        if outputs.get(rep) is None:
            continue
        for label, path in outputs.items():
            if label != rep and path not in (None, "-") and \
                    Path(path).resolve().is_relative_to(Path(outputs[rep]).resolve()):
                raise click.BadParameter(f"{path} is inside {rep} {outputs[rep]}, which is "
                                         f"replaced as a whole; write it elsewhere",
                                         param_hint=label)
    seen: dict = {}
    for label, path in outputs.items():
        if path in (None, "-"):
            continue
        real = Path(path).resolve()
        if real in seen and not (real.exists() and not real.is_file() and not real.is_dir()):
            # two outputs to one file: the second would replace the first (a device such
            # as /dev/null may take both)
            raise click.BadParameter(f"{path} is also the path of {seen[real]}: each output "
                                     "needs its own file", param_hint=label)
        seen[real] = label


def stdout_outputs(**paths) -> bool:
    """True when one output goes to standard output (``-``): the terminal table then goes
    to stderr.  Two outputs cannot share stdout."""
    dash = [name for name, p in paths.items() if p == "-"]
    if len(dash) > 1:
        raise click.UsageError("only one output can be '-' (standard output); got "
                               + " and ".join("--" + n.removesuffix("_path") for n in dash))
    return bool(dash)


json_opt = click.option("--json", "json_path", type=click.Path(allow_dash=True), default=None,
                        callback=output_path_callback,
                        help="Write the result as JSON to PATH ('-' for stdout).")
csv_opt = click.option("--csv", "csv_path", type=click.Path(allow_dash=True), default=None,
                       callback=output_path_callback,
                       help="Write the per-point table as CSV to PATH ('-' for stdout).")


def make_ro_options(method_flag: str = "--method"):
    """A decorator adding the relative-orientation options of ``aerotri ro``; their choices
    and defaults are those of :class:`aerotri.relative.ROOptions` and its modules, and
    :func:`ro_from` turns the parsed values into one.

    ``strip`` and ``block`` use ``--method`` for their own method (how a strip is oriented,
    bundle or independent models) and take the RO method as ``--ro-method``.
    """
    d = _defaults(ROOptions)
    opts = [
        click.option(method_flag, "ro_method", type=click.Choice(RO_METHODS),
                     default=d["method"], show_default=True, help="Relative orientation method."),
        click.option("--system", "ro_system", type=click.Choice(SYSTEMS),
                     default=d["system"], show_default=True,
                     help="System of elements: independent (1st) or dependent (2nd)."),
        click.option("--weights", "ro_weights", type=click.Choice(WEIGHTS),
                     default=d["weights"], show_default=True, help="Weights of the y-parallaxes."),
        click.option("--reject", "ro_reject", type=click.Choice(REJECTS),
                     default=d["reject"], show_default=True, help="Automatic point rejection."),
        click.option("--tolerance", "ro_tolerance_mm",
                     type=click.FloatRange(min=0, min_open=True), default=d["tolerance_mm"],
                     help="Rejection tolerance of a residual parallax, mm "
                          "(default: 3 sigma of a y-parallax)."),
        click.option("--init", "ro_init", type=click.Choice(INITS), default=d["init"],
                     show_default=True, help="Initial values."),
    ]
    return _stack(opts)


RO_PARAMS = {"ro_method": "method", "ro_system": "system", "ro_weights": "weights",
             "ro_reject": "reject", "ro_tolerance_mm": "tolerance_mm", "ro_init": "init"}
"""The parameters of :func:`make_ro_options` and the ROOptions fields they set."""


def ro_from(block, params: dict, strip_id=None) -> ROOptions:
    """The ROOptions of the parsed RO options in ``params`` (removed from it), with the
    block's image precision (:func:`aerotri.pipeline.ro_options_for`)."""
    changes = {field: params.pop(name) for name, field in RO_PARAMS.items() if name in params}
    return ro_options_for(block, strip_id, **changes)


def _defaults(cls) -> dict:
    return {f.name: f.default for f in dataclasses.fields(cls)}


def _stack(opts):
    def decorate(f):
        for o in reversed(opts):
            f = o(f)
        return f
    return decorate


ro_options = make_ro_options("--method")
"""The RO options as ``aerotri ro`` spells them."""

network_ro_options = make_ro_options("--ro-method")
"""The RO options of ``strip`` and ``block``, whose ``--method`` means something else."""

crs_opt = click.option("--crs", "crs", default=None, metavar="CRS",
                       help="Ground CRS of the block (anything pyproj accepts, e.g. EPSG:28404); "
                            "overrides [ground] crs of block.toml.")


def adjust_options(*names: str, method_flag: str = "--method"):
    """A decorator adding the adjustment options ``names`` (fields of
    :class:`aerotri.adjust.options.AdjustOptions`: method, robust, reject_threshold,
    covariance, model_covariance, centre_sigma_m, gnss, calibrate, crs) with the choices and
    defaults of AdjustOptions; :func:`adjust_from` turns the parsed values into one."""
    d = _defaults(AdjustOptions)
    table = {
        "method": click.option(
            method_flag, "method", type=click.Choice(ADJUST_METHODS), default=d["method"],
            show_default=True, help="Block adjustment: bundle (collinearity) or independent "
            "models (a 7-parameter similarity per model)."),
        "robust": click.option(
            "--robust", type=click.Choice(ROBUST_KERNELS), default=None,
            help="Robust kernel of the first adjustment round, before data snooping "
                 "(default: " + ", ".join(f"{k} for {m}" for m, k in DEFAULT_ROBUST.items())
                 + "; measured in docs/reliability.md)."),
        "reject_threshold": click.option(
            "--reject-threshold", type=click.FloatRange(min=0), default=d["reject_threshold"],
            show_default=True, help="Reject observations whose normalised residual exceeds "
            "this, one per point and photo per round (0 = no rejection)."),
        "covariance": click.option(
            "--covariance", type=click.Choice(COVARIANCES), default=None,
            help="Points whose sigmas are computed [default: all with --report up to "
                 f"{ALL_POINTS_MAX} points, else check]."),
        "model_covariance": click.option(
            "--model-covariance", type=click.Choice(MODEL_COVARIANCES),
            default=d["model_covariance"], show_default=True,
            help="Independent models: per-point intersection covariances, or each model's "
                 "joint covariance propagated through its relative orientation."),
        "centre_sigma_m": click.option(
            "--centre-sigma", "centre_sigma_m", type=click.FloatRange(min=0, min_open=True),
            default=d["centre_sigma_m"],
            help="Use exterior.csv projection centres as priors with this sigma (m)."),
        "gnss": click.option(
            "--gnss", "gnss", type=click.Choice(GNSS_MODES), default=d["gnss"],
            show_default=True,
            help="Per-strip corrections of the gnss.csv antenna positions (bundle): none, a "
                 "shift, or shift and linear drift; auto = shift when the control knows a "
                 "point in plan and one in height (shift-drift when an F test finds the "
                 "drifts significant and the control holds them), none without control "
                 "(docs/gnss.md)."),
        "calibrate": calibrate_options,
        "crs": crs_opt,
        "datum": click.option(
            "--datum", type=click.Choice(DATUMS), default=d["datum"], show_default=True,
            help="Datum of the bundle: control points, projection-centre priors "
                 "(--centre-sigma, gnss.csv), or free (inner constraints: the minimum-norm "
                 "solution over all points; free-centres over the photo centres; for an "
                 "imported or close-range model without control); auto = control when the "
                 "block has control, else centres, else free (docs/adjustment.md)."),
        "engine": click.option(
            "--engine", type=click.Choice(ENGINES), default=d["engine"], show_default=True,
            help="Bundle solver: schur (points eliminated, the reduced camera system "
                 "factored), gtsam (the factor graph), auto = schur unless GNSS/IMU or "
                 "self-calibration need gtsam (docs/performance.md)."),
    }
    bad = [n for n in names if n not in table]
    if bad:
        raise ValueError(f"no adjustment option {bad}")
    return _stack([table[n] for n in names])


CALIBRATE_PARAMS = ("calibrate_spec", "ap_prior_mm", "ap_select", "ap_per")
ADJUST_PARAMS = ("method", "robust", "reject_threshold", "covariance", "model_covariance",
                 "centre_sigma_m", "gnss", "crs", "datum", "engine")


def adjust_from(params: dict, **changes) -> AdjustOptions:
    """The AdjustOptions of the parsed adjustment options in ``params`` (removed from it),
    with ``changes``; a combination AdjustOptions refuses is a bad option (exit 2)."""
    kw = {n: params.pop(n) for n in ADJUST_PARAMS if n in params}
    if "covariance" in kw and kw["covariance"] is None:
        del kw["covariance"]
    if "calibrate_spec" in params:
        kw["calibrate"] = selfcal_options(*(params.pop(n) for n in CALIBRATE_PARAMS))
    try:
        return AdjustOptions(**{**kw, **changes})
    except ValueError as e:
        raise click.UsageError(str(e)) from None


def quiet() -> bool:
    """``-q`` given before or after the sub-command (:mod:`aerotri.cli.output`)."""
    ctx = click.get_current_context(silent=True)
    return bool(ctx and (ctx.find_root().params.get("quiet") or 0) > 0)


def load_block(path):
    """:func:`aerotri.io.read_block`, with every problem found on reading echoed once to
    stderr (unless ``-q``): the reader returns them in ``Block.warnings``."""
    blk = read_block(path)
    if not quiet():
        for w in blk.warnings:
            click.echo(f"aerotri: warning: {w}", err=True)
    return blk


def _calibrate_callback(ctx, param, value):
    """Check the ``--calibrate`` text when the options are parsed (bad: exit 2, listing the
    valid models and parameters)."""
    if str(value).strip().lower() == AUTO:
        return value
    try:
        parse_calibrate(value)
    except CalibrationSpecError as e:
        raise click.BadParameter(str(e)) from None
    return value


def calibrate_options(f):
    """``--calibrate``, ``--ap-prior``, ``--ap-select``, ``--ap-per``: the self-calibrating bundle
    (docs/camera.md); the command gets ``calibrate`` (a SelfCalOptions or None)."""
    opts = [
        click.option("--calibrate", "calibrate_spec", default=AUTO, show_default=True,
                     callback=_calibrate_callback,
                     help=f"Self-calibration: auto ({AUTO_SPEC} for the cameras block.toml "
                          "marks calibrated = false, as aerotri measure writes them; none for "
                          "calibrated cameras), none, brown (dc dx0 dy0 k1 k2 k3 p1 p2 b1 "
                          "b2), ebner (e1..e12), or MODEL:p,q,... for some (e.g. "
                          "brown:k1,k2,p1,p2), per camera; bal: BAL's camera (f, and k1, k2 "
                          "distorting the projection in coordinates normalised by f)."),
        click.option("--ap-prior", "ap_prior_mm", type=click.FloatRange(min=0, min_open=True),
                     default=PRIOR_MM,
                     show_default=True,
                     help="A-priori sigma of every additional parameter, as its displacement "
                          "(mm) at the reference radius (Brown r0, Ebner grid spacing)."),
        click.option("--ap-select", type=click.Choice(["drop", "flag"]), default=None,
                     help="Parameters correlated > 0.9 with the exterior orientation, then "
                          "insignificant ones (|t| < 3; of a pair correlated > 0.9 the weaker "
                          "first): drop them and re-solve, or keep and flag them.  A "
                          "significant parameter correlated with another is kept, flagged.  "
                          "[default: drop; flag for bal, whose problem keeps every camera's "
                          "f, k1, k2]"),
        click.option("--ap-per", type=click.Choice(["camera", "strip"]), default="camera",
                     show_default=True,
                     help="One set of additional parameters per camera or per strip."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def selfcal_options(calibrate_spec: str, ap_prior_mm: float, ap_select: str | None,
                    ap_per: str = "camera"):
    """The SelfCalOptions of the ``calibrate_options`` values (None for ``none``)."""
    if str(calibrate_spec).strip().lower() != AUTO and parse_calibrate(calibrate_spec) is None:
        return None
    if not ap_prior_mm > 0:
        raise click.BadParameter(f"must be > 0 mm, got {ap_prior_mm}", param_hint="--ap-prior")
    return SelfCalOptions(calibrate_spec, prior_mm=ap_prior_mm, select=ap_select, per=ap_per)


def exit_on_failed(verdict, what: str, written=()) -> None:
    """Raise :class:`aerotri.errors.ResultFailedError` (exit 3) when ``verdict`` failed;
    the failures themselves were printed with the result.  ``written``: the outputs, which
    hold the result marked failed."""
    if verdict.ok:
        return
    from aerotri.errors import ResultFailedError

    where = [str(w) for w in written if w is not None and str(w) != "-"]
    raise ResultFailedError(
        f"{what} failed its verdict ({', '.join(verdict.codes)})"
        + (f"; written, marked failed: {', '.join(where)}" if where else ""),
        failures=verdict.failures)
