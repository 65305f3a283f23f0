"""The seed's octree of bounding spheres."""

from dataclasses import dataclass

import numpy as np

from ..kernels.boxes import box_table, outward_float32, squared_box_distance
from ..kernels.spheres import item_spheres
from ..kernels.vectors import gather
from ..tree.build import build_tree
from ..validation import check_count, check_length
from .search_structure import SearchStructure
from .sphere_access import SphereAccess


@dataclass
class CentreBoxes:
    """A sphere octree's bounds: per node the float32 box table (see ``box_table``) of
    its sphere centres, and its largest radius (float64, and float32 rounded up)."""

    table: np.ndarray
    max_radius: np.ndarray
    max_radius32: np.ndarray


class SphereOctree(SphereAccess, SearchStructure):
    """Octree over the triangles' bounding spheres.

    Each node splits its spheres into eight octants at the centroid of their centres.
    A node keeps the box of its sphere centres and its largest radius; a query prunes
    the node when its distance to that box, less the largest radius, reaches the best
    distance found. For a point cloud the spheres have radius 0 (a plain octree).

    Parameters
    ----------
    min_count : int, default 8
        Nodes with at most this many triangles are leaves.
    min_diagonal : float, default 0.0
        Nodes whose centre box diagonal is at most this are leaves.
    """

    defaults = {"min_count": 8, "min_diagonal": 0.0}
    leaf_option = "min_count"

    def _check_options(self):
        check_count("min_count", self.options["min_count"])
        check_length("min_diagonal", self.options["min_diagonal"])

    def _build(self, items):
        centres, radii = item_spheres(items)
        min_count = self.options["min_count"]
        min_diagonal = self.options["min_diagonal"]

        def split(values, seg, counts, depth, first):
            coords = values[1:]
            extent = [np.maximum.reduceat(c, seg) - np.minimum.reduceat(c, seg) for c in coords]
            splits = (counts > min_count) & (np.sqrt(sum(e * e for e in extent)) > min_diagonal)
            keep = np.repeat(splits, counts)
            owned = counts[splits]
            # Octant of each centre around its node's centroid: bit k set above it along axis k.
            labels = sum((c[keep] > np.repeat(np.add.reduceat(c, seg)[splits] / owned, owned)) << k
                         for k, c in enumerate(coords))
            return labels, 8, splits

        expected_depth = int(np.ceil(np.log(max(items.count / min_count, 1)) / np.log(8)))
        tree, order = yield from build_tree(list(centres), split, expected_depth=expected_depth)
        # The first fit takes these in leaf order instead of computing them again.
        return tree, order, (gather(centres, order, axis=1), gather(radii, order))

    def _fit_bounds(self, built):
        centres, radii = built if built is not None else item_spheres(self._items)
        max_radius = self.tree.merge_up(radii, np.maximum)
        low, high = ([self.tree.merge_up(c, reduce) for c in centres] for reduce in (np.minimum, np.maximum))
        return CentreBoxes(box_table(np.stack(low, axis=1), np.stack(high, axis=1)), max_radius,
                           outward_float32(max_radius, max_radius)[1])

    def _lower_bound(self, px, py, pz, nodes, slack):
        box = np.sqrt(squared_box_distance(px, py, pz, self.bounds.table, nodes, slack))
        gap = np.maximum(box - gather(self.bounds.max_radius32, nodes), np.zeros_like(box))
        return gap * gap

    def _node_box_frames(self, depth):
        """Box of the sphere centres enlarged by the largest radius: it holds every triangle."""
        nodes = self.tree.level(depth)
        radius = self.bounds.max_radius[nodes, None]
        low = self.bounds.table[:3, nodes].T.astype(np.float64) - radius
        high = self.bounds.table[3:, nodes].T.astype(np.float64) + radius
        return None, low, high
