"""Relative orientation of stereo pairs (the method's LPI, Lobanov's coplanarity and the
classical small-angle equation), in both systems of elements.

Public API (described in ``docs/relative-orientation.md``)::

    from aerotri.relative import ROOptions, ROResult, solve_pair, solve_batch

Layout: :mod:`.options` (ROOptions), :mod:`.results` (ROResult, BatchSolution, Reason),
:mod:`.solve` (the calls), :mod:`.engine` (the batched numpy engine), :mod:`.kernel` (the
compiled LPI kernel); the formulas in :mod:`.rectify`, :mod:`.lpi`, :mod:`.lobanov`,
:mod:`.small_angle`, with :mod:`.weights`, :mod:`.rejection`, :mod:`.initial`.
"""

from aerotri.geometry.rotations import matrix_to_soviet, soviet_matrix
from aerotri.relative.elements import (
    NAMES,
    convert,
    dependent_to_independent,
    independent_to_dependent,
)
from aerotri.relative.options import ENGINES, METHODS, ROOptions
from aerotri.relative.rectify import rectify
from aerotri.relative.results import BatchSolution, Reason, ROResult
from aerotri.relative.solve import solve_batch, solve_batch_arrays, solve_pair

__all__ = ["ENGINES", "METHODS", "NAMES", "BatchSolution", "ROOptions", "ROResult", "Reason",
           "convert", "dependent_to_independent", "independent_to_dependent",
           "matrix_to_soviet", "rectify", "solve_batch", "solve_batch_arrays", "solve_pair",
           "soviet_matrix"]
