"""Signed distances to a mesh: positive outside, negative inside.

Two ways to decide inside from outside:

- ``"pseudonormal"``: the sign of ``(p - closest) . n`` where ``n`` is the angle-weighted
  pseudo-normal of the closest feature (face, edge or vertex). Exact for closed,
  consistently oriented meshes (Baerentzen and Aanaes 2005), and as fast as the
  unsigned query. Wrong near holes and near faces oriented against their neighbours.
- ``"winding_number"``: inside where the generalised winding number exceeds 1/2
  (Jacobson et al. 2013), evaluated hierarchically over the structure's tree within
  ``winding.SIGN_TOLERANCE`` of the exact sum (so the sign is exact on closed meshes).
  Robust on open meshes, holes and a few flipped faces; costs more.
"""

import numpy as np

from .winding import SIGN_TOLERANCE, winding_numbers

METHODS = ("pseudonormal", "winding_number")


def signed_distances(structure, points, method="pseudonormal", max_distance=None):
    """Signed closest-point distances; see :meth:`SearchStructure.signed_distances`."""
    if not structure.is_mesh:
        raise TypeError("signed distances need a mesh (triangles): a point cloud has no inside")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}; got {method!r}")
    result, features = structure.closest_features(points, max_distance)
    found = result.found
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if method == "pseudonormal":
        normals = _pseudonormals(structure, result.indices[found], features[found])
        side = np.einsum("ij,ij->i", points[found] - result.points[found], normals)
        inside = np.zeros(len(found), dtype=bool)
        inside[found] = side < 0
    else:
        inside = np.zeros(len(found), dtype=bool)
        inside[found] = winding_numbers(structure, points[found], SIGN_TOLERANCE) > 0.5
    result.distances = np.where(inside, -result.distances, result.distances)
    return result


def _pseudonormals(structure, indices, features):
    """Angle-weighted pseudo-normal of each closest feature (face, edge or vertex)."""
    topology = _topology(structure)
    triangles = structure.triangles[indices]
    normals = topology["face"][indices].copy()
    vertex = (features[:, 0] >= 0) & (features[:, 0] == features[:, 1])
    edge = (features[:, 0] >= 0) & ~vertex
    rows = np.arange(len(indices))
    if vertex.any():
        ids = triangles[rows[vertex], features[vertex, 0]]
        normals[vertex] = topology["vertex"][ids]
    if edge.any():
        ends = np.sort(np.stack([triangles[rows[edge], features[edge, 0]], triangles[rows[edge], features[edge, 1]]], axis=1), axis=1)
        keys = _edge_keys(ends, structure.vertex_count)
        normals[edge] = topology["edge"][np.searchsorted(topology["edge_keys"], keys)]
    return normals


def _topology(structure):
    """Face normals and the angle-weighted vertex and summed edge pseudo-normals."""
    return structure.derived("pseudonormal tables", lambda: _pseudonormal_tables(structure))


def _pseudonormal_tables(structure):
    corners = [corner[structure.leaf_positions] for corner in structure.items.corners]  # input order
    a, b, c = corners
    cross = np.cross(b - a, c - a)
    length = np.linalg.norm(cross, axis=1)
    degenerate = structure.items.frames.degenerate[structure.leaf_positions]
    face = np.where(degenerate[:, None], 0.0, cross / np.maximum(length, 1e-300)[:, None])
    triangles = structure.triangles
    n = structure.vertex_count
    vertex = np.zeros((n, 3))
    for k in range(3):
        u = corners[(k + 1) % 3] - corners[k]
        v = corners[(k + 2) % 3] - corners[k]
        angle = np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))
        for j in range(3):
            vertex[:, j] += np.bincount(triangles[:, k], weights=angle * face[:, j], minlength=n)
    ends = np.sort(np.stack([triangles, np.roll(triangles, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    keys, inverse = np.unique(_edge_keys(ends, n), return_inverse=True)
    edge_face = np.repeat(face, 3, axis=0)
    edge = np.stack([np.bincount(inverse, weights=edge_face[:, j], minlength=len(keys)) for j in range(3)], axis=1)
    return {"face": face, "vertex": vertex, "edge": edge, "edge_keys": keys}


def _edge_keys(ends, vertex_count):
    """One int64 per edge from its sorted end vertices (int64: the product overflows int32)."""
    ends = ends.astype(np.int64)
    return ends[:, 0] * vertex_count + ends[:, 1]
