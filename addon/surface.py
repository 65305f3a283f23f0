"""A target object's evaluated surface in world space, with its search structure.

Structures are cached per object and rebuilt only when the evaluated world-space
geometry (mesh, modifiers, transform) or the structure settings change: the cache key
is the geometry itself, compared exactly, so no change can be missed.
"""

import time

import numpy as np

from .. import core
from .common import UserError
from .mesh_data import to_world, world_matrix

_cache = {}


class TargetSurface:
    """Closest-point queries against one object's evaluated surface.

    Attributes
    ----------
    structure : core.SearchStructure
    build_seconds : float
        Time the build took (0 when it came from the cache).
    """

    def __init__(self, name, vertices, triangles, corner_normals, structure, build_seconds):
        self.name = name
        self.vertices = vertices
        self.triangles = triangles
        self.corner_normals = corner_normals
        self.structure = structure
        self.build_seconds = build_seconds

    def normals(self, result):
        """Unit surface normals at the found closest points, interpolated over each triangle."""
        found = result.indices >= 0
        normals = np.full((len(result.indices), 3), np.nan)
        corners = self.corner_normals[result.indices[found]]  # (k, 3, 3)
        blended = np.einsum("kc,kcj->kj", result.barycentric[found], corners)
        length = np.linalg.norm(blended, axis=1, keepdims=True)
        normals[found] = np.divide(blended, length, out=np.zeros_like(blended), where=length > 0)
        return normals


def read_surface(obj, depsgraph):
    """World-space vertices, triangles and per-corner unit normals of the evaluated mesh."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        tri_count = len(mesh.loop_triangles)
        triangles = np.empty(tri_count * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", triangles)
        loops = np.empty(tri_count * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("loops", loops)
        corner = np.empty(len(mesh.corner_normals) * 3, dtype=np.float32)
        mesh.corner_normals.foreach_get("vector", corner)
    finally:
        evaluated.to_mesh_clear()
    matrix = world_matrix(evaluated)
    vertices = to_world(co.reshape(-1, 3).astype(np.float64), matrix)
    # Normals transform with the inverse transpose; it keeps them outward under mirroring.
    normal_matrix = np.linalg.inv(matrix[:3, :3]).T
    normals = corner.reshape(-1, 3).astype(np.float64) @ normal_matrix.T
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    return vertices, triangles.reshape(-1, 3).astype(np.int64), normals[loops.reshape(-1, 3)]


def target_surface(obj, depsgraph, structure_name, options=None):
    """The cached :class:`TargetSurface` of ``obj``, rebuilt when anything changed."""
    options = dict(options or {})
    vertices, triangles, corner_normals = read_surface(obj, depsgraph)
    if len(triangles) == 0:
        raise UserError(f"The target '{obj.name}' has no faces to snap to: pick a mesh with faces")
    if not np.all(np.isfinite(vertices)):
        raise UserError(f"The target '{obj.name}' has non-finite vertex positions (NaN or inf)")
    key = (structure_name, tuple(sorted(options.items())))
    cached = _cache.get(obj.name_full)
    if (
        cached is not None
        and cached[0] == key
        and np.array_equal(cached[1].vertices, vertices)
        and np.array_equal(cached[1].triangles, triangles)
    ):
        surface = cached[1]
        surface.corner_normals = corner_normals
        surface.build_seconds = 0.0
        return surface
    start = time.perf_counter()
    structure = core.STRUCTURES[structure_name](vertices, triangles, **options)
    surface = TargetSurface(obj.name_full, vertices, triangles, corner_normals, structure, time.perf_counter() - start)
    _cache[obj.name_full] = (key, surface)
    return surface


def clear_cache():
    _cache.clear()
