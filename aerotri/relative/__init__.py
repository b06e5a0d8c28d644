"""Relative orientation of stereo pairs (the method's LPI, Lobanov's coplanarity and the
classical small-angle equation), in both systems of elements.

Public API (``notes/ro_api.md``)::

    from aerotri.relative import ROOptions, ROResult, solve_pair, solve_batch
"""

from aerotri.relative.elements import (
    NAMES,
    convert,
    dependent_to_independent,
    independent_to_dependent,
)
from aerotri.relative.rectify import matrix_to_soviet, rectify, soviet_matrix
from aerotri.relative.solve import (
    METHODS,
    BatchSolution,
    ROOptions,
    ROResult,
    solve_batch,
    solve_batch_arrays,
    solve_pair,
)

__all__ = ["METHODS", "NAMES", "BatchSolution", "ROOptions", "ROResult", "convert",
           "dependent_to_independent", "independent_to_dependent", "matrix_to_soviet",
           "rectify", "solve_batch", "solve_batch_arrays", "solve_pair", "soviet_matrix"]
