"""The exception hierarchy of aerotri.

One root, :class:`AerotriError`; every subclass also inherits the matching built-in so
that callers who catch ``ValueError`` or ``OSError`` keep working.  The CLI turns any
``AerotriError`` into a one-line message and exit code 1.
"""

from __future__ import annotations


class AerotriError(Exception):
    """Root of every error aerotri raises on purpose.

    Parameters
    ----------
    message : str
        What is wrong, what the likely cause is and what the user can do.
    code : str, optional
        Stable identifier of the refusal (as :class:`aerotri.diagnostics.Diagnostic` codes;
        default: the class's :attr:`code`).  Programs and tests decide on it, never on the
        message.
    photos, points, strips : iterable of str, optional
        The objects the refusal names.
    figures : mapping, optional
        Named numbers of the refusal, the unit in the name.
    """

    code = "error"

    def __init__(self, message: str = "", *args, code: str | None = None, photos=(),
                 points=(), strips=(), figures=None):
        super().__init__(message, *args)
        if code is not None:
            self.code = code
        self.photos = tuple(str(p) for p in photos)
        self.points = tuple(str(p) for p in points)
        self.strips = tuple(str(s) for s in strips)
        self.figures = dict(figures or {})

    def diagnostic(self):
        """The refusal as a :class:`aerotri.diagnostics.Diagnostic` (severity ``refusal``)."""
        from aerotri.diagnostics import Diagnostic
        return Diagnostic(self.code, str(self), photos=self.photos, points=self.points,
                          strips=self.strips, figures=self.figures, severity="refusal")


class BlockFormatError(AerotriError, ValueError):
    """A block directory violates FORMAT v1.

    Parameters
    ----------
    message : str
        What is wrong and what the user should do.
    file : str, optional
        The file (path as given) the problem is in.
    line : int, optional
        1-based line number in that file (the header is line 1 of a CSV).
    field : str, optional
        Column or key name.
    """

    code = "format.invalid"

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 field: str | None = None, *, code: str | None = None):
        self.file = file
        self.line = line
        self.field = field
        self.detail = message
        where = []
        if file is not None:
            where.append(str(file) if line is None else f"{file}:{line}")
        if field is not None:
            where.append(f"field '{field}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message, code=code)


class BlockIOError(AerotriError, OSError):
    """A file could not be read or written."""

    code = "io.failed"


class OutputPathError(BlockIOError):
    """An output path cannot be written (a directory where a file is expected, a missing or
    read-only parent directory); raised before any work is done."""

    code = "io.output_path"


class DegenerateGeometryError(AerotriError, ValueError):
    """The geometry does not determine the unknowns (too few or collinear points...)."""

    code = "geometry.degenerate"


class NotConvergedError(AerotriError, RuntimeError):
    """An iterative estimate did not converge."""

    code = "solution.not_converged"



class ResultFailedError(AerotriError, RuntimeError):
    """A result was computed and written but failed its verdict
    (:class:`aerotri.adjust.verdict.Verdict`).  The CLI prints each failure and exits
    :data:`EXIT_FAILED`."""

    code = "result.failed"
    exit_code = 3

    def __init__(self, message: str = "", *, failures=(), **kw):
        super().__init__(message, **kw)
        self.failures = tuple(failures)


EXIT_FAILED = 3
"""Exit code of a command whose result failed its verdict (written, marked failed)."""
