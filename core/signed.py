"""Signed distances to a mesh: positive outside, negative inside.

Two ways to decide inside from outside:

- ``"pseudonormal"``: the sign of ``(p - closest) . n`` where ``n`` is the angle-weighted
  pseudo-normal of the closest feature (face, edge or vertex). Exact for closed,
  consistently oriented meshes (Baerentzen and Aanaes 2005), and as fast as the
  unsigned query. Wrong near holes and near faces oriented against their neighbours.
- ``"winding_number"``: inside where the generalised winding number exceeds 1/2
  (Jacobson et al. 2013), evaluated hierarchically over the structure's tree (far
  nodes as dipoles, near triangles exactly). Robust on open meshes, holes and a few
  flipped faces; costs more.
"""

import numpy as np

from .tree import segment_positions

METHODS = ("pseudonormal", "winding_number")
# Nodes farther than this many times their radius are summed as dipoles.
_DIPOLE_RATIO = 2.5


def signed_distances(structure, points, method="pseudonormal", max_distance=None):
    """Signed closest-point distances; see :meth:`SearchStructure.signed_distances`."""
    if not structure.is_mesh:
        raise TypeError("signed distances need a mesh (triangles): a point cloud has no inside")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}; got {method!r}")
    result, features = structure._closest_with_features(points, max_distance)
    found = result.found
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if method == "pseudonormal":
        normals = _pseudonormals(structure, result.indices[found], features[found])
        side = np.einsum("ij,ij->i", points[found] - result.points[found], normals)
        inside = np.zeros(len(found), dtype=bool)
        inside[found] = side < 0
    else:
        inside = np.zeros(len(found), dtype=bool)
        inside[found] = winding_numbers(structure, points[found]) > 0.5
    result.distances = np.where(inside, -result.distances, result.distances)
    return result


def winding_numbers(structure, points):
    """Generalised winding number of the mesh at each point, shape (n,), float64.

    About 1 inside a closed outward-oriented mesh, 0 outside, fractional near holes.
    """
    if not structure.is_mesh:
        raise TypeError("winding numbers need a mesh (triangles)")
    data = _dipoles(structure)
    tree = structure.tree
    local = np.asarray(points, dtype=np.float64).reshape(-1, 3) - structure.origin
    total = np.zeros(len(local))
    q = np.arange(len(local))
    nodes = np.zeros(len(local), dtype=np.int64)
    while q.size:
        offset = data["centre"][nodes] - local[q]
        distance = np.linalg.norm(offset, axis=1)
        far = distance > _DIPOLE_RATIO * data["radius"][nodes]
        if far.any():
            contribution = np.einsum("ij,ij->i", data["area"][nodes[far]], offset[far]) / distance[far] ** 3
            total += np.bincount(q[far], weights=contribution, minlength=len(local))
        near_leaf = ~far & (tree.child_count[nodes] == 0)
        if near_leaf.any():
            lq, leaves = q[near_leaf], nodes[near_leaf]
            counts = tree.item_count[leaves]
            items = segment_positions(tree.item_start[leaves], counts)
            iq = np.repeat(lq, counts)
            total += np.bincount(iq, weights=_solid_angles(structure, local[iq], items), minlength=len(local))
        inner = ~far & ~near_leaf
        counts = tree.child_count[nodes[inner]]
        q, nodes = np.repeat(q[inner], counts), segment_positions(tree.first_child[nodes[inner]], counts)
    return total / (4.0 * np.pi)


def _solid_angles(structure, local_points, items):
    """Signed solid angle of triangles (leaf-order ``items``) seen from each point."""
    a, b, c = (corner - local_points for corner in structure._items.corners_of(items))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    numerator = np.einsum("ij,ij->i", a, np.cross(b, c))
    denominator = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
                   + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb)
    return 2.0 * np.arctan2(numerator, denominator)


def _dipoles(structure):
    """Per node: area-weighted normal sum, area centroid and a radius holding every corner."""
    return structure._items.derived("dipoles", lambda: _node_dipoles(structure))


def _node_dipoles(structure):
    a, b, c = structure._items.corners
    area = 0.5 * np.cross(b - a, c - a)  # area vectors, leaf order
    size = np.linalg.norm(area, axis=1)
    centroid = (a + b + c) / 3.0
    tree = structure.tree
    k = tree.node_count
    node_area = np.empty((k, 3))
    node_centre = np.empty((k, 3))
    node_radius = np.empty(k)
    for depth in range(tree.depth + 1):
        nodes = tree.level(depth)
        counts = tree.item_count[nodes]
        positions = segment_positions(tree.item_start[nodes], counts)
        seg = np.cumsum(counts) - counts
        weight = np.add.reduceat(size[positions], seg)
        node_area[nodes] = np.add.reduceat(area[positions], seg, axis=0)
        weighted = np.add.reduceat(centroid[positions] * size[positions, None], seg, axis=0)
        plain = np.add.reduceat(centroid[positions], seg, axis=0) / counts[:, None]
        node_centre[nodes] = np.where(weight[:, None] > 0, weighted / np.maximum(weight, 1e-300)[:, None], plain)
        owner = np.repeat(node_centre[nodes], counts, axis=0)
        reach = np.max([np.linalg.norm(corner[positions] - owner, axis=1) for corner in (a, b, c)], axis=0)
        node_radius[nodes] = np.maximum.reduceat(reach, seg)
    return {"area": node_area, "centre": node_centre, "radius": node_radius}


def _pseudonormals(structure, indices, features):
    """Angle-weighted pseudo-normal of each closest feature (face, edge or vertex)."""
    topology = _topology(structure)
    triangles = structure._triangles[indices]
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
    return structure._items.derived("pseudonormal tables", lambda: _pseudonormal_tables(structure))


def _pseudonormal_tables(structure):
    corners = [corner[structure._inverse] for corner in structure._items.corners]  # input order
    a, b, c = corners
    cross = np.cross(b - a, c - a)
    length = np.linalg.norm(cross, axis=1)
    degenerate = structure._items.frames.degenerate[structure._inverse]
    face = np.where(degenerate[:, None], 0.0, cross / np.maximum(length, 1e-300)[:, None])
    triangles = structure._triangles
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
