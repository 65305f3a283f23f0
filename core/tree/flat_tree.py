"""Flat trees: nodes breadth-first in flat arrays, and the segment arithmetic over them."""

from dataclasses import dataclass

import numpy as np


@dataclass
class FlatTree:
    """Node arrays of a tree, breadth-first.

    Attributes
    ----------
    first_child, child_count : ndarray, shape (k,), int64
        Children of node ``i`` are ``first_child[i] : first_child[i] + child_count[i]``;
        ``child_count == 0`` marks a leaf.
    item_start, item_count : ndarray, shape (k,), int64
        The node's items in leaf order.
    level_start : ndarray, shape (depth + 2,), int64
        Nodes of depth ``d`` are ``level_start[d] : level_start[d + 1]``.
    """

    first_child: np.ndarray
    child_count: np.ndarray
    item_start: np.ndarray
    item_count: np.ndarray
    level_start: np.ndarray

    @property
    def fanout(self):
        """Children of every inner node when they all have the same number, else 0."""
        if not hasattr(self, "_fanout"):
            counts = np.unique(self.child_count[self.child_count > 0])
            self._fanout = int(counts[0]) if len(counts) == 1 else 0
        return self._fanout

    @property
    def is_leaf(self):
        """Boolean mask, shape (k,): the node has no children. Read-only, computed once."""
        if not hasattr(self, "_is_leaf"):
            self._is_leaf = self.child_count == 0
            self._is_leaf.flags.writeable = False
        return self._is_leaf

    @property
    def leaves_in_item_order(self):
        """Leaf ids by their first item (ties in node order): their items are then
        0..m-1 in turn. Read-only, computed once."""
        if not hasattr(self, "_leaves_in_item_order"):
            leaves = np.flatnonzero(self.child_count == 0)
            self._leaves_in_item_order = leaves[np.argsort(self.item_start[leaves], kind="stable")]
            self._leaves_in_item_order.flags.writeable = False
        return self._leaves_in_item_order

    @property
    def node_count(self):
        return len(self.child_count)

    @property
    def depth(self):
        """Depth of the deepest level (the root has depth 0)."""
        return len(self.level_start) - 2

    def level(self, depth):
        """Node ids at ``depth`` (empty beyond the deepest level)."""
        if depth < 0 or depth > self.depth:
            return np.empty(0, dtype=np.int64)
        return np.arange(self.level_start[depth], self.level_start[depth + 1])

    def merge_up(self, per_item, reduce):
        """Per node, ``reduce`` (a ufunc like ``np.minimum``) over its items' values.

        ``per_item`` is (m,) or (m, c) in leaf order. Leaves reduce their items; inner
        nodes reduce their children's results, level by level upwards: O(m + nodes).
        """
        out = np.empty((self.node_count,) + per_item.shape[1:], dtype=per_item.dtype)
        # reduceat wants increasing starts: in item order the leaves' items are 0..m-1
        # in turn, so each leaf reduces its own slice of ``per_item`` as it is.
        leaves = self.leaves_in_item_order
        out[leaves] = reduce.reduceat(per_item, self.item_start[leaves], axis=0)
        for depth in range(self.depth - 1, -1, -1):
            nodes = self.level(depth)
            inner = nodes[self.child_count[nodes] > 0]
            if inner.size:
                # The children of a level's inner nodes are the next level's nodes, in order.
                first = self.first_child[inner]
                block = out[first[0]:first[-1] + self.child_count[inner[-1]]]
                out[inner] = reduce.reduceat(block, first - first[0], axis=0)
        return out


def segment_positions(starts, counts):
    """Concatenate ``arange(s, s + c)`` over the pairs of ``starts`` and ``counts``."""
    total = int(counts.sum())
    if total == 0:
        return np.empty(0, dtype=np.int64)
    offsets = np.cumsum(counts) - counts
    return np.repeat(starts - offsets, counts) + np.arange(total)


def padded_positions(starts, counts, width):
    """(width, k) table of segment positions: column i holds ``starts[i]`` onwards,
    the segment's last position repeated past its ``counts[i]`` (min and max are unchanged)."""
    return starts + np.minimum(np.arange(width)[:, None], np.maximum(counts - 1, 0))


def segment_chunks(counts, size):
    """Split consecutive segments of ``counts`` into runs of about ``size`` elements.

    Returns ``(first, last)`` index pairs: segments ``first:last`` hold at most ``size``
    elements together, unless a single segment is larger on its own.
    """
    ends = np.cumsum(counts)
    if not len(counts):
        return []
    if ends[-1] <= size:  # small trees: one chunk, no search
        return [(0, len(counts))]
    chunks, first = [], 0
    while first < len(counts):
        begin = ends[first - 1] if first else 0
        last = max(first + 1, int(np.searchsorted(ends, begin + size, side="right")))
        chunks.append((first, last))
        first = last
    return chunks


def run_starts(values):
    """Boolean mask of the first element of each run of equal values."""
    flags = np.empty(len(values), dtype=bool)
    if len(values):
        flags[0] = True
        np.not_equal(values[1:], values[:-1], out=flags[1:])
    return flags
