"""What a search structure searches: the triangles of a mesh or the points of a cloud.

Both kinds offer the same small interface to the tree builders and the traversal:
``corners`` (the points every bound must enclose), ``sort_points`` (the point that
decides which side of a split an item goes to), ``squared_distances`` for the hot
loop and ``closest`` for the final answer. Items are stored in the order given
(the structures pass them in leaf order).
"""

from contextlib import contextmanager, nullcontext
from functools import cached_property

import numpy as np

from .triangles import TriangleFrames


class TriangleItems:
    """Triangles of a mesh, ``vertices[triangles]``, in the given order."""

    is_mesh = True

    def __init__(self, vertices, triangles):
        self.vertices = vertices
        self.triangles = triangles
        self.count = len(triangles)
        self._held = None

    @property
    def corners(self):
        """The three corners, each (m, 3): gathered on demand rather than held (memory)."""
        if self._held is not None:
            return self._held
        return [self.vertices[self.triangles[:, k]] for k in range(3)]

    @contextmanager
    def holding_corners(self):
        """Gather ``corners`` once for the block's several uses, then let them go."""
        self._held = self.corners
        try:
            yield
        finally:
            self._held = None

    def corners_of(self, items):
        """The corners of the triangles at positions ``items`` only."""
        rows = self.triangles[items]
        return [self.vertices[rows[:, k]] for k in range(3)]

    @cached_property
    def frames(self):
        """Per-triangle frames (builders need only the corners; structures prepare them)."""
        return TriangleFrames(*self.corners)

    def prepare(self):
        """Compute what queries need, so that build and refit times include it."""
        self.frames

    @property
    def sort_points(self):
        """Triangle centroids, shape (m, 3)."""
        a, b, c = self.corners
        return (a + b + c) / 3.0

    def squared_distances(self, px, py, pz, items):
        return self.frames.squared_distances(px, py, pz, items)

    def facing(self, items, nx, ny, nz):
        """True where triangle ``items`` faces the direction ``n`` (positive dot product
        with its normal); degenerate triangles have no side and always count."""
        normal = np.take(self.frames.normals, items, axis=1)
        dot = nx * normal[0] + ny * normal[1] + nz * normal[2]
        return (dot > 0) | np.take(self.frames.degenerate, items)

    def closest(self, px, py, pz, items, features=False):
        points, weights, sq, *feature = self.frames.closest(px, py, pz, items, features)
        return (points, self.frames.barycentric_in_input_order(weights, items), sq, *feature)


class PointItems:
    """Points of a cloud in the given order."""

    is_mesh = False

    def __init__(self, points):
        self.corners = [np.ascontiguousarray(points)]
        self.count = len(points)
        self._xyz = [np.ascontiguousarray(points[:, k]) for k in range(3)]

    @property
    def sort_points(self):
        return self.corners[0]

    def prepare(self):
        pass

    def holding_corners(self):
        return nullcontext()

    def squared_distances(self, px, py, pz, items):
        dx = px - np.take(self._xyz[0], items)
        dy = py - np.take(self._xyz[1], items)
        dz = pz - np.take(self._xyz[2], items)
        return dx * dx + dy * dy + dz * dz

    def closest(self, px, py, pz, items, features=False):
        points = np.take(self.corners[0], items, axis=0)
        return points, None, self.squared_distances(px, py, pz, items)
