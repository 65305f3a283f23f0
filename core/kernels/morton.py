"""Morton (Z-order) codes: the order queries are searched in, and the bucket grid's cells."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..validation import as_points
from .vectors import gather


def query_order(points: ArrayLike) -> NDArray[np.int64]:
    """The order in which queries are searched: a permutation of ``points`` along a
    Morton (Z-order) curve.

    Parameters
    ----------
    points : array_like, shape (n, 3)

    Returns
    -------
    ndarray, shape (n,), int64
        Consecutive slices of it hold points close together, so searching them one call
        each (to show progress or to stop in between) costs about what one call for all
        does: at 1M triangles 100k points in slices of 16k in this order took 1.0-1.06
        times as long, in a random order 1.3-1.4 times.
    """
    return morton_order(np.ascontiguousarray(as_points("points", points).T))


def morton_order(columns):
    """Permutation that sorts points (rows x, y, z, shape (3, n)) along a Morton
    (Z-order) curve."""
    if columns.shape[1] < 2:
        return np.arange(columns.shape[1])
    low = [float(c.min()) for c in columns]
    extent = max(float(c.max()) - lo for c, lo in zip(columns, low))
    return np.argsort(morton_codes(columns, low, extent, _ORDER_BITS).astype(np.uint16), kind="stable")


# Bits of a Morton code per axis (_spread_bits's masks hold exactly 10).
MORTON_BITS = 10


# The queries' order needs only 32 cells a side: their codes fit 16 bits, which numpy
# sorts by radix, 10 times as fast as 64-bit codes (queries ran 2-5% faster, 1k-1M
# triangles), and blocks of queries stay compact.
_ORDER_BITS = 5


def morton_codes(columns, low, extent, bits=MORTON_BITS):
    """Morton (Z-order) codes, uint64, of points (three 1D arrays, x, y, z) in the cube
    of side ``extent`` from ``low``, ``2**bits`` cells a side (the last closed)."""
    code = np.zeros(len(columns[0]), dtype=np.uint64)
    extent = extent or 1.0  # every point in one cell
    for k, (column, lo) in enumerate(zip(columns, low)):
        # Divide first: 1024 / extent overflows for extents below about 1e-302. Clipped in
        # float, before the conversion: a point may lie a rounding outside the cube (a
        # centroid of corners a subnormal extent apart is rounded to their magnitude's
        # unit in the last place), far outside in cells, even at infinity.
        cell = np.clip((column - lo) / extent * float(1 << bits), 0.0, float((1 << bits) - 1)).astype(np.intp)
        code |= gather(_SPREAD_BITS, cell) << np.uint64(k)
    return code


def _spread_bits(v):
    """Insert two zero bits between each of the low 10 bits."""
    v = v & np.uint64(0x3FF)
    v = (v | (v << np.uint64(16))) & np.uint64(0x030000FF)
    v = (v | (v << np.uint64(8))) & np.uint64(0x0300F00F)
    v = (v | (v << np.uint64(4))) & np.uint64(0x030C30C3)
    v = (v | (v << np.uint64(2))) & np.uint64(0x09249249)
    return v


# Every MORTON_BITS value spread: one take per axis instead of the shifts.
_SPREAD_BITS = _spread_bits(np.arange(1 << MORTON_BITS, dtype=np.uint64))
