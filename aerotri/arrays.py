"""Array helpers of the frozen data model (block.py, navigation.py): read-only copies
with a checked shape, and equality with NaN equal to NaN."""

from __future__ import annotations

import numpy as np


def arrays_equal(a, b, atol: float = 0.0) -> bool:
    """Shape and value equality; NaN equals NaN; floats compared within ``atol``."""
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return False
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        return bool(np.all((np.abs(a - b) <= atol) | (np.isnan(a) & np.isnan(b))))
    return bool(np.array_equal(a, b))


def frozen_array(a, dtype=float, shape_tail=None, name="array"):
    arr = np.array(a, dtype=dtype, copy=True)
    if shape_tail is not None and arr.shape[1:] != shape_tail:
        if arr.size == 0:
            arr = arr.reshape((0,) + shape_tail)
        else:
            raise ValueError(f"{name} must have shape (n, {', '.join(map(str, shape_tail))}), "
                             f"got {arr.shape}")
    arr.flags.writeable = False
    return arr
