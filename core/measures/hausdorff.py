"""Two-way Hausdorff distance between two triangle meshes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from ..structures.search_structure import SearchStructure

from ..validation import as_points, check_count, check_length

# Every point of a triangle lies within its longest edge over sqrt(3) of one of its
# corners (the equilateral triangle's circumradius is the worst case; an obtuse one's
# is at most half its longest edge).
_COVERING = 1.0 / np.sqrt(3.0)


@dataclass
class HausdorffResult:
    """Directed and symmetric Hausdorff distances, with where they are attained.

    The sampled values bound the surfaces' own from below; where the samples are the
    default ones (see :func:`hausdorff_samples`), the bounds bound them from above:
    the surface-to-surface distance from A to B lies between ``forward`` and
    ``forward_bound``.

    Attributes
    ----------
    forward : float
        Largest distance from a sample of mesh A to the surface of mesh B.
    backward : float
        Largest distance from a sample of mesh B to the surface of mesh A.
    symmetric : float
        ``max(forward, backward)``.
    forward_point, backward_point : ndarray, shape (3,)
        The samples (of A and of B) where the directed distances are attained.
    forward_bound, backward_bound, symmetric_bound : float or None
        Upper bounds of the surfaces' own directed and symmetric Hausdorff distances
        (each value plus its samples' covering radius); None for samples given without one.
    closest_approach : float
        Smallest distance from a sample of either mesh to the other surface: the
        surfaces come at least this close.
    closest_approach_bound : float or None
        A lower bound of how close the surfaces come (0 where they may touch): each
        direction's smallest distance less its samples' covering radius, the larger
        of the two; None for samples given without any covering radius.
    """

    forward: float
    backward: float
    symmetric: float
    forward_point: np.ndarray
    backward_point: np.ndarray
    forward_bound: Optional[float] = None
    backward_bound: Optional[float] = None
    symmetric_bound: Optional[float] = None
    closest_approach: float = np.inf
    closest_approach_bound: Optional[float] = None

    @classmethod
    def from_distances(cls, samples_a: ArrayLike, forward: ArrayLike, samples_b: ArrayLike, backward: ArrayLike,
                       covering_a: Optional[float] = None, covering_b: Optional[float] = None) -> HausdorffResult:
        """The result from each sample's distance to the other surface (``forward``
        (k,) for ``samples_a`` (k, 3), ``backward`` for ``samples_b``), found by any
        search: what :func:`hausdorff` returns for the same distances. ``covering_a``
        and ``covering_b`` are the samples' covering radii (as :func:`hausdorff_samples`
        returns), for the upper bounds."""
        samples_a = as_points("samples_a", samples_a, allow_empty=False)
        samples_b = as_points("samples_b", samples_b, allow_empty=False)
        forward, backward = (_distances(name, d, len(s)) for name, d, s in
                             (("forward", forward, samples_a), ("backward", backward, samples_b)))
        for name, covering in (("covering_a", covering_a), ("covering_b", covering_b)):
            if covering is not None:
                check_length(name, covering)
        i, j = int(np.argmax(forward)), int(np.argmax(backward))
        bounds = [None if covering is None else float(value + covering)
                  for value, covering in ((forward[i], covering_a), (backward[j], covering_b))]
        symmetric_bound = None if None in bounds else max(bounds)
        nearest = (float(forward.min()), float(backward.min()))
        # Every point lies within the covering radius of a sample, whose distance is at
        # least the smallest: so each direction bounds the approach from below.
        below = [value - covering for value, covering in zip(nearest, (covering_a, covering_b)) if covering is not None]
        approach_bound = max(0.0, *below) if below else None
        return cls(float(forward[i]), float(backward[j]), float(max(forward[i], backward[j])),
                   samples_a[i], samples_b[j], *bounds, symmetric_bound, min(nearest), approach_bound)


def hausdorff(structure_a: SearchStructure, structure_b: SearchStructure, samples_a: Optional[ArrayLike] = None,
              samples_b: Optional[ArrayLike] = None, subdivisions: int = 1) -> HausdorffResult:
    """Two-way Hausdorff distance between the surfaces of two mesh structures.

    Each direction takes the largest exact distance from the samples of one mesh to the
    other surface: by default those of :func:`hausdorff_samples` with ``subdivisions``
    (then the result also bounds the surfaces' own distances from above), or the
    ``samples_a`` / ``samples_b`` arrays you pass.

    Parameters
    ----------
    structure_a, structure_b : SearchStructure
        Mesh structures (``triangles`` given).
    samples_a, samples_b : array_like, shape (k, 3), optional
    subdivisions : int, default 1
        See :func:`hausdorff_samples`.

    Returns
    -------
    HausdorffResult
    """
    for name, structure in (("structure_a", structure_a), ("structure_b", structure_b)):
        if not getattr(structure, "is_mesh", False):
            raise TypeError(f"{name} must be a mesh search structure (built with triangles)")
    check_count("subdivisions", subdivisions)
    (a, covering_a), (b, covering_b) = (
        hausdorff_samples(structure, subdivisions) if samples is None
        else (as_points(name, samples, allow_empty=False), None)
        for name, samples, structure in (("samples_a", samples_a, structure_a), ("samples_b", samples_b, structure_b)))
    return HausdorffResult.from_distances(a, structure_b.closest_points(a).distances,
                                          b, structure_a.closest_points(b).distances, covering_a, covering_b)


def hausdorff_samples(structure: SearchStructure, subdivisions: int = 1) -> tuple[np.ndarray, float]:
    """The default samples of :func:`hausdorff` on a mesh structure, and how densely
    they cover its surface.

    The samples are the vertices its triangles use, each triangle's centroid and, with
    ``subdivisions`` s > 1, the points that cut each triangle into s * s triangles
    similar to it: s - 1 on each edge (once per edge, however many triangles share it)
    and (s - 1)(s - 2) / 2 inside each triangle.

    Returns
    -------
    samples : ndarray, shape (k, 3), float64
        In the space the structure was built in.
    covering_radius : float
        Every point of the surface lies within this distance of a sample: the longest
        edge over s sqrt(3), plus a margin for the samples' rounding. The distance to
        the other surface changes by at most as much as the point moves, so the
        surfaces' own directed Hausdorff distance is at most the sampled one plus this.
    """
    if not getattr(structure, "is_mesh", False):
        raise TypeError("hausdorff_samples needs a mesh search structure (built with triangles)")
    check_count("subdivisions", subdivisions)
    s = subdivisions
    items = structure.items
    a, b, c = items.corners
    vertices, triangles = items.vertices, items.triangles
    # Points on edges once per edge, not once per triangle that has it (a third fewer
    # samples): each edge as its vertex pair in ascending order, as one integer key.
    pairs = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    edges = np.unique(pairs[:, 0] * len(vertices) + pairs[:, 1])
    start, end = vertices[edges // len(vertices)], vertices[edges % len(vertices)]
    on_edges = [((s - t) * start + t * end) / s for t in range(1, s)]
    # Inside each triangle: the lattice points off its edges, and the centroid where it
    # is not one of them.
    weights = [(i, j, s - i - j) for i in range(1, s) for j in range(1, s - i)]
    inside = [(i * a + j * b + k * c) / s for i, j, k in weights] + ([(a + b + c) / 3] if s % 3 else [])
    used = vertices[np.unique(triangles)]
    longest = np.sqrt(max(float(np.max(np.sum((p - q) ** 2, axis=1))) for p, q in ((a, b), (b, c), (c, a))))
    # The samples are rounded to their world coordinates' last places.
    rounding = 8 * np.finfo(np.float64).eps * (float(np.abs(vertices).max()) + float(np.abs(structure.origin).max()))
    samples = np.vstack([used, *on_edges, *inside]) + structure.origin
    return samples, longest * _COVERING / s + rounding


def _distances(name, values, count):
    """``values`` as float64 distances, one per sample (a clear error otherwise)."""
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (count,):
        raise ValueError(f"{name} must hold one distance per sample ({count}); got shape {values.shape}")
    return values
