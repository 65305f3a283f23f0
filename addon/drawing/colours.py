"""Colours for distances: the range a heatmap spans and the RGBA of each value on a ramp (numpy only)."""

import numpy as np


def colour_range(values, signed, low=None, high=None):
    """The (low, high) a heatmap spans: given, or from the data (symmetric about 0 when signed)."""
    finite = np.asarray(values, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    if low is not None and high is not None:
        if not high > low:
            raise ValueError(f"the heatmap range needs high > low; got {low} to {high}")
        return float(low), float(high)
    if finite.size == 0:
        return (-1.0, 1.0) if signed else (0.0, 1.0)
    if signed:
        reach = float(np.abs(finite).max()) or 1.0
        return -reach, reach
    top = float(finite.max())
    return 0.0, top if top > 0 else 1.0


def colours(values, lut, low, high, clamp=True, outside=(0.5, 0.5, 0.5, 1.0)):
    """RGBA per value from a lookup table sampled evenly from ``low`` to ``high``.

    Parameters
    ----------
    values : array_like, shape (n,)
    lut : ndarray, shape (k, 4)
        The ramp sampled at ``k`` even steps.
    clamp : bool
        Values beyond the range take the end colours; otherwise ``outside`` (also used
        for NaN and inf).

    Returns
    -------
    ndarray, shape (n, 4), float32
    """
    values = np.asarray(values, dtype=np.float64)
    lut = np.asarray(lut, dtype=np.float64)
    finite = np.isfinite(values)
    t = (np.where(finite, values, low) - low) / (high - low)
    beyond = (t < 0) | (t > 1)
    position = np.clip(t, 0.0, 1.0) * (len(lut) - 1)
    index = np.minimum(position.astype(np.int64), len(lut) - 2)
    frac = (position - index)[:, None]
    out = lut[index] * (1 - frac) + lut[index + 1] * frac
    grey = ~finite | (beyond & (not clamp))
    out[grey] = outside
    return out.astype(np.float32)
