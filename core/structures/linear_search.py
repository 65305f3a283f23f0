"""The seed's simplest search: every triangle (or point) for every query."""

import numpy as np

from ..tree.flat_tree import FlatTree
from .search_structure import SearchStructure

# Consecutive items per leaf: bounds the temporaries, prunes nothing.
_CHUNK = 4096


class LinearSearch(SearchStructure):
    """Exhaustive search; the reference the other structures must agree with.

    Cost grows with queries times triangles, so use it for small meshes or checks.
    No options.
    """

    def _build(self, items):
        m = items.count
        leaves = -(-m // _CHUNK)
        if leaves == 1:
            tree = FlatTree(
                first_child=np.array([-1]), child_count=np.array([0]),
                item_start=np.array([0]), item_count=np.array([m]),
                level_start=np.array([0, 1]),
            )
        else:
            starts = np.arange(leaves) * _CHUNK
            tree = FlatTree(
                first_child=np.r_[1, np.full(leaves, -1)],
                child_count=np.r_[leaves, np.zeros(leaves, dtype=np.int64)],
                item_start=np.r_[0, starts],
                item_count=np.r_[m, np.minimum(starts + _CHUNK, m) - starts],
                level_start=np.array([0, 1, 1 + leaves]),
            )
        yield 1.0  # the tree, in one stage
        return tree, np.arange(m, dtype=np.int64), None

    def _fit_bounds(self, built):
        return None  # every item is a candidate

    def _lower_bound(self, px, py, pz, nodes, slack):
        return np.zeros(len(nodes), dtype=np.float32)
