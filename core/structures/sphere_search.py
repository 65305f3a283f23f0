"""The seed's bounding sphere per triangle, pruning the careful checks."""

from dataclasses import dataclass

import numpy as np

from ..kernels.boxes import outward_float32
from ..kernels.spheres import item_spheres
from ..kernels.vectors import gather
from ..tree.flat_tree import FlatTree
from .search_structure import SearchStructure
from .sphere_access import SphereAccess

# (query, triangle) sphere tests held at once.
_PAIR_BUDGET = 1 << 21


@dataclass
class NodeSpheres:
    """A sphere search's bounds: per node (the root first, which bounds nothing), the
    float32 sphere centre, rows x, y, z, and radius rounded outwards."""

    centre: list
    radius: np.ndarray


class SphereSearch(SphereAccess, SearchStructure):
    """Linear list of triangles, each behind its smallest enclosing sphere.

    A triangle is tested exactly only when ``|p - centre| - radius`` is below the best
    distance found so far (the query is first seeded with the triangle whose sphere
    bound is smallest). Sphere tests still grow with queries times triangles. For a
    point cloud the spheres have radius 0. No options.
    """

    def _build(self, items):
        m = items.count
        tree = FlatTree(
            first_child=np.r_[1, np.full(m, -1)],
            child_count=np.r_[m, np.zeros(m, dtype=np.int64)],
            item_start=np.r_[0, np.arange(m)],
            item_count=np.r_[m, np.ones(m, dtype=np.int64)],
            level_start=np.array([0, 1, 1 + m]),
        )
        yield 1.0  # the tree, in one stage
        return tree, np.arange(m, dtype=np.int64), None

    def _fit_bounds(self, built):
        centres, radii = item_spheres(self._items)
        # Node 0 is the root, which bounds nothing (radius inf gives a bound of 0).
        return NodeSpheres(centre=[np.concatenate([[0.0], centres[k]]).astype(np.float32) for k in range(3)],
                           radius=outward_float32(np.zeros(1), np.concatenate([[np.inf], radii]))[1])

    def _lower_bound(self, px, py, pz, nodes, slack):
        centre, radius = self.bounds.centre, self.bounds.radius
        dx = px - gather(centre[0], nodes)
        dy = py - gather(centre[1], nodes)
        dz = pz - gather(centre[2], nodes)
        distance = np.sqrt(dx * dx + dy * dy + dz * dz)
        gap = np.maximum(distance - gather(radius, nodes) - np.float32(slack), np.zeros_like(distance))
        return gap * gap

    def _query_block(self):
        return max(1, min(super()._query_block(), _PAIR_BUDGET // self.item_count))
