"""Line and point geometry for drawing search trees and matches (numpy only).

The Blender overlay turns these arrays into GPU batches; keeping them here lets the
geometry be tested without Blender.
"""

import numpy as np

from . import colours

# The 12 edges of a box whose corner i has bits (x, y, z) = (i & 1, i >> 1 & 1, i >> 2 & 1).
BOX_EDGES = np.array([(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)])


def box_lines(corners):
    """Line segments of boxes.

    Parameters
    ----------
    corners : ndarray, shape (k, 8, 3)
        Box corners as returned by ``node_boxes``.

    Returns
    -------
    ndarray, shape (k * 24, 3), float32
        Segment end points, two per edge, 12 edges per box.
    """
    corners = np.asarray(corners, dtype=np.float64)
    return np.ascontiguousarray(corners[:, BOX_EDGES.ravel()].reshape(-1, 3), dtype=np.float32)


def sphere_lines(centres, radii, segments=24):
    """Three great circles per sphere (in the xy, yz and zx planes) as line segments.

    Returns
    -------
    ndarray, shape (k * 3 * segments * 2, 3), float32
    """
    angle = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    circle = np.stack([np.cos(angle), np.sin(angle)], axis=1)  # (segments + 1, 2)
    unit = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        ring = np.zeros((segments + 1, 3))
        ring[:, a], ring[:, b] = circle[:, 0], circle[:, 1]
        unit.append(np.stack([ring[:-1], ring[1:]], axis=1).reshape(-1, 3))
    unit = np.concatenate(unit)  # (3 * segments * 2, 3)
    points = centres[:, None, :] + radii[:, None, None] * unit[None]
    return np.ascontiguousarray(points.reshape(-1, 3), dtype=np.float32)


def capped(count, limit):
    """Indices of at most ``limit`` of ``count`` items, spread evenly over them."""
    if count <= limit:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, limit).round().astype(np.int64))


def distance_colours(distances, low=None, high=None, ramp=None):
    """RGBA colours (n, 4) float32 for distances on a ramp (from ``low`` to ``high``,
    by default the finite distances' range), ends clamped.

    The default ramp runs blue, cyan, green, yellow, red; NaN and inf get grey.
    """
    distances = np.asarray(distances, dtype=np.float64)
    if ramp is None:
        ramp = np.array([[0.10, 0.35, 0.95, 1], [0.10, 0.80, 0.90, 1], [0.25, 0.85, 0.30, 1],
                         [0.95, 0.85, 0.15, 1], [0.90, 0.20, 0.15, 1]])
    values = distances[np.isfinite(distances)]
    low = float(values.min()) if low is None and values.size else (low or 0.0)
    high = float(values.max()) if high is None and values.size else (high if high is not None else 1.0)
    return colours.colours(distances, ramp, low, high if high > low else low + 1.0)


def match_lines(sources, targets):
    """Segments from each source point to its match, (2n, 3) float32 (rows without a match dropped)."""
    sources = np.asarray(sources, dtype=np.float64)
    targets = np.asarray(targets, dtype=np.float64)
    keep = np.all(np.isfinite(targets), axis=1)
    lines = np.stack([sources[keep], targets[keep]], axis=1).reshape(-1, 3)
    return np.ascontiguousarray(lines, dtype=np.float32), keep


def spot_markers(positions, size):
    """Three crossed segments, along x, y and z, of length ``2 size`` centred on each
    position: (6k, 3) float32 segment end points."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    arms = np.repeat(np.eye(3) * size, 2, axis=0) * np.tile([[-1.0], [1.0]], (3, 1))  # (6, 3)
    return np.ascontiguousarray((positions[:, None, :] + arms[None]).reshape(-1, 3), dtype=np.float32)


def mouse_ray(view, projection, size, mouse):
    """The world-space ray under a pixel of a view: ``(origin, direction)``, the origin on
    the near clipping plane and the direction of unit length (perspective or orthographic).

    Parameters
    ----------
    view, projection : array_like, shape (4, 4)
        The view's matrices (``region_data.view_matrix`` and ``window_matrix``, or a
        camera's inverse world matrix and ``calc_matrix_camera``).
    size : (int, int)
        The region's width and height in pixels.
    mouse : (float, float)
        The pixel, from the region's bottom left (``event.mouse_region_x``, ``_y``).
    """
    inverse = np.linalg.inv(np.asarray(projection, dtype=np.float64) @ np.asarray(view, dtype=np.float64))
    x, y = (2.0 * mouse[0] / size[0] - 1.0, 2.0 * mouse[1] / size[1] - 1.0)
    near, far = (inverse @ np.array([x, y, depth, 1.0]) for depth in (-1.0, 1.0))
    near, far = near[:3] / near[3], far[:3] / far[3]
    direction = far - near
    return near, direction / np.linalg.norm(direction)


def ray_plane(origin, direction, point, normal):
    """Where the ray meets the plane through ``point`` across ``normal`` (None where it
    runs along the plane or away from it)."""
    facing = float(np.dot(direction, normal))
    if abs(facing) < 1e-12:
        return None
    t = float(np.dot(np.asarray(point) - origin, normal)) / facing
    return None if t < 0 else np.asarray(origin) + t * np.asarray(direction)
