"""Exports leave out the observations the adjustment rejected.

A report directory's ``observations.csv`` (``aerotri block --report``) flags every image
observation the data snooping removed (``rejected`` 1).  An export of that report (COLMAP,
BAL, PAT-B) writes the measurements the adjustment kept: a rejected observation (a blunder
of up to several pixels) written beside the adjusted orientation, unflagged, would be taken
as good by the next tool.  Independent-model reports reject model points, not image
observations: nothing is left out for them.
"""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np

from aerotri.block import ImageObservations
from aerotri.errors import BlockFormatError

OBSERVATIONS_FILE = "observations.csv"


def rejected_pairs(source) -> set[tuple[str, str]]:
    """(photo, point) of the image observations that ``source/observations.csv`` marks
    rejected (empty without the file, or for model observations)."""
    path = Path(source) / OBSERVATIONS_FILE
    if not path.is_file():
        return set()
    with open(path, newline="") as fh:
        rows = csv.DictReader(fh)
        if not {"photo", "point", "rejected"} <= set(rows.fieldnames or ()):
            return set()
        try:
            return {(r["photo"], r["point"]) for r in rows
                    if r["rejected"].strip().lower() in ("1", "true")}
        except (KeyError, AttributeError) as e:
            raise BlockFormatError(f"cannot read the rejected flags ({e})", str(path)) from None


def without_rejected(oriented, source=None):
    """``oriented`` without the image observations rejected by the adjustment of the report
    ``source`` (default ``oriented.source``), and how many were left out."""
    pairs = rejected_pairs(oriented.source if source is None else source)
    if not pairs:
        return oriented, 0
    blk = oriented.block
    img = blk.image
    photo = np.array(img.photo_ids, dtype=object)[img.photo_idx]
    point = np.array(img.point_ids, dtype=object)[img.point_idx]
    drop = np.array([(a, b) in pairs for a, b in zip(photo, point)], bool)
    if not drop.any():
        return oriented, 0
    keep = ~drop
    image = ImageObservations(photo_ids=img.photo_ids, point_ids=img.point_ids,
                              photo_idx=img.photo_idx[keep], point_idx=img.point_idx[keep],
                              xy_mm=img.xy_mm[keep], line=img.line[keep])
    return replace(oriented, block=replace(blk, image=image)), int(drop.sum())
