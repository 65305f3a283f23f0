"""The seed's bounding sphere around each triangle.

Take the longest edge ``(a, b)`` and its midpoint ``f``. If the third corner lies
within the sphere on that edge as diameter, that sphere is the smallest enclosing one.
Otherwise the triangle is acute and the smallest enclosing sphere is its circumsphere,
whose centre the seed finds on the line ``f + lambda * d`` with
``d = (u x v) x u``, ``u = a - f``, ``v = c - f``. Degenerate (collinear or coincident)
triangles always take the first branch. The radius is the largest distance from the
computed centre to a corner, so the sphere encloses every corner despite rounding.
"""

import numpy as np


def bounding_spheres(a, b, c):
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
    corners = np.stack([a, b, c], axis=1)
    edge_sq = np.stack([_sq(b - a), _sq(c - b), _sq(a - c)], axis=1)
    first = np.argmax(edge_sq, axis=1)
    rows = np.arange(len(first))[:, None]
    p, q, r = np.moveaxis(corners[rows, (first[:, None] + np.arange(3)) % 3], 1, 0)
    f = (p + q) / 2.0
    u = p - f
    v = r - f
    centres = f.copy()
    outside = _sq(v) > _sq(u)
    if outside.any():
        uo, vo = u[outside], v[outside]
        d = np.cross(np.cross(uo, vo), uo)
        denominator = 2.0 * np.einsum("ij,ij->i", d, vo - uo)
        # Only a clearly non-degenerate triangle can have its third corner outside the
        # diametral sphere; a vanishing denominator means collinear up to rounding.
        scale = np.sqrt(_sq(d) * _sq(vo - uo))
        solvable = denominator > 1e-12 * scale
        lam = np.zeros(len(uo))
        lam[solvable] = (_sq(vo) - _sq(uo))[solvable] / denominator[solvable]
        centres[outside] = f[outside] + np.maximum(lam, 0.0)[:, None] * d
    radii = np.sqrt(np.maximum(np.maximum(_sq(a - centres), _sq(b - centres)), _sq(c - centres)))
    return centres, radii


def _sq(v):
    return np.einsum("ij,ij->i", v, v)


def item_spheres(items):
    """Bounding spheres of search items in their stored order (radius 0 for points)."""
    if not items.is_mesh:
        return items.corners[0].copy(), np.zeros(items.count)
    return bounding_spheres(*items.corners)


class SphereAccess:
    """For structures built on the triangles' bounding spheres."""

    def spheres(self):
        """Bounding sphere of every triangle in triangle order, world space.

        Returns
        -------
        centres : ndarray, shape (m, 3), float64
        radii : ndarray, shape (m,), float64
        """
        centres, radii = item_spheres(self._items)
        return centres[self._inverse] + self.origin, radii[self._inverse]
