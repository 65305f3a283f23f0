"""What the overlay and the legend show, kept per undo step (see ``undo_state``): the
last matches and the last measurement's legend. Operators record them here; the
drawing code in ``ui/`` reads them."""

import numpy as np

from . import undo_state

# Last matches per source object: (source points, closest points, distances), world
# space, as undo_state shows them; the version changes with every change.
_matches = {"version": 0, "sets": {}}


class LegendData:
    """What the legend shows: the ramp, its range, units and the histogram."""

    def __init__(self, lut, low, high, counts, title, labels=None):
        self.lut = np.asarray(lut, dtype=np.float32)
        self.low, self.high = float(low), float(high)
        self.counts = np.asarray(counts)
        self.title = title
        # Text at the bottom, middle and top of the bar (values with units).
        self.labels = labels or [f"{v:.4g}" for v in (low, (low + high) / 2, high)]


def store_matches(scene, operator, matches):
    """Remember a snap's matches for drawing, as part of ``scene``'s undo step that
    ``operator`` records (see :func:`matches_with`)."""
    undo_state.record(scene, operator, matches=matches_with(matches))


def matches_with(matches):
    """The matches drawn, ``{source name: (source points, closest points, distances)}``,
    with those of ``matches`` replacing the ones of the same sources: the "matches" part
    of undo_state. The arrays are kept as given (not copied: undo states share them), so
    the caller must not change them afterwards."""
    kept = dict(undo_state.current("matches") or {})
    kept.update({name: tuple(np.asarray(a) for a in arrays) for name, arrays in matches.items()})
    return kept


def matches():
    """The matches shown now, ``{source name: (source points, closest points, distances)}``."""
    return _matches["sets"]


def matches_version():
    """A number that changes whenever the matches shown do."""
    return _matches["version"]


def _show_matches(sets):
    _matches["sets"] = dict(sets or {})
    _matches["version"] += 1


undo_state.add_part("matches", _show_matches)
