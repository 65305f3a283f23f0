"""The seed's covariance tree: a binary tree of oriented boxes."""

import numpy as np

from ._checks import check_count, check_length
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
        # Structure-of-arrays: long 1D arrays are several times faster than (m, 3) rows.
        sort = [np.ascontiguousarray(items.sort_points[:, k]) for k in range(3)]
        corners = items.corners
        leaf_size = self.options["leaf_size"]
        min_diagonal = self.options["min_diagonal"]
        frames, split_offsets = [], []

        def level_frames(order, starts, counts):
            ids = order[segment_positions(starts, counts)]
            seg = np.cumsum(counts) - counts
            node = np.repeat(np.arange(len(counts)), counts)
            coords = [np.take(c, ids) for c in sort]
            mean, rotation = _covariance_frames(coords, seg, counts, node)
            return ids, seg, node, coords, mean, rotation

        def split(order, starts, counts, depth):
            ids, seg, node, coords, mean, rotation = level_frames(order, starts, counts)
            frames.append(rotation)
            split_offsets.append(np.einsum("ij,ij->i", mean, rotation[:, 0]))
            splits = counts > leaf_size
            if min_diagonal > 0:
                low = np.minimum.reduceat(np.minimum.reduce([c[ids] for c in corners]), seg, axis=0)
                high = np.maximum.reduceat(np.maximum.reduce([c[ids] for c in corners]), seg, axis=0)
                splits &= np.linalg.norm(high - low, axis=1) > min_diagonal
            keep = np.flatnonzero(splits[node])
            owner = node[keep]
            # Local x of each sort point: its offset from the node centroid along the x axis,
            # i.e. the sign of p . x_axis - centroid . x_axis.
            axis = [np.take(np.ascontiguousarray(rotation[:, 0, k]), owner) for k in range(3)]
            x = np.take(coords[0], keep) * axis[0] + np.take(coords[1], keep) * axis[1] + np.take(coords[2], keep) * axis[2]
            return (x >= np.take(split_offsets[-1], owner)).astype(np.int64), 2, splits

        tree, order = build_tree(items.count, split)
        # Levels the builder did not split (the last one) still need frames.
        for depth in range(len(frames), tree.depth + 1):
            nodes = tree.level(depth)
            frames.append(level_frames(order, tree.item_start[nodes], tree.item_count[nodes])[5])
        self._rotation = np.concatenate(frames[: tree.depth + 1])
        self._set_split_planes(tree, np.concatenate(split_offsets))
        # Leaves bound only a few triangles, whose centroids alone leave the frame
        # arbitrary (two coplanar triangles give a line): use all their corners.
        leaves = np.flatnonzero(tree.child_count == 0)
        counts = tree.item_count[leaves]
        ids = order[segment_positions(tree.item_start[leaves], counts)]
        node = np.repeat(np.arange(len(leaves)), counts)
        per = len(corners)  # 3 for triangles, 1 for cloud points
        grouping = np.argsort(np.tile(node, per), kind="stable")
        grouped = [np.concatenate([np.take(corner[:, k], ids) for corner in corners])[grouping] for k in range(3)]
        self._rotation[leaves] = _covariance_frames(grouped, per * (np.cumsum(counts) - counts), per * counts,
                                                    np.repeat(np.arange(len(leaves)), per * counts))[1]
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
        """Exact boxes for the leaves from their triangles' corners, then each inner node's
        box around the leaf boxes beneath it (what refit runs too)."""
        tree = self.tree
        k = tree.node_count
        low = np.empty((k, 3))
        high = np.empty((k, 3))
        leaves = np.flatnonzero(tree.child_count == 0)
        counts = tree.item_count[leaves]
        positions = segment_positions(tree.item_start[leaves], counts)
        owner = np.repeat(leaves, counts)
        seg = np.cumsum(counts) - counts
        coords = [[np.take(corner[:, j], positions) for j in range(3)] for corner in self._items.corners]
        for i in range(3):
            axis = [np.take(self._rotation[:, i, j], owner) for j in range(3)]
            values = [c[0] * axis[0] + c[1] * axis[1] + c[2] * axis[2] for c in coords]
            low[leaves, i] = np.minimum.reduceat(np.minimum.reduce(values), seg)
            high[leaves, i] = np.maximum.reduceat(np.maximum.reduce(values), seg)
        # Every inner node: the union of the leaf boxes beneath it, each projected into
        # the node's frame (tight: no box of boxes compounding up the levels).
        leaf_order = np.argsort(tree.item_start[leaves], kind="stable")
        leaves, starts = leaves[leaf_order], tree.item_start[leaves][leaf_order]
        centre = [(low[leaves, k] + high[leaves, k]) / 2 for k in range(3)]
        half = [(high[leaves, k] - low[leaves, k]) / 2 for k in range(3)]
        leaf_axes = [[np.ascontiguousarray(self._rotation[leaves, i, j]) for j in range(3)] for i in range(3)]
        node_axes = [[np.ascontiguousarray(self._rotation[:, i, j]) for j in range(3)] for i in range(3)]
        inner = np.flatnonzero(tree.child_count > 0)
        first = np.searchsorted(starts, tree.item_start[inner])
        last = np.searchsorted(starts, tree.item_start[inner] + tree.item_count[inner])
        for chunk in np.array_split(np.arange(len(inner)), max(1, int((last - first).sum()) // 500_000)):
            nodes, fan = inner[chunk], last[chunk] - first[chunk]
            below = segment_positions(first[chunk], fan)
            owner = np.repeat(nodes, fan)
            lc = [np.take(c, below) for c in centre]
            lh = [np.take(h, below) for h in half]
            la = [[np.take(leaf_axes[k][j], below) for j in range(3)] for k in range(3)]
            seg = np.cumsum(fan) - fan
            for i in range(3):
                # Row i of M = R_node R_leaf^T; the leaf box spans M_i . c -+ |M_i| . h along axis i.
                ni = [np.take(node_axes[i][j], owner) for j in range(3)]
                row = [ni[0] * la[k][0] + ni[1] * la[k][1] + ni[2] * la[k][2] for k in range(3)]
                c = row[0] * lc[0] + row[1] * lc[1] + row[2] * lc[2]
                h = np.abs(row[0]) * lh[0] + np.abs(row[1]) * lh[1] + np.abs(row[2]) * lh[2]
                low[nodes, i] = np.minimum.reduceat(c - h, seg)
                high[nodes, i] = np.maximum.reduceat(c + h, seg)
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


def _covariance_frames(coords, seg, counts, node):
    """Centroid (k, 3) and rotation (k, 3, 3) per segment: rows x, y, z, x of largest variance.

    ``coords`` are the points' x, y, z as three 1D arrays, grouped by segment.
    """
    means = [np.add.reduceat(c, seg) / counts for c in coords]
    mean = np.stack(means, axis=1)
    u = [c - np.take(m, node) for m, c in zip(means, coords)]
    cov = np.empty((len(counts), 3, 3))
    for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
        cov[:, i, j] = cov[:, j, i] = np.add.reduceat(u[i] * u[j], seg)
    _, vectors = np.linalg.eigh(cov)  # ascending eigenvalues, vectors in columns
    x = vectors[:, :, 2]
    y = vectors[:, :, 1]
    return mean, np.stack([x, y, np.cross(x, y)], axis=1)
