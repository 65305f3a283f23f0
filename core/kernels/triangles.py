"""Exact closest points on triangles, vectorised over (point, triangle) pairs.

Each triangle is stored in a local orthonormal frame: origin at one end of its
longest edge ``A``, ``ex`` along that edge to ``B``, ``ey`` in the plane towards the
third corner ``C`` (Gram-Schmidt applied twice), ``ez`` the normal. In that frame the
triangle is ``A=(0, 0)``, ``B=(L, 0)``, ``C=(cx, cy)`` with ``0 <= cx <= L`` and
``cy >= 0``. A query becomes ``(x, y, z)``; its squared distance is ``z**2`` plus the
2D squared distance from ``(x, y)`` to the 2D triangle: zero when inside, else the
minimum over the three clamped edges. Trying every edge (not the seed's if/elif region
chain) is what keeps obtuse corners right; nothing divides by a small quantity, so
needles and slivers stay exact. Degenerate triangles (collinear or coincident corners,
detected relative to the longest edge) have ``cy = 0`` and no interior, so only their
edges count.
"""

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ..parallel import thread_map
from ..validation import as_query_points
from .vectors import cross3, dot3, gather, least_aligned_axis, set_rows, sub3

# Below this height relative to the longest edge a triangle is treated as a segment:
# the third corner moves by at most a few units in the last place.
_DEGENERATE_HEIGHT = 4.0 * np.finfo(np.float64).eps


# Triangles framed at once: 16k made frames 5-8% faster than 8k at 4k-248k triangles.
_CHUNK = 1 << 14


# Cyclic turns of the corners (0, 1, 2), by the input corner that comes first: frame
# corner k is input corner TURNS[first, k], and input corner j frame corner
# _FRAME_CORNERS[first, j].
TURNS = np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1]])


_FRAME_CORNERS = np.argsort(TURNS, axis=1)


class TrianglePoints(NamedTuple):
    """Closest points on triangles.

    Attributes
    ----------
    points : ndarray, shape (..., 3), float64
        The closest point on each triangle.
    barycentric : ndarray, shape (..., 3), float64
        Weights of the corners ``a, b, c`` that give ``points``; they sum to 1.
    distances : ndarray, shape (...), float64
        Euclidean distance from each query point to its closest point.
    """

    points: np.ndarray
    barycentric: np.ndarray
    distances: np.ndarray


class TriangleFrames:
    """Per-triangle frames stored structure-of-arrays for fast gathers.

    Two tables, one column per triangle: ``table`` (float64) holds what the frame is
    made of (``A``, ``ex``, ``ey``, ``L``, ``cx``, ``cy``; every other field follows
    from these by the same arithmetic each time, so exact answers derive them), and
    ``screen`` (float32) holds every field a distance needs, for the cheap first pass
    of the search (see :meth:`screen_distances`).

    Parameters
    ----------
    a, b, c : ndarray, shape (3, m), float64
        Triangle corners, rows x, y, z.
    turns : ndarray, shape (m,), int8, optional
        The corners come turned: ``a`` is input corner ``turns`` (a previous
        ``first_corner``, as a refit has). Where A->B is still the first longest edge
        they are taken as they are, which saves picking them; elsewhere they are turned
        again from the input order. The frames are those of the corners given plainly.
    workers : int, default 1
        Threads computing the chunks of triangles.
    """

    def __init__(self, a, b, c, turns=None, workers=1):
        # In cache-sized chunks: large temporaries cost more in page faults than in arithmetic.
        m = a.shape[1]
        self.count = m
        self.first_corner = np.empty(m, dtype=np.int8)
        self.table = np.empty((_STORED, m))
        self.screen = np.empty((_SCREENED, m), dtype=np.float32)

        def fill(start):
            part = slice(start, start + _CHUNK)
            corners = a[:, part], b[:, part], c[:, part]
            # The table's rows are written in place: no (rows, chunk) temporary, no copies.
            stored = list(self.table[:, part])
            if turns is None:
                self.first_corner[part] = self._frames(*corners, stored)
            else:
                self.first_corner[part] = self._turned_frames(*corners, turns[part], stored)
            for row, values in zip(self.screen[:, part], _fields(stored)[:_SCREENED]):
                row[:] = values

        thread_map(fill, range(0, m, _CHUNK), workers)

    @staticmethod
    def _frames(a, b, c, out):
        """Corner order of a chunk of triangles; their table columns go to the rows ``out``."""
        first, A, ab, ac, ab_sq = _turned(*(list(p) for p in (a, b, c)))
        _frame_columns(A, ab, ac, ab_sq, out)
        return first

    @staticmethod
    def _turned_frames(a, b, c, turns, out):
        """:meth:`_frames` for corners turned by ``turns``: the same frames."""
        a, b, c = (list(p) for p in (a, b, c))
        # AC is minus the edge CA: its square is CA's, bit for bit.
        ab, bc, ac = sub3(b, a), sub3(c, b), sub3(c, a)
        ab_sq, other_sq = dot3(ab, ab), np.maximum(dot3(bc, bc), dot3(ac, ac))
        # Still the first longest edge in the input order (BC comes before AB when the
        # turn is 2, CA unless it is 0): the turn a build would pick. Only a tie for the
        # longest can need the order, and ties are few: they are settled apart.
        kept = ab_sq >= other_sq
        tied = np.flatnonzero(ab_sq == other_sq)
        if tied.size:
            turn, tie_sq = turns[tied], ab_sq[tied]
            bc_tied, ac_tied = ([u[tied] for u in edge] for edge in (bc, ac))
            bc_sq, ca_sq = dot3(bc_tied, bc_tied), dot3(ac_tied, ac_tied)
            kept[tied] = ((turn != 2) | (tie_sq > bc_sq)) & ((turn == 0) | (tie_sq > ca_sq))
        first = turns.copy()
        A = a
        # A kept AB is the longest edge, and a turned one too: its square is the largest.
        longest_sq = np.maximum(ab_sq, other_sq)
        again = np.flatnonzero(~kept)
        if again.size:  # another edge is the longest now: turn these from the input order
            turned = [[u[again] for u in p] for p in (a, b, c)]
            place = _FRAME_CORNERS[turns[again]]  # where each input corner is among the turned ones
            inputs = [[np.choose(place[:, j], [corner[x] for corner in turned]) for x in range(3)] for j in range(3)]
            first[again], *picked, _ = _turned(*inputs)
            A = [u.copy() for u in a]
            for whole, part in zip((A, ab, ac), picked):
                set_rows(whole, again, part)
        _frame_columns(A, ab, ac, longest_sq, out)
        return first

    def normals_of(self, t):
        """Unit normals of triangles ``t`` (arbitrary for degenerate ones), rows x, y, z."""
        g = gather(self.table[3:9], t, axis=1)
        return np.array(cross3(g[0:3], g[3:6]))

    @property
    def degenerate(self):
        return self.table[11] == 0.0

    def _gather(self, px, py, pz, t):
        """Local (x, y, z) of the queries in the frames of triangles ``t`` and every field."""
        return _local(px, py, pz, _fields(gather(self.table, t, axis=1)))

    def screen_distances(self, px, py, pz, t):
        """Distances from float32 points to triangles ``t`` in float32 arithmetic:
        within :func:`screen_error` of the exact ones (1D arrays)."""
        x, y, z, g = _local(px, py, pz, gather(self.screen, t, axis=1))
        inside, ab, ac, bc = self._planar(x, y, g)
        planar = np.minimum(np.minimum(ab[1], ac[1]), bc[1])
        planar[inside] = 0.0
        return np.sqrt(z * z + planar)

    @staticmethod
    def _planar(x, y, g):
        """2D squared distances to the three edges, their parameters, and the interior test."""
        length = g[12]
        # Edge AB along the x axis.
        ab_x = np.minimum(np.maximum(x, 0.0), length)
        d_ab = (x - ab_x) ** 2 + y * y
        # Edge AC from the origin.
        u1, u2 = g[13], g[14]
        s_ac = np.minimum(np.maximum(x * u1 + y * u2, 0.0), g[15])
        d_ac = (x - s_ac * u1) ** 2 + (y - s_ac * u2) ** 2
        # Edge BC from B = (L, 0).
        w1, w2 = g[16], g[17]
        xb = x - length
        s_bc = np.minimum(np.maximum(xb * w1 + y * w2, 0.0), g[18])
        d_bc = (xb - s_bc * w1) ** 2 + (y - s_bc * w2) ** 2
        inside = (y >= g[19]) & (u2 * x - u1 * y >= 0.0) & (w1 * y - w2 * xb >= 0.0)
        return inside, (ab_x, d_ab), (s_ac, d_ac), (s_bc, d_bc)

    def squared_distances(self, px, py, pz, t):
        """Squared distance from points ``(px, py, pz)`` to triangles ``t`` (1D arrays)."""
        x, y, z, g = self._gather(px, py, pz, t)
        inside, ab, ac, bc = self._planar(x, y, g)
        planar = np.minimum(np.minimum(ab[1], ac[1]), bc[1])
        planar[inside] = 0.0
        return z * z + planar

    def closest(self, px, py, pz, t, features=False):
        """Closest points and frame-order barycentric weights, as (3, k) rows, and
        squared distances (k,).

        With ``features`` also the feature the point lies on, as a pair of the
        triangle's own corner indices per row: (-1, -1) inside the face, (i, j) on the
        edge between corners i and j, (i, i) at corner i.
        """
        x, y, z, g = self._gather(px, py, pz, t)
        inside, (ab_x, d_ab), (s_ac, d_ac), (s_bc, d_bc) = self._planar(x, y, g)
        length, u1, u2, w1, w2, cx, cy = g[12], g[13], g[14], g[16], g[17], g[20], g[21]
        # Closest 2D point and its barycentric weights (A, B, C), edge by edge.
        use_ac = d_ac < d_ab
        planar = np.where(use_ac, d_ac, d_ab)
        use_bc = d_bc < planar
        planar = np.where(use_bc, d_bc, planar)
        qx = np.where(inside, x, np.where(use_bc, length + s_bc * w1, np.where(use_ac, s_ac * u1, ab_x)))
        qy = np.where(inside, y, np.where(use_bc, s_bc * w2, np.where(use_ac, s_ac * u2, 0.0)))
        planar = np.where(inside, 0.0, planar)
        # Degenerate triangles have cy = 0: their points are expressed along AB.
        w_c = qy / _nonzero(cy)
        w_b = (qx - w_c * cx) / _nonzero(length)
        w_a = 1.0 - w_b - w_c
        # (3, k) rather than (k, 3): numpy is several times slower on rows of three.
        weights = np.stack([w_a, w_b, w_c])
        points = np.stack([g[k] + qx * g[3 + k] + qy * g[6 + k] for k in range(3)])
        if not features:
            return points, weights, z * z + planar
        return points, weights, z * z + planar, self._features(t, inside, use_ac, use_bc, ab_x, s_ac, s_bc, g)

    def _features(self, t, inside, use_ac, use_bc, ab_x, s_ac, s_bc, g):
        """Which face, edge or corner each closest point is on (see ``closest``)."""
        # In frame corners (A=0, B=1, C=2): the winning edge's ends, collapsed at a clamp.
        first = np.where(use_bc, 1, 0)
        second = np.where(use_bc | use_ac, 2, 1)
        param = np.where(use_bc, s_bc, np.where(use_ac, s_ac, ab_x))
        end = np.where(use_bc, g[18], np.where(use_ac, g[15], g[12]))
        second = np.where(param <= 0, first, second)
        first = np.where(param >= end, second, first)
        pair = np.take_along_axis(self.corner_of(t), np.stack([first, second], axis=1), axis=1)
        pair[inside] = -1
        return pair
    def corner_of(self, t):
        """(len(t), 3): frame corner k of triangle ``t`` is its input corner ``[:, k]``
        (the corners turn cyclically so that the first edge is the longest)."""
        return TURNS[self.first_corner[t]]

    def barycentric_in_input_order(self, weights, t):
        """Reorder frame-order weights (rows A, B, C, shape (3, k)) to the triangles'
        own corners (rows a, b, c)."""
        # A gather from the flat weights: a quarter of put_along_axis's time.
        count = weights.shape[1]
        return gather(weights, gather(_FRAME_CORNERS.T, self.first_corner[t], axis=1) * count + np.arange(count))


def closest_points_on_triangles(points: ArrayLike, a: ArrayLike, b: ArrayLike, c: ArrayLike) -> TrianglePoints:
    """Exact closest point on triangle ``(a[i], b[i], c[i])`` to ``points[i]``.

    Parameters
    ----------
    points : array_like, shape (..., 3)
        Query points.
    a, b, c : array_like, shape (..., 3)
        Triangle corners, broadcast against ``points`` as numpy does (a single
        ``(3,)`` corner serves every point).

    Returns
    -------
    TrianglePoints
        ``points`` (..., 3), ``barycentric`` (..., 3) weights of ``a, b, c`` and
        ``distances`` (...), all float64, of the broadcast shape.

    Raises
    ------
    TypeError, ValueError
        Non-numeric input, shapes that do not broadcast, NaN or infinite coordinates.
    """
    given = [("points", points), ("a", a), ("b", b), ("c", c)]
    rows = {name: as_query_points(name, value) for name, value in given}
    try:
        shape = np.broadcast_shapes(*(leading for _, leading in rows.values()))
    except ValueError:
        raise ValueError("points, a, b and c must broadcast to one shape (..., 3); got shapes "
                         + ", ".join(f"{name} {leading + (3,)}" for name, (_, leading) in rows.items())) from None
    points, a, b, c = (np.broadcast_to(flat.reshape(leading + (3,)), shape + (3,)).reshape(-1, 3)
                       for flat, leading in rows.values())
    n = len(points)
    # Work relative to each triangle's first corner so that far-from-origin input keeps its digits.
    frames = TriangleFrames(*(np.ascontiguousarray((corner - a).T) for corner in (a, b, c)))
    local = points - a
    t = np.arange(n)
    closest, weights, sq = frames.closest(local[:, 0], local[:, 1], local[:, 2], t)
    weights = frames.barycentric_in_input_order(weights, t)
    return TrianglePoints((closest.T + a).reshape(shape + (3,)), np.ascontiguousarray(weights.T).reshape(shape + (3,)),
                          np.sqrt(sq).reshape(shape))


# Stored float64 rows: A (3), ex (3), ey (3), L, cx, cy.
_STORED = 12


# Rows of _fields: A, ex, ey, ez (3 each), L, AC's unit vector and length, BC's unit
# vector and length, the interior's y floor, cx, cy; a distance needs all but the last two.
_SCREENED = 20


# See screen_error.
_SCREEN_RELATIVE = 4e-6


_SCREEN_FLOOR = 1e-21


def screen_error(point_bound, corner_bound):
    """Bound on |screened - exact| distance for points whose coordinates are at most
    ``point_bound`` in magnitude and triangles whose corners are at most ``corner_bound``.

    In units of float32's rounding (6e-8) of M = ``point_bound + corner_bound``: the
    local x, y, z are off by at most about 12 each (21 as a vector), the stored fields,
    rounded once each, move the triangle's edges by at most about 12 and its interior
    test by 7, and the edge parameters, squares and square root add about 20: some 60
    in all, under the 67 that 4e-6 M allows (the worst measured on random, needle and
    sliver triangles was 2.4). Squares below float32's normal range lose their
    relative precision; the floor covers the absolute error they leave (about 1e-22).
    """
    return _SCREEN_RELATIVE * (point_bound + corner_bound) + _SCREEN_FLOOR


def _turned(a, b, c):
    """Turn the corners cyclically (orientation kept) so that A->B is the longest edge
    (the first longest, as argmax would pick): the turn (the input corner that comes
    first), A, and the edge vectors AB and AC (component lists)."""
    edges = [sub3(b, a), sub3(c, b), sub3(a, c)]
    edge_sq = [dot3(e, e) for e in edges]
    first = np.where((edge_sq[0] >= edge_sq[1]) & (edge_sq[0] >= edge_sq[2]), 0, np.where(edge_sq[1] >= edge_sq[2], 1, 2))
    # Picking by 0/1 weights is exact for finite coordinates and faster than nested
    # wheres; AB and AC are picked from the edges (C - A is minus the edge into A).
    weight = [(first == k).astype(np.float64) for k in range(3)]
    pick = lambda p0, p1, p2: [x * weight[0] + y * weight[1] + z * weight[2] for x, y, z in zip(p0, p1, p2)]
    longest_sq = np.maximum(np.maximum(edge_sq[0], edge_sq[1]), edge_sq[2])
    return first, pick(a, b, c), pick(*edges), [-u for u in pick(edges[2], edges[0], edges[1])], longest_sq


def _frame_columns(A, ab, ac, ab_sq, out):
    """Write the stored table columns (A, ex, ey, L, cx, cy) of triangles A, A + ab,
    A + ac whose edge ab is a longest (``ab_sq`` its squared length) to the 12 rows ``out``."""
    for row, values in zip(out[0:3], A):
        row[:] = values
    ex, ey = out[3:6], out[6:9]
    length = np.sqrt(ab_sq, out=out[9])
    _unit3(ab, length, None, ex)
    cx = out[10]
    np.add(ac[0] * ex[0] + ac[1] * ex[1], ac[2] * ex[2], out=cx)  # dot3(ac, ex), in place
    h = [u - cx * e for u, e in zip(ac, ex)]
    along = dot3(h, ex)
    h = [u - along * e for u, e in zip(h, ex)]
    cy = out[11]
    np.sqrt(dot3(h, h), out=cy)
    degenerate = cy <= _DEGENERATE_HEIGHT * length
    cy[degenerate] = 0.0
    _unit3(h, cy, ex, ey)


def _fields(stored):
    """Every field a kernel reads (rows as in ``_SCREENED``, then cx, cy), from the
    stored float64 rows."""
    A, ex, ey = stored[0:3], stored[3:6], stored[6:9]
    length, cx, cy = stored[9], stored[10], stored[11]
    # sqrt of the sum of squares, not hypot (several times slower): the lengths
    # already come from squares (as in _frames), and the range check keeps them finite.
    bx = cx - length
    cy_sq = cy * cy
    ac_len = np.sqrt(cx * cx + cy_sq)
    bc_len = np.sqrt(bx * bx + cy_sq)
    ac, bc = _nonzero(ac_len), _nonzero(bc_len)
    return [
        *A, *ex, *ey, *cross3(ex, ey), length,
        cx / ac, cy / ac, ac_len,
        bx / bc, cy / bc, bc_len,
        # The interior test needs y >= y_floor: +inf removes the interior of degenerate
        # triangles (cy = 0 exactly when degenerate).
        np.where(cy == 0.0, np.inf, 0.0), cx, cy,
    ]


def _local(px, py, pz, g):
    """Local (x, y, z) of the queries in the frames of the gathered fields ``g``."""
    vx, vy, vz = px - g[0], py - g[1], pz - g[2]
    x = vx * g[3] + vy * g[4] + vz * g[5]
    y = vx * g[6] + vy * g[7] + vz * g[8]
    z = vx * g[9] + vy * g[10] + vz * g[11]
    return x, y, z, g


def _unit3(v, length, perpendicular_to, unit):
    """Write ``v / length`` (component lists) to the arrays ``unit``; where ``length``
    is 0, a unit vector perpendicular to ``perpendicular_to`` (its least aligned
    coordinate axis made orthogonal to it), or the x axis when that is None. Those rows
    are few: done apart."""
    safe = np.where(length > 0, length, 1.0)
    for x, row in zip(v, unit):
        np.divide(x, safe, out=row)
    rows = np.flatnonzero(length == 0)
    if rows.size:
        if perpendicular_to is None:
            fallback = [np.ones(rows.size), np.zeros(rows.size), np.zeros(rows.size)]
        else:
            d = [u[rows] for u in perpendicular_to]
            fallback = cross3(d, least_aligned_axis(d))
            along = dot3(fallback, d)
            fallback = [x - along * y for x, y in zip(fallback, d)]
            norm = np.sqrt(dot3(fallback, fallback))
            fallback = [x / norm for x in fallback]
        set_rows(unit, rows, fallback)


def _nonzero(denominator):
    """``denominator`` with its zeros made infinite: a finite value divided by it is
    the plain quotient, or 0 where it was 0 (faster than ``np.divide(where=...)``)."""
    return np.where(denominator > 0, denominator, np.inf)
