"""The ``aerotri`` click group.

Each command lives in its own module and is imported lazily, so that ``aerotri --help``
and ``aerotri info`` never pay for gtsam.  User errors (:class:`AerotriError`) become a
one-line message and exit code 1 (a result that failed its verdict, written and marked
failed, exit code 3), and so does a failed write (an ``OSError``: the file and
the likely cause); bad options exit 2 (click); SIGINT exits 130 and SIGTERM 143, both
through the clean-up of the outputs being written; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import importlib
import logging
import os
import signal
import sys
import threading

import click

from aerotri import __version__
from aerotri.errors import AerotriError

COMMANDS = {
    "info": ("aerotri.cli.info", "info", "Validate a block and summarise it."),
    "simulate": ("aerotri.cli.simulate", "simulate", "Write a seeded synthetic block with truth."),
    "ro": ("aerotri.cli.ro", "ro", "Relative orientation of every model."),
    "strip": ("aerotri.cli.strip", "strip",
              "Strip networks (single networks) to their own control."),
    "block": ("aerotri.cli.block", "block", "Block adjustment to ground control (gtsam)."),
    "report": ("aerotri.cli.report", "report", "Reports across blocks (the paper's Table 4)."),
    "study": ("aerotri.cli.study", "study", "Rerun the paper's experiments."),
    "import": ("aerotri.cli.exchange", "import_", "Read a COLMAP, BAL or PAT-B block."),
    "export": ("aerotri.cli.exchange", "export", "Write an oriented block to COLMAP, BAL, PAT-B."),
    "plan": ("aerotri.cli.plan", "plan", "Accuracy pre-analysis of a planned block."),
    "montecarlo": ("aerotri.cli.montecarlo", "montecarlo",
                   "Monte Carlo study of a design (serial or on Dask)."),
    "batch": ("aerotri.cli.batch", "batch", "Many blocks through the block adjustment."),
}


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that temporary outputs are removed."""


_MAIN_PID = os.getpid()


def _raise_terminated(signum, frame):
    if os.getpid() != _MAIN_PID:
        # a forked worker (a process pool) that inherited the handler: die as it would
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        return
    raise Terminated()


class LazyGroup(click.Group):
    """A group whose sub-commands are imported on first use."""

    def list_commands(self, ctx):
        return list(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[name]
        try:
            cmd = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:  # command not built yet
            help_text = COMMANDS[name][2]
            reason = str(e)

            @click.command(name=name, help=f"{help_text} (not available: {reason})",
                           context_settings={"ignore_unknown_options": True})
            @click.argument("args", nargs=-1, type=click.UNPROCESSED)
            def missing(args):
                raise AerotriError(f"'aerotri {name}' is not available in this build ({reason})")

            return missing
        from aerotri.cli.output import add_verbosity

        # -v / -q after the sub-command too (aerotri block X -v)
        return add_verbosity(cmd)

    def parse_args(self, ctx, args):
        # the command line as typed, for the provenance of the reports (not sys.argv: a
        # run inside another program, a test, has its own)
        ctx.meta["aerotri.argv"] = ["aerotri", *args]
        return super().parse_args(ctx, args)

    def format_commands(self, ctx, formatter):
        rows = [(name, COMMANDS[name][2]) for name in COMMANDS]
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def invoke(self, ctx):
        debug = ctx.params.get("debug", False) or "--debug" in sys.argv
        main = threading.current_thread() is threading.main_thread()
        old_term = signal.signal(signal.SIGTERM, _raise_terminated) if main else None
        try:
            return super().invoke(ctx)
        except (AerotriError, OSError) as e:
            if debug:
                raise
            # an OSError no writer turned into a message (a read is an AerotriError);
            # imported here: aerotri.io costs --help a quarter of a second
            from aerotri.io.atomic import write_error

            problems = getattr(e, "problems", None) or [
                e if isinstance(e, AerotriError) else write_error(e.filename or "aerotri", e,
                                                                  "failed")]
            for p in problems:
                click.echo(f"aerotri: error: {p}", err=True)
            ctx.exit(getattr(e, "exit_code", 1))
        except KeyboardInterrupt:
            click.echo("aerotri: interrupted", err=True)
            ctx.exit(130)
        except Terminated:
            click.echo("aerotri: terminated", err=True)
            ctx.exit(143)
        except Exception as e:
            # a signal inside an extension's import comes back as its ImportError
            cause = _signal_in(e)
            if cause is None or debug:
                raise
            click.echo(f"aerotri: {cause[0]}", err=True)
            ctx.exit(cause[1])
        finally:
            if main:
                signal.signal(signal.SIGTERM, old_term)


def _signal_in(e: BaseException):
    """("interrupted", 130) or ("terminated", 143) when SIGINT or SIGTERM is in the chain
    of ``e``, else None."""
    seen = set()
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, KeyboardInterrupt):
            return "interrupted", 130
        if isinstance(e, Terminated):
            return "terminated", 143
        e = e.__cause__ or e.__context__
    return None


def configure_logging(verbose: int = 0, quiet: int = 0) -> None:
    """Log aerotri's messages to stderr: warnings by default, the pipeline's stage
    messages (sigma0, rejections) with ``-v``, details (gtsam cost, each rejection) with
    ``-vv``; ``-q`` errors only.  Only the ``aerotri`` loggers: other libraries stay at
    warnings (matplotlib's debug output is no aerotri detail)."""
    level = max(logging.DEBUG, min(logging.CRITICAL,
                                   logging.WARNING - 10 * verbose + 10 * quiet))
    log = logging.getLogger("aerotri")
    log.setLevel(level)
    if not any(getattr(h, "_aerotri", False) for h in log.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        h._aerotri = True
        log.addHandler(h)
    else:
        for h in log.handlers:
            # a second run in one process (tests) writes to the stderr of that run
            if getattr(h, "_aerotri", False):
                h.setStream(sys.stderr)


def _print_version(ctx, param, value):
    """``--version``: the version and which relative-orientation engine is in use."""
    if not value or ctx.resilient_parsing:
        return
    from aerotri.relative import kernel

    engine = ("compiled LPI kernel" if kernel.engine() == "c" else
              "numpy (compiled LPI kernel disabled by AEROTRI_KERNEL=numpy)"
              if kernel.available() else "numpy (compiled LPI kernel not built)")
    click.echo(f"aerotri, version {__version__}\nrelative orientation engine: {engine}")
    ctx.exit()


@click.group(cls=LazyGroup)
@click.option("--version", is_flag=True, expose_value=False, is_eager=True,
              callback=_print_version, help="Show the version and the RO engine, and exit.")
@click.option("-v", "--verbose", count=True, help="More log output (-vv for debug).")
@click.option("-q", "--quiet", count=True, help="Less log output.")
@click.option("--debug", is_flag=True, help="Show tracebacks of errors.")
@click.pass_context
def cli(ctx, verbose, quiet, debug):
    """aerotri: aerial triangulation by rigorous relative orientation, model chaining and
    gtsam block adjustment, with check-point accuracy reports."""
    configure_logging(verbose, quiet)
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug or verbose >= 2


def main():  # pragma: no cover - console entry point alias
    cli(obj={})
