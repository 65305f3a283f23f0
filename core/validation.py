"""Input validation shared by the public entry points.

Every check raises ``TypeError`` (wrong kind of data) or ``ValueError`` (right
kind, wrong content) with a message that names the argument and says what to fix.
"""

import numpy as np


def as_points(name, values, allow_empty=True):
    """Return ``values`` as a C-contiguous float64 array of shape (n, 3)."""
    array = _as_float_array(name, values)
    if array.ndim == 1 and array.shape[0] == 3:
        array = array.reshape(1, 3)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(
            f"{name} must have shape (n, 3), one row of x, y, z per point; "
            f"got shape {array.shape}"
        )
    if not allow_empty and array.shape[0] == 0:
        raise ValueError(f"{name} is empty: give at least one point")
    _check_finite(name, array)
    return np.ascontiguousarray(array, dtype=np.float64)


def as_query_points(name, values):
    """Return query points of any shape (..., 3) as C-contiguous float64 rows (n, 3),
    with their leading shape ``(...)`` (``()`` for a single point): what the results
    are shaped back to."""
    array = _as_float_array(name, values)
    if array.shape == (0,):  # an empty list: no points
        array = array.reshape(0, 3)
    if array.ndim == 0 or array.shape[-1] != 3:
        raise ValueError(
            f"{name} must have shape (..., 3), x, y, z along the last axis; got shape {array.shape}"
        )
    return as_points(name, array.reshape(-1, 3)), array.shape[:-1]


def per_point(value, shape):
    """``value`` flattened as the points are where it has one entry per point in their
    leading ``shape`` (a scalar, a flat array or anything else stays as it is)."""
    try:
        given = np.shape(value)
    except ValueError:  # ragged: the checks that follow say what is wrong
        return value
    return np.reshape(value, -1) if len(given) > 1 and given == tuple(shape) else value


def as_triangles(triangles, n_vertices):
    """Return ``triangles`` as an int64 array of shape (m, 3) indexing vertices."""
    array = np.asarray(triangles)
    if array.dtype == object or not (
        np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)
    ):
        raise TypeError(
            f"triangles must be an integer array of vertex indices; got dtype {array.dtype}"
        )
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(
            f"triangles must have shape (m, 3), three vertex indices per triangle; "
            f"got shape {array.shape}"
        )
    if array.shape[0] == 0:
        raise ValueError("triangles is empty: give at least one triangle, or triangles=None for a point cloud")
    if np.issubdtype(array.dtype, np.floating):
        if not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
            raise TypeError("triangles must hold whole-number vertex indices")
    # Two reductions over the flat array first, several times faster than a test per row.
    if array.min() < 0 or array.max() >= n_vertices:
        array = array.astype(np.int64)
        bad = np.flatnonzero(np.any((array < 0) | (array >= n_vertices), axis=1))
        row = int(bad[0])
        raise ValueError(
            f"triangles row {row} {array[row].tolist()} indexes a vertex outside 0..{n_vertices - 1} "
            f"({bad.size} bad row(s) in all)"
        )
    # Half the memory where the indices fit.
    return np.ascontiguousarray(array, dtype=np.int32 if n_vertices < 2**31 else np.int64)


def as_max_distance(max_distance, n):
    """Return per-point squared distance limits, shape (n,), float64."""
    if max_distance is None:
        return np.full(n, np.inf)
    array = _as_float_array("max_distance", max_distance)
    if array.ndim == 0:
        array = np.full(n, float(array))
    elif array.shape != (n,):
        raise ValueError(
            f"max_distance must be a scalar or have shape ({n},), one value per point; "
            f"got shape {array.shape}"
        )
    bad = np.flatnonzero(np.isnan(array) | (array < 0))
    if bad.size:
        raise ValueError(
            f"max_distance must be >= 0 (inf allowed); entry {int(bad[0])} is {float(array[bad[0]])!r}"
        )
    return array * array


def _as_float_array(name, values):
    try:
        array = np.asarray(values)
    except Exception as error:  # ragged lists and the like
        raise TypeError(f"{name} must be a numeric array: {error}") from None
    if array.dtype == bool or not (
        np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)
    ):
        raise TypeError(f"{name} must hold real numbers; got dtype {array.dtype}")
    return array.astype(np.float64, copy=False)


def largest_magnitude(array):
    """``abs(array).max()`` of a non-empty array (NaN if any is NaN) without an
    array-sized temporary: two reductions over the flat array, many times faster than
    abs on (n, 3) rows."""
    # NaN first: Python's max keeps its first argument when a comparison is false.
    return max(float(array.max()), -float(array.min()))


def _check_finite(name, array):
    # NaN propagates through min and max and an infinity is one of them: one pass each
    # over the flat array, 10-20 times faster than isfinite on (n, 3) rows.
    if not array.size or np.isfinite(array.min()) and np.isfinite(array.max()):
        return
    bad = np.flatnonzero(~np.all(np.isfinite(array), axis=1))
    if bad.size:
        row = int(bad[0])
        raise ValueError(
            f"{name} row {row} is {array[row].tolist()}: coordinates must be finite "
            f"(no NaN or inf); {bad.size} such row(s) in all"
        )


# Bounds are screened in float32, whose squares overflow past about 1.8e19.
COORDINATE_LIMIT = 1e18


def check_range(name, array):
    """Search structures take coordinates up to COORDINATE_LIMIT in magnitude."""
    if array.size and largest_magnitude(array) > COORDINATE_LIMIT:
        row = int(np.flatnonzero(np.abs(array).max(axis=1) > COORDINATE_LIMIT)[0])
        raise ValueError(
            f"{name} row {row} is {array[row].tolist()}: coordinates beyond +-{COORDINATE_LIMIT:g} are not "
            f"supported (bounds are screened in float32); scale the input down"
        )
    return array


def check_count(name, value, minimum=1):
    """Options that count items: whole numbers >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be a whole number >= {minimum}; got {value!r}")


def check_parallel(parallel):
    """How workers run: ``"threads"`` or ``"processes"``."""
    if parallel not in ("threads", "processes"):
        raise ValueError(f"parallel must be 'threads' or 'processes'; got {parallel!r}")


def check_length(name, value):
    """Options that are lengths: numbers >= 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not value >= 0:
        raise ValueError(f"{name} must be a number >= 0; got {value!r}")
