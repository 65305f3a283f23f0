"""Rigid (optionally scaled) registration of points onto a surface: ICP with exact
closest points on the triangles, not on a sampled copy of the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import product

from typing import Any, Callable, Optional

import numpy as np
from numpy.typing import ArrayLike

from ..structures.search_structure import SearchStructure
from ..validation import as_points

METHODS = ("point_to_plane", "point_to_point")


# Iterations without a better RMS after which ICP counts as converged (see align).
STALL_ITERATIONS = 10


# A fit whose RMS is above this share of the target's size (its bounding box diagonal)
# is poor: the right pose leaves only the scan's noise (0.3-0.6% of the size for noise of
# 0.3-1%), a wrong local minimum several percent (3.5% for Suzanne turned 3 rad).
POOR_FIT = 0.01


# A 180-degree turn of the fitted source about one of its principal axes whose RMS is
# within this factor of the fit's: the shape is nearly symmetric and the pose ambiguous.
SYMMETRY_FACTOR = 1.5


@dataclass
class AlignResult:
    """Outcome of :func:`align`.

    Attributes
    ----------
    transform : ndarray, shape (4, 4), float64
        Maps source points onto the surface: ``p' = R s p + t`` as a homogeneous matrix.
    rms_before, rms_after : float
        RMS distance of the inlier pairs where the source starts (as given, or at
        ``initial``: before any coarse start) and after the last iteration; ``rms_before``
        is inf where fewer than 3 pairs lie within ``max_distance`` at the start.
    relative_rms : float
        ``rms_after`` as a share of the target's size (its bounding box diagonal).
    poor : bool
        ``relative_rms`` is above :data:`POOR_FIT`, or fewer than half the points were
        used: the fit is probably wrong (a local minimum, a mirrored source, a wrong part).
    inlier_fraction : float
        Fraction of the points used in the last iteration (within ``max_distance`` and
        kept by trimming).
    iterations : int
        Iterations run.
    converged : bool
        Stopped because the RMS stopped changing (not because of ``max_iterations``).
    warnings : list of str
        Signs that the fit may be wrong (heavy-tailed residuals, few inliers).
    """

    transform: np.ndarray
    rms_before: float
    rms_after: float
    inlier_fraction: float
    iterations: int
    converged: bool
    warnings: list = field(default_factory=list)
    relative_rms: float = 0.0
    poor: bool = False


def align(source_points: ArrayLike, structure: SearchStructure, method: str = "point_to_plane", scale: bool = False,
          max_distance: Optional[float] = None, overlap: float = 1.0, max_iterations: int = 100,
          tolerance: float = 1e-10, initial: Optional[ArrayLike] = None, principal_axes: bool = False,
          progress: Optional[Callable[[int, int], Any]] = None) -> AlignResult:
    """Align ``source_points`` to the surface of ``structure`` by iterative closest points.

    Parameters
    ----------
    source_points : array_like, shape (n, 3)
        Points to move (a scan, a part).
    structure : SearchStructure
        The target surface (a mesh structure; point clouds work with point_to_point).
    method : {"point_to_plane", "point_to_point"}
        Point-to-plane (linearised, Gauss-Newton) converges in far fewer iterations on
        surfaces; point-to-point is the closed-form SVD step (never a reflection).
    scale : bool
        Also fit one uniform scale (point_to_point only).
    max_distance : float, optional
        Pairs farther apart than this are ignored.
    overlap : float in (0, 1]
        Trimmed ICP: only this fraction of the pairs, the closest ones, is used, for
        partial scans and outliers.
    max_iterations : int
    tolerance : float
        Stop when the RMS changes by less than this fraction of the source's size
        (the diagonal of its bounding box), or when it has not bettered its best by
        that much for ``STALL_ITERATIONS`` iterations: trimming and ties between
        triangles can make it cycle between nearly equal fits at the noise floor. The
        best fit seen is returned.
    initial : array_like, shape (4, 4), optional
        Starting transform.
    principal_axes : bool
        Coarse start for large misalignments: match centroids and principal axes
        (trying each proper sign flip of the axes) and keep the best.
    progress : callable, optional
        ``progress(iteration, max_iterations)``; may raise to cancel.

    Returns
    -------
    AlignResult
    """
    points = as_points("source_points", source_points, allow_empty=False)
    _check_options(structure, method, scale, max_distance, overlap, max_iterations, tolerance)
    if not np.ptp(points, axis=0).any():
        raise ValueError("source_points all coincide: a fit needs points spread over the shape to align")
    given = np.eye(4) if initial is None else np.array(initial, dtype=np.float64)
    if given.shape != (4, 4) or not np.all(np.isfinite(given)):
        raise ValueError("initial must be a finite (4, 4) transform")
    if principal_axes:
        starts = _principal_axes_starts(points, structure)
        trials = [_icp(points, structure, method, scale, max_distance, overlap, 10, tolerance, start, None) for start in starts]
        # A start that shrank the source to a point fits nothing, however small its RMS.
        size = _size(points)
        start = min(trials, key=lambda r: (scale and _shrank(r.transform, size, structure), r.rms_after)).transform
    else:
        start = given
    result = _icp(points, structure, method, scale, max_distance, overlap, max_iterations, tolerance, start, progress)
    if principal_axes:
        result.rms_before = _rms(points, given, structure, max_distance, overlap)
    _judge(result, points, structure, max_distance, overlap)
    return result


def _rms(points, transform, structure, max_distance, overlap):
    """RMS distance of the inlier pairs of ``points`` moved by ``transform`` (inf with fewer than 3)."""
    moved = points @ transform[:3, :3].T + transform[:3, 3]
    distances = structure.closest_points(moved, max_distance=max_distance).distances
    used = _inliers(distances, overlap)
    return float(np.sqrt(np.mean(distances[used] ** 2))) if used.sum() >= 3 else float("inf")


def _judge(result, points, structure, max_distance, overlap):
    """Add how good the fit is to ``result``: its RMS against the target's size, the share
    of points used, and whether a half turn about one of the fitted source's principal
    axes fits about as well (a nearly symmetric shape, so an ambiguous pose)."""
    samples, _ = structure.surface_samples()
    size = float(np.linalg.norm(np.ptp(samples, axis=0))) or 1.0
    result.relative_rms = result.rms_after / size
    few = result.inlier_fraction < 0.5 and overlap == 1.0
    result.poor = bool(result.relative_rms > POOR_FIT or few)
    first = 0 if result.converged else 1  # after the note that it did not converge
    if result.relative_rms > POOR_FIT:
        result.warnings.insert(first, f"the fit is poor: RMS {result.rms_after:.3g} is {result.relative_rms:.1%} of the "
                               "target's size; the source may be mirrored, another shape, or caught in a wrong pose "
                               "(try principal axes, or start closer)")
    elif few:
        result.warnings.insert(first, f"the fit is poor: only {result.inlier_fraction:.0%} of the points lie within reach")
    if result.poor or not result.converged:
        return
    moved = points @ result.transform[:3, :3].T + result.transform[:3, 3]
    centre, axes = _frame(moved, np.ones(len(moved)))
    for axis in axes.T:
        turn = np.eye(4)
        turn[:3, :3] = 2.0 * np.outer(axis, axis) - np.eye(3)  # half a turn about the axis
        turn[:3, 3] = centre - turn[:3, :3] @ centre
        other = _rms(moved, turn, structure, max_distance, overlap)
        if other <= SYMMETRY_FACTOR * result.rms_after + 1e-3 * size:
            result.warnings.append(f"a half turn about one of the source's axes fits nearly as well (RMS {other:.3g} "
                                   f"against {result.rms_after:.3g}): the shape is nearly symmetric, so check the pose")
            return


def _check_options(structure, method, scale, max_distance, overlap, max_iterations, tolerance):
    if not isinstance(structure, SearchStructure):
        raise TypeError("structure must be a core search structure, e.g. CovarianceTree(vertices, triangles)")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}; got {method!r}")
    if method == "point_to_plane" and not structure.is_mesh:
        raise ValueError("point_to_plane needs a mesh (surface normals); use method='point_to_point' for a point cloud")
    if scale and method != "point_to_point":
        raise ValueError("scale=True needs method='point_to_point'")
    if max_distance is not None and not max_distance > 0:
        raise ValueError(f"max_distance must be > 0 or None; got {max_distance!r}")
    if not 0 < overlap <= 1:
        raise ValueError(f"overlap must be in (0, 1]; got {overlap!r}")
    if int(max_iterations) != max_iterations or max_iterations < 1:
        raise ValueError(f"max_iterations must be a whole number >= 1; got {max_iterations!r}")
    if not tolerance >= 0:
        raise ValueError(f"tolerance must be >= 0; got {tolerance!r}")


def _icp(points, structure, method, scale, max_distance, overlap, max_iterations, tolerance, start, progress):
    transform = start.copy()
    size = _size(points)  # not 0: coincident sources are refused
    previous = None  # last matches: an upper bound that seeds the next search
    rms_before = rms = None
    converged = False
    iterations = 0
    best_rms, best_transform, stalled = np.inf, transform, 0
    used = np.zeros(len(points), dtype=bool)
    for iterations in range(1, int(max_iterations) + 1):
        moved = points @ transform[:3, :3].T + transform[:3, 3]
        limit = np.full(len(points), np.inf if max_distance is None else float(max_distance))
        if previous is not None:
            # The previous closest point is still on the surface: the new one is no farther.
            bound = np.linalg.norm(moved - previous, axis=1)
            limit = np.fmin(limit, np.nextafter(bound, np.inf))  # fmin: NaN (no previous match) is ignored
        result = structure.closest_points(moved, max_distance=limit)
        previous = np.where(result.found[:, None], result.points, previous if previous is not None else np.nan)
        used = _inliers(result.distances, overlap)
        if used.sum() < 3:
            raise ValueError(
                "fewer than 3 point pairs within max_distance: raise max_distance or start closer (principal_axes=True)"
            )
        current = float(np.sqrt(np.mean(result.distances[used] ** 2)))
        if rms_before is None:
            rms_before = current
        if current < best_rms - tolerance * size:
            best_rms, best_transform, stalled = current, transform, 0
        else:
            stalled += 1
        if (rms is not None and abs(rms - current) <= tolerance * size) or stalled >= STALL_ITERATIONS:
            converged = True
            if current > best_rms:
                transform = best_transform
            break
        rms = current
        if scale and _shrank(transform, size, structure):
            break  # nothing left to fit: a step would divide by the moved points' zero spread
        p, q = moved[used], result.points[used]
        if method == "point_to_point":
            step = _point_to_point(p, q, scale)
        else:
            step = _point_to_plane(p, q, structure.face_normals(result.indices[used]))
        transform = step @ transform
        if progress is not None:
            progress(iterations, int(max_iterations))
    moved = points @ transform[:3, :3].T + transform[:3, 3]
    final = structure.closest_points(moved, max_distance=max_distance)
    used = _inliers(final.distances, overlap)
    rms_after = float(np.sqrt(np.mean(final.distances[used] ** 2))) if used.any() else float("inf")
    notes = _warnings(final.distances[used], converged, max_iterations, used.mean())
    if scale and _shrank(transform, size, structure):
        converged = False
        notes.insert(0, f"the fit shrank the source to a point (scale {_scale_of(transform):.3g}): start closer "
                        "(principal axes) or fit without scale")
    return AlignResult(
        transform=transform, rms_before=rms_before, rms_after=rms_after,
        inlier_fraction=float(used.mean()), iterations=iterations, converged=converged, warnings=notes,
    )


def _size(points):
    """The diagonal of the points' bounding box."""
    return float(np.linalg.norm(np.ptp(points, axis=0)))


def _shrank(transform, size, structure):
    """Whether ``transform`` shrinks points of ``size`` (see :func:`_size`) to (nearly) a
    point against the target's size: with a free scale, ICP can fit every point onto one
    spot of the surface."""
    return _scale_of(transform) * size < 1e-6 * 2.0 * structure.extent


def _scale_of(transform):
    """The uniform scale of a similarity transform."""
    return abs(np.linalg.det(transform[:3, :3])) ** (1 / 3)


def _inliers(distances, overlap):
    """Pairs found within the limit, trimmed to the closest ``overlap`` fraction."""
    found = np.isfinite(distances)
    if overlap < 1 and found.any():
        keep = max(3, int(round(overlap * found.sum())))
        cut = np.partition(distances[found], min(keep, found.sum()) - 1)[min(keep, found.sum()) - 1]
        found &= distances <= cut
    return found


def _point_to_point(p, q, scale):
    """Best rotation (never a reflection), translation and optional scale taking p to q."""
    mp, mq = p.mean(axis=0), q.mean(axis=0)
    a, b = p - mp, q - mq
    u, s, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    fix = np.diag([1.0, 1.0, d])
    rotation = u @ fix @ vt
    factor = float((s * np.diag(fix)).sum() / np.sum(a * a)) if scale else 1.0
    step = np.eye(4)
    step[:3, :3] = factor * rotation
    step[:3, 3] = mq - factor * rotation @ mp
    return step


def _point_to_plane(p, q, n):
    """One Gauss-Newton step of the point-to-plane error, as an exact rigid transform."""
    centre = p.mean(axis=0)
    pc = p - centre
    a = np.hstack([np.cross(pc, n), n])  # (k, 6): d/d(omega, t) of ((R p + t - q) . n)
    b = np.einsum("ij,ij->i", q - p, n)
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    rotation = _rodrigues(x[:3])
    step = np.eye(4)
    step[:3, :3] = rotation
    step[:3, 3] = centre + x[3:] - rotation @ centre
    return step


def _rodrigues(omega):
    angle = float(np.linalg.norm(omega))
    if angle < 1e-300:
        return np.eye(3)
    k = omega / angle
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


def _principal_axes_starts(points, structure):
    """Transforms matching centroid and principal axes, one per proper sign flip."""
    samples, weights = structure.surface_samples()
    (mp, ap), (mq, aq) = _frame(points, np.ones(len(points))), _frame(samples, weights)
    starts = []
    for signs in product((1.0, -1.0), repeat=3):
        flip = np.diag(signs)
        rotation = aq @ flip @ ap.T
        if np.linalg.det(rotation) < 0:
            continue
        start = np.eye(4)
        start[:3, :3] = rotation
        start[:3, 3] = mq - rotation @ mp
        starts.append(start)
    return starts


def _frame(points, weights):
    """Weighted centroid and principal axes (columns, largest variance first)."""
    mean = np.average(points, axis=0, weights=weights)
    _, vectors = np.linalg.eigh(np.cov((points - mean).T, aweights=weights))
    return mean, vectors[:, ::-1]


def _warnings(distances, converged, max_iterations, inlier_fraction):
    notes = []
    if not converged:
        notes.append(f"did not converge in {max_iterations} iterations: start closer (principal axes) or allow more")
    if distances.size >= 10:
        robust = 1.4826 * np.median(distances)
        rms = np.sqrt(np.mean(distances ** 2))
        if rms > 3.0 * max(robust, 1e-300):
            notes.append(
                f"residuals are heavy-tailed (RMS {rms:.3g} against a typical {robust:.3g}): outliers or a partial "
                "overlap pull the fit; set overlap below 1 (trimming) or a max distance"
            )
    if inlier_fraction < 0.3:
        notes.append(f"only {inlier_fraction:.0%} of the points were used")
    return notes
