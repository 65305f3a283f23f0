"""The seed's bounding sphere around each triangle.

Take the longest edge ``(a, b)`` and its midpoint ``f``. If the third corner lies
within the sphere on that edge as diameter, that sphere is the smallest enclosing one.
Otherwise the triangle is acute and the smallest enclosing sphere is its circumsphere,
whose centre the seed finds on the line ``f + lambda * d`` with
``d = (u x v) x u``, ``u = a - f``, ``v = c - f``. Degenerate (collinear or coincident)
triangles always take the first branch. The radius is the largest distance from the
computed centre to a corner, so the sphere encloses every corner despite rounding.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .vectors import cross3, dot3, sub3

# Triangles per chunk: large temporaries cost more in page faults than in arithmetic.
_CHUNK = 1 << 13


def bounding_spheres(a: ArrayLike, b: ArrayLike, c: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Smallest enclosing sphere of each triangle.

    Parameters
    ----------
    a, b, c : ndarray, shape (m, 3), float64
        Triangle corners.

    Returns
    -------
    centres : ndarray, shape (m, 3), float64
    radii : ndarray, shape (m,), float64
    """
    centres, radii = sphere_columns(*(list(np.asarray(p, dtype=np.float64).T) for p in (a, b, c)))
    return centres.T.copy(), radii


def sphere_columns(a, b, c):
    """:func:`bounding_spheres` on component lists (each corner three 1D arrays x, y,
    z, several times faster than (m, 3) rows): centres (3, m) and radii (m,)."""
    m = len(a[0])
    centres, radii = np.empty((3, m)), np.empty(m)
    for start in range(0, m, _CHUNK):
        part = slice(start, start + _CHUNK)
        centres[:, part], radii[part] = _spheres(*([x[part] for x in corner] for corner in (a, b, c)))
    return centres, radii


def _spheres(a, b, c):
    edge_sq = [dot3(e, e) for e in (sub3(b, a), sub3(c, b), sub3(a, c))]
    # The corners rotated so that p -> q is the first longest edge.
    first = (edge_sq[0] >= edge_sq[1]) & (edge_sq[0] >= edge_sq[2])
    second = ~first & (edge_sq[1] >= edge_sq[2])
    third = ~first & ~second
    pick = lambda x, y, z: [np.where(third, w3, np.where(second, w2, w1)) for w1, w2, w3 in zip(x, y, z)]
    p, q, r = pick(a, b, c), pick(b, c, a), pick(c, a, b)
    f = [(x + y) / 2.0 for x, y in zip(p, q)]
    u, v = sub3(p, f), sub3(r, f)
    u_sq, v_sq = dot3(u, u), dot3(v, v)
    d = cross3(cross3(u, v), u)
    w = sub3(v, u)
    denominator = 2.0 * dot3(d, w)
    # Only a clearly non-degenerate triangle can have its third corner outside the
    # diametral sphere; a vanishing denominator means collinear up to rounding.
    circum = (v_sq > u_sq) & (denominator > 1e-12 * np.sqrt(dot3(d, d) * dot3(w, w)))
    lam = np.maximum((v_sq - u_sq) / np.where(circum, denominator, 1.0), 0.0) * circum
    centres = [x + lam * y for x, y in zip(f, d)]
    # The largest distance to a corner: the sphere holds all three despite rounding.
    reach = [dot3(e, e) for e in (sub3(corner, centres) for corner in (a, b, c))]
    radii = np.sqrt(np.maximum(np.maximum(reach[0], reach[1]), reach[2]))
    return centres, radii


def item_spheres(items):
    """Bounding spheres of search items in their stored order (radius 0 for points):
    centres (3, m), rows x, y, z, and radii (m,)."""
    if not items.is_mesh:
        return items.corner_columns[0].copy(), np.zeros(items.count)
    return sphere_columns(*(list(corner) for corner in items.corner_columns))
