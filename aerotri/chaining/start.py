"""Start values of a block adjustment: which source gives them, and what to do when strip
chaining fails.

In order: exterior.csv for every photo (block growing from the given poses), GNSS with IMU
(the photos oriented directly), strip chaining of the models, and where chaining fails,
GNSS centres under the model pieces or block growing seeded with the strips that do chain.
The relative orientations and models are solved by the caller (the pipeline) and handed
in: this stage never runs an earlier one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from aerotri.chaining.block import assemble_block_detailed
from aerotri.chaining.gnss import navigation_start
from aerotri.chaining.grow import StartFrom, grow_block
from aerotri.diagnostics import Diagnostic, note, warning
from aerotri.errors import DegenerateGeometryError
from aerotri.model import StereoModel
from aerotri.network import Network
from aerotri.relative.block import BlockRO


@dataclass(frozen=True)
class StartValues:
    """Initial values of a block adjustment and how they were found.

    Attributes
    ----------
    network : Network
        Photos (rotations, centres) and points in the ground frame.
    warnings : tuple of Diagnostic
        Of the relative orientation policy and of chaining.
    chaining_failure : Diagnostic or None
        Why strip chaining failed (the refusal of chaining, its strips named) when block
        growing from the models gave the start instead; None when chaining (or
        exterior.csv, GNSS/IMU) gave it.
    """

    network: Network
    warnings: tuple
    chaining_failure: Diagnostic | None = None


def needs_models(block) -> bool:
    """Whether the start values need the relative orientations: not when exterior.csv
    orients every photo, nor with GNSS and IMU."""
    return not (_exterior_for_all(block) or _navigation_with_imu(block))


def _exterior_for_all(block) -> bool:
    return block.exterior is not None and set(block.photos) <= set(block.exterior.photo_ids)


def _navigation_with_imu(block) -> bool:
    return block.navigation is not None and block.navigation.imu is not None


def initial_network(block, block_ro: BlockRO | None = None,
                    models: Sequence[StereoModel] | None = None, *,
                    free: bool = False) -> StartValues:
    """Initial values of a block adjustment (see the module docstring).

    ``block_ro`` and ``models``: the relative orientations and models (needed unless
    :func:`needs_models` is False).  ``free``: the datum is a free network, so a block
    without any known point (no control, GNSS or exterior.csv: a relative-orientation
    project) starts in the frame of its strongest model (:func:`model_seed`).

    Raises
    ------
    AerotriError
        Errors of chaining (a strip without tie or control) that block growing cannot
        repair, naming the strip.
    """
    if _exterior_for_all(block):
        g = grow_block(block)
        return StartValues(g.network, (note("start.exterior", "start values from "
                                            "exterior.csv"),) + tuple(g.warnings))
    if _navigation_with_imu(block):
        # GNSS and IMU orient the photos directly: no relative orientation, no chaining
        g = navigation_start(block)
        return StartValues(g.network, tuple(g.warnings))
    if block_ro is None or models is None:
        raise ValueError("initial_network needs the relative orientations and models of "
                         "a block without exterior.csv or GNSS/IMU")
    if free and not _has_known_points(block) and block.navigation is None and models:
        seed = model_seed(models)
        g = grow_block(block, models, seeds=(seed,))
        grown = len(block.photos) > 2
        w = note("start.model_frame", f"start values in the frame of model {seed.photo_ids[0]}"
                 f"-{seed.photo_ids[1]} (its base is the unit of length: no control, GNSS or "
                 "exterior.csv gives a scale)" + (", the other photos grown from it"
                                                  if grown else ""),
                 photos=list(seed.photo_ids))
        return StartValues(g.network, tuple(block_ro.warnings) + (w,) + tuple(g.warnings))
    try:
        a = assemble_block_detailed(block, block_ro=block_ro, models=models)
    except DegenerateGeometryError as e:
        return _after_chaining_failed(block, block_ro, models, e)
    return StartValues(a.network, tuple(block_ro.warnings) + tuple(a.warnings))


def _has_known_points(block) -> bool:
    """Whether the block knows any ground coordinate of a point (control of any role)."""
    g = block.ground
    return g is not None and bool(np.any(g.used_mask()))


def model_seed(models: Sequence[StereoModel]) -> Network:
    """The model with the most points as a network in its own frame (base 1): the start of
    a free network that knows no point, centre or orientation."""
    m = max(models, key=lambda m: len(m.point_ids))
    return Network((m.left, m.right), np.stack([m.R_left, m.R_right]),
                   np.stack([m.C_left, m.C_right]), m.point_ids, m.XYZ, frame="model")


def _after_chaining_failed(block, block_ro, models, e: DegenerateGeometryError) -> StartValues:
    """Sparse control (4 corners, none): the model pieces on the GNSS centres, or block
    growing seeded with the strips that chain."""
    if block.navigation is not None:
        g = navigation_start(block, models)
        return StartValues(g.network, tuple(block_ro.warnings) + tuple(g.warnings))
    g = _grow_from_chained(block, block_ro, models)
    resected = sorted(p for p, h in g.how.items() if h.kind is StartFrom.RESECTION)
    failure = e.diagnostic()
    msg = (f"strip chaining failed ({failure.message}); start values by block growing from "
           "the models that solved" + (f", photo(s) {', '.join(resected)} by resection"
                                       if resected else ""))
    w = warning("start.chaining_failed", msg, strips=failure.strips, photos=resected)
    return StartValues(g.network, tuple(block_ro.warnings) + (w,) + tuple(g.warnings), failure)


def _grow_from_chained(block, block_ro, models):
    """Block growing seeded with the strips that chain and orient: their photos keep
    their chained poses, the others are resected photo by photo from the points those
    photos intersect.  Merging every model into pieces instead accumulates the models'
    errors over the whole block (kilometres at 1,000 photos, clean or not) and is
    quadratic in the models; it stays the way when no strip chains."""
    try:
        part = assemble_block_detailed(block, block_ro=block_ro, models=models, partial=True)
    except DegenerateGeometryError:
        return grow_block(block, models)
    left_out = {sid for sid, how in part.attached.items() if how.left_out}
    return grow_block(block, [m for m in models if m.strip in left_out],
                      seeds=(part.network,))
