"""Summary statistics of point-to-surface distances."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray


def distance_statistics(distances: ArrayLike, max_distance: Optional[float] = None,
                        bands: Sequence[float] = ()) -> dict:
    """Summarise distances the way the measure tools report them.

    Parameters
    ----------
    distances : array_like, shape (n,)
        Distances; inf marks points with nothing within the search limit.
    max_distance : float, optional
        Points farther than this (in absolute value, for signed distances) are counted
        in ``beyond`` and left out of the rest.
    bands : sequence of float, optional
        Tolerances (each >= 0) whose band ``|distance| <= tolerance`` is counted.

    Returns
    -------
    dict
        ``count`` (points summarised), ``beyond`` (points past ``max_distance``, or
        not found), and ``min``, ``max``, ``mean``, ``median``, ``rms``, ``std``
        (standard deviation about the mean, as CloudCompare reports it beside the
        mean), ``p95`` (95th percentile, linear interpolation) of the rest; None when
        no point is left. With ``bands``, ``bands``: per tolerance in the order given,
        ``{"tolerance", "count", "fraction"}``, the points (of all, beyond included)
        within it.
    """
    distances = np.asarray(distances, dtype=np.float64).ravel()
    if np.isnan(distances).any():
        raise ValueError("distances contain NaN: pass inf for points with no result")
    bands = [float(b) for b in bands]
    if not all(b >= 0 and np.isfinite(b) for b in bands):
        raise ValueError(f"bands must be finite tolerances >= 0; got {bands}")
    inside = np.isfinite(distances)
    if max_distance is not None:
        inside &= np.abs(distances) <= max_distance
    kept = distances[inside]
    summary = {"count": int(kept.size), "beyond": int((~inside).sum())}
    if bands:
        magnitude = np.abs(distances)
        counts = [int((magnitude <= b).sum()) for b in bands]
        summary["bands"] = [{"tolerance": b, "count": c, "fraction": c / max(distances.size, 1)}
                            for b, c in zip(bands, counts)]
    names = ("min", "max", "mean", "median", "rms", "std", "p95")
    if kept.size == 0:
        return {**summary, **dict.fromkeys(names)}
    values = (
        kept.min(), kept.max(), kept.mean(), np.median(kept),
        np.sqrt(np.mean(kept * kept)), kept.std(), np.percentile(kept, 95),
    )
    return {**summary, **{name: float(v) for name, v in zip(names, values)}}


def worst_spots(points: ArrayLike, distances: ArrayLike, count: int, radius: float) -> NDArray[np.int64]:
    """The worst deviations, one per place: indices of up to ``count`` points, largest
    ``|distance|`` first, each the worst point within ``radius`` of itself among those not
    already taken (greedy suppression: a spot's neighbours within ``radius`` are passed
    over), so that the list names different places.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Where the distances were measured (world space).
    distances : array_like, shape (n,)
        Distances (signed or not); non-finite ones (no match) are never a spot.
    count : int
        Spots wanted (>= 0).
    radius : float
        Neighbourhood a spot stands for (>= 0; 0 keeps every point a spot of its own).

    Returns
    -------
    ndarray, shape (k,), int64
        Indices into ``points``, k <= count, by decreasing ``|distance|`` (ties: lower index first).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    magnitude = np.abs(np.asarray(distances, dtype=np.float64).ravel())
    if len(magnitude) != len(points):
        raise ValueError(f"distances must have one value per point ({len(points)}); got {len(magnitude)}")
    if isinstance(count, bool) or int(count) != count or count < 0:
        raise ValueError(f"count must be a whole number >= 0; got {count!r}")
    if not 0 <= radius < np.inf:
        raise ValueError(f"radius must be a finite number >= 0; got {radius!r}")
    # Largest first; the stable sort keeps the lower index first among equals.
    order = np.argsort(-np.where(np.isfinite(magnitude), magnitude, -np.inf), kind="stable")
    order = order[np.isfinite(magnitude[order])]
    free = np.ones(len(order), dtype=bool)
    spots = []
    # One pass per spot (count is small), each over the remaining candidates at once.
    while len(spots) < count and free.any():
        first = int(np.argmax(free))
        spot = order[first]
        spots.append(spot)
        free[first] = False
        near = np.einsum("ij,ij->i", points[order] - points[spot], points[order] - points[spot]) <= radius * radius
        free &= ~near
    return np.array(spots, dtype=np.int64)
