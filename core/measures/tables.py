"""Histograms and per-vertex CSV tables of measured distances."""

from __future__ import annotations

import io

from typing import Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike


def histogram(values: ArrayLike, low: float, high: float, bins: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Counts (bins,) and edges (bins + 1,) of the finite values over [low, high] (clamped in)."""
    values = np.asarray(values)
    values = np.clip(values[np.isfinite(values)], low, high)
    counts, edges = np.histogram(values, bins=bins, range=(low, high))
    return counts, edges


def csv_table(indices: ArrayLike, positions: ArrayLike, closest: ArrayLike, distances: ArrayLike, items: ArrayLike,
              item_name: str = "triangle", targets: Optional[Sequence[str]] = None,
              columns: Sequence[tuple[str, ArrayLike]] = (), offsets: Optional[ArrayLike] = None) -> str:
    """Per-vertex CSV text: index, world position, closest point, distance, the index of
    the item matched, in a column named ``item_name`` (triangle, edge or vertex), then
    ``columns``, ``(name, ints (n,))`` pairs, with ``offsets`` (n, 3) the columns dx, dy,
    dz, and with ``targets`` (n,) a last column naming the target each match lies on
    (quoted).

    Floats are written with 17 significant digits, so they read back exactly.
    """
    extra = [] if offsets is None else [offsets]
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


def statistics_table(names: Sequence[str], summaries: Sequence[dict]) -> str:
    """CSV text with one row per measured object: its name (quoted), then the fields of
    its ``distance_statistics`` summary (count, beyond, min, max, mean, median, rms, std,
    p95, and each band's fraction as ``within_<tolerance>``); empty where a field is None.
    Floats carry 17 significant digits, so they read back exactly."""
    fields = ["count", "beyond", "min", "max", "mean", "median", "rms", "std", "p95"]
    tolerances = [band["tolerance"] for band in summaries[0].get("bands", [])] if summaries else []
    header = ["source"] + fields + [f"within_{t:.17g}" for t in tolerances]
    lines = [",".join(header)]
    for name, summary in zip(names, summaries):
        values = [summary.get(f) for f in fields] + [band["fraction"] for band in summary.get("bands", [])]
        lines.append(",".join([csv_cell(str(name))] + [csv_cell(v) for v in values]))
    return "\n".join(lines) + "\n"


def csv_cell(value) -> str:
    """One CSV cell: empty for None, a text quoted (quotes doubled), an integer as it is
    (a float format would round those beyond 2**53), a float with 17 significant digits."""
    if value is None:
        return ""
    if isinstance(value, str):
        return '"' + value.replace('"', '""') + '"'
    if isinstance(value, (int, np.integer, np.bool_)):  # bool is an int: 0 or 1
        return str(int(value))
    return f"{float(value):.17g}"
