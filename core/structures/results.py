"""What queries return: closest points, and the items within reach of each point."""

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class ClosestPoints:
    """Result of :meth:`SearchStructure.closest_points` for ``n`` query points.

    Attributes
    ----------
    points : ndarray, shape (n, 3), float64
        Closest point on the mesh surface (or the closest cloud point); NaN where
        nothing lies within ``max_distance``.
    distances : ndarray, shape (n,), float64
        Distance to ``points``; inf where nothing lies within ``max_distance``.
    indices : ndarray, shape (n,), int64
        Triangle (or cloud point) index, the lowest one among exact ties; -1 where
        nothing lies within ``max_distance``.
    barycentric : ndarray, shape (n, 3), float64, or None
        Weights of the triangle's corners (in the order the triangle lists them) that
        give ``points``; NaN where not found; None for point clouds.
    """

    points: np.ndarray
    distances: np.ndarray
    indices: np.ndarray
    barycentric: Optional[np.ndarray]

    @property
    def found(self):
        """Boolean mask, shape (n,): a closest point lies within ``max_distance``."""
        return self.indices >= 0


@dataclass
class ItemsWithin:
    """Result of :meth:`SearchStructure.within_distance` for ``n`` query points: ``k``
    (point, item) pairs, point by point.

    Attributes
    ----------
    offsets : ndarray, shape (n + 1,), int64
        The pairs of point ``i`` are ``offsets[i]:offsets[i + 1]``, in no particular
        order, or nearest first (equal distances by lower index) when asked for.
    indices : ndarray, shape (k,), int64
        Triangle (or cloud point) index of each pair.
    distances : ndarray, shape (k,), float64
        Distance from the point to the item.
    points : ndarray, shape (k, 3), float64
        The closest point on the triangle (or the cloud point itself).
    barycentric : ndarray, shape (k, 3), float64, or None
        Weights of the triangle's corners (in the order the triangle lists them) that
        give ``points``; None for point clouds.
    """

    offsets: np.ndarray
    indices: np.ndarray
    distances: np.ndarray
    points: np.ndarray
    barycentric: Optional[np.ndarray]

    @property
    def counts(self):
        """Pairs per query point, shape (n,), int64."""
        return np.diff(self.offsets)

    @property
    def queries(self):
        """The query point of each pair, shape (k,), int64."""
        return np.repeat(np.arange(len(self.offsets) - 1), self.counts)
