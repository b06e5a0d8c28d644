"""Pausing Python's cyclic garbage collector while a stage builds millions of objects.

Reading a 20,000-photo block (570,000 CSV rows split into lists) and writing its report
(750,000 row dicts, their columns and text) allocate millions of container objects that
never form cycles.  The collector is triggered by allocation counts and each of its full
passes walks every live object, so such a stage spends seconds in collections that free
nothing.  :func:`gc_paused` switches it off for the stage and back on after (cycles made
meanwhile are collected then); the results do not depend on it.
"""

from __future__ import annotations

import gc
from contextlib import contextmanager


@contextmanager
def gc_paused():
    """Context manager (and decorator: ``@gc_paused()``) that disables the cyclic garbage
    collector inside and restores its previous state on the way out."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
