"""Closest Surface core: exact closest points on triangle meshes and in point clouds.

Pure numpy (1.26 and 2.x), no Blender. Every structure is built once and queried
many times through the same interface::

    tree = CovarianceTree(vertices, triangles)
    result = tree.closest_points(points, max_distance=0.5)
    result.points, result.distances, result.indices, result.barycentric
    pairs = tree.within_distance(points, 0.5)   # every triangle within reach of each point
    pairs.indices[pairs.offsets[i]:pairs.offsets[i + 1]]
"""

from ._checks import COORDINATE_LIMIT
from .align import AlignResult, align
from .bucket_grid import BucketGrid
from . import heatmap
from .hausdorff import HausdorffResult, hausdorff, hausdorff_samples
from .covariance_tree import CovarianceTree
from .linear_search import LinearSearch
from . import overlay_geometry
from .spheres import bounding_spheres
from .sphere_octree import SphereOctree
from .sphere_search import SphereSearch
from .statistics import distance_statistics, worst_spots
from .structure import ClosestPoints, ItemsWithin, SearchStructure, query_order
from .triangles import TrianglePoints, closest_points_on_triangles
from .version import __version__

#: Every search structure, by name.
STRUCTURES = {
    cls.__name__: cls for cls in (CovarianceTree, SphereOctree, BucketGrid, SphereSearch, LinearSearch)
}
#: The structure the Blender operators use.
DEFAULT_STRUCTURE = CovarianceTree

__all__ = [
    "AlignResult", "BucketGrid", "COORDINATE_LIMIT", "HausdorffResult", "ItemsWithin", "hausdorff", "hausdorff_samples", "heatmap", "ClosestPoints", "CovarianceTree", "DEFAULT_STRUCTURE", "LinearSearch",
    "STRUCTURES", "SearchStructure", "overlay_geometry", "SphereOctree", "SphereSearch", "TrianglePoints",
    "__version__", "align", "bounding_spheres", "closest_points_on_triangles", "distance_statistics", "query_order",
    "worst_spots",
]
