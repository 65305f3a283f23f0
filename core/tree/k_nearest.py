"""The k nearest items to every query: the fixed-reach traversal, with a reach that
holds k items for sure.

Each query's reach is bounded first by items near it: the greedy descent gives its
leaf, and the few times k items around that leaf in leaf order (which keeps near items
together) are measured exactly; the k-th nearest item lies no farther than the k-th
nearest of them.
Every item within that reach is then found by :func:`within.within`, and each query
keeps its k nearest, and the items within rounding of the k-th.
"""

from dataclasses import replace

import numpy as np

from ..kernels.vectors import gather
from ..validation import largest_magnitude
from .nearest import descend
from .within import order_nearest_first, within

#: The items around a query's seed leaf measured for its reach, in multiples of k.
WINDOW = 4


def k_nearest(searched, block, k):
    """The ``k`` nearest items of every query of ``block`` (a :class:`QueryBlock`)
    within its ``limit_sq`` in ``searched`` (a :class:`SearchedTree`), exact, and the
    items tied with the k-th within rounding: which of them are nearest is for the
    caller's final distances to decide (an exact vertex's, correctly rounded).

    Returns
    -------
    iq : ndarray, shape (p,), int64
        The query of each pair, by query and then nearest first; ``k`` pairs a query
        or fewer, more where items tie with the k-th.
    pos : ndarray, shape (p,), int64
        The leaf-order position of its item.
    sq : ndarray, shape (p,), float64
        Their squared distance.
    """
    reach_sq = np.minimum(block.limit_sq, window_reach_sq(searched, block, k))
    iq, pos, sq = within(searched, replace(block, limit_sq=reach_sq))[:3]
    distances = np.sqrt(sq)
    by = order_nearest_first(iq, distances, gather(searched.item_ids, pos), block.count)
    iq, pos, sq, distances = (gather(a, by) for a in (iq, pos, sq, distances))
    first = np.searchsorted(iq, np.arange(block.count + 1))  # each query's first pair
    rank = np.arange(len(iq)) - gather(first, iq)
    kth = np.full(block.count, np.inf)
    full = np.flatnonzero(first[1:] - first[:-1] >= k)
    kth[full] = gather(distances, gather(first, full) + k - 1)
    # The rounding of a distance by the kernels: a few units of 2**-52 of the coordinates.
    rounding = 2.0**-40 * (searched.extent + max(largest_magnitude(c) for c in (block.px, block.py, block.pz)))
    kept = np.flatnonzero((rank < k) | (distances <= gather(kth, iq) + rounding))
    return gather(iq, kept), gather(pos, kept), gather(sq, kept)


def window_reach_sq(searched, block, k):
    """Per query, a squared distance within which ``k`` items lie for sure (inf where
    there are fewer): the k-th nearest of the ``WINDOW * k`` leaf-order items around its
    seed leaf (the farthest of k consecutive items, which span splits of the tree, put
    700 items within reach a query for k = 16 in a cloud; this, 40)."""
    items, tree = searched.items, searched.tree
    if items.count < k:
        return np.full(block.count, np.inf)
    width = min(items.count, WINDOW * k)
    leaf, _ = descend(searched, block)
    start = np.clip(gather(tree.item_start, leaf) + gather(tree.item_count, leaf) // 2 - width // 2, 0,
                    items.count - width)
    iq = np.repeat(np.arange(block.count), width)
    pos = np.repeat(start, width) + np.tile(np.arange(width), block.count)
    sq = items.squared_distances(gather(block.px, iq), gather(block.py, iq), gather(block.pz, iq), pos)
    kth = np.partition(sq.reshape(block.count, width), k - 1, axis=1)[:, k - 1]
    # Margins for the other rounding of the same distances by ``within`` (relative, and
    # absolute for a query on an item).
    scale = 1e-12 * (searched.extent + max(largest_magnitude(c) for c in (block.px, block.py, block.pz)))
    return kth * (1.0 + 1e-9) + scale * scale
