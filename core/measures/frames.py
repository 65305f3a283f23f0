"""Distances of the same points over frames of an animation: each frame's statistics,
the worst frame, the frames where points went inside, and each point's worst value."""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .tables import csv_cell

#: The statistics of each frame, in the per-frame table's order (as ``distance_statistics`` names them).
FIELDS = ("count", "beyond", "min", "max", "mean", "median", "rms", "std", "p95")
#: Where a frame's extreme distances lie: ``largest`` (of magnitude) and, signed, ``smallest``.
PLACES = ("largest", "smallest")


class FrameSeries:
    """Measurements of the same ``n`` points, one frame at a time.

    Parameters
    ----------
    signed : bool
        The distances are signed (negative inside). Then a point's worst value over the
        frames is its smallest (deepest inside, else its closest approach); otherwise its
        largest.
    keep : bool
        Keep every frame's distances (8 bytes a point a frame) for :attr:`distances`.
    """

    def __init__(self, signed: bool = False, keep: bool = False) -> None:
        self.signed = bool(signed)
        self.keep = bool(keep)
        #: The frames added, in order.
        self.frames: list[int] = []
        #: Each frame's summary: its ``distance_statistics`` and whatever else was given with it.
        self.summaries: list[dict] = []
        self._worst: Optional[NDArray[np.float64]] = None
        self._kept: list[NDArray[np.float64]] = []

    def add(self, frame: int, distances: ArrayLike, summary: dict) -> NDArray[np.bool_]:
        """Add one frame's ``distances`` (n,) (inf: nothing within reach) and its summary
        (a dict with at least the ``distance_statistics`` fields). Returns (n,) bool: the
        points whose worst value is now this frame's (all at the first frame; a tie keeps
        the earlier frame), so that what else is known of them can be kept alike."""
        distances = np.asarray(distances, dtype=np.float64)
        if distances.ndim != 1:
            raise ValueError(f"distances must have shape (n,); got {distances.shape}")
        if np.isnan(distances).any():
            raise ValueError("distances contain NaN: pass inf for points with no result")
        if self._worst is not None and len(distances) != len(self._worst):
            raise ValueError(f"frame {frame} measured {len(distances)} points, the frames before {len(self._worst)}: "
                             "the same points must be measured at every frame")
        missing = [field for field in FIELDS if field not in summary]
        if missing:
            raise ValueError(f"the summary of frame {frame} lacks {missing}: pass distance_statistics' summary")
        if self._worst is None:
            worse = np.ones(len(distances), dtype=bool)
            self._worst = distances.copy()
            self._worst_frames = np.full(len(distances), int(frame), dtype=np.int64)
        else:
            worse = distances < self._worst if self.signed else distances > self._worst
            self._worst[worse] = distances[worse]
            self._worst_frames[worse] = int(frame)
        if self.keep:
            self._kept.append(distances.copy())
        self.frames.append(int(frame))
        self.summaries.append(dict(summary, frame=int(frame)))
        return worse

    @property
    def worst(self) -> NDArray[np.float64]:
        """(n,) each point's worst distance over the frames (see ``signed``)."""
        if self._worst is None:
            raise ValueError("no frame added yet")
        return self._worst

    @property
    def worst_frames(self) -> NDArray[np.int64]:
        """(n,) the frame of each point's worst distance (the first of equal ones)."""
        if self._worst is None:
            raise ValueError("no frame added yet")
        return self._worst_frames

    @property
    def distances(self) -> NDArray[np.float64]:
        """(frames, n) every frame's distances, in the order added (needs ``keep``)."""
        if not self.keep:
            raise ValueError("the frames' distances were not kept: make the series with keep=True")
        return np.array(self._kept).reshape(len(self._kept), -1)

    def overview(self, tolerance: Optional[float] = None) -> dict:
        """What the frames add up to: ``frame_count``, ``first``, ``last``, the
        ``worst_frame`` (largest distance in magnitude) and its ``worst_distance``; signed,
        also the ``deepest_frame`` (most negative distance, None where no point went
        inside) and its ``deepest_distance``, and with ``tolerance`` the
        ``frames_inside``: the frames where a point lies inside by more than it."""
        if not self.frames:
            raise ValueError("no frame added yet")
        magnitude = [_magnitude(s) for s in self.summaries]
        worst = int(np.argmax(magnitude))
        result = {"frame_count": len(self.frames), "first": self.frames[0], "last": self.frames[-1],
                  "worst_frame": self.frames[worst] if magnitude[worst] >= 0 else None,
                  "worst_distance": _extreme(self.summaries[worst])}
        if self.signed:
            lowest = [np.inf if s["min"] is None else s["min"] for s in self.summaries]
            deepest = int(np.argmin(lowest))
            inside = lowest[deepest] < 0
            result.update(deepest_frame=self.frames[deepest] if inside else None,
                          deepest_distance=lowest[deepest] if inside else None)
            if tolerance is not None:
                if not (np.isfinite(tolerance) and tolerance >= 0):
                    raise ValueError(f"tolerance must be a finite distance >= 0; got {tolerance}")
                result["frames_inside"] = [f for f, low in zip(self.frames, lowest) if low < -tolerance]
        return result

    def table(self, extra: Sequence[str] = ()) -> str:
        """CSV text, one row per frame: ``frame``, the statistics (:data:`FIELDS`), the
        summaries' ``extra`` fields (scalars), then where the largest (and, signed, the
        smallest) distance lies: source (quoted), index, x, y, z, distance; empty cells
        where a frame has none. Floats carry 17 significant digits."""
        places = PLACES if self.signed else PLACES[:1]
        header = ["frame", *FIELDS, *extra] + [f"{place}_{part}" for place in places
                                              for part in ("source", "index", "x", "y", "z", "distance")]
        lines = [",".join(header)]
        for summary in self.summaries:
            cells = [csv_cell(summary["frame"])] + [csv_cell(summary.get(f)) for f in (*FIELDS, *extra)]
            for place in places:
                spot = summary.get(place)
                if spot is None:
                    cells += [""] * 6
                else:
                    cells += [csv_cell(str(spot["source"])), csv_cell(spot["index"]),
                              *(csv_cell(v) for v in spot["position"]), csv_cell(spot["distance"])]
            lines.append(",".join(cells))
        return "\n".join(lines) + "\n"


def _magnitude(summary):
    """A frame's largest distance in magnitude (-1 where it summarised no point)."""
    if summary["count"] == 0:
        return -1.0
    return max(abs(summary["min"]), abs(summary["max"]))


def _extreme(summary):
    """The frame's distance of largest magnitude, with its sign (None: none measured)."""
    if summary["count"] == 0:
        return None
    return summary["min"] if abs(summary["min"]) > abs(summary["max"]) else summary["max"]
