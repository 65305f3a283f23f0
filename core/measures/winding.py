"""Generalised winding numbers over a structure's tree, within a stated tolerance.

The winding number at ``p`` is the sum of the triangles' signed solid angles over 4 pi
(Jacobson et al. 2013). A node far enough from ``p`` is summed whole by the first three
terms of the Taylor expansion of the solid angle's kernel ``K(y) = y / |y|^3`` about the
node's centre ``c`` (``y = c - p``; ``a_i`` the vector areas of its triangles, ``x``
the points on them)::

    sum_i a_i . K(y)  +  sum_i a_i . J(y) int (x - c)  +  1/2 sum_i a_i . D2K(y) int (x - c)(x - c)

(the integrals over each triangle, per unit of area) and its error is bounded
rigorously: along a segment from ``c`` the kernel's third derivative is at most
``24 / (|y| - r)^5`` (``r`` the node's radius; the fourth derivative of ``1/|y|``), so
the node's error, in units of the solid angle, is at most ``4 T / (|y| - r)^5`` with
``T`` its third moment of area about ``c`` (bounded by the second moment times each
triangle's farthest corner). A node is accepted when that bound is within its share of
the tolerance (see ``WindingCollector``): the errors of the disjoint nodes a query
accepts add up to at most the tolerance, so every winding number is within it of the
exact sum (but for float64's rounding of the sums, some 1e-13 for a million
triangles). The rest of the triangles are summed exactly. libigl's fast winding number
(Barill et al. 2018) uses the same expansion with a fixed distance criterion instead.
"""

from itertools import permutations

import numpy as np

from ..tree.flat_tree import segment_positions
from ..tree.traversal import traverse
from ..validation import check_length

#: The tolerance ``winding_numbers`` keeps by default.
DEFAULT_TOLERANCE = 1e-3
#: The tolerance inside-or-outside is decided with (``contains``, signed distances by
#: winding number): the answer is the exact sum's wherever that is more than this from
#: 1/2, so always on a closed mesh. Cheaper than the default: 147 against 2313 us a
#: point on the Stanford bunny (69k triangles; docs/benchmarks.md).
SIGN_TOLERANCE = 0.25


def winding_numbers(structure, points, tolerance=DEFAULT_TOLERANCE):
    """Generalised winding number of the mesh at each point, shape (n,), float64,
    within ``tolerance`` of the exact sum of solid angles.

    About 1 inside a closed outward-oriented mesh, 0 outside, fractional near holes.
    """
    if not structure.is_mesh:
        raise TypeError("winding numbers need a mesh (triangles)")
    check_length("tolerance", tolerance)
    local = np.asarray(points, dtype=np.float64).reshape(-1, 3) - structure.origin
    collector = WindingCollector(structure, local, float(tolerance))
    n = len(local)
    traverse(structure.tree, collector, np.arange(n), np.zeros(n, dtype=np.int64))
    return collector.total / (4.0 * np.pi)


class WindingCollector:
    """The traversal's result set for winding numbers: a node whose expansion's error
    bound is within its share of the tolerance is summed whole and not descended into;
    the triangles of the other leaves are summed exactly.

    Each query holds the error it may still make and the area not yet summed; a node's
    share is that error in proportion to its area. The nodes accepted at a level use at
    most the error left (their areas add up to at most the area left), and the share
    per unit of area never falls: nodes that use less than their share, and leaves
    summed exactly, leave more for the nearer nodes summed later."""

    def __init__(self, structure, local, tolerance):
        self.structure, self.local = structure, local
        self.nodes = _expansions(structure)
        n = len(local)
        # The error left, in units of the solid angle (4 pi a turn), and the area left.
        self.error_left = np.full(n, 4.0 * np.pi * tolerance)
        self.area_left = np.full(n, self.nodes.area[0])
        self.total = np.zeros(n)

    def joining(self, depth):
        return False

    def prune(self, depth, q, nodes):
        data, n = self.nodes, len(self.local)
        y = data.centre[nodes] - self.local[q]
        distance = np.sqrt(np.einsum("ij,ij->i", y, y))
        clear = np.maximum(distance - data.radius[nodes], 0.0)
        area = data.area[nodes]
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = 4.0 * data.third_moment[nodes] / clear**5
            # bound <= error_left * area / area_left, without a division by an area left of 0.
            far = (clear > 0) & (bound * self.area_left[q] <= self.error_left[q] * area)
        if far.any():
            at, bound = q[far], np.where(area[far] > 0, bound[far], 0.0)
            self.total += np.bincount(at, weights=_expansion(data, nodes[far], y[far], distance[far]), minlength=n)
            self.error_left -= np.bincount(at, weights=bound, minlength=n)
            self.area_left -= np.bincount(at, weights=area[far], minlength=n)
        return q, nodes, ~far, None

    def leaves(self, q, leaves, bound):
        tree, n = self.structure.tree, len(self.local)
        counts = tree.item_count[leaves]
        items = segment_positions(tree.item_start[leaves], counts)
        iq = np.repeat(q, counts)
        self.total += np.bincount(iq, weights=_solid_angles(self.structure, self.local[iq], items), minlength=n)
        self.area_left -= np.bincount(q, weights=self.nodes.area[leaves], minlength=n)  # summed exactly

    def level_done(self, depth, q, nodes):
        pass


# The expansion is a polynomial in y over powers of |y|: per node, one row of its
# coefficients (see NodeExpansions.terms) against the monomials of y.
_PAIRS = [(i, j) for i in range(3) for j in range(i, 3)]
_TRIPLES = [(i, j, k) for i in range(3) for j in range(i, 3) for k in range(j, 3)]


def _expansion(data, nodes, y, distance):
    """The nodes' solid angles by the expansion, seen from ``c - y``."""
    terms = data.terms[nodes]  # (k, 23)
    inverse2 = 1.0 / (distance * distance)
    squares = np.stack([y[:, i] * y[:, j] for i, j in _PAIRS], axis=1)
    cubes = np.stack([squares[:, _PAIRS.index((i, j))] * y[:, k] for i, j, k in _TRIPLES], axis=1)
    over3 = np.einsum("ij,ij->i", terms[:, 0:3], y) + terms[:, 3]
    over5 = np.einsum("ij,ij->i", terms[:, 4:10], squares) + np.einsum("ij,ij->i", terms[:, 10:13], y)
    over7 = np.einsum("ij,ij->i", terms[:, 13:23], cubes)
    return (over3 + (over5 + over7 * inverse2) * inverse2) * inverse2 / distance


def _solid_angles(structure, local_points, items):
    """Signed solid angle of triangles (leaf-order ``items``) seen from each point."""
    a, b, c = (corner - local_points for corner in structure.items.corners_of(items))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    numerator = np.einsum("ij,ij->i", a, np.cross(b, c))
    denominator = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
                   + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb)
    return 2.0 * np.arctan2(numerator, denominator)


class NodeExpansions:
    """Per node of a tree, what the expansion and its error bound take (moments about
    the node's centre ``c`` of the vector areas ``a_i`` over the points ``x`` of its
    triangles, the integrals per unit of area).

    Attributes
    ----------
    vector_area : ndarray, shape (k, 3)
        Sum of the triangles' vector areas (half the cross product of their edges).
    terms : ndarray, shape (k, 23)
        The expansion's coefficients, from ``N`` (the vector area), ``F = sum_i a_i
        int (x - c)^T`` and ``H = sum_i a_i int (x - c)(x - c)^T``: the solid angle is
        ``(N.y + tr F) / |y|^3 - (3 y.F y + (3 u + 3/2 w).y) / |y|^5 + 15/2 H[y, y, y] / |y|^7``
        (``u_m = H_kkm``, ``w_k = H_kll``), stored as ``N`` (3), ``tr F`` (1), the
        coefficients of ``y_i y_j`` (i <= j, 6) and of ``y`` (3) over ``|y|^5``, and of
        ``y_i y_j y_k`` (i <= j <= k, 10) over ``|y|^7``.
    centre : ndarray, shape (k, 3)
        The area-weighted centroid (the plain one where the area is zero).
    radius : ndarray, shape (k,)
        The distance from ``centre`` to the farthest corner.
    area : ndarray, shape (k,)
        Sum of the triangles' areas.
    third_moment : ndarray, shape (k,)
        A bound on the sum of the integrals of ``|x - c|^3`` over the triangles: each
        triangle's second moment about ``c`` times its farthest corner from ``c``.
    """

    def __init__(self, structure):
        a, b, c = structure.items.corners
        vector_area = 0.5 * np.cross(b - a, c - a)  # leaf order
        size = np.linalg.norm(vector_area, axis=1)
        centroid = (a + b + c) / 3.0
        # Over a triangle, the mean of (x - g)(x - g)^T is a twelfth of the sum over its
        # corners v of (v - g)(v - g)^T (g the centroid).
        spread = sum((v - centroid)[:, :, None] * (v - centroid)[:, None, :] for v in (a, b, c)) / 12.0
        tree = structure.tree
        k = tree.node_count
        # Empty nodes keep zeros: nothing to sum.
        self.vector_area, self.terms = np.zeros((k, 3)), np.zeros((k, 23))
        self.centre, self.radius, self.area, self.third_moment = np.zeros((k, 3)), np.zeros(k), np.zeros(k), np.zeros(k)
        for depth in range(tree.depth + 1):
            nodes = tree.level(depth)
            nodes = nodes[tree.item_count[nodes] > 0]
            counts = tree.item_count[nodes]
            positions = segment_positions(tree.item_start[nodes], counts)
            seg = np.cumsum(counts) - counts
            weight = np.add.reduceat(size[positions], seg)
            self.area[nodes] = weight
            self.vector_area[nodes] = np.add.reduceat(vector_area[positions], seg, axis=0)
            weighted = np.add.reduceat(centroid[positions] * size[positions, None], seg, axis=0)
            plain = np.add.reduceat(centroid[positions], seg, axis=0) / counts[:, None]
            centre = np.where(weight[:, None] > 0, weighted / np.maximum(weight, 1e-300)[:, None], plain)
            self.centre[nodes] = centre
            owner = np.repeat(centre, counts, axis=0)
            reach = np.max([np.linalg.norm(corner[positions] - owner, axis=1) for corner in (a, b, c)], axis=0)
            self.radius[nodes] = np.maximum.reduceat(reach, seg)
            offset = centroid[positions] - owner
            areas = vector_area[positions]
            first = np.add.reduceat(areas[:, :, None] * offset[:, None, :], seg, axis=0)
            square = offset[:, :, None] * offset[:, None, :] + spread[positions]
            second = np.add.reduceat(areas[:, :, None, None] * square[:, None], seg, axis=0)
            self.terms[nodes] = _terms(self.vector_area[nodes], first, second)
            second_moment = size[positions] * (square[:, 0, 0] + square[:, 1, 1] + square[:, 2, 2])
            self.third_moment[nodes] = np.add.reduceat(second_moment * reach, seg)


def _terms(vector_area, first, second):
    """The rows of ``NodeExpansions.terms`` from ``N``, ``F`` and ``H`` per node."""
    u = np.einsum("kiim->km", second)
    w = np.einsum("kill->ki", second)
    squares = [-3.0 * (first[:, i, j] + first[:, j, i]) if i != j else -3.0 * first[:, i, i] for i, j in _PAIRS]
    # H[y, y, y] summed over the orderings of each monomial's indices (H is symmetric in its last two).
    cubes = [7.5 * sum(second[:, a, b, c] for a, b, c in set(permutations(triple))) for triple in _TRIPLES]
    return np.column_stack([vector_area, np.einsum("kii->k", first), *squares, -3.0 * u - 1.5 * w, *cubes])


def _expansions(structure):
    return structure.derived("winding_expansions", lambda: NodeExpansions(structure))
