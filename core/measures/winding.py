"""Generalised winding numbers over a structure's tree (far nodes as dipoles)."""

import numpy as np

from ..tree.flat_tree import segment_positions
from ..tree.traversal import traverse

# Nodes farther than this many times their radius are summed as dipoles.
_DIPOLE_RATIO = 2.5


def winding_numbers(structure, points):
    """Generalised winding number of the mesh at each point, shape (n,), float64.

    About 1 inside a closed outward-oriented mesh, 0 outside, fractional near holes.
    """
    if not structure.is_mesh:
        raise TypeError("winding numbers need a mesh (triangles)")
    local = np.asarray(points, dtype=np.float64).reshape(-1, 3) - structure.origin
    collector = WindingCollector(structure, local)
    n = len(local)
    traverse(structure.tree, collector, np.arange(n), np.zeros(n, dtype=np.int64))
    return collector.total / (4.0 * np.pi)


class WindingCollector:
    """The traversal's result set for winding numbers: a node far enough from a query
    (beyond ``_DIPOLE_RATIO`` times its radius) is summed whole as a dipole and not
    descended into; the triangles of the near leaves are summed exactly."""

    def __init__(self, structure, local):
        self.structure, self.local = structure, local
        self.dipoles = _dipoles(structure)
        self.total = np.zeros(len(local))

    def joining(self, depth):
        return False

    def prune(self, depth, q, nodes):
        data, n = self.dipoles, len(self.local)
        offset = data["centre"][nodes] - self.local[q]
        distance = np.linalg.norm(offset, axis=1)
        far = distance > _DIPOLE_RATIO * data["radius"][nodes]
        if far.any():
            contribution = np.einsum("ij,ij->i", data["area"][nodes[far]], offset[far]) / distance[far] ** 3
            self.total += np.bincount(q[far], weights=contribution, minlength=n)
        return q, nodes, ~far, None

    def leaves(self, q, leaves, bound):
        tree = self.structure.tree
        counts = tree.item_count[leaves]
        items = segment_positions(tree.item_start[leaves], counts)
        iq = np.repeat(q, counts)
        self.total += np.bincount(iq, weights=_solid_angles(self.structure, self.local[iq], items),
                                  minlength=len(self.local))

    def level_done(self, depth, q, nodes):
        pass


def _solid_angles(structure, local_points, items):
    """Signed solid angle of triangles (leaf-order ``items``) seen from each point."""
    a, b, c = (corner - local_points for corner in structure.items.corners_of(items))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    numerator = np.einsum("ij,ij->i", a, np.cross(b, c))
    denominator = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
                   + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb)
    return 2.0 * np.arctan2(numerator, denominator)


def _dipoles(structure):
    """Per node: area-weighted normal sum, area centroid and a radius holding every corner."""
    return structure.derived("dipoles", lambda: _node_dipoles(structure))


def _node_dipoles(structure):
    a, b, c = structure.items.corners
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
