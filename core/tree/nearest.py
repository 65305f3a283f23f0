"""The nearest item to every query: the traversal with a bound that shrinks.

Each query is first seeded by a greedy descent to one leaf, whose items give an upper
bound at once; the traversal then keeps the (query, node) pairs whose lower bound is
within it, tightens it every other level from anchor points on the nodes kept, and
visits the leaves kept in batches. Items are screened in float32 first and only the
ones that may be nearest are measured exactly, once, at the end.
"""

from functools import partial

import numpy as np

from ..kernels.vectors import gather
from .traversal import expand, traverse, visit_leaves

_NO_ITEM = np.iinfo(np.int64).max
# Every this many levels, each query's upper bound is tightened from the anchor points
# of the nodes it keeps. Anchors made queries at 1M triangles 9-14% faster than two
# re-seeding descents did; since the traversal starts below the seed path, every second
# level is 1-6% faster far from the surface than every third, and within 2% near it.
ANCHOR_EVERY = 2
# Leaves kept by the traversal wait until there are this many (query, leaf) pairs per
# query: fewer, longer batches; near the surface 3-7% faster than visiting every level's.
LEAF_WAIT = 2


def nearest(searched, block):
    """Nearest item to every query of ``block`` (a :class:`QueryBlock`) in ``searched``
    (a :class:`SearchedTree`), exact.

    Returns
    -------
    best_sq : ndarray, shape (n,), float64
        Squared distance to the nearest item, or ``limit_sq`` where none lies within it.
    best_id : ndarray, shape (n,), int64
        Input index of the nearest item (lowest among exact ties), -1 where none.
    """
    tree = searched.tree
    if searched.seed_side is not None and tree.depth > 0 and tree.fanout != 2:
        raise ValueError("seed_side needs a binary tree (every inner node with two children)")
    collector = NearestCollector(searched, block)
    empty = np.empty(0, dtype=np.int64)
    traverse(tree, collector, empty, empty)
    return collector.result()


class NearestCollector:
    """The traversal's result set for :func:`nearest`: the best distance and item per
    query so far, and the bound pairs are pruned against (the best found, or less
    where an anchor is nearer)."""

    def __init__(self, searched, block):
        self.searched, self.block = searched, block
        n = block.count
        self.best_sq = block.limit_sq.astype(np.float64, copy=True)
        self.best_id = np.full(n, _NO_ITEM, dtype=np.int64)
        bx, by, bz = block.coords32
        self.screen = None if block.screen_error is None else _Screen(bx, by, bz, block.screen_error, self.best_sq)
        if self.screen is not None:
            self.visit = partial(self.screen.add, searched.items)
        else:
            self.visit = partial(_measure, searched, block, state=(self.best_sq, self.best_id))
        # Seed every query with a good upper bound: descend to the leaf whose key is
        # smallest at each step and test that leaf, so that pruning starts at once.
        seed, self.passed = descend(searched, block)
        visit_leaves(searched.tree, searched.items, np.arange(n, dtype=np.int64), seed, block.normals, self.visit)
        self.prune_sq = self._found_sq().copy()
        self.waiting, self.waiting_count = [], 0

    def joining(self, depth):
        # The nodes on the way down to the seed are kept without a test: each level takes
        # the children the descent passed by at that depth instead of their parent's children.
        return depth <= len(self.passed)

    def prune(self, depth, q, nodes):
        bound = None
        if depth <= len(self.passed):
            joining, joining_nodes, joining_bound = self.passed[depth - 1]
            if joining_bound is not None:  # the descent's keys are these lower bounds
                bound = np.concatenate([self.block.bounds(self.searched, q, nodes), joining_bound])
            q, nodes = np.concatenate([q, joining]), np.concatenate([nodes, joining_nodes])
        if bound is None:
            bound = self.block.bounds(self.searched, q, nodes)
        return q, nodes, bound <= gather(self.prune_sq, q), bound

    def leaves(self, q, nodes, bound):
        self.waiting.append((q, nodes, bound))
        self.waiting_count += q.size

    def level_done(self, depth, q, nodes):
        if self.waiting and (self.waiting_count >= LEAF_WAIT * self.block.count or not (q.size or depth < len(self.passed))):
            self._visit_waiting_leaves()
        if self.searched.anchors is not None and depth % ANCHOR_EVERY == 0 and q.size:
            self._tighten_by_anchors(q, nodes)

    def result(self):
        """``(best_sq, best_id)`` once the traversal is done (see :func:`nearest`)."""
        if self.screen is not None:
            self.screen.measure(self.searched, self.block, (self.best_sq, self.best_id))
        return self.best_sq, np.where(self.best_id == _NO_ITEM, -1, self.best_id)

    def _visit_waiting_leaves(self):
        """Visit the waiting ``(query, leaf, lower bound)`` pairs in one batch, but the
        ones that the bounds found since have pruned; then tighten ``prune_sq``."""
        if len(self.waiting) == 1:  # kept against the current bounds: nothing to drop or join
            q, nodes, _ = self.waiting[0]
        else:
            q, nodes, bound = (np.concatenate(column) for column in zip(*self.waiting))
            still = np.flatnonzero(bound <= gather(self.prune_sq, q))
            q, nodes = gather(q, still), gather(nodes, still)
        visit_leaves(self.searched.tree, self.searched.items, q, nodes, self.block.normals, self.visit)
        np.minimum(self.prune_sq, self._found_sq(), out=self.prune_sq)
        self.waiting, self.waiting_count = [], 0

    def _found_sq(self):
        """Squared upper bounds on each query's nearest distance from the items visited."""
        return self.best_sq if self.screen is None else np.minimum(self.best_sq, self.screen.upper_sq())

    def _tighten_by_anchors(self, q, nodes):
        """Lower ``prune_sq`` to the squared distance from each query to its nearest
        anchor among the (query, node) pairs."""
        positions, points = self.searched.anchors
        block = self.block
        a = gather(points, nodes, axis=1)
        dx, dy, dz = gather(block.px, q) - a[0], gather(block.py, q) - a[1], gather(block.pz, q) - a[2]
        sq = dx * dx + dy * dy + dz * dz
        if block.normals is not None:  # only an item the query may match bounds its distance
            sq[~self.searched.items.facing(gather(positions, nodes), *(gather(c, q) for c in block.normals))] = np.inf
        # The margin covers the rounding of the squared distance (a few units in the last place).
        sq *= 1.0 + 1e-12
        np.minimum.at(self.prune_sq, q, sq)


def node_anchors(tree, items):
    """Anchors for :func:`nearest`: each node's middle item and a point on it."""
    positions = np.minimum(tree.item_start + tree.item_count // 2, max(items.count - 1, 0))
    return positions, items.points_on(positions)


def _first_minimum(q, values, count):
    """Index of the first smallest value among the pairs of each ``q`` in ``0..count-1``."""
    smallest = np.full(count, np.inf, dtype=values.dtype)
    np.minimum.at(smallest, q, values)
    at_min = np.flatnonzero(values == gather(smallest, q))
    first = np.full(count, len(values), dtype=np.int64)
    np.minimum.at(first, gather(q, at_min), at_min)
    return first


def descend(searched, block):
    """Greedy descent of every query from the root to a leaf, one child per step: the
    query's own side of each split where the structure says it (``seed_side``), else
    the child with the smallest lower bound.

    Returns the leaf of every query and, per depth from 1 down, the ``(query, node,
    lower bound)`` of the children it passed by at that depth (the bound None when
    chosen by side): their subtrees and the leaf hold every item exactly once.
    """
    tree, n = searched.tree, block.count
    step = _step_by_side if searched.seed_side is not None else _step_by_bound
    node = np.zeros(n, dtype=np.int64)
    inner = np.arange(n) if not tree.is_leaf[0] else np.empty(0, dtype=np.int64)
    passed = []
    while inner.size:
        chosen, passed_by = step(searched, block, inner, gather(node, inner))
        passed.append(passed_by)
        node[inner] = chosen
        inner = inner[~gather(tree.is_leaf, chosen)]
    return node, passed


def _step_by_side(searched, block, inner, parents):
    """One step of :func:`descend` in a binary tree: the child passed by is the other one."""
    # Until the first query reaches its leaf, every query descends: no gathers.
    coords = block.coords32 if len(inner) == block.count else (gather(c, inner) for c in block.coords32)
    second = searched.seed_side(*coords, parents)
    first = gather(searched.tree.first_child, parents)
    return first + second, (inner, first + 1 - second, None)


def _step_by_bound(searched, block, inner, parents):
    """One step of :func:`descend` to the child with the smallest lower bound."""
    at, children = expand(np.arange(len(inner)), parents, searched.tree)
    qq = gather(inner, at)
    score = block.bounds(searched, qq, children)
    picked = _first_minimum(at, score, len(inner))
    other = np.ones(len(children), dtype=bool)
    other[picked] = False
    other = np.flatnonzero(other)
    return gather(children, picked), (gather(qq, other), gather(children, other), gather(score, other))


class _Screen:
    """The float32 first pass of :func:`nearest`: screens (query, item) pairs, keeps
    the ones that may hold a query's nearest item, and measures those exactly once, at
    the end: one call per block of queries instead of one per visit (13 against 41-100
    for 100k queries at 4k-62k triangles), with a fifth fewer pairs, made queries 3-4%
    faster."""

    def __init__(self, bx, by, bz, error, limit_sq):
        self._coords, self._error = (bx, by, bz), error
        self._limit = np.sqrt(limit_sq)
        self._smallest = np.full(len(bx), np.inf, dtype=bx.dtype)  # per query, so far
        self._kept = []

    def add(self, items, iq, pos):
        distance = items.screen_distances(*(gather(c, iq) for c in self._coords), pos)
        # ufunc.at folds pairs in any order into per-query values, faster than reduceat
        # over the short runs of each query.
        np.minimum.at(self._smallest, iq, distance)
        self._kept.append(self._within_reach(iq, pos, distance))

    def upper_sq(self):
        """Squared upper bounds on each query's nearest distance, from the screening."""
        upper = self._smallest.astype(np.float64) + self._error
        return upper * upper * (1.0 + 1e-12)  # the margin covers the square's rounding

    def measure(self, searched, block, state):
        """Fold the exact distances of the kept pairs that may still be nearest into ``state``."""
        if not self._kept:
            return
        iq, pos, _ = self._within_reach(*(np.concatenate(column) for column in zip(*self._kept)))
        if iq.size:
            _measure(searched, block, iq, pos, state)

    def _within_reach(self, iq, pos, distance):
        # Some item lies within the smallest screened distance plus the error (or within
        # the limit). An item's screened distance is within the error of its own, so the
        # nearest has one within that reach plus the error; the second error is margin
        # for the rounding of these sums and of the square root.
        reach = np.minimum(self._smallest + self._error, self._limit) + 2 * self._error
        may = np.flatnonzero(distance <= gather(reach, iq))
        return gather(iq, may), gather(pos, may), gather(distance, may)


def _measure(searched, block, iq, pos, state):
    """Fold the exact distances from queries ``iq`` to items ``pos`` into the best."""
    sq = searched.items.squared_distances(gather(block.px, iq), gather(block.py, iq), gather(block.pz, iq), pos)
    _keep_best(iq, pos, sq, searched.item_ids, state)


def _keep_best(iq, pos, sq, item_ids, state):
    """Fold the distances ``sq`` from queries ``iq`` to items ``pos`` into the best."""
    best_sq, best_id = state
    before = gather(best_sq, iq)
    np.minimum.at(best_sq, iq, sq)
    after = gather(best_sq, iq)
    # A query whose distance dropped forgets its item; then the lowest id among the
    # items at its best distance wins (ties with the limit count: it is inclusive, but
    # an infinite distance never does).
    best_id[gather(iq, np.flatnonzero(after < before))] = _NO_ITEM
    at = np.flatnonzero((sq == after) & (sq < np.inf))
    np.minimum.at(best_id, gather(iq, at), gather(item_ids, gather(pos, at)))
