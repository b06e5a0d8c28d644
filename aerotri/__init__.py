"""aerotri: aerial triangulation from measured image coordinates.

Relative orientation by A. L. Dorozhinsky's rigorous y-parallax method (LPI) and
Lobanov's coplanarity method, model chaining into strips and blocks, and a gtsam
factor-graph adjustment to ground control with check-point accuracy reports.

The public API (a notebook walk-through is in ``docs/python-api.md``)::

    import aerotri
    block = aerotri.read_block("sample_blocks/area1")      # Block
    ro = aerotri.orient_models(block)                      # BlockRO: one ModelRO per model
    strips = aerotri.orient_strips(block)                  # StripsResult: single networks
    run = aerotri.adjust_block(block)                      # BlockRun
    im = aerotri.adjust_block(block, aerotri.AdjustOptions(method="independent-models"))
    run.accuracy                                           # Accuracy(m_x=..., m_y=..., ...)
    sim = aerotri.simulate(aerotri.preset("demo"))         # Simulation: block and truth
    aerotri.write_block(sim.block, "demo_copy")

Names are imported on first use (PEP 562), so ``import aerotri`` and ``aerotri --help``
stay fast; ``dir(aerotri)`` lists them all.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version

from aerotri.errors import (
    AerotriError,
    BlockFormatError,
    BlockIOError,
    DegenerateGeometryError,
    NotConvergedError,
)

try:
    __version__ = version("aerotri")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

_API = {
    # reading, writing, simulating
    "read_block": ("aerotri.io.reader", "read_block"),
    "write_block": ("aerotri.io.writer", "write_block"),
    "simulate": ("aerotri.simulation", "simulate"),
    "preset": ("aerotri.simulation", "preset"),
    "SimulationConfig": ("aerotri.simulation", "SimulationConfig"),
    "Simulation": ("aerotri.simulation", "Simulation"),
    # the three stages a user runs
    "orient_models": ("aerotri.pipeline.ro", "orient_models"),
    "orient_strips": ("aerotri.pipeline.strip", "run_strips"),
    "adjust_block": ("aerotri.pipeline.block", "run_block"),
    # the data model
    "Block": ("aerotri.block", "Block"),
    "Camera": ("aerotri.block", "Camera"),
    "Strip": ("aerotri.block", "Strip"),
    "ImageObservations": ("aerotri.block", "ImageObservations"),
    "GroundPoints": ("aerotri.block", "GroundPoints"),
    "Exterior": ("aerotri.block", "Exterior"),
    "Truth": ("aerotri.block", "Truth"),
    # result types
    "ROOptions": ("aerotri.relative.options", "ROOptions"),
    "AdjustOptions": ("aerotri.adjust.options", "AdjustOptions"),
    "Diagnostic": ("aerotri.diagnostics", "Diagnostic"),
    "ROResult": ("aerotri.relative.results", "ROResult"),
    "BlockRO": ("aerotri.relative.block", "BlockRO"),
    "ModelRO": ("aerotri.relative.block", "ModelRO"),
    "StereoModel": ("aerotri.model", "StereoModel"),
    "StripsResult": ("aerotri.pipeline.strip", "StripsResult"),
    "StripRun": ("aerotri.pipeline.strip", "StripRun"),
    "BlockRun": ("aerotri.pipeline.block", "BlockRun"),
    "AdjustmentResult": ("aerotri.adjust.result", "AdjustmentResult"),
    "Network": ("aerotri.network", "Network"),
    "Accuracy": ("aerotri.accuracy", "Accuracy"),
    "PointDifferences": ("aerotri.accuracy", "PointDifferences"),
}

__all__ = ["AerotriError", "BlockFormatError", "BlockIOError", "DegenerateGeometryError",
           "NotConvergedError", "__version__", *_API]


def __getattr__(name: str):
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'aerotri' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # the next look-up is a plain attribute
    return value


def __dir__():
    return __all__
