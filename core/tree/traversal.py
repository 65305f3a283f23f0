"""Flat trees and the one batched traversal every search structure shares.

A :class:`FlatTree` stores nodes breadth-first in flat arrays: the children of a node
are contiguous, every node owns a contiguous range of items (in leaf order), and the
nodes of depth ``d`` are ``level_start[d]:level_start[d + 1]``. A structure is then a
builder (which items go to which child) plus a lower bound on the distance from a
point to anything under a node; :func:`nearest` (and :func:`within` for every item
within reach) does the rest for all of them.
"""

from functools import partial

import numpy as np

from ..kernels.vectors import gather
from .flat_tree import segment_positions

_NO_ITEM = np.iinfo(np.int64).max


# Items evaluated per batch of (query, item) pairs: keeps temporaries in cache-sized
# blocks and memory bounded for structures with large leaves.
_ITEM_BATCH = 1 << 16


# Queries traversed together: fewer, longer numpy calls. 8192 made queries near the
# surface 5-10% faster than 4096 at 1k-1M triangles, and far from it -2% to +12% (noisy);
# 12288 and 16384 gained no more.
QUERY_BLOCK = 8192


# Fanouts up to this expand by one strided write per child (binary trees, octrees).
_STRIDED_FANOUT = 8


# Every this many levels, each query's upper bound is tightened from the anchor points
# of the nodes it keeps. Anchors made queries at 1M triangles 9-14% faster than two
# re-seeding descents did; since the traversal starts below the seed path, every second
# level is 1-6% faster far from the surface than every third, and within 2% near it.
ANCHOR_EVERY = 2


# Leaves kept by the traversal wait until there are this many (query, leaf) pairs per
# query: fewer, longer batches; near the surface 3-7% faster than visiting every level's.
LEAF_WAIT = 2


def nearest(tree, items, item_ids, lower_bound, px, py, pz, limit_sq, normals=None, seed_side=None, bound_coords=None,
            anchors=None, screen_error=None):
    """Nearest item to every query point, exact, by batched best-first pruning.

    Parameters
    ----------
    tree : FlatTree
    items : TriangleItems or PointItems
        Items in leaf order.
    item_ids : ndarray, shape (m,), int64
        Original id of each leaf-order item (ties resolve to the lowest id).
    lower_bound : callable
        ``lower_bound(px, py, pz, nodes) -> squared lower bounds``, 1D arrays.
    px, py, pz : ndarray, shape (n,), float64
        Query coordinates in the structure's frame.
    limit_sq : ndarray, shape (n,), float64
        Squared distance limit per query; farther items are ignored.
    normals : tuple of three ndarrays, shape (n,), optional
        Query normals; only items facing the same way count (see ``items.facing``).
    bound_coords : tuple of three ndarrays, optional
        The query coordinates handed to ``lower_bound`` and ``seed_side`` (for
        example float32 copies); default ``(px, py, pz)``.
    seed_side : callable, optional
        ``seed_side(px, py, pz, nodes) -> bool`` picks the child the seeding descent
        follows, True for the second (the query's own side of a split; binary trees
        only); by default the child with the smallest lower bound.
    anchors : tuple ``(positions, points)``, optional
        Per node, the leaf-order position of one item beneath it, shape (k,), int64,
        and a point on that item, shape (3, k), float64 (see :func:`node_anchors`).
        The distance to a point on any item bounds the nearest distance from above,
        so every ``ANCHOR_EVERY`` levels the nodes a query keeps tighten its pruning
        bound without testing their items: far from the surface that prunes much of
        what a single seed leaf cannot.
    screen_error : float, optional
        A bound on the error of ``items.screen_distances`` for ``bound_coords`` (float32);
        then items are screened by those first, the screened distances bound the
        pruning, and only the items that may be nearest are measured exactly, once,
        after the traversal (see :class:`_Screen`).

    Returns
    -------
    best_sq : ndarray, shape (n,), float64
        Squared distance to the nearest item, or ``limit_sq`` where none lies within it.
    best_id : ndarray, shape (n,), int64
        Original id of the nearest item (lowest id among exact ties), -1 where none.
    """
    if seed_side is not None and tree.depth > 0 and tree.fanout != 2:
        raise ValueError("seed_side needs a binary tree (every inner node with two children)")
    n = len(px)
    best_sq = limit_sq.astype(np.float64, copy=True)
    best_id = np.full(n, _NO_ITEM, dtype=np.int64)
    state = (best_sq, best_id)
    is_leaf = tree.child_count == 0
    bx, by, bz = bound_coords if bound_coords is not None else (px, py, pz)
    screen = None if screen_error is None else _Screen(bx, by, bz, screen_error, best_sq)

    # Seed every query with a good upper bound: descend to the leaf whose key is
    # smallest at each step and test that leaf, so that pruning starts at once.
    if screen is not None:
        visit = partial(screen.add, items)
    else:
        visit = partial(_measure, items, item_ids, px=px, py=py, pz=pz, state=state)
    guide = ("side", seed_side) if seed_side is not None else ("key", lower_bound)
    seed, passed = _descend(tree, is_leaf, n, guide, bx, by, bz)
    _visit_leaves(tree, items, np.arange(n, dtype=np.int64), seed, normals, visit)
    # What pairs are pruned against: the best found, or less where an anchor is nearer.
    prune_sq = _found_sq(state, screen).copy()

    # Breadth-first over (query, node) pairs, level by level, pruned by the lower bound.
    # The nodes on the way down to the seed are kept without a test: each level takes
    # the children the descent passed by at that depth instead of their parent's children.
    q = nodes = np.empty(0, dtype=np.int64)
    leaves, waiting = [], 0
    depth = 1
    while q.size or depth <= len(passed):
        bound = None
        if depth <= len(passed):
            joining, joining_nodes, joining_bound = passed[depth - 1]
            if joining_bound is not None:  # the descent's keys are these lower bounds
                bound = np.concatenate([lower_bound(gather(bx, q), gather(by, q), gather(bz, q), nodes), joining_bound])
            q, nodes = np.concatenate([q, joining]), np.concatenate([nodes, joining_nodes])
        if bound is None:
            bound = lower_bound(gather(bx, q), gather(by, q), gather(bz, q), nodes)
        keep = bound <= gather(prune_sq, q)
        # One mask per use instead of compressing everything first: fewer passes.
        # (Index arrays and gathers throughout: boolean indexing costs several times more.)
        leaf = gather(is_leaf, nodes)
        fresh = np.flatnonzero(keep & leaf)
        if fresh.size:
            leaves.append((gather(q, fresh), gather(nodes, fresh), gather(bound, fresh)))
            waiting += fresh.size
        inner = np.flatnonzero(keep & ~leaf)
        q, nodes = gather(q, inner), gather(nodes, inner)
        if leaves and (waiting >= LEAF_WAIT * n or not (q.size or depth < len(passed))):
            _visit_waiting_leaves(tree, items, leaves, prune_sq, normals, visit, state, screen)
            leaves, waiting = [], 0
        if anchors is not None and depth % ANCHOR_EVERY == 0 and q.size:
            _tighten_by_anchors(items, anchors, q, nodes, px, py, pz, normals, prune_sq)
        q, nodes = _expand(q, nodes, tree)
        depth += 1
    if screen is not None:
        screen.measure(items, item_ids, px, py, pz, state)
    return best_sq, np.where(best_id == _NO_ITEM, -1, best_id)


def within(tree, items, lower_bound, px, py, pz, limit_sq, bound_coords, screen_error=None):
    """Every (query, item) pair within each query's distance limit, exact.

    The traversal of :func:`nearest` with a bound that never tightens: a (query, node)
    pair is dropped when the node lies beyond the query's limit, the items of the
    leaves kept are screened in float32 (with ``screen_error``) and the pairs that may
    lie within the limit are measured exactly.

    Parameters
    ----------
    tree, items, lower_bound, px, py, pz, limit_sq, bound_coords, screen_error
        As for :func:`nearest` (``bound_coords`` required).

    Returns
    -------
    iq : ndarray, shape (k,), int64
        The query of each pair.
    pos : ndarray, shape (k,), int64
        The leaf-order position of its item.
    sq : ndarray, shape (k,), float64
        Their squared distance, at most the query's ``limit_sq``.
    closest, weights : ndarray, shape (3, k), float64, or None
        Triangles: the closest point on each (local coordinates) and its barycentric
        weights (corners in input order); None for points.
    """
    bx, by, bz = bound_coords
    is_leaf = tree.child_count == 0
    # The screened distance of an item within the limit is within the error of its own;
    # the second error covers the rounding of the sum.
    reach = None if screen_error is None else np.sqrt(limit_sq) + 2 * screen_error
    found = []

    def measure(iq, pos):
        if reach is not None:
            may = np.flatnonzero(items.screen_distances(gather(bx, iq), gather(by, iq), gather(bz, iq), pos)
                                 <= gather(reach, iq))
            iq, pos = gather(iq, may), gather(pos, may)
        # The closest points with the exact distances: measured once.
        closest, weights, sq = items.closest(gather(px, iq), gather(py, iq), gather(pz, iq), pos)[:3]
        inside = np.flatnonzero(sq <= gather(limit_sq, iq))
        found.append((gather(iq, inside), gather(pos, inside), gather(sq, inside),
                      *(None if rows is None else gather(rows, inside, axis=1) for rows in (closest, weights))))

    q = np.arange(len(px), dtype=np.int64)
    nodes = np.zeros(len(px), dtype=np.int64)
    while q.size:
        keep = lower_bound(gather(bx, q), gather(by, q), gather(bz, q), nodes) <= gather(limit_sq, q)
        leaf = gather(is_leaf, nodes)
        fresh = np.flatnonzero(keep & leaf)
        if fresh.size:
            _visit_leaves(tree, items, gather(q, fresh), gather(nodes, fresh), None, measure)
        inner = np.flatnonzero(keep & ~leaf)
        q, nodes = _expand(gather(q, inner), gather(nodes, inner), tree)
    if not found:
        rows = np.empty((3, 0)) if items.is_mesh else None
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty(0), rows, rows
    iq, pos, sq, closest, weights = zip(*found)
    return (np.concatenate(iq), np.concatenate(pos), np.concatenate(sq),
            *(None if rows[0] is None else np.concatenate(rows, axis=1) for rows in (closest, weights)))


def node_anchors(tree, items):
    """Anchors for :func:`nearest`: each node's middle item and a point on it."""
    positions = np.minimum(tree.item_start + tree.item_count // 2, max(items.count - 1, 0))
    return positions, items.points_on(positions)


def _tighten_by_anchors(items, anchors, q, nodes, px, py, pz, normals, prune_sq):
    """Lower ``prune_sq`` to the squared distance from each query to its nearest anchor
    among the (query, node) pairs."""
    positions, points = anchors
    a = gather(points, nodes, axis=1)
    dx, dy, dz = gather(px, q) - a[0], gather(py, q) - a[1], gather(pz, q) - a[2]
    sq = dx * dx + dy * dy + dz * dz
    if normals is not None:  # only an item the query may match bounds its distance
        sq[~items.facing(gather(positions, nodes), *(gather(c, q) for c in normals))] = np.inf
    # The margin covers the rounding of the squared distance (a few units in the last place).
    sq *= 1.0 + 1e-12
    np.minimum.at(prune_sq, q, sq)


def _first_minimum(q, values, count):
    """Index of the first smallest value among the pairs of each ``q`` in ``0..count-1``."""
    smallest = np.full(count, np.inf, dtype=values.dtype)
    np.minimum.at(smallest, q, values)
    at_min = np.flatnonzero(values == gather(smallest, q))
    first = np.full(count, len(values), dtype=np.int64)
    np.minimum.at(first, gather(q, at_min), at_min)
    return first


def _descend(tree, is_leaf, n, guide, px, py, pz):
    """Greedy descent of every query from the root to a leaf, one child per step.

    ``guide`` is either ``("side", f)`` with ``f(px, py, pz, nodes) -> bool`` choosing
    directly (binary trees: True for the second child), or ``("key", f)`` with ``f``
    scoring each child (the smallest wins).

    Returns the leaf of every query and, per depth from 1 down, the ``(query, node,
    score)`` of the children it passed by at that depth (``score`` None when the guide
    chose directly): their subtrees and the leaf hold every item exactly once.
    """
    kind, function = guide
    node = np.zeros(n, dtype=np.int64)
    inner = np.arange(n) if not is_leaf[0] else np.empty(0, dtype=np.int64)
    passed = []
    while inner.size:
        parents = gather(node, inner)
        if kind == "side":  # binary trees: the child passed by is the other one
            # Until the first query reaches its leaf, every query descends: no gathers.
            coords = (px, py, pz) if len(inner) == n else (gather(c, inner) for c in (px, py, pz))
            second = function(*coords, parents)
            first = gather(tree.first_child, parents)
            chosen = first + second
            passed.append((inner, first + 1 - second, None))
        else:
            at, children = _expand(np.arange(len(inner)), parents, tree)
            qq = gather(inner, at)
            score = function(gather(px, qq), gather(py, qq), gather(pz, qq), children)
            picked = _first_minimum(at, score, len(inner))
            chosen = gather(children, picked)
            other = np.ones(len(children), dtype=bool)
            other[picked] = False
            other = np.flatnonzero(other)
            passed.append((gather(qq, other), gather(children, other), gather(score, other)))
        node[inner] = chosen
        inner = inner[~gather(is_leaf, chosen)]
    return node, passed


def _expand(q, nodes, tree):
    """Replace each (query, node) pair by its (query, child) pairs, query order kept."""
    fanout = tree.fanout
    if fanout:
        # Every inner node has the same number of children: no per-pair counts needed.
        first = gather(tree.first_child, nodes)
        if fanout <= _STRIDED_FANOUT:
            # One strided write per child: several times faster than stacking, broadcasting
            # to (n, fanout) or np.repeat with a constant count.
            queries = np.empty(len(q) * fanout, dtype=q.dtype)
            children = np.empty(len(q) * fanout, dtype=first.dtype)
            for k in range(fanout):
                queries[k::fanout] = q
                np.add(first, k, out=children[k::fanout])
            return queries, children
        # A root over every item or leaf (the linear searches).
        return np.repeat(q, fanout), (first[:, None] + np.arange(fanout)).ravel()
    counts = gather(tree.child_count, nodes)
    return np.repeat(q, counts), segment_positions(gather(tree.first_child, nodes), counts)


def _visit_waiting_leaves(tree, items, leaves, prune_sq, normals, visit, state, screen):
    """Visit the ``(query, leaf, lower bound)`` pairs the traversal kept, in one batch,
    but the ones that the bounds found since have pruned; then tighten ``prune_sq``."""
    if len(leaves) == 1:  # kept against the current bounds: nothing to drop or join
        q, nodes, _ = leaves[0]
    else:
        q, nodes, bound = (np.concatenate(column) for column in zip(*leaves))
        still = np.flatnonzero(bound <= gather(prune_sq, q))
        q, nodes = gather(q, still), gather(nodes, still)
    _visit_leaves(tree, items, q, nodes, normals, visit)
    np.minimum(prune_sq, _found_sq(state, screen), out=prune_sq)


def _found_sq(state, screen):
    """Squared upper bounds on each query's nearest distance from the items visited."""
    return state[0] if screen is None else np.minimum(state[0], screen.upper_sq())


def _visit_leaves(tree, items, q, leaves, normals, visit):
    """``visit(iq, pos)`` the (query, leaf-order item) pairs of the given (query, leaf)
    pairs (in any order), in batches, but the items not facing a query's normal."""
    counts = gather(tree.item_count, leaves)
    if not counts.all():  # empty leaves would give zero-length segments below
        q, leaves, counts = q[counts > 0], leaves[counts > 0], counts[counts > 0]
    ends = np.cumsum(counts)
    cut = 0
    while cut < len(q):
        stop = int(np.searchsorted(ends, ends[cut - 1] + _ITEM_BATCH if cut else _ITEM_BATCH, side="right"))
        stop = max(stop, cut + 1)
        qs, ls, cs = q[cut:stop], leaves[cut:stop], counts[cut:stop]
        cut = stop
        iq = np.repeat(qs, cs)
        pos = segment_positions(gather(tree.item_start, ls), cs)
        if normals is not None:
            facing = np.flatnonzero(items.facing(pos, *(gather(n, iq) for n in normals)))
            iq, pos = gather(iq, facing), gather(pos, facing)
        if iq.size:
            visit(iq, pos)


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

    def measure(self, items, item_ids, px, py, pz, state):
        """Fold the exact distances of the kept pairs that may still be nearest into ``state``."""
        if not self._kept:
            return
        iq, pos, _ = self._within_reach(*(np.concatenate(column) for column in zip(*self._kept)))
        if iq.size:
            _measure(items, item_ids, iq, pos, px, py, pz, state)

    def _within_reach(self, iq, pos, distance):
        # Some item lies within the smallest screened distance plus the error (or within
        # the limit). An item's screened distance is within the error of its own, so the
        # nearest has one within that reach plus the error; the second error is margin
        # for the rounding of these sums and of the square root.
        reach = np.minimum(self._smallest + self._error, self._limit) + 2 * self._error
        may = np.flatnonzero(distance <= gather(reach, iq))
        return gather(iq, may), gather(pos, may), gather(distance, may)


def _measure(items, item_ids, iq, pos, px, py, pz, state):
    """Fold the exact distances from queries ``iq`` to items ``pos`` into the best."""
    _keep_best(iq, pos, items.squared_distances(gather(px, iq), gather(py, iq), gather(pz, iq), pos), item_ids, state)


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
