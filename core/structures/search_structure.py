"""The interface every search structure implements, and what they share."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from contextlib import closing
from typing import Any, Callable, Generator, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import dask_arrays
from ..dask_arrays import is_dask_array
from ..kernels.morton import morton_order
from ..kernels.rounded_lengths import correctly_rounded_distances
from ..kernels.vectors import gather, shifted
from ..memory import settle_allocator
from ..parallel import SharedArrays, forked_map
from ..tree.flat_tree import segment_positions
from ..tree.items import PointItems, TriangleItems
from ..tree.k_nearest import k_nearest
from ..tree.nearest import nearest, node_anchors
from ..tree.queries import QUERY_BLOCK, QueryBlock, SearchedTree
from ..tree.within import order_by_query, order_nearest_first, within
from ..validation import (as_max_distance, as_points, as_query_points, as_triangles, check_count, check_parallel,
                          check_range, largest_magnitude, per_point)
from ..version import __version__
from .results import ClosestPoints, ItemsWithin


#: ``progress(done, total)``, called after each block of queries.
Progress = Callable[[int, int], Any]


class SearchStructure:
    """Closest-point search over a triangle mesh surface or a point cloud.

    Parameters
    ----------
    vertices : array_like, shape (v, 3)
        Vertex positions (any real dtype; float32 input is widened to float64).
    triangles : array_like, shape (m, 3), optional
        Vertex indices of each triangle. ``None`` searches the points ``vertices``.
    workers : int, default 1
        Threads the build may use (each level's chunks of nodes, the leaves' frames,
        the triangle tables, the box fits; 1.2-1.3 times as fast with 2 from 250k
        triangles up, the same structure whatever the number). Not kept: queries take
        their own ``workers``.
    **options
        Structure-specific build options (see each structure).

    Notes
    -----
    Build once, query many times. Coordinates are held relative to the centre of the
    bounding box so that meshes far from the origin keep their digits.
    """

    #: Options a structure accepts and their defaults; subclasses override.
    defaults = {}
    #: The option that sets how many items a leaf (or a cell) holds, or None.
    leaf_option = None

    def __init__(self, vertices: ArrayLike, triangles: Optional[ArrayLike] = None, *, workers: int = 1,
                 **options: Any) -> None:
        for _ in self._construct(vertices, triangles, options, workers):
            pass

    @classmethod
    def build_in_steps(cls, vertices: ArrayLike, triangles: Optional[ArrayLike] = None, *, workers: int = 1,
                       **options: Any) -> Generator[float, None, SearchStructure]:
        """Build the structure a stage at a time, for callers that must stay responsive
        (an interactive tool answering Esc): ``cls(vertices, triangles, **options)``
        built as a generator that yields the estimated fraction done (a float from 0
        to 1, rising) after each stage (each level of a tree, then the leaves' frames
        and the items' tables; the last stage, fitting the bounds, is the longest, about
        a quarter of a covariance tree's build) and returns the structure. Closing it
        stops the build.

        Examples
        --------
        >>> steps = CovarianceTree.build_in_steps(vertices, triangles)
        >>> while True:
        ...     try:
        ...         fraction = next(steps)  # answer the user, show the fraction
        ...     except StopIteration as built:
        ...         tree = built.value
        ...         break
        """
        structure = cls.__new__(cls)
        yield from structure._construct(vertices, triangles, options, workers)
        return structure

    # Threads the build or refit at hand may use; none is kept with a structure.
    _workers = 1

    def _construct(self, vertices, triangles, options, workers=1):
        """The build, as a generator (see :meth:`build_in_steps`)."""
        check_count("workers", workers)
        settle_allocator()
        unknown = sorted(set(options) - set(self.defaults))
        if unknown:
            raise TypeError(
                f"{type(self).__name__} got unknown option(s) {unknown}; "
                f"it accepts {sorted(self.defaults) or 'none'}"
            )
        self.options = {**self.defaults, **options}
        self._check_options()
        given = vertices
        vertices = _own(check_range("vertices", as_points("vertices", vertices, allow_empty=False)), given)
        self._triangles = None if triangles is None else as_triangles(triangles, len(vertices))
        self.vertex_count = len(vertices)
        self._refit_done = True  # False while a refit is under way (see refit_in_steps)
        # The input vertices: a cloud's answers, and a mesh's where a vertex is closest,
        # returned exactly as given.
        self._vertices = vertices
        # Reduced along contiguous rows: min(axis=0) over (n, 3) rows takes 40 times as long.
        columns = np.ascontiguousarray(vertices.T)
        self.origin = (columns.min(axis=1) + columns.max(axis=1)) / 2.0
        local = shifted(vertices, -self.origin)
        self._extent = largest_magnitude(local)
        self._workers = workers
        try:
            self.tree, self._order, built = yield from _rescaled(self._build(self._make_items(local, None)), 0.0, _TREE_SHARE)
            self._inverse = np.empty_like(self._order)  # the permutation inverted, in O(m)
            self._inverse[self._order] = np.arange(len(self._order))
            self._items = self._make_items(local, self._order)
            yield from _rescaled(self._prepare_items(building=True, built=built), _TREE_SHARE, 1.0)
        finally:
            del self._workers

    def __getstate__(self):
        # Pickled as the arrays it holds, marked with the release that laid them out.
        return {**self.__dict__, _PICKLED_BY: __version__}

    def __setstate__(self, state):
        state = dict(state)
        version = state.pop(_PICKLED_BY, None)
        if version != __version__:
            by = f"Closest Surface {version}" if version else "a release that did not record its version"
            raise ValueError(
                f"this {type(self).__name__} was pickled by {by} and this is {__version__}, "
                "whose structures may hold other arrays: build it again from the mesh"
            )
        self.__dict__.update(state)

    @property
    def is_mesh(self) -> bool:
        """True when searching triangles, False for a point cloud."""
        return self._triangles is not None

    @property
    def item_count(self) -> int:
        """Number of triangles (or cloud points)."""
        return len(self._order)

    @property
    def extent(self) -> float:
        """Largest coordinate magnitude of the vertices relative to ``origin``."""
        return self._extent

    @property
    def vertices(self) -> NDArray[np.float64]:
        """The vertices as given to the build or the last refit (float64), shape (v, 3)."""
        return self._vertices

    @property
    def triangles(self) -> Optional[NDArray[np.integer]]:
        """The triangles as given (checked, int64), shape (m, 3); None for a point cloud."""
        return self._triangles

    @property
    def items(self) -> Union[TriangleItems, PointItems]:
        """What is searched, in leaf order and relative to ``origin``: ``TriangleItems``
        (``vertices``, ``triangles``, ``corners``, ``frames``) or ``PointItems``."""
        return self._items

    @property
    def leaf_order(self) -> NDArray[np.int64]:
        """Index of each triangle (or point) of ``items``, in leaf order, shape (m,)."""
        return self._order

    @property
    def leaf_positions(self) -> NDArray[np.int64]:
        """Position in leaf order (in ``items``) of each triangle or point, shape (m,)."""
        return self._inverse

    def derived(self, name: str, compute: Callable[[], Any]) -> Any:
        """``compute()``, once per set of vertices: tables derived from the items (the
        signed distances' pseudo-normals, the winding numbers' expansions) live as long as
        they do and go with a refit."""
        return self._items.derived(name, compute)

    def closest_points(self, points: ArrayLike, max_distance: Optional[ArrayLike] = None,
                       normals: Optional[ArrayLike] = None, progress: Optional[Progress] = None,
                       workers: int = 1, parallel: str = "threads") -> ClosestPoints:
        """Closest point on the surface (or in the cloud) for each query point.

        Parameters
        ----------
        points : array_like or dask array, shape (..., 3)
            Query points: any leading shape (a single point, rows, an image of
            points...), numpy arrays or nested lists; a dask array gives dask arrays
            back, computed block by block (see ``dask_arrays``).
        max_distance : float or array_like, shape (...), optional
            Only consider answers within this distance (inclusive); one value for all
            points or one per point. Points with nothing that close get index -1,
            distance inf and NaN coordinates. An upper bound also speeds the search.
        normals : array_like, shape (..., 3), optional
            Meshes only: a direction per point (need not be unit length). Only
            triangles whose normal has a positive dot product with it are considered,
            so that points on one side of a thin shell do not match its back side.
        progress : callable, optional
            Called as ``progress(done, total)`` after each block of queries; it may
            raise an exception to cancel the search.
        workers : int
            Threads or processes searching blocks of queries at once; the results are
            identical whatever the number.
        parallel : {"threads", "processes"}
            How ``workers`` above 1 run. ``"threads"``: in this process; numpy
            releases the GIL in its array loops only, so they overlap there alone.
            ``"processes"``: ``workers - 1`` children forked for the call (``os.fork``:
            Linux, macOS; they share the structure and the points with this process
            without copying them and write their answers into shared memory), each
            with a GIL of its own. ``docs/benchmarks.md`` has both speed-ups measured.

        Returns
        -------
        ClosestPoints
            Arrays of shape (...) and (..., 3), the points' leading shape.
        """
        if is_dask_array(points):
            return dask_arrays.closest_points(self, points, max_distance, normals, workers, parallel)
        points, shape = as_query_points("points", points)
        if normals is not None and self.is_mesh:  # (a cloud's are refused below)
            normals, normals_shape = as_query_points("normals", normals)
            if normals_shape != shape:
                raise ValueError(f"normals must have the points' shape {shape + (3,)}; got {normals_shape + (3,)}")
        return self._search(points, per_point(max_distance, shape), normals, progress, workers,
                            parallel=parallel).reshaped(shape)

    def signed_distances(self, points: ArrayLike, method: str = "pseudonormal",
                         max_distance: Optional[ArrayLike] = None) -> ClosestPoints:
        """Like :meth:`closest_points`, with ``distances`` signed: positive outside,
        negative inside (meshes only).

        Parameters
        ----------
        method : {"pseudonormal", "winding_number"}
            ``"pseudonormal"`` (the sign of the closest feature's angle-weighted
            normal) is exact and fast on closed, consistently oriented meshes. Use
            ``"winding_number"`` (inside where the generalised winding number exceeds
            1/2) on open meshes, meshes with holes or some inverted faces.
        """
        from ..measures.signed import signed_distances

        if is_dask_array(points):
            return dask_arrays.signed_distances(self, points, method, max_distance)
        points, shape = as_query_points("points", points)
        return signed_distances(self, points, method, per_point(max_distance, shape)).reshaped(shape)

    def winding_numbers(self, points: ArrayLike, tolerance: float = 1e-3) -> NDArray[np.float64]:
        """Generalised winding number of the mesh at each point, within ``tolerance`` of
        the exact sum of the triangles' solid angles (about 1 inside a closed,
        outward-oriented mesh, 0 outside, fractional near holes).

        Parameters
        ----------
        points : array_like, shape (..., 3)
        tolerance : float, default 1e-3
            The most any winding number may differ from the exact sum (a bound proven
            for every point, but for float64's rounding; the errors measured were some
            100 times smaller). Nodes of the tree far enough for their expansion to stay
            within it are summed whole; 0 sums every triangle.

        Returns
        -------
        ndarray, shape (...), float64
        """
        from ..measures.winding import winding_numbers

        self._check_complete()
        if is_dask_array(points):
            return dask_arrays.winding_numbers(self, points, tolerance)
        points, shape = as_query_points("points", points)
        return winding_numbers(self, points, tolerance).reshape(shape)

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point lies inside the mesh: its generalised winding number is
        above one half, as libigl's and Open3D's occupancy give it.

        For a closed, outward-oriented mesh that is exactly the solid (the winding
        number is 1 inside, 0 outside); for an open mesh, a mesh with holes or a few
        inverted faces it is the robust generalisation (Jacobson et al. 2013). The
        winding numbers are taken within 1/4 (see ``measures.winding.SIGN_TOLERANCE``):
        the answer is the exact sum's wherever that is more than 1/4 from one half.

        Parameters
        ----------
        points : array_like, shape (..., 3)

        Returns
        -------
        ndarray, shape (...), bool
        """
        from ..measures.winding import SIGN_TOLERANCE

        return self.winding_numbers(points, SIGN_TOLERANCE) > 0.5

    def closest_features(self, points: ArrayLike, max_distance: Optional[ArrayLike] = None
                         ) -> tuple[ClosestPoints, NDArray[np.int64]]:
        """:meth:`closest_points` (meshes), and the feature each closest point lies on.

        Returns
        -------
        result : ClosestPoints
            Arrays of shape (...) and (..., 3), the points' leading shape.
        features : ndarray, shape (..., 2), int64
            The corners (0, 1, 2, in the triangle's order) of the feature: the same
            corner twice for a vertex, two corners for an edge, -1 and -1 for the face
            (and where nothing was found).
        """
        if not self.is_mesh:
            raise TypeError("a point cloud has no features: closest_features needs a mesh")
        points, shape = as_query_points("points", points)
        result, features = self._search(points, per_point(max_distance, shape), None, None, features=True)
        return result.reshaped(shape), features.reshape(tuple(shape) + (2,))

    def _search(self, points, max_distance, normals, progress, workers=1, features=False, parallel="threads"):
        """The :class:`ClosestPoints` of the nearest items to ``points`` (checked rows
        (n, 3), as ``normals``), and with ``features`` (meshes)
        the corner pair of the feature each closest point lies on (see TriangleFrames.closest)."""
        self._check_complete()
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
            raise ValueError(f"workers must be a whole number >= 1; got {workers!r}")
        check_parallel(parallel)
        if normals is not None and not self.is_mesh:
            raise TypeError("normals filter triangles by facing; a point cloud has none: leave normals=None")
        points = check_range("points", points)
        n = len(points)
        limit_sq = as_max_distance(max_distance, n)
        result = ClosestPoints(points=np.full((n, 3), np.nan), distances=np.full(n, np.inf),
                               indices=np.empty(n, dtype=np.int64),
                               barycentric=np.full((n, 3), np.nan) if self.is_mesh else None)
        pairs = np.full((n, 2), -1, dtype=np.int64) if features else None
        # Queries are ordered and searched a chunk at a time, so that what the search
        # holds besides the answers stays bounded however many points there are.
        done = 0
        for start in range(0, n, SEARCH_CHUNK):
            part = slice(start, start + SEARCH_CHUNK)
            chunk, chunk_pairs = _answers_in({name: a[part] for name, a in _answer_arrays(result, pairs).items()})
            with closing(self._search_chunk(chunk, chunk_pairs, points[part], limit_sq[part],
                                            None if normals is None else normals[part], workers, parallel)) as counts:
                for count in counts:  # (a progress that raises stops the chunk's threads or processes)
                    done += count
                    if progress is not None:
                        progress(done, n)
        return (result, pairs) if features else result

    def _search_chunk(self, result, pairs, points, limit_sq, normals, workers, parallel):
        """Answer ``points`` into ``result`` (and ``pairs``) in Morton-ordered blocks,
        ``workers`` threads or processes at a time: a generator yielding each block's
        size when done."""
        local = np.subtract(points.T, self.origin[:, None], order="C")
        order = morton_order(local)
        step = self._query_block()
        if workers > 1 and parallel == "threads":
            # Threads gain from longer arrays: more of the time is in numpy's loops, outside the GIL.
            step *= 2
        blocks = [order[start:start + step] for start in range(0, len(points), step)]
        searched = self._searched()
        forked = parallel == "processes" and workers > 1 and len(blocks) >= 2
        if forked:  # the children write where the parent reads: shared copies of the answers
            shared = SharedArrays({name: (a.shape, a.dtype) for name, a in _answer_arrays(result, pairs).items()})
            for name, a in _answer_arrays(result, pairs).items():
                shared.arrays[name][...] = a
            into, into_pairs = _answers_in(shared.arrays)
        else:
            into, into_pairs = result, pairs

        def search(block):
            px, py, pz = gather(local, block, axis=1)
            block_normals = None if normals is None else tuple(np.ascontiguousarray(normals[block, k]) for k in range(3))
            best_sq, best_id = nearest(searched, QueryBlock.of(searched, px, py, pz, limit_sq[block], block_normals))
            # Answered while the block is in cache: 12-22% less time than answering all
            # points at the end.
            # (Facing triangles only: the lowest on a vertex need not face the query's way.)
            self._answer_block(into, into_pairs, block, best_sq, best_id, points, block, px, py, pz,
                               lowest=normals is None)
            return len(block)

        if forked:
            yield from forked_map(search, blocks, workers)
            for name, a in _answer_arrays(result, pairs).items():
                a[...] = shared.arrays[name]
        elif workers == 1 or len(blocks) < 2:
            yield from map(search, blocks)
        else:
            pool = ThreadPoolExecutor(workers)
            try:
                yield from pool.map(search, blocks)
            finally:
                pool.shutdown(cancel_futures=True)

    def within_distance(self, points: ArrayLike, max_distance: ArrayLike, nearest_first: bool = False,
                        progress: Optional[Progress] = None) -> ItemsWithin:
        """Every triangle (or cloud point) within ``max_distance`` of each query point.

        Parameters
        ----------
        points : array_like, shape (..., 3)
            Query points, taken in C order (as ``points.reshape(-1, 3)``).
        max_distance : float or array_like, shape (...)
            The reach (inclusive): one value for all points or one per point; ``inf``
            takes every item. The pairs found are what memory must hold: some 64 bytes
            each.
        nearest_first : bool, default False
            Each point's pairs by distance, equal distances by lower index; by default
            they come in no particular order (still point by point), as
            ``BVHTree.find_nearest_range`` gives them: the sort took 1.3-2.2 times as
            long in all where points had some 70-200 pairs each.
        progress : callable, optional
            Called as ``progress(done, total)`` after each block of queries; it may
            raise an exception to cancel the search.

        Returns
        -------
        ItemsWithin
        """
        if not isinstance(nearest_first, (bool, np.bool_)):
            raise TypeError(f"nearest_first must be True or False; got {nearest_first!r}")
        if is_dask_array(points):
            raise TypeError("within_distance's pairs are ragged, which a dask array cannot hold: "
                            "count_within gives their counts as a dask array")
        points, shape, n, pairs_by_block = self._within_blocks(points, max_distance, progress)
        blocks = []  # per block: its queries, their pair counts, and the pairs' ids, distances, points, weights
        for block, iq, pos, sq, closest, weights in pairs_by_block:
            ids, distances = gather(self._order, pos), np.sqrt(sq)
            by = order_nearest_first(iq, distances, ids, len(block)) if nearest_first else order_by_query(iq, len(block))
            iq, ids, distances = (gather(a, by) for a in (iq, ids, distances))
            if not self.is_mesh:  # the input points themselves
                closest = gather(self._vertices, ids, axis=0)
            else:
                closest, weights = (gather(closest, by, axis=1) + self.origin[:, None]).T, gather(weights, by, axis=1).T
            blocks.append((block, np.bincount(iq, minlength=len(block)), ids, distances, closest, weights))
        return self._pairs_by_point(blocks, n, shape)

    def count_within(self, points: ArrayLike, max_distance: ArrayLike,
                     progress: Optional[Progress] = None) -> NDArray[np.int64]:
        """How many triangles (or cloud points) lie within ``max_distance`` of each point:
        ``within_distance(points, max_distance).counts`` without holding the pairs.

        Parameters
        ----------
        points : array_like or dask array, shape (..., 3)
        max_distance : float or array_like, shape (...)
            The reach (inclusive): one value for all points or one per point.
        progress : callable, optional
            Called as ``progress(done, total)`` after each block of queries.

        Returns
        -------
        ndarray (or dask array), shape (...), int64
        """
        if is_dask_array(points):
            return dask_arrays.count_within(self, points, max_distance)
        points, shape, n, pairs_by_block = self._within_blocks(points, max_distance, progress)
        counts = np.zeros(n, dtype=np.int64)
        for block, iq, *_ in pairs_by_block:
            counts[block] = np.bincount(iq, minlength=len(block))
        return counts.reshape(shape)

    def _within_blocks(self, points, max_distance, progress):
        """``(points (n, 3), their shape, n, pairs)`` for the queries of
        :meth:`within_distance`: ``pairs`` yields, block by block of queries, the block
        and its pairs' queries (within the block), items' leaf positions, squared
        distances, closest points and weights (see ``within.within``)."""
        self._check_complete()
        points, shape = as_query_points("points", points)
        if max_distance is None:
            raise TypeError("within_distance needs max_distance, the reach within which items count "
                            "(a scalar or one per point); for the nearest item alone use closest_points")
        points, limit_sq, local, order = self._local_queries(points, per_point(max_distance, shape))
        n, step, searched = len(points), self._query_block(), self._searched()

        def pairs():
            for start in range(0, n, step):
                block = order[start:start + step]
                px, py, pz = gather(local, block, axis=1)
                yield (block, *within(searched, QueryBlock.of(searched, px, py, pz, limit_sq[block])))
                if progress is not None:
                    progress(min(start + step, n), n)

        return points, shape, n, pairs()

    def _local_queries(self, points, max_distance):
        """Checked query rows ``points`` (n, 3), their squared limits (n,), their
        coordinates relative to ``origin`` as (3, n) rows (each block's are then one
        gather) and their Morton order (near points searched together)."""
        points = check_range("points", points)
        limit_sq = as_max_distance(max_distance, len(points))
        local = np.subtract(points.T, self.origin[:, None], order="C")
        return points, limit_sq, local, morton_order(local)

    def k_closest(self, points: ArrayLike, k: int, max_distance: Optional[ArrayLike] = None,
                  progress: Optional[Progress] = None) -> ClosestPoints:
        """The ``k`` closest triangles (or cloud points) to each query point, nearest first.

        Parameters
        ----------
        points : array_like, shape (..., 3)
            Query points.
        k : int
            How many per point, >= 1.
        max_distance : float or array_like, shape (...), optional
            Only items within this distance (inclusive) count: one value for all points
            or one per point. Where fewer than ``k`` lie within it (or the structure
            holds fewer), the rest are padded with index -1, distance inf and NaN.
        progress : callable, optional
            Called as ``progress(done, total)`` after each block of queries; it may
            raise an exception to cancel the search.

        Returns
        -------
        ClosestPoints
            ``indices``, ``distances`` of shape (..., k) and ``points``, ``barycentric``
            (..., k, 3): the ``j``-th nearest item in ``[..., j]``, equal distances by
            lower index. Each answer is computed as :meth:`closest_points` computes
            it, exact vertices included: ``[..., 0]`` is its answer.
        """
        self._check_complete()
        check_count("k", k)
        if is_dask_array(points):
            return dask_arrays.k_closest(self, points, k, max_distance)
        points, shape = as_query_points("points", points)
        points, limit_sq, local, order = self._local_queries(points, per_point(max_distance, shape))
        n = len(points)
        result = ClosestPoints(points=np.full((n * k, 3), np.nan), distances=np.full(n * k, np.inf),
                               indices=np.full(n * k, -1, dtype=np.int64),
                               barycentric=np.full((n * k, 3), np.nan) if self.is_mesh else None)
        # Each query's reach holds some k to a few times k items: fewer queries a block for large k.
        step = max(64, self._query_block() * 16 // max(k, 16))
        searched = self._searched()
        for start in range(0, n, step):
            block = order[start:start + step]
            px, py, pz = gather(local, block, axis=1)
            iq, pos, sq = k_nearest(searched, QueryBlock.of(searched, px, py, pz, limit_sq[block]), k)
            # The pairs answered as closest_points answers, then ranked as it ranks: by
            # those distances (a vertex's, correctly rounded, may differ by a unit in the
            # last place from the one the pairs were found by), then by the squared
            # distance found (but at a vertex, where every triangle on it is as near),
            # then by index.
            asked, count = gather(block, iq), len(iq)
            pairs = ClosestPoints(points=np.empty((count, 3)), distances=np.empty(count),
                                  indices=np.empty(count, dtype=np.int64),
                                  barycentric=np.empty((count, 3)) if self.is_mesh else None)
            self._answer_block(pairs, None, np.arange(count), sq, gather(self._order, pos), points, asked,
                               *(gather(c, iq) for c in (px, py, pz)))
            found_sq = sq if not self.is_mesh else np.where(pairs.barycentric.max(axis=1) == 1.0, 0.0, sq)
            by = np.lexsort((pairs.indices, found_sq, pairs.distances, iq))
            first = np.searchsorted(gather(iq, by), np.arange(len(block)))
            rank = np.arange(count) - gather(first, gather(iq, by))
            kept = gather(by, np.flatnonzero(rank < k))
            to = gather(asked, kept) * k + gather(rank, np.flatnonzero(rank < k))
            result.points[to], result.distances[to], result.indices[to] = (
                gather(pairs.points, kept, axis=0), gather(pairs.distances, kept), gather(pairs.indices, kept))
            if self.is_mesh:
                result.barycentric[to] = gather(pairs.barycentric, kept, axis=0)
            if progress is not None:
                progress(min(start + step, n), n)
        return result.reshaped(tuple(shape) + (k,))

    def _pairs_by_point(self, blocks, n, shape):
        """The :class:`ItemsWithin` of ``n`` points from the pairs of each block of them
        (its queries, their pair counts, and the pairs' ids, distances, points, weights)."""
        counts = np.zeros(n, dtype=np.int64)
        for block, block_counts, *_ in blocks:
            counts[block] = block_counts
        offsets = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        k = int(offsets[-1])
        result = ItemsWithin(offsets=offsets, indices=np.empty(k, dtype=np.int64), distances=np.empty(k),
                             points=np.empty((k, 3)), barycentric=np.empty((k, 3)) if self.is_mesh else None,
                             shape=tuple(shape))
        # Each block's pairs, grouped by point, go where their points' runs start.
        for block, block_counts, ids, distances, closest, weights in blocks:
            to = np.arange(len(ids)) + np.repeat(offsets[block] - (np.cumsum(block_counts) - block_counts), block_counts)
            result.indices[to], result.distances[to], result.points[to] = ids, distances, closest
            if weights is not None:
                result.barycentric[to] = weights
        return result

    def _searched(self):
        """The tree and items as the traversal sees them (a :class:`SearchedTree`)."""
        return SearchedTree(self.tree, self._items, self._order, self._lower_bound, self._extent,
                            self._seed_side, self._anchors)

    def refit(self, vertices: ArrayLike, triangles: Optional[ArrayLike] = None, tight: bool = False,
              workers: int = 1) -> None:
        """Move the vertices (same count) and update the bounds.

        The tree keeps its topology and node frames; only the bounds are refitted, so
        this is cheaper than a rebuild and queries stay exact (though pruning may be
        less tight after large deformations).

        Parameters
        ----------
        vertices : array_like, shape (v, 3)
            New vertex positions, in the same order as at build time.
        triangles : array_like, shape (m, 3), optional
            New triangles, as many as at build time (meshes only): each takes the place
            of the one in its row, as when a quad's diagonal flips after an edit. Queries
            stay exact whatever they are, and prune as well as before where they are
            near the triangles they replace. Default: the triangles stay.
        tight : bool, default False
            Fit every bound as a build does. By default a structure may take looser
            bounds that are cheaper to compute: a covariance tree then fits no inner box
            to its corners, a large one fits each inner box around the boxes a few
            levels down, and it keeps what the first such refit found about the tree
            for the next. That made the refit 31-35% faster (62k-248k triangles) and
            the queries after it 8-28% slower (62k-1M triangles): when more
            than some 10k (62k triangles) to 100k (248k) queries follow a refit,
            ``tight=True`` pays for itself.
        workers : int, default 1
            Threads the refit may use (the triangle tables and the box fits, as a
            build's); the same bounds whatever the number.
        """
        for _ in self.refit_in_steps(vertices, triangles, tight, workers):
            pass

    def refit_in_steps(self, vertices: ArrayLike, triangles: Optional[ArrayLike] = None,
                       tight: bool = False, workers: int = 1) -> Generator[float, None, None]:
        """:meth:`refit` a stage at a time (see :meth:`build_in_steps`): a generator that
        yields the estimated fraction done after the triangles' tables are made (at
        1M triangles the bounds' fit after them took about 0.3 s). The input is checked
        before anything changes, at the first step. A refit closed part-way leaves the
        structure half-way, so that its searches raise until it is refitted again."""
        if not isinstance(tight, (bool, np.bool_)):
            raise TypeError(f"tight must be True or False; got {tight!r}")
        check_count("workers", workers)
        vertices = _own(check_range("vertices", as_points("vertices", vertices, allow_empty=False)), vertices)
        if len(vertices) != self.vertex_count:
            raise ValueError(
                f"refit needs the same number of vertices as the build ({self.vertex_count}); "
                f"got {len(vertices)}. Build a new structure when the topology changes."
            )
        if triangles is not None:
            if not self.is_mesh:
                raise TypeError("triangles given to the refit of a point cloud: a cloud has none; pass only vertices")
            triangles = as_triangles(triangles, self.vertex_count)
            if len(triangles) != self.item_count:
                raise ValueError(
                    f"refit needs the same number of triangles as the build ({self.item_count}); "
                    f"got {len(triangles)}. Build a new structure when the topology changes."
                )
        local = shifted(vertices, -self.origin)
        self._refit_done = False  # until the bounds fit the new items
        self._extent = largest_magnitude(local)
        if triangles is not None:
            self._triangles = triangles
        if self.is_mesh:  # the previous turns start the frames (a hint: any turn is right)
            previous = self._items
            kept = previous.triangles if triangles is None else None
            self._items = self._make_items(local, self._order, previous.frames.first_corner, kept)
            # The old frames (177 bytes a triangle) go now, not after the bounds' fit:
            # held through it, they raised a 1M-triangle job's peak by 190 MB.
            del previous
        else:
            self._items = self._make_items(local, self._order)
        self._vertices = vertices
        self._workers = workers
        try:
            yield from self._prepare_items(refit=not tight)
        finally:
            del self._workers
        self._refit_done = True

    def _check_complete(self):
        if not self._refit_done:
            raise RuntimeError(f"This {type(self).__name__}'s refit was stopped part-way: refit it again, or build a new one")

    def face_normals(self, indices: ArrayLike) -> NDArray[np.float64]:
        """Unit normals of triangles ``indices`` (mesh only), any shape (...): shape (..., 3).

        Degenerate triangles get an arbitrary unit vector.
        """
        if not self.is_mesh:
            raise TypeError("a point cloud has no face normals")
        indices = np.asarray(indices)
        return self._items.frames.normals_of(self._inverse[indices.reshape(-1)]).T.reshape(indices.shape + (3,))

    def surface_samples(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points spread over the surface with weights: triangle centroids and areas
        (cloud points and ones for a point cloud), world space."""
        if not self.is_mesh:
            return self._vertices, np.ones(len(self._vertices))
        a, b, c = self._items.corners
        areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        return (a + b + c) / 3.0 + self.origin, areas + 1e-300

    def node_boxes(self, depth: int) -> NDArray[np.float64]:
        """Boxes of the nodes at ``depth`` (root is 0), for drawing.

        Returns
        -------
        ndarray, shape (k, 8, 3), float64
            World-space corners of each node's box; corner ``i`` has bit 0, 1, 2 of
            ``i`` choosing the low or high side along the box's local x, y, z axes
            (oriented for the covariance tree). Empty (0, 8, 3) beyond the deepest level.
        """
        self._check_complete()
        rotation, low, high = self._node_box_frames(int(depth))
        bits = (np.arange(8)[:, None] >> np.arange(3)) & 1  # (8, 3)
        local = np.where(bits[None], high[:, None, :], low[:, None, :])  # (k, 8, 3)
        if rotation is not None:
            local = np.einsum("kij,kci->kcj", rotation, local)
        return local + self.origin

    #: Optional ``(px, py, pz, nodes) -> bool``: the seeding descent's choice of child
    #: in a binary tree (True: the second).
    _seed_side = None

    def _query_block(self):
        """Queries traversed together; structures with very wide nodes use fewer."""
        return QUERY_BLOCK

    # The contract: a structure is a builder and a bound. ``_build`` makes the tree,
    # ``_fit_bounds`` returns the bounds (a small record of the structure's own, kept
    # as ``self.bounds``) and ``_lower_bound`` reads them; ``_refit_bounds`` may fit
    # cheaper bounds after a refit; the rest is optional.
    def _check_options(self):
        pass

    def _build(self, items):
        """A generator that yields the fraction of its work done (rising, from 0 to 1)
        after each stage (a level of the tree) and returns ``(FlatTree, order, built)``
        for the items (input order): ``order`` the item ids in leaf order, ``built``
        what the build found that the first fit uses (a record of the structure's
        own), or None."""
        raise NotImplementedError

    def _finish_build(self, built):
        """Complete what the build found with the items in leaf order (``self._items``),
        what is cheaper there than in input order; returns what ``_fit_bounds`` takes."""
        return built

    def _fit_bounds(self, built):
        """The node bounds of ``self.tree`` around ``self._items`` (leaf order), from
        what the build found (``built``, finished), or None on a refit (the tree kept
        from the build)."""
        raise NotImplementedError

    def _refit_bounds(self):
        """The bounds after a refit that need not be tight: they must still enclose
        the items, and may be cheaper to compute. By default as tight as at the build."""
        return self._fit_bounds(None)

    def _lower_bound(self, px, py, pz, nodes, slack):
        """Squared lower bound on the distance from each point to anything under its
        node, from ``self.bounds``.

        ``px, py, pz`` are float32; the bound must hold after subtracting ``slack`` from
        every distance computed from them (the float32 rounding it allows for).
        """
        raise NotImplementedError

    def _node_box_frames(self, depth):
        """``(rotation (k, 3, 3) or None, low (k, 3), high (k, 3))`` of the boxes at ``depth``.

        By default the axis-aligned box of every corner of the node's items.
        """
        _, low, high = self._level_corner_extents(depth)
        return None, low, high

    # Shared machinery.
    def _prepare_items(self, refit=False, building=False, built=None):
        """What queries need from the items (leaf order): their kernels' tables and the
        bounds; ``building`` right after ``_build`` (with what it found, ``built``),
        ``refit`` after a refit that need not be tight. A generator: yields the fraction
        of this work done after each stage."""
        with self._items.holding_corners():
            if building:
                built = self._finish_build(built)
                yield 0.25
            self._items.prepare(self._workers)
            yield 0.45
            self.bounds = self._refit_bounds() if refit else self._fit_bounds(built)
        self._anchors = node_anchors(self.tree, self._items)

    def _make_items(self, local_vertices, order, turns=None, leaf_triangles=None):
        """Items in ``order`` (None: input order); a refit passes the previous frames'
        ``turns`` and, where the triangles stayed, the ``leaf_triangles`` already in
        that order."""
        # Rows gathered by take: a quarter of the time of fancy indexing on rows of three.
        if self._triangles is None:
            return PointItems(local_vertices if order is None else gather(local_vertices, order, axis=0))
        if leaf_triangles is None:
            leaf_triangles = self._triangles if order is None else gather(self._triangles, order, axis=0)
        return TriangleItems(local_vertices, leaf_triangles, turns)

    def _answer_block(self, result, pairs, block, best_sq, best_id, points, asked, px, py, pz, lowest=False):
        """Write the answers of rows ``block`` of ``result`` (and their features into
        ``pairs``) from their items ``best_id`` at squared distances ``best_sq``: the
        answers to the queries ``points[asked]`` (world), at local coordinates ``px, py, pz``.
        With ``lowest`` (the nearest item alone) a vertex found is answered with the
        lowest-indexed triangle on it: every one is at that distance exactly.

        Where a vertex (or a cloud point) is closest, the answer is that vertex as given
        and the distance the exact one correctly rounded (from the world coordinates, so
        as precise far from the origin); a point on an edge is kept between its ends."""
        result.indices[block] = best_id
        found = np.flatnonzero(best_id >= 0)
        if found.size < len(block):  # the rest keep NaN, inf and -1
            block, asked, best_sq, best_id, px, py, pz = (gather(a, found) for a in (block, asked, best_sq, best_id, px, py, pz))
        if not found.size:
            return
        if not self.is_mesh:  # the input points themselves: nothing to compute
            result.points[block] = nearest = gather(self._vertices, best_id, axis=0)
            result.distances[block] = correctly_rounded_distances(gather(points, asked, axis=0), nearest)
            return
        result.distances[block] = np.sqrt(best_sq)
        closest, weights, _, feature = self._items.closest(px, py, pz, self._inverse[best_id], True)
        # Column by column from the (3, k) rows: about a third of the time of rows of three.
        for k in range(3):
            result.points[block, k] = closest[k] + self.origin[k]
            result.barycentric[block, k] = weights[k]
        if pairs is not None:
            pairs[block] = feature
        # A vertex: the feature found, or a corner the point found is within rounding of
        # (a projection onto the face that lands on a corner is reported as the face).
        near = np.flatnonzero(np.maximum(np.maximum(weights[0], weights[1]), weights[2]) > 1.0 - _NEAR_CORNER)
        if near.size:
            corner = gather(weights, near, axis=1).argmax(axis=0)
            vertex = gather(self._vertices, self._triangles[gather(best_id, near), corner], axis=0)
            rows, queries = gather(block, near), gather(points, gather(asked, near), axis=0)
            rounding = _POINT_ROUNDING * (self._extent + np.abs(queries - self.origin).max(axis=1))
            hit = np.abs(result.points[rows] - vertex).max(axis=1) <= rounding
            rows, corner, vertex, queries = rows[hit], corner[hit], vertex[hit], queries[hit]
            at, answer = self._triangles[gather(best_id, near)[hit], corner], gather(best_id, near)[hit]
            if lowest:
                answer = gather(self.derived("first_triangle", self._first_triangles), at)
                result.indices[rows] = answer
            # The first of its corners on the vertex (a degenerate triangle may repeat it).
            corner = np.argmax(self._triangles[answer] == at[:, None], axis=1)
            result.points[rows] = vertex
            result.distances[rows] = correctly_rounded_distances(queries, vertex)
            result.barycentric[rows] = np.eye(3)[corner]
            if pairs is not None:
                pairs[rows] = corner[:, None]
        on_edge = np.flatnonzero(feature[:, 0] != feature[:, 1])
        if on_edge.size:
            rows, triangles = gather(block, on_edge), self._triangles[gather(best_id, on_edge)]
            ends = [gather(self._vertices, np.take_along_axis(triangles, feature[on_edge, e:e + 1], axis=1)[:, 0], axis=0)
                    for e in (0, 1)]
            result.points[rows] = np.clip(result.points[rows], np.minimum(*ends), np.maximum(*ends))

    def _first_triangles(self):
        """The lowest index of the triangles on each vertex, shape (v,) (m where none)."""
        m = len(self._triangles)
        first = np.full(self.vertex_count, m, dtype=np.int64)
        np.minimum.at(first, self._triangles.reshape(-1), np.repeat(np.arange(m), 3))
        return first

    def _level_corner_extents(self, depth):
        """Per node of ``depth``: the axis-aligned box of its items' corners.

        Returns ``(nodes, low (k, 3), high (k, 3))``.
        """
        nodes = self.tree.level(depth)
        if len(nodes) == 0:
            return nodes, np.empty((0, 3)), np.empty((0, 3))
        counts = self.tree.item_count[nodes]
        positions = segment_positions(self.tree.item_start[nodes], counts)
        seg = np.cumsum(counts) - counts
        corners = [corner[positions] for corner in self._items.corners]
        low = np.minimum.reduceat(np.minimum.reduce(corners), seg, axis=0)
        high = np.maximum.reduceat(np.maximum.reduce(corners), seg, axis=0)
        return nodes, low, high


def _own(vertices, given):
    """``vertices``, copied where they are the caller's own array: the structure returns
    them as answers, which the caller changing its array afterwards must not change."""
    return vertices.copy() if isinstance(given, np.ndarray) and np.may_share_memory(vertices, given) else vertices


# A found point whose largest weight is within this of 1 may be a corner's: it is, when it
# lies within _POINT_ROUNDING times the coordinates' magnitude of it (the rounding of the
# frames and the shift to world coordinates stays under a few units of 2**-52).
_NEAR_CORNER = 1e-6
_POINT_ROUNDING = 2.0**-46


def _answer_arrays(result, pairs):
    """The arrays a search writes answers into, by name."""
    arrays = {"points": result.points, "distances": result.distances, "indices": result.indices}
    if result.barycentric is not None:
        arrays["barycentric"] = result.barycentric
    if pairs is not None:
        arrays["pairs"] = pairs
    return arrays


def _answers_in(arrays):
    """``(ClosestPoints, pairs)`` over the arrays of :func:`_answer_arrays`."""
    return (ClosestPoints(points=arrays["points"], distances=arrays["distances"], indices=arrays["indices"],
                          barycentric=arrays.get("barycentric")), arrays.get("pairs"))


# Queries ordered and searched at a time: with 10M points the search's own arrays (their
# local coordinates and order, a few times 8 bytes a point) stay some 100 MB beside the
# answers, at the same cost per query (1M points per chunk take 100 blocks: the Morton
# order within a chunk keeps neighbours together as well as over all points).
SEARCH_CHUNK = 1 << 20

# The key under which a pickled structure records the release that pickled it.
_PICKLED_BY = "closest_surface_version"


# The share of a build's progress that the tree's levels take (the rest: items and bounds;
# 48% of a covariance tree's build at 1M triangles, 50% at 16k).
_TREE_SHARE = 0.5


def _rescaled(steps, low, high):
    """``yield from steps``, its fractions (0 to 1) mapped onto ``low`` to ``high``."""
    while True:
        try:
            fraction = next(steps)
        except StopIteration as done:
            return done.value
        yield low + (high - low) * fraction
