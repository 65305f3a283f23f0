"""Independent brute-force oracles for closest points on triangles.

Written separately from the core on purpose, by the textbook rule: the projection onto
the triangle's plane when it falls inside, else the nearest of the three clamped edges.
``exact_squared_distance`` does it in rational arithmetic (Python fractions), so its
answer is exact for any float input, needles and degenerate triangles included.
"""

import math
from fractions import Fraction

import numpy as np


def _segment(p, a, b):
    """Closest points on segments a-b (arrays of shape (n, 3)); zero-length safe."""
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    t = np.einsum("ij,ij->i", p - a, ab) / np.where(den > 0, den, 1.0)
    t = np.clip(np.where(den > 0, t, 0.0), 0.0, 1.0)
    return a + t[:, None] * ab


def closest_on_triangles(p, a, b, c):
    """Float64 closest point per (point, triangle) row pair: (points (n, 3), sq distances (n,))."""
    candidates = [_segment(p, a, b), _segment(p, b, c), _segment(p, c, a)]
    e0, e1, v = b - a, c - a, p - a
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((e0, e0), (e0, e1), (e1, e1)))
    d20, d21 = np.einsum("ij,ij->i", v, e0), np.einsum("ij,ij->i", v, e1)
    det = d00 * d11 - d01 * d01
    ok = det > 1e-14 * d00 * d11
    safe = np.where(ok, det, 1.0)
    beta = (d11 * d20 - d01 * d21) / safe
    gamma = (d00 * d21 - d01 * d20) / safe
    inside = ok & (beta >= 0) & (gamma >= 0) & (beta + gamma <= 1)
    face = a + beta[:, None] * e0 + gamma[:, None] * e1
    sq = [np.einsum("ij,ij->i", p - x, p - x) for x in candidates]
    best = np.argmin(np.stack(sq, axis=1), axis=1)
    point = np.choose(best[:, None], candidates)
    dist = np.min(np.stack(sq, axis=1), axis=1)
    face_sq = np.einsum("ij,ij->i", p - face, p - face)
    use_face = inside & (face_sq <= dist)
    point[use_face] = face[use_face]
    dist[use_face] = face_sq[use_face]
    return point, dist


def closest_on_mesh(points, vertices, triangles, chunk=200000):
    """Brute force over every triangle: (points (n, 3), distances (n,), indices (n,))."""
    points = np.asarray(points, dtype=np.float64)
    a, b, c = (np.asarray(vertices, dtype=np.float64)[triangles[:, k]] for k in range(3))
    m = len(triangles)
    out_p = np.empty_like(points)
    out_d = np.empty(len(points))
    out_i = np.empty(len(points), dtype=np.int64)
    step = max(1, chunk // m)
    for s in range(0, len(points), step):
        q = points[s:s + step]
        rep = np.repeat(q, m, axis=0)
        cp, sq = closest_on_triangles(rep, np.tile(a, (len(q), 1)), np.tile(b, (len(q), 1)), np.tile(c, (len(q), 1)))
        sq = sq.reshape(len(q), m)
        idx = np.argmin(sq, axis=1)
        out_i[s:s + step] = idx
        out_d[s:s + step] = np.sqrt(sq[np.arange(len(q)), idx])
        out_p[s:s + step] = cp.reshape(len(q), m, 3)[np.arange(len(q)), idx]
    return out_p, out_d, out_i


def assert_brute_force_distances(result, points, vertices, triangles):
    """Distances to the mesh, or to the nearest cloud point when ``triangles`` is None."""
    if triangles is None:
        expected = np.linalg.norm(points[:, None] - vertices[None], axis=2).min(axis=1)
    else:
        expected = closest_on_mesh(points, vertices, triangles)[1]
    np.testing.assert_allclose(result.distances, expected, rtol=1e-12, atol=1e-12)


def _f(v):
    return [Fraction(float(x)) for x in v]


def _sub(u, v):
    return [x - y for x, y in zip(u, v)]


def _dot(u, v):
    return sum(x * y for x, y in zip(u, v))


def exact_squared_distance(p, a, b, c):
    """Exact squared distance from point ``p`` to triangle ``a, b, c`` (rational arithmetic)."""
    p, a, b, c = _f(p), _f(a), _f(b), _f(c)
    best = None
    for s, e in ((a, b), (b, c), (c, a)):
        d = _sub(e, s)
        den = _dot(d, d)
        t = Fraction(0) if den == 0 else min(max(_dot(_sub(p, s), d) / den, Fraction(0)), Fraction(1))
        r = _sub(p, [x + t * y for x, y in zip(s, d)])
        sq = _dot(r, r)
        best = sq if best is None else min(best, sq)
    e0, e1, v = _sub(b, a), _sub(c, a), _sub(p, a)
    d00, d01, d11 = _dot(e0, e0), _dot(e0, e1), _dot(e1, e1)
    det = d00 * d11 - d01 * d01
    if det != 0:
        d20, d21 = _dot(v, e0), _dot(v, e1)
        beta = (d11 * d20 - d01 * d21) / det
        gamma = (d00 * d21 - d01 * d20) / det
        if beta >= 0 and gamma >= 0 and beta + gamma <= 1:
            r = [pv - (av + beta * x + gamma * y) for pv, av, x, y in zip(p, a, e0, e1)]
            best = min(best, _dot(r, r))
    return best


def fraction_sqrt(q):
    """The square root of a non-negative Fraction, within a unit or so in the last place,
    also where its square under- or overflows float64: brought near 1 by a power of
    four first (exact), then scaled back by the power of two (exact but for subnormals)."""
    if q == 0:
        return 0.0
    e = (q.numerator.bit_length() - q.denominator.bit_length()) // 2
    return math.ldexp(math.sqrt(float(q / Fraction(4) ** e)), e)


def exact_closest_on_mesh(points, vertices, triangles):
    """Exact distances (n,) and the set of minimising triangle indices per point.

    Every triangle that could be closest is compared in rational arithmetic; the others
    are ruled out soundly first: a triangle whose bounding box is farther (squared, with
    float64's rounding allowed for) than the exact distance to some triangle cannot win.
    That candidate is the float64 oracle's nearest, which need not be right: it only
    sets the bar."""
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles)
    corners = vertices[triangles]
    low, high = corners.min(axis=1), corners.max(axis=1)
    distances, winners = [], []
    for p in np.asarray(points, dtype=np.float64):
        rows = np.broadcast_to(p, (len(triangles), 3))
        guess = int(np.argmin(closest_on_triangles(rows, corners[:, 0], corners[:, 1], corners[:, 2])[1]))
        bar = exact_squared_distance(p, *corners[guess])
        # Each gap is one rounded subtraction and the sum three more: within 1e-12 relative.
        gap = np.maximum(np.maximum(low - p, p - high), 0.0)
        box_sq = np.einsum("ij,ij->i", gap, gap) * (1.0 - 1e-12)
        candidates = np.flatnonzero(box_sq <= float(bar) * (1.0 + 1e-12))
        sq = {int(i): exact_squared_distance(p, *corners[i]) for i in candidates}
        lowest = min(sq.values())
        distances.append(fraction_sqrt(lowest))
        winners.append({i for i, s in sq.items() if s == lowest})
    return np.array(distances), winners


def hausdorff_samples(vertices, triangles, s):
    """The Hausdorff distance's samples, built point by point: the vertices the triangles
    use, the points dividing each edge (once per edge) into s equal parts, each
    triangle's barycentric lattice of s steps inside it, and the centroids where the
    lattice does not hold them; with the samples' covering radius, each triangle's
    longest edge over s sqrt(3) at most."""
    points = [vertices[np.unique(triangles)]]
    edges = {tuple(sorted((int(u), int(v)))) for row in triangles for u, v in zip(row, np.roll(row, -1))}
    for u, v in sorted(edges):
        points += [[((s - t) * vertices[u] + t * vertices[v]) / s] for t in range(1, s)]
    for a, b, c in vertices[triangles]:
        for i in range(1, s):
            for j in range(1, s - i):
                points.append([(i * a + j * b + (s - i - j) * c) / s])
        if s % 3:
            points.append([(a + b + c) / 3])
    corners = vertices[triangles]
    longest = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max()
    return np.concatenate(points), longest / (s * np.sqrt(3))


def all_pairs(points, vertices, triangles=None, exact=False):
    """Brute force over every (point, item) pair: distances (n, m) and closest points
    (n, m, 3), to every triangle, or to every vertex when ``triangles`` is None. With
    ``exact`` the distances to triangles are the rational ones (rounded once) and the
    closest points None."""
    points, vertices = np.asarray(points, dtype=np.float64), np.asarray(vertices, dtype=np.float64)
    n = len(points)
    if exact and triangles is not None:
        return np.array([[fraction_sqrt(exact_squared_distance(p, *vertices[t])) for t in triangles] for p in points]), None
    if triangles is None:
        closest = np.broadcast_to(vertices, (n,) + vertices.shape)
        return np.linalg.norm(points[:, None] - closest, axis=2), closest
    m = len(triangles)
    corners = [np.tile(vertices[triangles[:, k]], (n, 1)) for k in range(3)]
    closest, sq = closest_on_triangles(np.repeat(points, m, axis=0), *corners)
    return np.sqrt(sq).reshape(n, m), closest.reshape(n, m, 3)


def exact_features(p, a, b, c):
    """The features the closest point of triangle (a, b, c) to ``p`` lies on, in exact
    rational arithmetic: {"face"}, or the edges ("edge", i, j) (corners sorted) that reach
    it inside their span, or the corners ("corner", i) at it. Several where a degenerate
    triangle's edges overlap or corners coincide; a corner wins over the edges that end
    there. Degenerate triangles have no face."""
    P, *corners = ([Fraction(float(x)) for x in v] for v in (p, a, b, c))

    def sub(u, v):
        return [x - y for x, y in zip(u, v)]

    def dot(u, v):
        return sum(x * y for x, y in zip(u, v))

    e0, e1, w = sub(corners[1], corners[0]), sub(corners[2], corners[0]), sub(P, corners[0])
    d00, d01, d11, d20, d21 = dot(e0, e0), dot(e0, e1), dot(e1, e1), dot(w, e0), dot(w, e1)
    det = d00 * d11 - d01 * d01
    if det != 0:
        beta, gamma = (d11 * d20 - d01 * d21) / det, (d00 * d21 - d01 * d20) / det
        if beta > 0 and gamma > 0 and beta + gamma < 1:
            return {"face"}
    found = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        x, y = corners[i], corners[j]
        d = sub(y, x)
        length = dot(d, d)
        t = Fraction(0) if length == 0 else min(max(dot(sub(P, x), d) / length, Fraction(0)), Fraction(1))
        q = [xi + t * di for xi, di in zip(x, d)]
        found.append((dot(sub(P, q), sub(P, q)), q, ("edge", *sorted((i, j))) if 0 < t < 1 else None))
    nearest = min(squared for squared, _, _ in found)
    at = next(q for squared, q, _ in found if squared == nearest)
    on_corners = {("corner", k) for k in range(3) if corners[k] == at}
    return on_corners or {feature for squared, _, feature in found if squared == nearest and feature}


def solid_angle_winding(points, vertices, triangles):
    """Winding numbers by brute force: the signed solid angles of every triangle."""
    a, b, c = (vertices[triangles[:, k]][None] - points[:, None] for k in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    dot = lambda u, v: np.einsum("pti,pti->pt", u, v)
    angles = 2 * np.arctan2(dot(a, np.cross(b, c)), la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb)
    return angles.sum(axis=1) / (4 * np.pi)


def minimal_sphere_radius(a, b, c):
    """Radius of the smallest sphere holding triangle (a, b, c): half its longest edge when
    the third corner lies within that sphere, else the circumradius."""
    pairs = [(a, b, c), (b, c, a), (c, a, b)]
    p, q, r = max(pairs, key=lambda t: np.dot(t[1] - t[0], t[1] - t[0]))
    mid, half = (p + q) / 2, np.linalg.norm(q - p) / 2
    if np.linalg.norm(r - mid) <= half * (1 + 1e-12):
        return half
    # Circumradius R = |ab| |bc| |ca| / (4 area).
    ab, bc, ca = np.linalg.norm(b - a), np.linalg.norm(c - b), np.linalg.norm(a - c)
    area = np.linalg.norm(np.cross(b - a, c - a)) / 2
    return ab * bc * ca / (4 * area)


def worst_spots(points, distances, count, radius):
    """The ``count`` largest |distances|, each farther than ``radius`` from those taken
    before it: greedy suppression, one point at a time."""
    candidates = sorted((i for i in range(len(points)) if np.isfinite(distances[i])), key=lambda i: (-abs(distances[i]), i))
    spots = []
    for i in candidates:
        if len(spots) == count:
            break
        if all(np.linalg.norm(points[i] - points[j]) > radius for j in spots):
            spots.append(i)
    return spots
