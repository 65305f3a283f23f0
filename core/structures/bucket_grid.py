"""The seed's bucket grid ("simple spatial sort"): a uniform grid of cells."""

from __future__ import annotations

import numpy as np

from ..kernels.boxes import box_table, squared_box_distance
from ..kernels.morton import MORTON_BITS, morton_codes
from ..kernels.vectors import gather
from ..tree.flat_tree import FlatTree, run_starts
from .search_structure import SearchStructure

_MAX_LEVEL = MORTON_BITS  # finest grid: 1024 cells along the longest side, as the codes


class BucketGrid(SearchStructure):
    """Uniform grid of cubic cells (buckets), searched coarse to fine.

    Each item goes to the cell holding its sort point (triangle centroid or cloud
    point). Every occupied cell keeps the tight box of all corners of its items, the
    exact lower bound the search prunes with. Cells are visited through a pyramid of
    coarser grids (each cell of one grid is 2 x 2 x 2 cells of the next), so a query
    touches the cells near it rather than every cell.

    Parameters
    ----------
    bucket_size : float, default 4
        Mean number of items per occupied cell the resolution is chosen for.
    resolution : int, optional
        Cells along the longest side of the bounding box, rounded up to a power of
        two (at most 1024); overrides ``bucket_size``.
    """

    defaults = {"bucket_size": 4, "resolution": None}
    leaf_option = "bucket_size"

    def _check_options(self):
        size = self.options["bucket_size"]
        if isinstance(size, bool) or not isinstance(size, (int, float, np.integer, np.floating)) or not size > 0:
            raise ValueError(f"bucket_size must be a number > 0; got {size!r}")
        res = self.options["resolution"]
        if res is not None and (isinstance(res, bool) or not isinstance(res, (int, np.integer)) or not 1 <= res <= 1024):
            raise ValueError(f"resolution must be a whole number from 1 to 1024, or None; got {res!r}")

    def _build(self, items):
        # Rows x, y, z of every corner: long 1D arrays, several times faster than (m, 3).
        corners = items.corner_columns
        low = np.minimum.reduce([c.min(axis=1) for c in corners])
        high = np.maximum.reduce([c.max(axis=1) for c in corners])
        extent = float((high - low).max()) or 1.0  # all items at one point: one cell
        code = morton_codes(list(sum(corners) / len(corners)), low, extent)
        order = _stable_order(code)
        yield 0.5  # the Morton order found
        code = code[order]
        levels = self._choose_levels(code, items.count)
        self.resolution = 1 << levels
        self.cell_size = extent / self.resolution
        self.grid_origin = low
        keys, starts = [], []
        for depth in range(levels + 1):
            key = code >> np.uint64(3 * (_MAX_LEVEL - depth))
            first = np.flatnonzero(run_starts(key))
            keys.append(key[first])
            starts.append(first)
        sizes = [len(k) for k in keys]
        level_start = np.r_[0, np.cumsum(sizes)].astype(np.int64)
        first_child, child_count = [], []
        for depth in range(levels):
            parent_of_child = keys[depth + 1] >> np.uint64(3)
            left = np.searchsorted(parent_of_child, keys[depth], side="left")
            right = np.searchsorted(parent_of_child, keys[depth], side="right")
            first_child.append(level_start[depth + 1] + left)
            child_count.append(right - left)
        # The buckets: the last level, leaves all.
        first_child.append(np.full(sizes[levels], -1))
        child_count.append(np.zeros(sizes[levels], dtype=np.int64))
        item_start = np.concatenate(starts)
        item_count = np.concatenate([np.diff(np.r_[s, items.count]) for s in starts])
        tree = FlatTree(
            first_child=np.concatenate(first_child).astype(np.int64),
            child_count=np.concatenate(child_count).astype(np.int64),
            item_start=item_start.astype(np.int64),
            item_count=item_count.astype(np.int64),
            level_start=level_start,
        )
        return tree, order.astype(np.int64), None

    def _choose_levels(self, sorted_code, count):
        resolution = self.options["resolution"]
        if resolution is not None:
            return int(np.ceil(np.log2(resolution)))
        best = 0
        for level in range(1, _MAX_LEVEL + 1):
            key = sorted_code >> np.uint64(3 * (_MAX_LEVEL - level))
            occupied = 1 + np.count_nonzero(key[1:] != key[:-1])
            if count / occupied < self.options["bucket_size"]:
                break
            best = level
        return best

    def _fit_bounds(self, built):
        """The float32 box table (see ``box_table``) of every cell's items' corners."""
        corners = self._items.corner_columns
        low, high = ([self.tree.merge_up(reduce.reduce([c[k] for c in corners]), reduce) for k in range(3)]
                     for reduce in (np.minimum, np.maximum))
        return box_table(np.stack(low, axis=1), np.stack(high, axis=1))

    def _lower_bound(self, px, py, pz, nodes, slack):
        return squared_box_distance(px, py, pz, self.bounds, nodes, slack)

    def cells(self, depth: int) -> np.ndarray:
        """The grid cells of the nodes at ``depth`` (cubes, the finest grid at the
        deepest level), as ``(k, 8, 3)`` world-space corners like ``node_boxes``."""
        nodes = self.tree.level(int(depth))
        size = self.cell_size * 2 ** (self.tree.depth - int(depth))
        # A cell holds the sort point of each of its items; the first one names it.
        first = self._items.sort_points[self.tree.item_start[nodes]]
        index = np.minimum(np.floor((first - self.grid_origin) / size), 2 ** int(depth) - 1)  # top face: last cell
        low = self.grid_origin + index * size
        bits = (np.arange(8)[:, None] >> np.arange(3)) & 1
        return low[:, None, :] + bits[None] * size + self.origin

    def _node_box_frames(self, depth):
        nodes = self.tree.level(depth)
        return None, self.bounds[:3, nodes].T.astype(np.float64), self.bounds[3:, nodes].T.astype(np.float64)


def _stable_order(code):
    """``np.argsort(code, kind="stable")`` for codes below 2**32, as two stable passes
    over 16 bits each, which numpy sorts by radix (64-bit keys take a merge sort):
    about half the time for 63k triangles' codes."""
    low_first = np.argsort((code & np.uint64(0xFFFF)).astype(np.uint16), kind="stable")
    high = gather((code >> np.uint64(16)).astype(np.uint16), low_first)
    return gather(low_first, np.argsort(high, kind="stable"))
