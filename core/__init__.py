"""Closest Surface core: exact closest points on triangle meshes and in point clouds.

Pure numpy (1.26 and 2.x), no Blender. Every structure is built once and queried
many times through the same interface::

    tree = CovarianceTree(vertices, triangles)
    result = tree.closest_points(points, max_distance=0.5)
    result.points, result.distances, result.indices, result.barycentric
    pairs = tree.within_distance(points, 0.5)   # every triangle within reach of each point
    pairs.indices[pairs.offsets[i]:pairs.offsets[i + 1]]

The folders follow the course notes: ``kernels/`` (closest point on a triangle,
spheres, frames), ``tree/`` (the flat tree, its build and the one traversal),
``structures/`` (one module per search method) and ``measures/`` (signed distances,
winding numbers, Hausdorff, alignment, statistics). ``docs/architecture.md`` maps them.
"""

from . import dask_arrays
from .kernels.morton import query_order
from .kernels.spheres import bounding_spheres
from .kernels.triangles import TrianglePoints, closest_points_on_triangles
from .measures.align import AlignResult, align
from .measures.frames import FrameSeries
from .measures.hausdorff import HausdorffResult, hausdorff, hausdorff_samples
from .measures.statistics import distance_statistics, worst_spots
from .measures.tables import csv_table, histogram, statistics_table
from .structures.bucket_grid import BucketGrid
from .structures.covariance_tree import CovarianceTree
from .structures.linear_search import LinearSearch
from .structures.results import ClosestPoints, ItemsWithin
from .structures.search_structure import SearchStructure
from .structures.transformed import TransformedStructure
from .structures.sphere_octree import SphereOctree
from .structures.sphere_search import SphereSearch
from .validation import COORDINATE_LIMIT
from .version import __version__

#: Every search structure, by name.
STRUCTURES = {
    cls.__name__: cls for cls in (CovarianceTree, SphereOctree, BucketGrid, SphereSearch, LinearSearch)
}
#: The structure the Blender operators use.
DEFAULT_STRUCTURE = CovarianceTree

__all__ = [
    "AlignResult", "BucketGrid", "COORDINATE_LIMIT", "ClosestPoints", "CovarianceTree", "DEFAULT_STRUCTURE",
    "FrameSeries", "HausdorffResult", "ItemsWithin", "LinearSearch", "STRUCTURES", "SearchStructure", "SphereOctree",
    "SphereSearch", "TransformedStructure", "TrianglePoints", "__version__", "align", "bounding_spheres",
    "closest_points_on_triangles", "csv_table", "dask_arrays", "distance_statistics", "hausdorff",
    "hausdorff_samples", "histogram", "query_order", "statistics_table", "worst_spots",
]
