"""Colour maps, histograms and tables for distance measurements (numpy only)."""

import io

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


def histogram(values, low, high, bins=20):
    """Counts (bins,) and edges (bins + 1,) of the finite values over [low, high] (clamped in)."""
    values = np.asarray(values, dtype=np.float64)
    values = np.clip(values[np.isfinite(values)], low, high)
    counts, edges = np.histogram(values, bins=bins, range=(low, high))
    return counts, edges


def csv_table(indices, positions, closest, distances, items, item_name="triangle", targets=None, columns=(),
              offsets=None):
    """Per-vertex CSV text: index, world position, closest point, distance, the index of
    the item matched, in a column named ``item_name`` (triangle, edge or vertex), then
    ``columns``, ``(name, ints (n,))`` pairs, with ``offsets`` (n, 3) the columns dx, dy,
    dz, and with ``targets`` (n,) a last column naming the target each match lies on
    (quoted).

    Floats are written with 17 significant digits, so they read back exactly.
    """
    extra = [] if offsets is None else [np.asarray(offsets, dtype=np.float64)]
    table = np.column_stack([indices, positions, closest, distances, items, *(values for _, values in columns),
                             *extra])
    names = ["index", "x", "y", "z", "closest_x", "closest_y", "closest_z", "distance", item_name,
             *(name for name, _ in columns), *(["dx", "dy", "dz"] if extra else [])]
    formats = ["%d"] + ["%.17g"] * 7 + ["%d"] * (1 + len(columns)) + ["%.17g"] * (3 * len(extra))
    lines = io.StringIO()
    np.savetxt(lines, table, delimiter=",", fmt=formats)
    if targets is None:
        return ",".join(names) + "\n" + lines.getvalue()
    # Names are quoted, doubled quotes inside, as CSV readers expect.
    quoted = ['"' + str(name).replace('"', '""') + '"' for name in targets]
    body = "".join(f"{line},{name}\n" for line, name in zip(lines.getvalue().splitlines(), quoted))
    return ",".join(names + ["target"]) + "\n" + body
