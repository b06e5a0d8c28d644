"""Warnings and refusals as records.

A :class:`Diagnostic` is what a stage says about its result beside the numbers: a stable
``code`` (what kind of finding it is, for programs and tests), the ``message`` a person
reads (rendered once by the stage that found it, from the same values the record carries),
the objects it names (photos, points, strips, models) and its figures (named numbers, the
unit in the name).  Code decides on codes and fields, never on the wording; the JSON
reports carry the records whole (:meth:`Diagnostic.as_dict`), the terminal prints the
message.

Codes are dotted, lower case, ``stage.what`` (``gnss.drift_not_significant``,
``chaining.failed``); :data:`SEVERITIES` says how serious it is.  A refusal (an error the
user must act on) is an :class:`aerotri.errors.AerotriError` carrying a code of its own.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

SEVERITIES = ("note", "warning", "failure", "refusal")
"""``note``: information (which start values, which GNSS model was chosen and why);
``warning``: the result stands but is weaker than it looks; ``failure``: a result was
computed but is not acceptable (the verdict, :class:`aerotri.adjust.verdict.Verdict`: it is
written, marked failed, and the command exits 3); ``refusal``: no result."""


LISTED = 8
"""Most names a message lists before `` ...``."""
MANY_CAMERAS = 5
"""More cameras than this with the same per-camera warning get one record for all (a BAL
import has a camera per photo)."""


def listed(ids, limit: int = LISTED) -> str:
    """``ids`` as a comma-separated list in a message, the first ``limit`` and `` ...``."""
    ids = [str(i) for i in ids]
    return ", ".join(ids[:limit]) + (" ..." if len(ids) > limit else "")


def _names(v) -> tuple[str, ...]:
    if v is None:
        return ()
    if isinstance(v, str):
        return (v,)
    return tuple(str(x) for x in v)


@dataclass(frozen=True)
class Diagnostic:
    """One warning, note or refusal.

    Attributes
    ----------
    code : str
        Stable identifier, ``stage.what`` (see the module docstring).
    message : str
        The whole text for a person; never cut, never parsed.
    photos, points, strips, models : tuple of str
        The objects the finding names (ids as in the block; a model as ``strip:index``).
    figures : tuple of (str, float) pairs
        Named numbers of the finding, the unit in the name (``sigma0``, ``rms_mm``);
        :meth:`figure` reads one.
    severity : {"note", "warning", "failure", "refusal"}
    """

    code: str
    message: str
    photos: tuple[str, ...] = ()
    points: tuple[str, ...] = ()
    strips: tuple[str, ...] = ()
    models: tuple[str, ...] = ()
    figures: tuple[tuple[str, float], ...] = field(default=())
    severity: str = "warning"

    def __post_init__(self):
        if not self.code or self.code != self.code.strip() or " " in self.code:
            raise ValueError(f"a diagnostic code is one word: got {self.code!r}")
        if self.severity not in SEVERITIES:
            raise ValueError(f"severity {self.severity!r} is not one of {SEVERITIES}")
        for name in ("photos", "points", "strips", "models"):
            object.__setattr__(self, name, _names(getattr(self, name)))
        figs = self.figures.items() if isinstance(self.figures, Mapping) else self.figures
        object.__setattr__(self, "figures", tuple((str(k), _number(v)) for k, v in figs))

    def __str__(self) -> str:
        return self.message

    def figure(self, name: str, default=None):
        """The figure ``name`` (None, or ``default``, when the record has none)."""
        for k, v in self.figures:
            if k == name:
                return v
        return default

    def as_dict(self) -> dict:
        """The JSON form: every field, empty ones left out but code, severity and message."""
        out: dict = {"code": self.code, "severity": self.severity, "message": self.message}
        for name in ("photos", "points", "strips", "models"):
            if getattr(self, name):
                out[name] = list(getattr(self, name))
        if self.figures:
            out["figures"] = dict(self.figures)
        return out


def _number(v):
    if isinstance(v, bool) or v is None:
        return v
    if isinstance(v, int):
        return int(v)
    try:
        return float(v)
    except (TypeError, ValueError):
        return str(v)


def note(code: str, message: str, **kw) -> Diagnostic:
    """A :class:`Diagnostic` of severity ``note``."""
    return Diagnostic(code, message, severity="note", **kw)


def warning(code: str, message: str, **kw) -> Diagnostic:
    """A :class:`Diagnostic` of severity ``warning``."""
    return Diagnostic(code, message, severity="warning", **kw)


def failure(code: str, message: str, **kw) -> Diagnostic:
    """A :class:`Diagnostic` of severity ``failure`` (a verdict against a computed result)."""
    return Diagnostic(code, message, severity="failure", **kw)


def as_diagnostic(w, code: str = "unclassified") -> Diagnostic:
    """``w`` when it is a Diagnostic, else a warning with ``code`` and ``w`` as its text (for
    the few callers that still hand over plain strings: a foreign library's message)."""
    return w if isinstance(w, Diagnostic) else Diagnostic(code, str(w))


def codes(ds: Iterable) -> tuple[str, ...]:
    """The codes of ``ds`` in order (strings count as ``unclassified``)."""
    return tuple(as_diagnostic(d).code for d in ds)


def with_code(ds: Iterable, *prefixes: str) -> tuple[Diagnostic, ...]:
    """The diagnostics of ``ds`` whose code is one of ``prefixes`` or below one
    (``with_code(ws, "gnss")`` finds ``gnss.weak_correction``)."""
    out = []
    for d in ds:
        d = as_diagnostic(d)
        if any(d.code == p or d.code.startswith(p + ".") for p in prefixes):
            out.append(d)
    return tuple(out)


def as_records(ds: Iterable) -> list[dict]:
    """The JSON list of ``ds`` (:meth:`Diagnostic.as_dict` of each; a record already in its
    JSON form is kept)."""
    return [d if isinstance(d, dict) else as_diagnostic(d).as_dict() for d in ds]


def message_of(d) -> str:
    """The text a person reads of ``d``: a Diagnostic, its JSON record or a plain string."""
    return str(d["message"]) if isinstance(d, Mapping) else str(d)
