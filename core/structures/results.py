"""What queries return: closest points, and the items within reach of each point."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class ClosestPoints:
    """Result of :meth:`SearchStructure.closest_points` for ``n`` query points (or
    points of any shape (..., 3): then the arrays below have that leading shape).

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
    def found(self) -> np.ndarray:
        """Boolean mask, shape (n,): a closest point lies within ``max_distance``."""
        return self.indices >= 0

    def reshaped(self, shape: tuple) -> ClosestPoints:
        """The same answers for points of leading shape ``shape``: arrays (...) and (..., 3)."""
        shape = tuple(shape)
        return ClosestPoints(points=self.points.reshape(shape + (3,)), distances=self.distances.reshape(shape),
                             indices=self.indices.reshape(shape),
                             barycentric=None if self.barycentric is None else self.barycentric.reshape(shape + (3,)))


@dataclass
class ItemsWithin:
    """Result of :meth:`SearchStructure.within_distance` for ``n`` query points: ``k``
    (point, item) pairs, point by point. Points of any shape (..., 3) are taken in C
    order (as ``points.reshape(-1, 3)``); ``counts`` has their leading shape.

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
    #: The query points' leading shape; None: (n,).
    shape: Optional[tuple] = None

    @property
    def counts(self) -> np.ndarray:
        """Pairs per query point, shape (n,) (the points' leading shape), int64."""
        counts = np.diff(self.offsets)
        return counts if self.shape is None else counts.reshape(self.shape)

    @property
    def queries(self) -> np.ndarray:
        """The query point of each pair (its row in C order), shape (k,), int64."""
        return np.repeat(np.arange(len(self.offsets) - 1), np.diff(self.offsets))
