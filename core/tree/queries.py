"""What a traversal takes: the searched tree and a block of queries.

Both are small records made once per block, so that the traversal and its collectors
read named fields instead of a dozen positional arguments.
"""

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ..kernels.vectors import gather
from ..validation import largest_magnitude

# Queries traversed together: fewer, longer numpy calls. 8192 made queries near the
# surface 5-10% faster than 4096 at 1k-1M triangles, and far from it -2% to +12% (noisy);
# 12288 and 16384 gained no more.
QUERY_BLOCK = 8192


@dataclass(frozen=True)
class SearchedTree:
    """A structure's tree and items, as the traversal sees them.

    Attributes
    ----------
    tree : FlatTree
    items : TriangleItems or PointItems
        Items in leaf order, in the structure's frame.
    item_ids : ndarray, shape (m,), int64
        Input index of each leaf-order item (ties resolve to the lowest).
    lower_bound : callable
        ``lower_bound(px, py, pz, nodes, slack) -> squared lower bounds``: float32
        query coordinates, the bound holding after ``slack`` is taken from every
        distance computed from them.
    extent : float
        The largest coordinate magnitude of the items (for the float32 error bounds).
    seed_side : callable, optional
        ``seed_side(px, py, pz, nodes) -> bool`` picks the child the seeding descent
        follows, True for the second (the query's own side of a split; binary trees
        only); by default the child with the smallest lower bound.
    anchors : tuple ``(positions, points)``, optional
        Per node, the leaf-order position of one item beneath it, shape (k,), int64,
        and a point on that item, shape (3, k), float64 (see ``nearest.node_anchors``).
    """

    tree: object
    items: object
    item_ids: np.ndarray
    lower_bound: Callable
    extent: float
    seed_side: Optional[Callable] = None
    anchors: Optional[tuple] = None


@dataclass(frozen=True)
class QueryBlock:
    """Queries searched together, in the structure's frame.

    Attributes
    ----------
    px, py, pz : ndarray, shape (n,), float64
        Query coordinates.
    limit_sq : ndarray, shape (n,), float64
        Squared distance limit per query (inclusive); farther items are ignored.
    coords32 : tuple of three ndarrays, shape (n,), float32
        The coordinates the bounds and the float32 screening read.
    slack : float
        What the lower bounds take from every distance for float32's rounding.
    screen_error : float or None
        A bound on the error of ``items.screen_distances`` for ``coords32``; None where
        items are measured exactly at once (point clouds).
    normals : tuple of three ndarrays, shape (n,), optional
        Query directions: only items facing the same way count (see ``items.facing``).
    """

    px: np.ndarray
    py: np.ndarray
    pz: np.ndarray
    limit_sq: np.ndarray
    coords32: tuple
    slack: float
    screen_error: Optional[float]
    normals: Optional[tuple] = None

    @classmethod
    def of(cls, searched, px, py, pz, limit_sq, normals=None):
        """The block of queries at ``px, py, pz``, with the slack and screening error
        that cover float32's rounding for these points and ``searched``'s items."""
        point_bound = max(largest_magnitude(c) for c in (px, py, pz))
        return cls(px, py, pz, limit_sq, coords32=tuple(c.astype(np.float32) for c in (px, py, pz)),
                   slack=4e-6 * (point_bound + searched.extent),
                   screen_error=searched.items.screen_error(point_bound, searched.extent), normals=normals)

    @property
    def count(self):
        return len(self.px)

    def bounds(self, searched, q, nodes):
        """Squared lower bounds from queries ``q`` to ``nodes``."""
        bx, by, bz = self.coords32
        return searched.lower_bound(gather(bx, q), gather(by, q), gather(bz, q), nodes, self.slack)
