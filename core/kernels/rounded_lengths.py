"""Correctly rounded distances between float64 points, from error-free transformations.

A difference ``p - q`` of two doubles is exactly ``hi + lo`` (Knuth's TwoSum), a product
exactly ``p + e`` (Dekker's TwoProduct, by splitting each factor into 26-bit halves), so
the squared length of the exact difference is summed to about 2**-104 relative; one
Newton step from the float64 square root then lands within a small fraction of a unit
in the last place of the exact length, which the final addition rounds correctly
(within about 2**-100 of a halfway point between two doubles, where the error terms
cannot tell which way to round, the few such rows are rounded in rational arithmetic).

Valid for coordinates of magnitude below about 1e150 (the split overflows near 1e300,
the squares long before); the core takes coordinates up to 1e18. Rows whose difference
is tiny (below 2**-450, where the error terms would underflow) are worked out scaled by
2**600, which is exact; a length that is itself subnormal is then rounded twice.
"""

import math
from fractions import Fraction

import numpy as np

# Dekker's splitter for float64: 2**27 + 1.
_SPLIT = 134217729.0


# Results within _DOUBT (in ulps) of halfway between two doubles are rounded exactly.
_DOUBT = 2.0**-40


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
    # Where the unrounded length lies, in units in the last place from the result: near
    # one half, the rounding is in doubt.
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = ((root - length) + step) / np.spacing(length)
    doubtful = np.flatnonzero(np.abs(np.abs(offset) - 0.5) < _DOUBT)
    if tiny.any():
        length[tiny] /= _SCALE
    for row in doubtful:
        length[row] = _exact_length(p[row], q[row])
    return length


def _exact_length(p, q):
    """``|p - q|`` rounded to the nearest double (ties to even), in rational arithmetic."""
    square = sum((Fraction(float(a)) - Fraction(float(b))) ** 2 for a, b in zip(p, q))
    length = math.sqrt(float(square))
    while True:  # the float square root is within an ulp or so: a step or two at most
        up, down = math.nextafter(length, math.inf), math.nextafter(length, 0.0)
        above, below = (Fraction(length) + Fraction(up)) / 2, (Fraction(length) + Fraction(down)) / 2
        if above * above < square or (above * above == square and _odd(length)):
            length = up
        elif length > 0 and (below * below > square or (below * below == square and _odd(length))):
            length = down
        else:
            return length


def _odd(x):
    """Whether the last bit of the double ``x``'s significand is 1."""
    return int(math.frexp(x)[0] * 2.0**53) & 1 == 1
