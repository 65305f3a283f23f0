"""Principal frames of many small point sets at once, from their summed moments.

The covariance tree needs one frame per node, hundreds of thousands of them;
``np.linalg.eigh`` on (k, 3, 3) stacks costs about a microsecond each. The closed form
for symmetric 3x3 matrices (eigenvalues by the trigonometric formula, eigenvectors as
cross products of rows of ``A - lambda I``) runs on long 1D arrays instead. A frame only
has to be orthonormal for the bounds to hold; how well it follows the point set only
changes how tight they are, so near-repeated eigenvalues fall back to any valid frame.
"""

import numpy as np

from .vectors import cross3, dot3, gather, least_aligned_axis, set_rows

# Below this many sets, one LAPACK call beats the closed form's per-call overhead.
_FEW = 256


# Second moments in the order the sums are given: xx, xy, xz, yy, yz, zz.
PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


_FIRST, _SECOND = np.array(PAIRS).T


# A symmetric matrix's nine entries, row by row, as rows of PAIRS.
_MATRIX = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])


# Components for cross products: a x b = a[_NEXT] b[_LAST] - a[_LAST] b[_NEXT].
_NEXT, _LAST = np.array([1, 2, 0]), np.array([2, 0, 1])


def moment_sums(point_sets, seg, counts):
    """Moments of segments of points for :func:`principal_frames`.

    ``point_sets`` is a list of point sets, each three 1D arrays (x, y, z) cut into the
    same segments: segment ``i`` is ``seg[i]:seg[i] + counts[i]`` of every set (say,
    the three corners of a run of triangles). Returns each segment's first point of
    the first set (three arrays) and, relative to it, the sums over all sets of x, y, z
    and of the six products in ``PAIRS`` (nine arrays). Moments about a point of the
    set itself keep their digits for small sets far from the origin.
    """
    reference = [c[seg] for c in point_sets[0]]
    spread = [np.repeat(r, counts) for r in reference]
    sums = None
    for coords in point_sets:
        local = [c - r for c, r in zip(coords, spread)]
        terms = local + [local[i] * local[j] for i, j in PAIRS]
        sums = terms if sums is None else [s + t for s, t in zip(sums, terms)]
    return reference, [np.add.reduceat(s, seg) for s in sums]


def principal_frames(moments, counts):
    """Centroids and frames of point sets from :func:`moment_sums` and point counts.

    Returns
    -------
    mean : list of three ndarrays, shape (k,)
    rotation : ndarray, shape (k, 3, 3), float64
        Rows are orthonormal axes, right-handed: x of largest variance, z of smallest.
    """
    reference, sums = moments
    # As (rows, k) arrays: small levels pay per call, not per element.
    scaled = np.asarray(sums) / counts
    cov = scaled[3:] - scaled[_FIRST] * scaled[_SECOND]  # rows in the order of PAIRS
    mean = list(scaled[:3] + np.asarray(reference))
    if len(counts) < _FEW:
        return mean, _frames_by_eigh(cov)
    a00, a01, a02, a11, a12, a22 = cov
    q = (a00 + a11 + a22) / 3.0
    off = a01 * a01 + a02 * a02 + a12 * a12
    d0, d1, d2 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    b00, b11, b22, b01, b02, b12 = d0 / safe, d1 / safe, d2 / safe, a01 / safe, a02 / safe, a12 / safe
    half_det = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
    phi = np.arccos(np.clip(half_det, -1.0, 1.0)) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    rows = [[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]]
    # An eigenvector counts when its cross product is well above rounding of p**2.
    tiny = 1e-10 * p * p
    x, x_ok = _null_vector(rows, largest, tiny)
    z, z_ok = _null_vector(rows, smallest, tiny)
    z_ok &= ~x_ok | (np.abs(dot3(x, z)) < 0.5)
    # The fallbacks are for the few sets without a clear axis: computed for those alone.
    unclear = np.flatnonzero(~x_ok)
    if unclear.size:
        ones, zeros = np.ones(unclear.size), np.zeros(unclear.size)
        set_rows(x, unclear, _choose(z_ok[unclear], _perpendicular([c[unclear] for c in z]), [ones, zeros, zeros]))
    x = _normalised(x)
    # z: the smallest-variance axis made orthogonal to x, else any perpendicular.
    along = dot3(z, x)
    z = [zi - along * xi for zi, xi in zip(z, x)]
    z_ok &= dot3(z, z) > 0.25
    unclear = np.flatnonzero(~z_ok)
    if unclear.size:
        set_rows(z, unclear, _perpendicular([c[unclear] for c in x]))
    z = _normalised(z)
    y = cross3(z, x)
    return mean, np.stack([np.stack(x, axis=1), np.stack(y, axis=1), np.stack(z, axis=1)], axis=1)


def _frames_by_eigh(cov):
    """The same frames through LAPACK: cheaper than the closed form's many array
    operations when there are only a few sets."""
    vectors = np.linalg.eigh(gather(cov, _MATRIX, axis=0).T.reshape(-1, 3, 3))[1]  # ascending, in columns
    x, z = vectors[:, :, 2], vectors[:, :, 0]
    # np.cross costs some 40 microseconds a call.
    y = gather(z, _NEXT, axis=1) * gather(x, _LAST, axis=1) - gather(z, _LAST, axis=1) * gather(x, _NEXT, axis=1)
    return np.stack([x, y, z], axis=1)


def _null_vector(rows, value, tiny):
    """Unit vector spanning the null space of ``A - value I`` where it is one-dimensional."""
    r = [[rows[i][j] - value if i == j else rows[i][j] for j in range(3)] for i in range(3)]
    candidates = [cross3(r[0], r[1]), cross3(r[0], r[2]), cross3(r[1], r[2])]
    # The longest candidate (the first of equals), by comparisons in turn: several
    # times faster than argmax over the stacked norms and np.choose.
    vector = candidates[0]
    norm_sq = dot3(vector, vector)
    for candidate in candidates[1:]:
        candidate_sq = dot3(candidate, candidate)
        longer = candidate_sq > norm_sq
        vector = _choose(longer, candidate, vector)
        norm_sq = np.where(longer, candidate_sq, norm_sq)
    ok = norm_sq > tiny * tiny
    return _divided(vector, np.sqrt(norm_sq)), ok


def _perpendicular(v):
    """A unit vector perpendicular to each unit ``v``: crossed with its least aligned axis."""
    return _normalised(cross3(v, least_aligned_axis(v)))


def _choose(condition, a, b):
    return [np.where(condition, u, v) for u, v in zip(a, b)]


def _normalised(v):
    return _divided(v, np.sqrt(dot3(v, v)))


def _divided(v, norm):
    """``v`` over its ``norm`` where that is positive, else unchanged."""
    norm = np.where(norm > 0, norm, 1.0)
    return [c / norm for c in v]
