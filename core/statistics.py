"""Summary statistics of point-to-surface distances."""

import numpy as np


def distance_statistics(distances, max_distance=None, bands=()):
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
