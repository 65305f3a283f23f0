"""The seed's covariance tree: a binary tree of oriented boxes."""

import numpy as np

from .sphere_octree import check_count, check_length
from .structure import SearchStructure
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

        def split(order, starts, counts, depth):
            positions = segment_positions(starts, counts)
            ids = order[positions]
            seg = np.cumsum(counts) - counts
            node = np.repeat(np.arange(len(counts)), counts)
            points = sort_points[ids]
            mean, rotation = _covariance_frames(points, seg, counts, node)
            frames.append(rotation)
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
        self._axes = [[np.ascontiguousarray(self._rotation[:, i, j]) for j in range(3)] for i in range(3)]
        return tree, order

    def _fit_bounds(self):
        low = np.empty((self.tree.node_count, 3))
        high = np.empty((self.tree.node_count, 3))
        for depth in range(self.tree.depth + 1):
            nodes = self.tree.level(depth)
            _, low[nodes], high[nodes] = self._level_corner_extents(depth, self._rotation[nodes])
        self._low = [np.ascontiguousarray(low[:, k]) for k in range(3)]
        self._high = [np.ascontiguousarray(high[:, k]) for k in range(3)]

    def _lower_bound(self, px, py, pz, nodes):
        total = None
        for axis, lo, hi in zip(self._axes, self._low, self._high):
            local = px * np.take(axis[0], nodes) + py * np.take(axis[1], nodes) + pz * np.take(axis[2], nodes)
            gap = np.maximum(np.maximum(np.take(lo, nodes) - local, local - np.take(hi, nodes)), 0.0)
            total = gap * gap if total is None else total + gap * gap
        return total

    def _node_box_frames(self, depth):
        nodes = self.tree.level(depth)
        low = np.stack([lo[nodes] for lo in self._low], axis=1)
        high = np.stack([hi[nodes] for hi in self._high], axis=1)
        return self._rotation[nodes], low, high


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
