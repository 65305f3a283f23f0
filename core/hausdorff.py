"""Two-way Hausdorff distance between two triangle meshes."""

from dataclasses import dataclass

import numpy as np

from ._checks import as_points


@dataclass
class HausdorffResult:
    """Directed and symmetric Hausdorff distances, with where they are attained.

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
    """

    forward: float
    backward: float
    symmetric: float
    forward_point: np.ndarray
    backward_point: np.ndarray

    @classmethod
    def from_distances(cls, samples_a, forward, samples_b, backward):
        """The result from each sample's distance to the other surface (``forward``
        (k,) for ``samples_a`` (k, 3), ``backward`` for ``samples_b``), found by any
        search: what :func:`hausdorff` returns for the same distances."""
        samples_a = as_points("samples_a", samples_a, allow_empty=False)
        samples_b = as_points("samples_b", samples_b, allow_empty=False)
        forward, backward = (_distances(name, d, len(s)) for name, d, s in
                             (("forward", forward, samples_a), ("backward", backward, samples_b)))
        i, j = int(np.argmax(forward)), int(np.argmax(backward))
        return cls(float(forward[i]), float(backward[j]), float(max(forward[i], backward[j])),
                   samples_a[i], samples_b[j])


def hausdorff(structure_a, structure_b, samples_a=None, samples_b=None):
    """Two-way Hausdorff distance between the surfaces of two mesh structures.

    Each direction takes the largest exact distance from the samples of one mesh to the
    other surface; the samples default to each mesh's vertices and triangle centroids
    (pass denser ``samples_a`` / ``samples_b`` arrays to bound the surface-to-surface
    value more tightly: it can be attained inside a triangle).

    Parameters
    ----------
    structure_a, structure_b : SearchStructure
        Mesh structures (``triangles`` given).
    samples_a, samples_b : array_like, shape (k, 3), optional

    Returns
    -------
    HausdorffResult
    """
    for name, structure in (("structure_a", structure_a), ("structure_b", structure_b)):
        if not getattr(structure, "is_mesh", False):
            raise TypeError(f"{name} must be a mesh search structure (built with triangles)")
    a = hausdorff_samples(structure_a) if samples_a is None else as_points("samples_a", samples_a, allow_empty=False)
    b = hausdorff_samples(structure_b) if samples_b is None else as_points("samples_b", samples_b, allow_empty=False)
    return HausdorffResult.from_distances(a, structure_b.closest_points(a).distances,
                                          b, structure_a.closest_points(b).distances)


def hausdorff_samples(structure):
    """The default samples of :func:`hausdorff`: the vertices a mesh structure's
    triangles use, then its triangles' centroids, shape (k, 3), float64 (in the space
    the structure was built in). For searching them in slices of one's own."""
    if not getattr(structure, "is_mesh", False):
        raise TypeError("hausdorff_samples needs a mesh search structure (built with triangles)")
    items = structure._items
    vertices = items.vertices[np.unique(items.triangles)] + structure.origin
    return np.vstack([vertices, structure.surface_samples()[0]])


def _distances(name, values, count):
    """``values`` as float64 distances, one per sample (a clear error otherwise)."""
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (count,):
        raise ValueError(f"{name} must hold one distance per sample ({count}); got shape {values.shape}")
    return values
