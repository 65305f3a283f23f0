"""The seed's covariance tree: a binary tree of oriented boxes."""

import numpy as np

from .sphere_octree import check_count, check_length
from .structure import SearchStructure, outward_float32
from .tree import build_tree, segment_positions


class CovarianceTree(SearchStructure):
    """Binary tree whose nodes are boxes aligned with their contents' principal axes.

    Each node's frame comes from the eigenvectors of the covariance of its items'
    sort points (triangle centroids, or the cloud points); items go left or right by
    the sign of their sort point's local x coordinate (x is the axis of largest
    variance, origin at the centroid). Each node bounds all corners of its triangles
    in its own frame, so the lower bound is the exact distance to an oriented box.

    Parameters
    ----------
    leaf_size : int, default 8
        Nodes with at most this many items are leaves (the seed's ``minCount``).
    min_diagonal : float, default 0.0
        Nodes whose axis-aligned box of corners has at most this diagonal are leaves
        (the seed's ``minDiag``).
    """

    defaults = {"leaf_size": 8, "min_diagonal": 0.0}

    def _check_options(self):
        check_count("leaf_size", self.options["leaf_size"])
        check_length("min_diagonal", self.options["min_diagonal"])

    def _build(self, items):
        sort_points = items.sort_points
        corners = items.corners
        leaf_size = self.options["leaf_size"]
        min_diagonal = self.options["min_diagonal"]
        frames = []
        split_offsets = []

        def split(order, starts, counts, depth):
            positions = segment_positions(starts, counts)
            ids = order[positions]
            seg = np.cumsum(counts) - counts
            node = np.repeat(np.arange(len(counts)), counts)
            points = sort_points[ids]
            mean, rotation = _covariance_frames(points, seg, counts, node)
            frames.append(rotation)
            split_offsets.append(np.einsum("ij,ij->i", mean, rotation[:, 0]))
            splits = counts > leaf_size
            if min_diagonal > 0:
                low = np.minimum.reduceat(np.minimum.reduce([c[ids] for c in corners]), seg, axis=0)
                high = np.maximum.reduceat(np.maximum.reduce([c[ids] for c in corners]), seg, axis=0)
                splits &= np.linalg.norm(high - low, axis=1) > min_diagonal
            keep = splits[node]
            offset = points[keep] - mean[node[keep]]
            x = np.einsum("ij,ij->i", offset, rotation[node[keep], 0])
            return (x >= 0).astype(np.int64), 2, splits

        tree, order = build_tree(items.count, split)
        # Levels the builder did not split (the last one) still need frames.
        for depth in range(len(frames), tree.depth + 1):
            nodes = tree.level(depth)
            counts = tree.item_count[nodes]
            ids = order[segment_positions(tree.item_start[nodes], counts)]
            seg = np.cumsum(counts) - counts
            node = np.repeat(np.arange(len(counts)), counts)
            frames.append(_covariance_frames(sort_points[ids], seg, counts, node)[1])
        self._rotation = np.concatenate(frames[: tree.depth + 1])
        self._set_split_planes(tree, np.concatenate(split_offsets))
        return tree, order

    def _set_split_planes(self, tree, offsets):
        """Each inner node's split plane: x axis and centroid offset along it.

        The seeding descent goes to the query's own side of each split (child boxes
        overlap, and near the surface a query is often inside both).
        """
        self._split = np.ascontiguousarray(np.concatenate([self._rotation[:, 0].T, offsets[None]]), dtype=np.float32)

    def _seed_child(self, px, py, pz, nodes):
        g = np.take(self._split, nodes, axis=1)
        right = px * g[0] + py * g[1] + pz * g[2] >= g[3]
        return self.tree.first_child[nodes] + (right & (self.tree.child_count[nodes] > 1))

    def _fit_bounds(self):
        low = np.empty((self.tree.node_count, 3))
        high = np.empty((self.tree.node_count, 3))
        for depth in range(self.tree.depth + 1):
            nodes = self.tree.level(depth)
            _, low[nodes], high[nodes] = self._level_corner_extents(depth, self._rotation[nodes])
        # float32 rows: the frame's 9 entries (x, y, z axes), then low x, y, z, high x, y, z
        # rounded outwards; the query's slack covers the rotation's rounding.
        self._low, self._high = low, high
        low32, high32 = outward_float32(low, high)
        self._boxes = np.ascontiguousarray(np.concatenate([self._rotation.reshape(-1, 9).T.astype(np.float32), low32.T, high32.T]))

    def _lower_bound(self, px, py, pz, nodes, slack):
        g = np.take(self._boxes, nodes, axis=1)
        total = None
        slack = np.float32(slack)
        for k in range(3):
            local = px * g[3 * k] + py * g[3 * k + 1] + pz * g[3 * k + 2]
            gap = np.maximum(np.maximum(g[9 + k] - local, local - g[12 + k]) - slack, np.float32(0.0))
            total = gap * gap if total is None else total + gap * gap
        return total

    def _node_box_frames(self, depth):
        nodes = self.tree.level(depth)
        return self._rotation[nodes], self._low[nodes], self._high[nodes]


def _covariance_frames(points, seg, counts, node):
    """Centroid and rotation (rows x, y, z; x of largest variance) per segment of points."""
    mean = np.add.reduceat(points, seg, axis=0) / counts[:, None]
    u = points - mean[node]
    products = np.stack([u[:, i] * u[:, j] for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))], axis=1)
    sums = np.add.reduceat(products, seg, axis=0)
    cov = sums[:, [0, 1, 2, 1, 3, 4, 2, 4, 5]].reshape(-1, 3, 3)
    _, vectors = np.linalg.eigh(cov)  # ascending eigenvalues, vectors in columns
    x = vectors[:, :, 2]
    y = vectors[:, :, 1]
    z = np.cross(x, y)
    return mean, np.stack([x, y, z], axis=1)
