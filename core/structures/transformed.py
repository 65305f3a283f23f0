"""A search structure seen through a rotation, uniform scale and translation.

When a whole target moves rigidly (an object's transform animated, a prop carried),
its structure need not change at all: a query point is taken back into the space the
structure was built in, searched there, and its answer brought forward again. Closest
points survive this because distances change by the same factor everywhere under a
similarity; under a shear, a non-uniform scale or a mirror they do not (nor, for a
mirror, does inside and outside), so those must refit or rebuild.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from ..validation import as_query_points, per_point
from .results import ClosestPoints
from .search_structure import Progress, SearchStructure

#: How far from orthonormal a transform's linear part (over its scale) may be, in its
#: largest entry: distances through it are then within about this share of the truth.
#: (A rotation stored in float32, as Blender's matrices are, is some 1e-7 off: two
#: transforms with the same rotation and scale give 1e-16, any translation between them.)
ROTATION_TOLERANCE = 1e-12


class TransformedStructure:
    """Queries against ``structure``'s items moved by ``matrix``, without moving them.

    Parameters
    ----------
    structure : SearchStructure
        The structure, as built.
    matrix : array_like, shape (4, 4)
        Where its items are now: ``matrix @ [x, y, z, 1]`` for each built position. Its
        linear part must be a rotation times a positive uniform scale (no shear, no
        mirror), its last row (0, 0, 0, 1).

    Raises
    ------
    ValueError
        Where ``matrix`` is not such a similarity (refit the structure to the moved
        vertices instead).
    """

    def __init__(self, structure: SearchStructure, matrix: ArrayLike) -> None:
        if not isinstance(structure, SearchStructure):
            raise TypeError(f"structure must be a SearchStructure; got {type(structure).__name__}")
        matrix = np.array(matrix, dtype=np.float64)
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise ValueError(f"matrix must be a finite 4x4 array; got shape {matrix.shape}")
        if not np.array_equal(matrix[3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError(f"matrix's last row must be (0, 0, 0, 1), an affine transform; got {matrix[3].tolist()}")
        scale = similarity_scale(matrix[:3, :3])
        if scale is None:
            raise ValueError("matrix must rotate, scale uniformly and translate only (no shear, non-uniform scale or "
                             "mirror), or distances would not scale alike: refit the structure to the moved vertices")
        self.structure = structure
        self.matrix = matrix
        self.scale = scale
        self._linear = matrix[:3, :3]
        self._inverse = np.linalg.inv(self._linear)
        self._shift = matrix[:3, 3]

    def to_built(self, points: np.ndarray) -> np.ndarray:
        """Points (..., 3) taken into the space the structure was built in."""
        return (points - self._shift) @ self._inverse.T

    def rotate_normals(self, normals: np.ndarray) -> np.ndarray:
        """Directions (..., 3) in the built space turned as the items were (length kept)."""
        return normals @ self._linear.T / self.scale

    def closest_points(self, points: ArrayLike, max_distance: Optional[ArrayLike] = None,
                       normals: Optional[ArrayLike] = None, progress: Optional[Progress] = None,
                       workers: int = 1) -> ClosestPoints:
        """:meth:`SearchStructure.closest_points` against the moved items: the same
        parameters (``max_distance`` and ``normals`` in the moved space) and results."""
        points, shape = as_query_points("points", points)
        back_normals = normals
        if normals is not None and self.structure.is_mesh:  # (the structure refuses a cloud's)
            normals, normals_shape = as_query_points("normals", normals)
            if normals_shape != shape:
                raise ValueError(f"normals must have the points' shape {shape + (3,)}; got {normals_shape + (3,)}")
            # A direction turns back by the rotation's transpose; only its direction matters.
            back_normals = normals @ self._linear
        found = self.structure.closest_points(self.to_built(points), self._back_limit(max_distance, shape), back_normals,
                                              progress, workers)
        return self._forward(found).reshaped(shape)

    def signed_distances(self, points: ArrayLike, method: str = "pseudonormal",
                         max_distance: Optional[ArrayLike] = None) -> ClosestPoints:
        """:meth:`SearchStructure.signed_distances` against the moved items."""
        points, shape = as_query_points("points", points)
        found = self.structure.signed_distances(self.to_built(points), method, self._back_limit(max_distance, shape))
        return self._forward(found).reshaped(shape)

    def _back_limit(self, max_distance: Optional[ArrayLike], shape: tuple) -> Optional[np.ndarray]:
        """``max_distance`` (a scalar or one per point) in the built space's lengths."""
        if max_distance is None:
            return None
        return np.asarray(per_point(max_distance, shape), dtype=np.float64) / self.scale

    def _forward(self, found: ClosestPoints) -> ClosestPoints:
        """Answers found in the built space, moved to where the items are."""
        return ClosestPoints(points=found.points @ self._linear.T + self._shift, distances=found.distances * self.scale,
                             indices=found.indices, barycentric=found.barycentric)


def similarity_scale(linear: np.ndarray) -> Optional[float]:
    """The uniform scale ``s`` of a 3x3 ``linear`` part that is ``s`` times a rotation
    (``s > 0``, no mirror), else None."""
    determinant = np.linalg.det(linear)
    if not determinant > 0:
        return None
    scale = float(np.cbrt(determinant))
    rotation = linear / scale
    if np.abs(rotation.T @ rotation - np.eye(3)).max() > ROTATION_TOLERANCE:
        return None
    return scale
