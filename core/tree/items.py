"""What a search structure searches: the triangles of a mesh or the points of a cloud.

Both kinds offer the same small interface to the tree builders and the traversal:
``corners`` (the points every bound must enclose), ``sort_points`` (the point that
decides which side of a split an item goes to) and ``squared_distances`` for the hot
loop; triangles also give ``closest`` for the final answer (a cloud's answers are its
points). Items are stored in the order given (the structures pass them in leaf order).
"""

from contextlib import contextmanager, nullcontext
from functools import cached_property

import numpy as np

from ..kernels.triangles import TURNS, TriangleFrames, screen_error
from ..kernels.vectors import gather


class TriangleItems:
    """Triangles of a mesh, ``vertices[triangles]``, in the given order."""

    is_mesh = True

    def __init__(self, vertices, triangles, turns=None):
        self.vertices = vertices
        self.triangles = triangles
        self.count = len(triangles)
        self._held = None
        self._derived = {}
        # A refit's previous frames' first corners: its frames start from those turns.
        self._turns = turns

    def derived(self, name, compute):
        """``compute()``, once: what is derived from these triangles (the signed
        distances' normal tables, the winding numbers' expansions) lives as long as they do,
        so a refit, which makes new items, drops it with the old vertices."""
        if name not in self._derived:
            self._derived[name] = compute()
        return self._derived[name]

    @property
    def corners(self):
        """The three corners, each (m, 3): gathered on demand rather than held (memory)."""
        return self._gathered("corners", lambda: [gather(self.vertices, self._corner_index(k), axis=0) for k in range(3)])

    @property
    def corner_columns(self):
        """The three corners, each (3, m) with rows x, y, z: what kernels and fits read."""
        def compute():
            columns = [np.ascontiguousarray(self.vertices[:, j]) for j in range(3)]
            out = [np.empty((3, self.count)) for _ in range(3)]
            for corner, rows in enumerate(out):
                index = self._corner_index(corner)
                for column, row in zip(columns, rows):
                    np.take(column, index, out=row, mode="wrap")
            return out
        return self._gathered("corner_columns", compute)

    @property
    def corner_vertices(self):
        """Vertex index of every corner, shape (m, 3) (triangles share vertices)."""
        return self.triangles

    @property
    def vertex_columns(self):
        """The vertices, shape (3, v), rows x, y, z."""
        return self._gathered("vertex_columns", lambda: np.ascontiguousarray(self.vertices.T))

    def _corner_index(self, corner):
        """Vertex index of every triangle's corner ``corner``, as intp: ``np.take``
        converts int32 indices on every call (6 times as long), and the indices were
        checked when the structure took them, so the gathers skip their bounds checks
        (see :func:`gather`; with ``out``, mode "raise" buffers a copy)."""
        return self.triangles[:, corner].astype(np.intp)

    def _gathered(self, name, compute):
        if self._held is None:
            return compute()
        if name not in self._held:
            self._held[name] = compute()
        return self._held[name]

    @contextmanager
    def holding_corners(self):
        """Keep ``corners``, ``corner_columns`` and ``vertex_columns`` once gathered for
        the block's several uses, then let them go."""
        self._held = {}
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
        return self._frames(1)

    def _frames(self, workers):
        if self._turns is None:
            return TriangleFrames(*self.corner_columns, workers=workers)
        # Each triangle's corners gathered as its previous frame turned them: where its
        # first edge is still the first longest, nothing needs picking (refits 4-8% faster
        # at 1k-1M triangles; the same frames).
        # Corner k of triangle i turned by t is flat corner 3 i + TURNS[t, k], its input
        # corner gathered by table (an integer % costs 3 ns an item).
        turns = self._turns.astype(np.intp)
        flat = np.asarray(self.triangles, dtype=np.intp).ravel()  # int64 already: no copy
        rows = 3 * np.arange(self.count)
        turned = [gather(self.vertex_columns, gather(flat, rows + gather(corner, turns)), axis=1) for corner in TURNS.T]
        frames = TriangleFrames(*turned, turns=self._turns, workers=workers)
        self._turns = None  # needed once: the frames keep their own
        return frames

    def prepare(self, workers=1):
        """Compute what queries need, so that build and refit times include it, on
        ``workers`` threads."""
        if "frames" not in self.__dict__:
            self.frames = self._frames(workers)

    @property
    def sort_points(self):
        """Triangle centroids, shape (m, 3)."""
        a, b, c = self.corners
        return (a + b + c) / 3.0

    def squared_distances(self, px, py, pz, items):
        return self.frames.squared_distances(px, py, pz, items)

    def screen_distances(self, px, py, pz, items):
        """float32 distances, for a first pass (see ``TriangleFrames.screen_distances``)."""
        return self.frames.screen_distances(px, py, pz, items)

    @staticmethod
    def screen_error(point_bound, corner_bound):
        """Bound on the error of ``screen_distances`` (see ``triangles.screen_error``)."""
        return screen_error(point_bound, corner_bound)

    def points_on(self, items):
        """A point on each of the triangles ``items``: its first corner in the frame
        table, shape (3, k)."""
        return gather(self.frames.table[0:3], items, axis=1)

    def facing(self, items, nx, ny, nz):
        """True where triangle ``items`` faces the direction ``n`` (positive dot product
        with its normal); degenerate triangles have no side and always count."""
        normal = self.frames.normals_of(items)
        dot = nx * normal[0] + ny * normal[1] + nz * normal[2]
        return (dot > 0) | gather(self.frames.degenerate, items)

    def closest(self, px, py, pz, items, features=False):
        points, weights, sq, *feature = self.frames.closest(px, py, pz, items, features)
        return (points, self.frames.barycentric_in_input_order(weights, items), sq, *feature)


class PointItems:
    """Points of a cloud in the given order."""

    is_mesh = False

    def __init__(self, points):
        self.corners = [np.ascontiguousarray(points)]
        self.corner_columns = [np.ascontiguousarray(points.T)]
        self.count = len(points)
        self._xyz = list(self.corner_columns[0])
        self.vertex_columns = self.corner_columns[0]

    @property
    def corner_vertices(self):
        """Each point is its own one corner, shape (m, 1)."""
        return np.arange(self.count)[:, None]

    @property
    def sort_points(self):
        return self.corners[0]

    def prepare(self, workers=1):
        pass

    def holding_corners(self):
        return nullcontext()

    def squared_distances(self, px, py, pz, items):
        dx = px - gather(self._xyz[0], items)
        dy = py - gather(self._xyz[1], items)
        dz = pz - gather(self._xyz[2], items)
        return dx * dx + dy * dy + dz * dz

    @staticmethod
    def screen_error(point_bound, corner_bound):
        """None: point distances are cheap and exact, no float32 first pass."""
        return None

    def points_on(self, items):
        """The points ``items``, shape (3, k)."""
        return gather(self.corner_columns[0], items, axis=1)

    def closest(self, px, py, pz, items):
        """As ``TriangleItems.closest``, but the points and weights None: the closest
        points are the cloud's own, which the caller holds as given."""
        return None, None, self.squared_distances(px, py, pz, items)
