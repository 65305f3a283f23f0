"""Every item within a fixed reach of each query: the traversal with a bound that
never tightens."""

import numpy as np

from ..kernels.vectors import gather
from .traversal import traverse, visit_leaves


def within(searched, block):
    """Every (query, item) pair of ``block`` (a :class:`QueryBlock`) within each query's
    ``limit_sq`` in ``searched`` (a :class:`SearchedTree`), exact.

    A (query, node) pair is dropped when the node lies beyond the query's limit, the
    items of the leaves kept are screened in float32 and the pairs that may lie within
    the limit are measured exactly.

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
    collector = WithinCollector(searched, block)
    traverse(searched.tree, collector, np.arange(block.count, dtype=np.int64), np.zeros(block.count, dtype=np.int64))
    return collector.result()


class WithinCollector:
    """The traversal's result set for :func:`within`: the pairs found, block by block."""

    def __init__(self, searched, block):
        self.searched, self.block = searched, block
        # The screened distance of an item within the limit is within the error of its own;
        # the second error covers the rounding of the sum.
        self.reach = None if block.screen_error is None else np.sqrt(block.limit_sq) + 2 * block.screen_error
        self.found = []

    def joining(self, depth):
        return False

    def prune(self, depth, q, nodes):
        return q, nodes, self.block.bounds(self.searched, q, nodes) <= gather(self.block.limit_sq, q), None

    def leaves(self, q, nodes, bound):
        visit_leaves(self.searched.tree, self.searched.items, q, nodes, None, self._measure)

    def level_done(self, depth, q, nodes):
        pass

    def result(self):
        """The pairs found (see :func:`within`)."""
        if not self.found:
            rows = np.empty((3, 0)) if self.searched.items.is_mesh else None
            return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty(0), rows, rows
        iq, pos, sq, closest, weights = zip(*self.found)
        return (np.concatenate(iq), np.concatenate(pos), np.concatenate(sq),
                *(None if rows[0] is None else np.concatenate(rows, axis=1) for rows in (closest, weights)))

    def _measure(self, iq, pos):
        items, block = self.searched.items, self.block
        if self.reach is not None:
            bx, by, bz = block.coords32
            may = np.flatnonzero(items.screen_distances(gather(bx, iq), gather(by, iq), gather(bz, iq), pos)
                                 <= gather(self.reach, iq))
            iq, pos = gather(iq, may), gather(pos, may)
        # The closest points with the exact distances: measured once.
        closest, weights, sq = items.closest(gather(block.px, iq), gather(block.py, iq), gather(block.pz, iq), pos)[:3]
        inside = np.flatnonzero(sq <= gather(block.limit_sq, iq))
        self.found.append((gather(iq, inside), gather(pos, inside), gather(sq, inside),
                           *(None if rows is None else gather(rows, inside, axis=1) for rows in (closest, weights))))


def order_by_query(query, count, first=None):
    """A stable order of pairs (after ``first``, an order of them) by their ``query``
    in ``0..count-1``: by radix where the queries fit 16 bits."""
    key = query if first is None else gather(query, first)
    by = np.argsort(key.astype(np.uint16 if count <= 1 << 16 else np.int64), kind="stable")
    return by if first is None else gather(first, by)


def order_nearest_first(query, distances, ids, count):
    """The order of (query, item) pairs by query (``0..count-1``), then distance, then
    id: by distance, then stably by query, and the runs of equal distances by id: a
    third of the time of ``np.lexsort`` on the three."""
    by = order_by_query(query, count, np.argsort(distances))  # ties are ordered below
    q, d = gather(query, by), gather(distances, by)
    tied = (q[1:] == q[:-1]) & (d[1:] == d[:-1])
    if tied.any():
        run = np.cumsum(np.concatenate([[True], ~tied]))  # a label per run of equal (query, distance)
        at = np.flatnonzero(np.concatenate([[False], tied]) | np.concatenate([tied, [False]]))
        by[at] = gather(by, gather(at, np.lexsort((gather(ids, gather(by, at)), gather(run, at)))))
    return by
