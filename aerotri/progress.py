"""Progress of long computations, for the person waiting.

The pipeline sets a reporter (a callable taking one message) for the duration of a stage
(:func:`reporting`); code deep inside the stage, such as the rejection rounds of the
adjustment, calls :func:`report`.  Without a reporter (the API, the tests) nothing is
said.  A context variable, so that threads and nested runs keep their own reporter.
"""

from __future__ import annotations

import contextvars
from contextlib import contextmanager

_reporter: contextvars.ContextVar = contextvars.ContextVar("aerotri_progress", default=None)


@contextmanager
def reporting(fn):
    """Within the ``with`` block, :func:`report` calls ``fn(message)`` (None: silent)."""
    token = _reporter.set(fn)
    try:
        yield
    finally:
        _reporter.reset(token)


def report(message: str) -> None:
    """Tell the current reporter ``message``, if there is one."""
    fn = _reporter.get()
    if fn is not None:
        fn(message)
