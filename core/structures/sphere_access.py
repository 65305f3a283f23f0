"""What structures built on the triangles' bounding spheres share."""

from __future__ import annotations

import numpy as np

from ..kernels.spheres import item_spheres


class SphereAccess:
    """For structures built on the triangles' bounding spheres."""

    def spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounding sphere of every triangle in triangle order, world space.

        Returns
        -------
        centres : ndarray, shape (m, 3), float64
        radii : ndarray, shape (m,), float64
        """
        centres, radii = item_spheres(self._items)
        return centres.T[self._inverse] + self.origin, radii[self._inverse]
