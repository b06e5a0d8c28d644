"""Options shared by several commands (after rasterio's ``rio`` options module)."""

from __future__ import annotations

from pathlib import Path

import click

from aerotri.adjust.calibration import CalibrationSpecError, parse_calibrate
from aerotri.adjust.selfcal import PRIOR_MM, SelfCalOptions
from aerotri.errors import OutputPathError
from aerotri.io.atomic import check_not_input, check_output_path, replace_problem
from aerotri.io.reader import read_block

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
    replaced : iterable of str
        The labels of directories replaced as a whole (``--report``: ``atomic_dir``).
    """
    pairs = [(k, p) for k, v in inputs.items()
             for p in (v if isinstance(v, (list, tuple)) else [v])]
    for label, path in outputs.items():
        try:
            check_not_input(path, label, pairs, whole=label in whole or label in replaced)
        except OutputPathError as e:
            msg = str(e).removeprefix(f"{label} ")  # click names the option itself
            raise click.BadParameter(msg, param_hint=label) from None
        problem = replace_problem(path) if path is not None and label in replaced else None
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
    """A decorator adding the relative-orientation options of ``aerotri ro``.

    ``strip`` and ``block`` use ``--method`` for their own method (how a strip is oriented,
    bundle or independent models) and take the RO method as ``--ro-method``.
    Defaults: lpi, independent, propagated, tolerance, dorozhinsky.
    """
    def decorate(f):
        opts = [
            click.option(method_flag, "ro_method",
                         type=click.Choice(["lpi", "lobanov", "small-angle"]),
                         default="lpi", show_default=True, help="Relative orientation method."),
            click.option("--system", "ro_system", type=click.Choice(["independent", "dependent"]),
                         default="independent", show_default=True,
                         help="System of elements: independent (1st) or dependent (2nd)."),
            click.option("--weights", "ro_weights",
                         type=click.Choice(["equal", "antipov", "propagated"]),
                         default="propagated", show_default=True,
                         help="Weights of the y-parallaxes."),
            click.option("--reject", "ro_reject",
                         type=click.Choice(["none", "tolerance", "snooping"]),
                         default="tolerance", show_default=True, help="Automatic point rejection."),
            click.option("--tolerance", "ro_tolerance_mm", type=float, default=None,
                         help="Rejection tolerance of a residual parallax, mm "
                              "(default: 3 sigma of a y-parallax)."),
            click.option("--init", "ro_init",
                         type=click.Choice(["zero", "dorozhinsky", "closed-form"]),
                         default="dorozhinsky", show_default=True, help="Initial values."),
        ]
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


def quiet() -> bool:
    """``-q`` given to the ``aerotri`` group."""
    ctx = click.get_current_context(silent=True)
    return bool(ctx and ctx.find_root().params.get("quiet", 0) > 0)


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
    try:
        parse_calibrate(value)
    except CalibrationSpecError as e:
        raise click.BadParameter(str(e)) from None
    return value


def calibrate_options(f):
    """``--calibrate``, ``--ap-prior``, ``--ap-select``, ``--ap-per``: the self-calibrating bundle
    (docs/camera.md); the command gets ``calibrate`` (a SelfCalOptions or None)."""
    opts = [
        click.option("--calibrate", "calibrate_spec", default="none", show_default=True,
                     callback=_calibrate_callback,
                     help="Self-calibration: none, brown (dc dx0 dy0 k1 k2 k3 p1 p2 b1 b2), "
                          "ebner (e1..e12), or MODEL:p,q,... for some (e.g. "
                          "brown:k1,k2,p1,p2), per camera."),
        click.option("--ap-prior", "ap_prior_mm", type=float, default=PRIOR_MM,
                     show_default=True,
                     help="A-priori sigma of every additional parameter, as its displacement "
                          "(mm) at the reference radius (Brown r0, Ebner grid spacing)."),
        click.option("--ap-select", type=click.Choice(["drop", "flag"]), default="drop",
                     show_default=True,
                     help="Parameters correlated > 0.9 with the exterior orientation, then "
                          "insignificant ones (|t| < 3; of a pair correlated > 0.9 the weaker "
                          "first): drop them and re-solve, or keep and flag them.  A "
                          "significant parameter correlated with another is kept, flagged."),
        click.option("--ap-per", type=click.Choice(["camera", "strip"]), default="camera",
                     show_default=True,
                     help="One set of additional parameters per camera or per strip."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def selfcal_options(calibrate_spec: str, ap_prior_mm: float, ap_select: str,
                    ap_per: str = "camera"):
    """The SelfCalOptions of the ``calibrate_options`` values (None for ``none``)."""
    if parse_calibrate(calibrate_spec) is None:
        return None
    if not ap_prior_mm > 0:
        raise click.BadParameter(f"must be > 0 mm, got {ap_prior_mm}", param_hint="--ap-prior")
    return SelfCalOptions(calibrate_spec, prior_mm=ap_prior_mm, select=ap_select, per=ap_per)
