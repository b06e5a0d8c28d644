"""The output contract of every command (docs/outputs.md, "The output contract").

* ``--json PATH|-`` and ``--csv PATH|-``: a file written atomically
  (:func:`aerotri.io.atomic.atomic_write_text`, never over an input:
  :func:`aerotri.cli.options.check_outputs`), or standard output for ``-``; then stdout
  carries that document alone and the terminal table goes to stderr.
* Every JSON document has a versioned ``schema`` (``aerotri.<command>/N``) and a
  ``provenance`` (:func:`aerotri.report.provenance.provenance`: version, command line,
  options, input checksums) first.
* Every key and column with a unit ends in it (:data:`UNIT_SUFFIXES`); the numbers without
  one are named in :data:`DIMENSIONLESS`.
* ``-q`` and ``-v`` are accepted after the sub-command as well as before it
  (:func:`add_verbosity`): ``-q`` leaves errors alone on stderr (no notes, warnings or
  progress), ``-v`` adds the pipeline's stage messages, ``-vv`` details and tracebacks.
* Commands running longer than a few seconds say how far they are (:class:`Progress`): a
  bar on a terminal, one line per step otherwise (a log, a CI job).
"""

from __future__ import annotations

import sys
import time

import click

from aerotri.report.build import write_json, write_output
from aerotri.report.provenance import provenance

UNIT_SUFFIXES = ("_m", "_cm", "_mm", "_um", "_px", "_deg", "_rad", "_arcsec", "_s",
                 "_m_per_s", "_ppm", "_bx", "_m2", "_mm2", "_per_mm2", "_per_mm4",
                 "_per_mm6", "_per_mm", "_pct", "_crs")
"""The unit suffixes of keys and columns (metres, centimetres, millimetres, micrometres,
pixels, degrees, radians, arc seconds, seconds, ..., fractions of the base b_x, per cent;
``_crs``: the units of the ground CRS's axes).  A key with a suffix gives its unit to
everything under it (``residuals_mm: {point: value}``)."""

DIMENSIONLESS = frozenset({
    "sigma0", "r", "w", "r_min", "r_median", "r_mean", "r_x", "r_y", "r_X", "r_Y", "r_Z",
    "w_x", "w_y", "w_X", "w_Y", "w_Z", "delta0", "alpha0",
    "beta0", "uncontrolled_below_r", "chi2", "redundancy", "ratio", "t", "f_test", "p_value",
    "condition", "correlation", "scale", "rho", "k", "rays", "n", "reject_threshold",
    "gtsam_cost_initial", "gtsam_cost_final", "tol", "forward_overlap", "side_overlap",
    "blunder_rate", "film_affinity", "film_shear", "film_sigma", "connection_rms",
})
"""Numeric keys that are numbers without a unit (statistics, counts, redundancy numbers,
ratios, fractions; ``connection_rms`` is in strip units: the first base = 1); every other
key with a non-integer number carries a suffix of
:data:`UNIT_SUFFIXES`."""


def document(schema: str, body: dict, *, block=None, inputs=None, options=None) -> dict:
    """A JSON document of the contract: ``schema``, ``provenance``, then ``body``.

    Parameters
    ----------
    schema : str
        ``aerotri.<command>/<version>``.
    body : dict
        The command's content (keys with units).
    block : str or Path, optional
        The one block directory read.
    inputs : sequence of str or Path, optional
        Several inputs (blocks, design files).
    options : dict, optional
        The options in force (JSON-ready, units in the keys).
    """
    prov = provenance(block, options, inputs=inputs)
    return {"schema": schema, "provenance": prov,
            **{k: v for k, v in body.items() if k not in ("schema", "provenance")}}


def emit_json(path, doc: dict) -> None:
    """Write ``doc`` to ``path`` (atomically) or to stdout (``-``); nothing for None."""
    if path is not None:
        write_json(doc, path)


def emit_text(path, text: str) -> None:
    """Write a CSV (or any text) to ``path`` (atomically) or to stdout (``-``)."""
    if path is not None:
        write_output(path, text)


def to_stdout(*paths) -> bool:
    """True when one of the outputs is standard output: the table then goes to stderr.
    Two outputs cannot share stdout (exit 2)."""
    dash = [p for p in paths if p is not None and str(p) == "-"]
    if len(dash) > 1:
        raise click.UsageError("only one output can be '-' (standard output)")
    return bool(dash)


def verbosity() -> tuple[int, int]:
    """(verbose, quiet) counts of the root context: before and after the sub-command."""
    ctx = click.get_current_context(silent=True)
    if ctx is None:
        return 0, 0
    p = ctx.find_root().params
    return int(p.get("verbose") or 0), int(p.get("quiet") or 0)


def is_quiet() -> bool:
    return verbosity()[1] > 0


def say(message: str, *, prefix: str = "aerotri: ") -> None:
    """A note, warning or progress line to stderr, unless ``-q``."""
    if not is_quiet():
        click.echo(f"{prefix}{message}", err=True)


def _bump(name: str):
    def callback(ctx, param, value):
        if not value:
            return
        root = ctx.find_root()
        root.params[name] = int(root.params.get(name) or 0) + int(value)
        from aerotri.cli.main import configure_logging

        configure_logging(int(root.params.get("verbose") or 0),
                          int(root.params.get("quiet") or 0))
        if root.obj is not None and name == "verbose":
            root.obj["debug"] = root.obj.get("debug") or root.params["verbose"] >= 2
    return callback


def add_verbosity(cmd: click.Command) -> click.Command:
    """Give ``cmd`` (and every sub-command of a group) ``-v``/``-q`` of its own, adding to
    the counts given before it (once per command)."""
    if getattr(cmd, "_aerotri_verbosity", False):
        return cmd
    if isinstance(cmd, click.Group):
        for sub in cmd.commands.values():
            add_verbosity(sub)
    else:
        cmd.params += [
            click.Option(["-v", "--verbose", "_verbose_after"], count=True,
                         expose_value=False, callback=_bump("verbose"),
                         help="More log output (-vv for debug); also before the command."),
            click.Option(["-q", "--quiet", "_quiet_after"], count=True, expose_value=False,
                         callback=_bump("quiet"),
                         help="Errors only on stderr (no notes, warnings, progress); also "
                              "before the command."),
        ]
    cmd._aerotri_verbosity = True
    return cmd


class Progress:
    """How far a long command is: a click progress bar on a terminal, else one line per
    step (``[3/10] label: what (12.3 s, about 28 s left)``); nothing with ``-q``.

    Use as ``with Progress(label, total) as p: ... p.step(what)`` or ``p.set(done)``."""

    def __init__(self, label: str, total: int, *, done: int = 0, tty: bool | None = None):
        self.label, self.total, self.done = label, int(total), int(done)
        self.t0 = time.perf_counter()
        self.start = self.done
        self.quiet = is_quiet()
        self.tty = sys.stderr.isatty() if tty is None else tty
        self.bar = None

    def __enter__(self):
        if not self.quiet and self.tty:
            self.bar = click.progressbar(length=self.total, label=self.label, file=sys.stderr,
                                         show_pos=True, show_eta=True)
            self.bar.__enter__()
            self.bar.update(self.done)
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)
        return False

    def set(self, done: int, what: str = "") -> None:
        """``done`` of ``total`` steps are done (the last one: ``what``)."""
        step = done - self.done
        self.done = int(done)
        if self.quiet or step <= 0:
            return
        if self.bar is not None:
            self.bar.update(step)
            return
        s = time.perf_counter() - self.t0
        rate = (self.done - self.start) / s if s > 0 else 0.0
        left = (f", about {(self.total - self.done) / rate:.0f} s left"
                if rate > 0 and self.done < self.total else "")
        click.echo(f"[{self.done}/{self.total}] {self.label}"
                   + (f": {what}" if what else "") + f" ({s:.1f} s{left})", err=True)

    def step(self, what: str = "") -> None:
        self.set(self.done + 1, what)

    def begin(self, what: str) -> None:
        """Step ``done + 1`` of ``total`` (``what``) starts (a line, no bar move)."""
        if not self.quiet and self.bar is None:
            click.echo(f"[{self.done + 1}/{self.total}] {self.label}: {what} ...", err=True)

    def end(self) -> None:
        """The step begun is done (the bar moves; no line)."""
        self.done += 1
        if self.bar is not None and not self.quiet:
            self.bar.update(1)
