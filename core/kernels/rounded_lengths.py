"""Correctly rounded distances between float64 points, from error-free transformations.

A difference ``p - q`` of two doubles is exactly ``hi + lo`` (Knuth's TwoSum), a product
exactly ``p + e`` (Dekker's TwoProduct, by splitting each factor into 26-bit halves), so
the squared length of the exact difference is summed to about 2**-104 relative; one
Newton step from the float64 square root then lands within a small fraction of a unit
in the last place of the exact length, which the final addition rounds correctly
(except within about 2**-100 of a halfway point between two doubles).

Valid for coordinates of magnitude below about 1e150 (the split overflows near 1e300,
the squares long before); the core takes coordinates up to 1e18. Rows whose difference
is tiny (below 2**-450, where the error terms would underflow) are worked out scaled by
2**600, which is exact; a length that is itself subnormal is then rounded twice.
"""

import numpy as np

# Dekker's splitter for float64: 2**27 + 1.
_SPLIT = 134217729.0


# Differences below _TINY are worked out times _SCALE.
_TINY, _SCALE = 2.0**-450, 2.0**600


def _two_sum(a, b):
    """``a + b`` as ``s + e`` exactly (s the rounded sum)."""
    s = a + b
    b_part = s - a
    return s, (a - (s - b_part)) + (b - b_part)


def _halves(a):
    t = _SPLIT * a
    high = t - (t - a)
    return high, a - high


def _two_square(a):
    """``a * a`` as ``p + e`` exactly (p the rounded product)."""
    p = a * a
    high, low = _halves(a)
    cross = high * low
    return p, (((high * high - p) + cross) + cross) + low * low


def correctly_rounded_distances(p, q):
    """``|p - q|`` per row, the exact length rounded to the nearest double.

    Parameters
    ----------
    p, q : ndarray, shape (n, 3), float64

    Returns
    -------
    ndarray, shape (n,), float64
    """
    high, low = _two_sum(p, -q)
    tiny = np.abs(high).max(axis=1) < _TINY
    if tiny.any():
        scale = np.where(tiny, _SCALE, 1.0)[:, None]
        high, low = _two_sum(p * scale, -(q * scale))
    square, square_error = _two_square(high)
    # The rest of (high + low)**2: low is below half an ulp of high, so one rounding of
    # these small terms costs nothing at the precision kept.
    rest = square_error + low * (2.0 * high + low)
    total, first_error = _two_sum(square[:, 0], square[:, 1])
    total, second_error = _two_sum(total, square[:, 2])
    tail = first_error + second_error + rest.sum(axis=1)
    root = np.sqrt(total)
    root_square, root_square_error = _two_square(root)
    # total - root**2 is exact (the two are within a few ulps of each other).
    residual = (total - root_square) - root_square_error + tail
    with np.errstate(divide="ignore", invalid="ignore"):
        step = np.where(root > 0.0, residual / (2.0 * root), 0.0)
    length = root + step
    if tiny.any():
        length[tiny] /= _SCALE
    return length
