"""Vector helpers on component lists: three 1D arrays ``[x, y, z]`` instead of (n, 3)
rows, which numpy processes several times faster; and the gather every hot loop uses.
"""

import numpy as np

# Rows of three per block in shifted: the offset, tiled, spans a block's rows.
_ROW_BLOCK = 1024


def sub3(u, v):
    return [x - y for x, y in zip(u, v)]


def dot3(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def cross3(u, v):
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def set_rows(columns, rows, values):
    """Set ``rows`` of each array of the component list ``columns`` to the matching
    array of ``values``."""
    for column, value in zip(columns, values):
        column[rows] = value


def least_aligned_axis(v):
    """Per row, the coordinate axis least aligned with ``v`` (for completing frames)."""
    ax, ay, az = (np.abs(x) for x in v)
    use_x = (ax <= ay) & (ax <= az)
    use_y = ~use_x & (ay <= az)
    return [use_x.astype(np.float64), use_y.astype(np.float64), (~use_x & ~use_y).astype(np.float64)]


def gather(values, indices, axis=None):
    """``np.take`` for indices that are valid by construction (0 <= i < n): mode
    "wrap" then changes nothing and is numpy's fastest (on numpy 1.26, 1.3-1.8 times
    as fast as the default "raise" and 1.2-1.4 times "clip"). ``values`` is an array:
    its own method skips ``np.take``'s dispatch, a microsecond a call."""
    return values.take(indices, axis=axis, mode="wrap")


def shifted(rows, offset):
    """``rows + offset`` for C-contiguous (n, 3) float64 rows and a (3,) offset. numpy
    broadcasts the offset one row of three at a time (5-6 times as long); blocks of
    rows, as long flat rows, take it tiled."""
    out = np.empty(rows.shape)
    width = 3 * _ROW_BLOCK
    whole = len(rows) // _ROW_BLOCK * _ROW_BLOCK
    np.add(rows[:whole].reshape(-1, width), np.tile(offset, _ROW_BLOCK), out=out[:whole].reshape(-1, width))
    np.add(rows[whole:], offset, out=out[whole:])
    return out
