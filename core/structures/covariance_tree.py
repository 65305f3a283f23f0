"""The seed's covariance tree: a binary tree of oriented boxes, over triangles or
over the points of a cloud (its boxes are fitted in ``oriented_boxes``)."""

import threading
from dataclasses import dataclass

import numpy as np

from ..kernels.frames import moment_sums, principal_frames
from ..kernels.vectors import gather
from ..parallel import thread_map
from ..tree.build import BUILD_CHUNK, build_tree
from ..tree.flat_tree import segment_chunks
from ..validation import check_count, check_length
from .oriented_boxes import FRAME_EVERY, NodeFrames, fit_boxes, fit_plan
from .search_structure import SearchStructure


@dataclass
class _BuiltFrames:
    """What the build found: every node's frame, (k, 3, 3) rows x, y, z (the leaves'
    the identity until their corners give theirs), and the split planes."""

    rotation: np.ndarray
    split: np.ndarray


class CovarianceTree(SearchStructure):
    """Binary tree whose nodes are boxes aligned with their contents' principal axes.

    A node's frame comes from the eigenvectors of the covariance of its items' sort
    points (triangle centroids, or the cloud points); items go left or right by the
    sign of their sort point's local x coordinate (x is the axis of largest variance,
    origin at the centroid). Every second level saves the covariance: a node takes its
    parent's frame turned a quarter turn about z (x becomes the parent's y), and so
    splits across its parent's split (the halves of a patch are cut into quarters).
    Each node bounds all corners of its triangles in its own frame, so the lower bound
    is the exact distance to an oriented box.

    Parameters
    ----------
    leaf_size : int, default 8
        Nodes with at most this many items are leaves (the seed's ``minCount``).
    min_diagonal : float, default 0.0
        Nodes whose axis-aligned box of corners has at most this diagonal are leaves
        (the seed's ``minDiag``).
    exact_box_items : int, default 32
        Inner nodes with at most this many items also bound their corners exactly, as
        leaves do; larger ones bound the leaf boxes beneath them, which overshoot. With
        32 (against 0) queries on 1k-248k triangles ran 5-12% faster and builds took
        at most 5% longer; for building once and querying many times, 512 made queries
        on 4k-1M triangles 6-13% faster than 0 and builds 10-30% longer (measured before
        nodes took their children's boxes where they share axes; now 512 against 32
        costs about 3% more build time at 62k triangles for 8% fewer box tests).
    """

    defaults = {"leaf_size": 8, "min_diagonal": 0.0, "exact_box_items": 32}
    leaf_option = "leaf_size"

    def _check_options(self):
        check_count("leaf_size", self.options["leaf_size"])
        check_length("min_diagonal", self.options["min_diagonal"])
        check_count("exact_box_items", self.options["exact_box_items"], minimum=0)

    def _build(self, items):
        # Structure-of-arrays: long 1D arrays are several times faster than (m, 3) rows.
        corners = items.corner_columns
        # The levels split float32 sort points: half the bytes to move and compute (builds
        # 5-11% faster at 248k-1M triangles, the same work for queries after them); a
        # power of two scales them to about unit size, so that the moments' squares
        # neither overflow nor underflow (its exponent clipped for subnormal extents).
        scale = np.ldexp(1.0, -max(int(np.frexp(self._extent)[1]), -1000))
        sort = [(c * scale).astype(np.float32) for c in sum(corners) / len(corners)]
        leaf_size = self.options["leaf_size"]
        split = _PrincipalSplit(corners, leaf_size, self.options["min_diagonal"])
        expected_depth = int(np.ceil(np.log2(max(items.count / leaf_size, 1))))
        tree, order = yield from build_tree(sort, split, expected_depth=expected_depth, workers=self._workers)
        rotation = np.concatenate(split.frames)
        # Each inner node's split plane, x axis and centroid offset along it: the seeding
        # descent goes to the query's own side of each split (child boxes overlap, and
        # near the surface a query is often inside both).
        planes = np.ascontiguousarray(np.concatenate([rotation[:, 0].T, (np.concatenate(split.offsets) / scale)[None]]),
                                      dtype=np.float32)
        # The leaves' frames come from their corners, in leaf order (_finish_build).
        return tree, order, _BuiltFrames(rotation, planes)

    def _finish_build(self, built):
        # Leaves bound only a few triangles, whose centroids alone leave the frame
        # arbitrary (two coplanar triangles give a line): use all their corners, each
        # leaf's as one point set, in cache-sized chunks of leaves. In leaf order the
        # items' corner columns hold every leaf's corners as one slice.
        tree, rotation = self.tree, built.rotation
        leaves = tree.leaves_in_item_order
        counts = tree.item_count[leaves]
        corners = self._items.corner_columns
        ends = np.cumsum(counts)

        def fit(chunk):
            first, last = chunk
            lo, hi = ends[first - 1] if first else 0, ends[last - 1]
            own = [list(corner[:, lo:hi]) for corner in corners]
            fan = counts[first:last]
            rotation[leaves[first:last]] = principal_frames(moment_sums(own, np.cumsum(fan) - fan, fan), len(corners) * fan)[1]

        thread_map(fit, segment_chunks(counts, BUILD_CHUNK), self._workers)
        # Row 3 i + j: component j of every node's axis i, contiguous for the fits and
        # bounds (the frames stay fixed through refits).
        return NodeFrames(np.ascontiguousarray(rotation.reshape(len(rotation), 9).T), built.split)

    def _seed_side(self, px, py, pz, nodes):
        g = gather(self.bounds.frames.split, nodes, axis=1)
        return px * g[0] + py * g[1] + pz * g[2] >= g[3]

    def _fit_bounds(self, frames):
        """Exact boxes for the leaves (and inner nodes up to ``exact_box_items``) from
        their triangles' corners, then each other inner node's box around the leaf boxes
        beneath it, or from its children's where they share its axes (see
        ``oriented_boxes``); ``frames`` None refits the kept frames as tightly."""
        if frames is None:
            frames = self.bounds.frames
        plan = fit_plan(self.tree, self._items, self.options["exact_box_items"], refit=False)
        return fit_boxes(plan, self._items, frames, self.tree.node_count, self._workers)

    def _refit_bounds(self):
        """Boxes from the refit plan (made at the first refit, kept: the tree never
        changes): a large tree's from the boxes ``REFIT_LEVELS`` levels down, no inner
        node fitted exactly (still enclosing; 24-41% more bound tests after it at
        62k-1M triangles)."""
        frames = self.bounds.frames
        if frames.refit_plan is None:
            frames.refit_plan = fit_plan(self.tree, self._items, self.options["exact_box_items"], refit=True)
        return fit_boxes(frames.refit_plan, self._items, frames, self.tree.node_count, self._workers)

    def _lower_bound(self, px, py, pz, nodes, slack):
        g = gather(self.bounds.table, nodes, axis=1)
        total = None
        slack = np.float32(slack)
        # Against an array of zeros: against the scalar 0, np.maximum takes 3 times as long
        # (numpy 1.26 and 2.x): this bound 6% faster on the pairs of 100k queries at 4k triangles.
        zero = np.zeros(len(nodes), dtype=np.float32)
        for k in range(3):
            local = px * g[3 * k] + py * g[3 * k + 1] + pz * g[3 * k + 2]
            gap = np.maximum(np.maximum(g[9 + k] - local, local - g[12 + k]) - slack, zero)
            total = gap * gap if total is None else total + gap * gap
        return total

    def _node_box_frames(self, depth):
        nodes = self.tree.level(depth)
        boxes = self.bounds
        return boxes.frames.axes[:, nodes].T.reshape(-1, 3, 3), boxes.low[nodes], boxes.high[nodes]


class _PrincipalSplit:
    """The covariance tree's split rule for ``build_tree``: a node divides at the plane
    through its sort points' centroid normal to its frame's x axis. The frame is the
    node's own principal axes at depths divisible by ``FRAME_EVERY``, else its parent's
    turned a quarter about z. Collects every node's frame and split offset by (depth,
    first node of the call), so that a level's calls may come in any order, on threads
    at once; :attr:`frames` and :attr:`offsets` give them in node order."""

    def __init__(self, corners, leaf_size, min_diagonal):
        self.corners, self.leaf_size, self.min_diagonal = corners, leaf_size, min_diagonal
        self._frames, self._offsets = {}, {}
        # Per depth: the frames of the dividing nodes by call, and joined in node order
        # (once, for the level below, under the lock).
        self._dividing, self._joined = {}, {}
        self._lock = threading.Lock()

    @property
    def frames(self):
        return [self._frames[key] for key in sorted(self._frames)]

    @property
    def offsets(self):
        return [self._offsets[key] for key in sorted(self._offsets)]

    def __call__(self, values, seg, counts, depth, first):
        ids, coords = values[0], values[1:]
        splits = self._splits(ids, seg, counts)
        # Only dividing nodes need a frame here (a leaf's comes from its corners);
        # small trees pay per call, so the common case, where all divide, masks nothing.
        every = bool(splits.all())
        divide = slice(None) if every else np.flatnonzero(splits)
        owned = counts[divide]
        kept = coords if every else [c[np.repeat(splits, counts)] for c in coords]
        starts = np.cumsum(owned) - owned
        mean, dividing_frames = self._node_frames(depth, first, counts, divide, every, kept, starts, owned)
        # Which side of the plane through the centroid, normal to the x axis.
        axis = dividing_frames[:, 0]
        axis32 = axis.astype(np.float32)
        x = kept[0] * np.repeat(axis32[:, 0], owned)
        x += kept[1] * np.repeat(axis32[:, 1], owned)
        x += kept[2] * np.repeat(axis32[:, 2], owned)
        if mean is not None:
            plane = mean[0] * axis[:, 0] + mean[1] * axis[:, 1] + mean[2] * axis[:, 2]
        else:
            plane = np.add.reduceat(x, starts) / owned if owned.size else np.zeros(0)
        if every:
            self._offsets[depth, first] = plane
        else:
            self._offsets[depth, first] = offsets = np.zeros(len(counts))  # leaves have no split plane
            offsets[divide] = plane
        return x >= np.repeat(plane.astype(np.float32), owned), 2, splits

    def _splits(self, ids, seg, counts):
        """Which nodes divide: more than ``leaf_size`` items, and a corner box's diagonal
        above ``min_diagonal``."""
        splits = counts > self.leaf_size
        if self.min_diagonal > 0:
            own = [c[:, ids] for c in self.corners]
            low = np.minimum.reduceat(np.minimum.reduce(own), seg, axis=1)
            high = np.maximum.reduceat(np.maximum.reduce(own), seg, axis=1)
            splits &= np.linalg.norm(high - low, axis=0) > self.min_diagonal
        return splits

    def _node_frames(self, depth, first, counts, divide, every, kept, starts, owned):
        """The frames of this call's nodes (recorded) and of the dividing ones (returned,
        with their sort points' mean where the frames are their own, else None)."""
        if depth % FRAME_EVERY == 0:  # leaves keep the identity until their corners' frames replace it
            mean, dividing_frames = principal_frames(moment_sums([kept], starts, owned), owned)
            if every:
                rotation = dividing_frames
            else:
                rotation = np.broadcast_to(np.eye(3), (len(counts), 3, 3)).copy()
                rotation[divide] = dividing_frames
        else:
            # A dividing node always has two children: node i of this level is a
            # child of the (i // 2)-th dividing node of the level above.
            parent = self._parents(depth)[(first + np.arange(len(counts))) // 2]
            rotation = np.stack([parent[:, 1], -parent[:, 0], parent[:, 2]], axis=1)
            mean, dividing_frames = None, rotation if every else rotation[divide]
        if (depth + 1) % FRAME_EVERY:  # the next level turns these frames
            with self._lock:
                self._dividing.setdefault(depth, {})[first] = dividing_frames
        self._frames[depth, first] = rotation
        return mean, dividing_frames

    def _parents(self, depth):
        """The dividing nodes' frames of the level above ``depth``, in node order."""
        with self._lock:
            if depth - 1 not in self._joined:
                calls = self._dividing.pop(depth - 1)
                self._joined = {depth - 1: np.concatenate([calls[first] for first in sorted(calls)])}
            return self._joined[depth - 1]
