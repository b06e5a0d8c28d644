"""Automatic tie-point measurement: photographs in, a FORMAT v2 block out (issue 27).

``flight`` (projected GNSS positions, strips from the track), ``pairs`` (image pairs from
the predicted footprints), ``features`` (SIFT, matching and two-view verification by
pycolmap), ``tracks`` (multi-image tracks with consistency checks), ``gruber`` (tie points
in the standard positions of every model), ``run`` (the stages in order).  Reading the
photographs and writing the block live in :mod:`aerotri.io.exif` and
:mod:`aerotri.io.measured`.
"""
