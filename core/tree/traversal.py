"""The one batched traversal every query shares.

Queries descend a :class:`FlatTree` together, as (query, node) pairs, level by level:
at each level a *collector* says which pairs to keep (a lower bound within the
query's reach, or a node near enough not to be summed whole), takes the kept leaves'
items, and may tighten its reach between levels. The collectors are the result sets:
``nearest.NearestCollector`` (the nearest item, with a shrinking bound),
``within.WithinCollector`` (every item within a fixed reach) and
``measures.winding.WindingCollector`` (winding numbers, nodes whose expansion is
within the tolerance accepted whole).

A collector provides::

    joining(depth) -> bool          # pairs still join at this depth (a seeded descent)
    prune(depth, q, nodes)          # -> (q, nodes, keep mask, bounds or None)
    leaves(q, nodes, bounds)        # the kept (query, leaf) pairs
    level_done(depth, q, nodes)     # the kept inner pairs, before they expand
"""

import numpy as np

from ..kernels.vectors import gather
from .flat_tree import segment_positions

# Items evaluated per batch of (query, item) pairs: keeps temporaries in cache-sized
# blocks and memory bounded for structures with large leaves.
_ITEM_BATCH = 1 << 16
# Fanouts up to this expand by one strided write per child (binary trees, octrees).
_STRIDED_FANOUT = 8


def traverse(tree, collector, q, nodes):
    """Walk the (query, node) pairs ``q, nodes`` down ``tree`` until none is left,
    ``collector`` deciding at every level (see the module's docstring)."""
    is_leaf = tree.is_leaf
    depth = 1
    while q.size or collector.joining(depth):
        q, nodes, keep, bound = collector.prune(depth, q, nodes)
        # One mask per use instead of compressing everything first: fewer passes.
        # (Index arrays and gathers throughout: boolean indexing costs several times more.)
        leaf = gather(is_leaf, nodes)
        fresh = np.flatnonzero(keep & leaf)
        if fresh.size:
            collector.leaves(gather(q, fresh), gather(nodes, fresh), None if bound is None else gather(bound, fresh))
        inner = np.flatnonzero(keep & ~leaf)
        q, nodes = gather(q, inner), gather(nodes, inner)
        collector.level_done(depth, q, nodes)
        q, nodes = expand(q, nodes, tree)
        depth += 1


def expand(q, nodes, tree):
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


def visit_leaves(tree, items, q, leaves, normals, visit):
    """``visit(iq, pos)`` the (query, leaf-order item) pairs of the given (query, leaf)
    pairs (in any order), in batches, but the items not facing a query's normal."""
    counts = gather(tree.item_count, leaves)  # empty leaves give empty segments: nothing to visit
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
