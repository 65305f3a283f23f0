"""Building a :class:`FlatTree` level by level from a split rule."""

import numpy as np

from ..kernels.vectors import gather
from ..parallel import thread_map
from .flat_tree import FlatTree, segment_chunks, segment_positions

# Items a build handles at once: the per-level temporaries stay in cache. 64k against
# 32k: builds 5-6% faster at 62k triangles (a level is one chunk, half the calls),
# within noise at 248k-1M; queries after it tested 0-1.2% more boxes.
BUILD_CHUNK = 1 << 16


def build_tree(fields, split, max_depth=48, expected_depth=1, workers=1):
    """Build a :class:`FlatTree` over items, level by level: a generator that yields,
    after each level, the estimated fraction built (levels done over
    ``expected_depth + 1``, kept below 1) and returns ``(tree, order)``.

    Parameters
    ----------
    fields : list of ndarray, each shape (m,)
        Per-item values the split needs (say, sort point coordinates), in item order.
        The builder keeps them permuted with the items so that every node's values are
        a contiguous slice, and processes each level in chunks of whole nodes of about
        ``BUILD_CHUNK`` items: the temporaries stay in cache.
    split : callable
        ``split(values, seg, counts, depth, first) -> (labels, n_groups, splits)``,
        called with consecutive nodes of one level, the first of them the level's node
        ``first``: ``values`` are the item ids followed by ``fields``, each sliced to
        those nodes' items; node ``i`` owns ``values[k][seg[i]:seg[i] + counts[i]]``.
        ``splits`` (k,) bool says which nodes divide; ``labels`` gives, for every item
        of the dividing nodes in node order, a group in ``0..n_groups-1`` (integers, or
        bool for two groups). Empty groups are dropped; a division that leaves
        everything in one group falls back to halving the range, so that the build
        always terminates. Every node comes in exactly one call; a level's calls come
        after all of the level above's, in any order among themselves (on threads at
        once when ``workers`` > 1).
    max_depth : int
        Nodes at this depth become leaves (whatever ``split`` says).
    expected_depth : int
        The depth the leaves are expected at, for the fractions yielded.
    workers : int
        Threads dividing each level's chunks of nodes.

    Returns
    -------
    tree : FlatTree
    order : ndarray, shape (m,), int64
        Item ids in leaf order.
    """
    count = len(fields[0]) if fields else 0
    order = np.empty(count, dtype=np.int64)
    # Items of nodes still dividing, node after node; leaves leave these arrays.
    active = [np.arange(count, dtype=np.int64)] + [np.asarray(f) for f in fields]
    starts = np.zeros(1, dtype=np.int64)  # each node's first position in the final order
    counts = np.array([count], dtype=np.int64)
    levels = []  # per level: item starts, item counts, child counts
    for depth in range(max_depth + 1):
        seg = np.cumsum(counts) - counts
        ends = seg + counts
        child_counts = np.zeros(len(counts), dtype=np.int64)

        def divide(chunk):
            """One chunk of this level's nodes: its leaves' items placed, and its dividing
            nodes' children (their items' positions in ``active``, starts and sizes)."""
            first, last = chunk
            lo, hi = seg[first], ends[last - 1]
            values = [a[lo:hi] for a in active]
            c_counts, c_seg = counts[first:last], seg[first:last] - lo
            labels, n_groups, splits = split(values, c_seg, c_counts, depth, first)
            if depth == max_depth:
                splits = np.zeros(last - first, dtype=bool)
            if not splits.all():
                done = ~splits
                order[segment_positions(starts[first:last][done], c_counts[done])] = values[0][np.repeat(done, c_counts)]
            if not splits.any():
                return None
            perm, groups, group_starts, group_sizes = _divide(labels, max(n_groups, 2), c_counts[splits],
                                                              starts[first:last][splits])
            child_counts[first + np.flatnonzero(splits)] = groups
            # Index arrays composed, one take per field and level: no masked copies.
            moved = lo + (perm if splits.all() else gather(np.flatnonzero(np.repeat(splits, c_counts)), perm))
            return moved, group_starts, group_sizes

        divided = [part for part in thread_map(divide, segment_chunks(counts, BUILD_CHUNK), workers) if part is not None]
        levels.append((starts, counts, child_counts))
        if not divided:
            break
        yield min((depth + 1) / (expected_depth + 1), 0.99)
        moved, child_starts, child_sizes = zip(*divided)
        moved = np.concatenate(moved)
        # (On threads only when long: dispatching small gathers costs more than they do.)
        active = thread_map(lambda a: gather(a, moved), active, workers if len(moved) >= BUILD_CHUNK else 1)
        starts, counts = np.concatenate(child_starts), np.concatenate(child_sizes)
    return _flat_tree(levels), order


def _divide(labels, n_groups, node_counts, node_starts):
    """The children of dividing nodes (``node_counts`` items each, the first at
    ``node_starts`` in the final order) from their items' ``labels``: the permutation
    grouping their items, the children per node, and each child's first position and
    size (empty groups dropped)."""
    perm, sizes = _group_within_nodes(labels, n_groups, node_counts)
    # Each group's first position, from one running count over the flat (node, group)
    # sizes: reductions along rows of (k, 2) arrays are slow.
    sizes = sizes.ravel()
    before = np.cumsum(sizes) - sizes
    offsets = before + np.repeat(node_starts - before[::n_groups], n_groups)
    nonempty = sizes > 0
    if nonempty.all():
        return perm, n_groups, offsets, sizes
    return perm, nonempty.reshape(-1, n_groups).sum(axis=1), offsets[nonempty], sizes[nonempty]


def _flat_tree(levels):
    """The :class:`FlatTree` of ``levels``, per level (item starts, item counts, child counts)."""
    sizes = [len(level[0]) for level in levels]
    child_count = np.concatenate([level[2] for level in levels])
    first_child = 1 + np.cumsum(child_count) - child_count
    return FlatTree(
        first_child=np.where(child_count > 0, first_child, -1),
        child_count=child_count,
        item_start=np.concatenate([level[0] for level in levels]),
        item_count=np.concatenate([level[1] for level in levels]),
        level_start=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
    )


def _group_within_nodes(labels, n_groups, node_counts):
    """Stable permutation grouping each node's items by label, and the group sizes.

    The nodes' items are consecutive, ``node_counts`` of them each. A node whose items
    all share one label is halved instead (its first half labelled 0, the rest 1), so
    that every node divides. Returns ``perm`` with ``new[i] = old[perm[i]]`` and
    ``sizes`` (nodes, n_groups).
    """
    starts = np.cumsum(node_counts) - node_counts
    if n_groups == 2:
        return _split_within_nodes(labels, starts, node_counts)
    labels = np.asarray(labels)
    single = np.minimum.reduceat(labels, starts) == np.maximum.reduceat(labels, starts)
    labels = _halve(labels, single, starts, node_counts)
    # A stable sort by (node, label) is the permutation. Keys of 16 bits sort by radix,
    # in O(items): 6-10 times as fast as placing each group's items by a running count
    # (63k items in 8 groups); wider keys take a merge sort, still about twice as fast.
    groups = len(node_counts) * n_groups
    kind = np.uint16 if groups <= 1 << 16 else np.int64
    key = np.repeat(np.arange(0, groups, n_groups, dtype=kind), node_counts) + labels.astype(kind)
    sizes = np.bincount(key, minlength=groups).reshape(len(node_counts), n_groups)
    return np.argsort(key, kind="stable"), sizes


def _split_within_nodes(labels, starts, node_counts):
    """:func:`_group_within_nodes` for labels 0 and 1 (binary trees): one count of ones
    per node finds the nodes to halve and sizes the groups, and the items of each kind,
    in order, are written where their nodes' zeros and ones go (group steps of builds
    43-50% faster at 62k-1M triangles than placing every item by a running count)."""
    ones_mask = np.asarray(labels, dtype=bool)  # bool labels (a byte each) or 0/1 integers
    ones = np.add.reduceat(ones_mask, starts, dtype=np.intp)
    single = (ones == 0) | (ones == node_counts)
    if single.any():
        ones_mask = _halve(ones_mask, single, starts, node_counts)
        ones[single] = node_counts[single] - node_counts[single] // 2
    sizes = np.empty((len(ones), 2), dtype=np.intp)  # np.stack costs 10 us a call
    np.subtract(node_counts, ones, out=sizes[:, 0])
    sizes[:, 1] = ones
    # In the new order each node holds its zeros, then its ones.
    to_ones = np.repeat(np.tile(np.array([False, True]), len(ones)), sizes.ravel())
    perm = np.empty(len(ones_mask), dtype=np.intp)
    perm[to_ones] = np.flatnonzero(ones_mask)
    perm[~to_ones] = np.flatnonzero(~ones_mask)
    return perm, sizes


def _halve(labels, single, starts, node_counts):
    """``labels`` with each node where ``single`` holds labelled 0 in its first half
    and 1 in the rest."""
    if not single.any():
        return labels
    node = np.repeat(np.arange(len(node_counts)), node_counts)
    rank = np.arange(len(labels)) - np.repeat(starts, node_counts)
    stuck = single[node]
    labels = labels.copy()
    labels[stuck] = rank[stuck] >= (node_counts[node[stuck]] // 2)
    return labels
