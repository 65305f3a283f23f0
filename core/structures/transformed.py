"""A search structure seen through an affine transform: the items moved, the structure not.

When a whole target moves (an object's transform animated, a prop carried), its
structure need not change: a query point is taken back into the space the structure
was built in and searched there. Under a rotation, uniform scale and translation (a
similarity) distances scale alike everywhere, so the closest item there is the closest
here and its answer is brought forward as it is. Any other transform that keeps the
orientation (a shear, a non-uniform scale, or the 1e-7 by which two rotations stored in
float32 miss being one another's similarity) can make another item the closest: the
search there then gives a first item and, through it, a reach in the built space that
surely holds the true closest one (every item within the first's moved distance ``d``
lies within ``d / s_min`` there, ``s_min`` the transform's smallest stretch), and the
items within that reach are measured exactly where they are now.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from ..kernels.rounded_lengths import correctly_rounded_distances
from ..kernels.triangles import closest_points_on_triangles
from ..validation import as_query_points, per_point
from .results import ClosestPoints
from .search_structure import _NEAR_CORNER, _POINT_ROUNDING, Progress, SearchStructure

#: How far from orthonormal a transform's linear part (over its scale) may be, in its
#: largest entry, to be taken as a similarity: distances through it are then within
#: about this share of the truth.
ROTATION_TOLERANCE = 1e-12
#: The largest ratio of a transform's largest to smallest stretch taken.
MAX_CONDITION = 1e8
# A reach widened by this share (and this share of the coordinates' size) covers the
# rounding of the distances it comes from.
_REACH_MARGIN = 1e-9


class TransformedStructure:
    """Queries against ``structure``'s items moved by ``matrix``, without moving them.

    Parameters
    ----------
    structure : SearchStructure
        The structure, as built.
    matrix : array_like, shape (4, 4)
        Where its items are now: ``matrix @ [x, y, z, 1]`` for each built position. An
        affine transform (last row 0, 0, 0, 1) that keeps the orientation (a positive
        determinant: no mirror), with stretches within ``MAX_CONDITION`` of each other.

    Notes
    -----
    ``closest_points`` is exact under any such transform. Where it is a similarity
    (see :data:`ROTATION_TOLERANCE`) one search answers, as on the structure itself;
    otherwise each point also takes a fixed-reach search and the exact distance to every
    item within it (a near-similarity's reach holds its exact ties only). The facing
    filter (``normals``) and ``signed_distances`` need a similarity: an affine map keeps
    inside and outside of a closed mesh but not the angles that pseudo-normals and the
    winding numbers of open meshes weigh.

    Raises
    ------
    ValueError
        Where ``matrix`` mirrors, is singular or too far from a rotation.
    """

    def __init__(self, structure: SearchStructure, matrix: ArrayLike) -> None:
        if not isinstance(structure, SearchStructure):
            raise TypeError(f"structure must be a SearchStructure; got {type(structure).__name__}")
        matrix = np.array(matrix, dtype=np.float64)
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise ValueError(f"matrix must be a finite 4x4 array; got shape {matrix.shape}")
        if not np.array_equal(matrix[3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError(f"matrix's last row must be (0, 0, 0, 1), an affine transform; got {matrix[3].tolist()}")
        linear = matrix[:3, :3]
        if not np.linalg.det(linear) > 0:
            raise ValueError("matrix mirrors or flattens the items (its determinant is not positive), which turns "
                             "them inside out: refit the structure to the moved vertices")
        stretches = np.linalg.svd(linear, compute_uv=False)
        if not stretches[0] <= MAX_CONDITION * stretches[-1]:
            raise ValueError(f"matrix stretches one way {stretches[0] / stretches[-1]:.3g} times as much as another "
                             f"(at most {MAX_CONDITION:g}): refit the structure to the moved vertices")
        self.structure = structure
        self.matrix = matrix
        #: The uniform scale where ``matrix`` is a similarity, else None.
        self.scale = similarity_scale(linear)
        self._smallest_stretch = float(stretches[-1])
        self._linear = linear
        self._inverse = np.linalg.inv(linear)
        self._shift = matrix[:3, 3]
        self._moved_vertices = None

    def to_built(self, points: np.ndarray) -> np.ndarray:
        """Points (..., 3) taken into the space the structure was built in."""
        return (points - self._shift) @ self._inverse.T

    def closest_points(self, points: ArrayLike, max_distance: Optional[ArrayLike] = None,
                       normals: Optional[ArrayLike] = None, progress: Optional[Progress] = None,
                       workers: int = 1) -> ClosestPoints:
        """:meth:`SearchStructure.closest_points` against the moved items: the same
        parameters (``max_distance`` and ``normals`` in the moved space) and results."""
        points, shape = as_query_points("points", points)
        limit = None if max_distance is None else np.asarray(per_point(max_distance, shape), dtype=np.float64)
        if self.scale is None:
            if normals is not None:
                raise ValueError("normals (the facing filter) need a transform that is a similarity: refit the "
                                 "structure to the moved vertices")
            return self._exactly(points, limit, progress, workers).reshaped(shape)
        back_normals = normals
        if normals is not None and self.structure.is_mesh:  # (the structure refuses a cloud's)
            normals, normals_shape = as_query_points("normals", normals)
            if normals_shape != shape:
                raise ValueError(f"normals must have the points' shape {shape + (3,)}; got {normals_shape + (3,)}")
            # A face's normal moves by the inverse transpose: its facing is the same test there.
            back_normals = normals @ self._inverse.T
        back_limit = None if limit is None else limit / self.scale
        found = self.structure.closest_points(self.to_built(points), back_limit, back_normals, progress, workers)
        return self._forward(found).reshaped(shape)

    def signed_distances(self, points: ArrayLike, method: str = "pseudonormal",
                         max_distance: Optional[ArrayLike] = None) -> ClosestPoints:
        """:meth:`SearchStructure.signed_distances` against the moved items (a similarity only)."""
        if self.scale is None:
            raise ValueError("signed distances need a transform that is a similarity (pseudo-normals and the "
                             "winding numbers of open meshes weigh angles, which other transforms change): refit "
                             "the structure to the moved vertices")
        points, shape = as_query_points("points", points)
        back_limit = None if max_distance is None else np.asarray(per_point(max_distance, shape),
                                                                 dtype=np.float64) / self.scale
        found = self.structure.signed_distances(self.to_built(points), method, back_limit)
        return self._forward(found).reshaped(shape)

    def _forward(self, found: ClosestPoints) -> ClosestPoints:
        """Answers found in the built space, moved to where the items are."""
        return ClosestPoints(points=found.points @ self._linear.T + self._shift, distances=found.distances * self.scale,
                             indices=found.indices, barycentric=found.barycentric)

    def _exactly(self, points: np.ndarray, limit: Optional[np.ndarray], progress, workers) -> ClosestPoints:
        """Closest points under a transform that is not a similarity (see the module)."""
        structure = self.structure
        if self._moved_vertices is None:
            self._moved_vertices = structure.vertices @ self._linear.T + self._shift
            self._vertex_size = float(np.abs(structure.vertices).max())
        back = self.to_built(points)
        widen = 1.0 + _REACH_MARGIN
        back_limit = None if limit is None else limit / self._smallest_stretch * widen
        first = structure.closest_points(back, back_limit, progress=progress, workers=workers)
        n = len(points)
        result = ClosestPoints(points=np.full((n, 3), np.nan), distances=np.full(n, np.inf),
                               indices=np.full(n, -1, dtype=np.int64),
                               barycentric=np.full((n, 3), np.nan) if structure.is_mesh else None)
        rows = np.flatnonzero(first.found)
        if not len(rows):
            return result
        # The point taken back is rounded (by some 1e-16 of the coordinates' size): a
        # slack of that size keeps an item it touches within reach.
        slack = _REACH_MARGIN * (np.abs(back[rows]).max(axis=1) + self._vertex_size)
        reach = self._measured(points[rows], first.indices[rows])[1] / self._smallest_stretch * widen + slack
        pairs = structure.within_distance(back[rows], reach)
        owner = np.repeat(np.arange(len(rows)), np.diff(pairs.offsets))
        closest, measured, weights = self._measured(points[rows][owner], pairs.indices)
        # Per point the nearest pair, equal distances by the lower index.
        order = np.lexsort((pairs.indices, measured, owner))
        best = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
        keep = rows[owner[best]]
        distances = measured[best]
        if limit is not None:
            inside = distances <= np.broadcast_to(limit, (n,))[keep]
            best, keep, distances = best[inside], keep[inside], distances[inside]
        result.points[keep] = closest[best]
        result.distances[keep] = distances
        result.indices[keep] = pairs.indices[best]
        if result.barycentric is not None:
            result.barycentric[keep] = weights[best]
            self._vertex_hits(result, keep, points[keep])
        return result

    def _vertex_hits(self, result, rows, points):
        """Where a vertex is closest, answer as the structure does: that vertex (moved),
        its distance correctly rounded, the lowest-indexed triangle on it (every one is
        at that distance exactly, though the kernel's rounding may favour another)."""
        weights = result.barycentric[rows]
        corner = weights.argmax(axis=1)
        near = weights[np.arange(len(rows)), corner] > 1.0 - _NEAR_CORNER
        rows, corner, points = rows[near], corner[near], points[near]
        vertex_ids = self.structure.triangles[result.indices[rows], corner]
        vertices = self._moved_vertices[vertex_ids]
        rounding = _POINT_ROUNDING * (self._vertex_size + np.abs(points).max(axis=1))
        hit = np.abs(result.points[rows] - vertices).max(axis=1) <= rounding
        rows, vertex_ids, vertices, points = rows[hit], vertex_ids[hit], vertices[hit], points[hit]
        lowest = self.structure.derived("first_triangle", self.structure._first_triangles)[vertex_ids]
        result.indices[rows] = lowest
        result.points[rows] = vertices
        result.distances[rows] = correctly_rounded_distances(points, vertices)
        # The first of its corners on the vertex (a degenerate triangle may repeat it).
        result.barycentric[rows] = np.eye(3)[np.argmax(self.structure.triangles[lowest] == vertex_ids[:, None], axis=1)]

    def _measured(self, points, items):
        """The exact closest point of each moved item ``items[i]`` (a triangle, or a cloud
        point) to ``points[i]``: ``(points, distances, weights)``, weights None for a cloud."""
        if self.structure.is_mesh:
            corners = self._moved_vertices[self.structure.triangles[items]]
            found = closest_points_on_triangles(points, corners[:, 0], corners[:, 1], corners[:, 2])
            return found.points, found.distances, found.barycentric
        found = self._moved_vertices[items]
        return found, correctly_rounded_distances(points, found), None


def similarity_scale(linear: np.ndarray) -> Optional[float]:
    """The uniform scale ``s`` of a 3x3 ``linear`` part that is ``s`` times a rotation
    (``s > 0``, no mirror) to within :data:`ROTATION_TOLERANCE`, else None."""
    determinant = np.linalg.det(linear)
    if not determinant > 0:
        return None
    scale = float(np.cbrt(determinant))
    rotation = linear / scale
    if np.abs(rotation.T @ rotation - np.eye(3)).max() > ROTATION_TOLERANCE:
        return None
    return scale
