"""Queries on dask arrays of points: computed block by block wherever dask runs them.

A structure's ``closest_points``, ``signed_distances``, ``k_closest``,
``count_within`` and ``winding_numbers`` (and so ``contains``) given a dask array of
points return dask arrays, one task per block of points. Where a
``dask.distributed`` client is in use (``Client(...)``, pointing at a
``LocalCluster`` or a real cluster), the structure is sent to every worker once per
call (``Client.scatter(..., broadcast=True)``), not once per block; without one it is a
single node of the graph, which dask's local schedulers share between their threads.

The answers of several arrays (the closest points, distances, indices and weights) are
computed together, as one array a block, and taken apart lazily: compute the ones
wanted in one call (``dask.compute(result.points, result.distances)``) so that the
blocks are searched once.

Dask is optional: nothing here imports it until a query is given a dask array. The
options are checked when the query is made; the points, block by block, when computed.
"""

from uuid import uuid4

import numpy as np

from .structures.results import ClosestPoints
from .validation import check_count, check_parallel, check_length

#: Columns of a block of closest-point answers: the point (3), the distance, the index,
#: and for meshes the barycentric weights (3).
_MESH_COLUMNS, _CLOUD_COLUMNS = 8, 5


def is_dask_array(values):
    """True for a ``dask.array.Array`` (recognised without importing dask)."""
    return type(values).__module__.split(".")[0] == "dask" and hasattr(values, "map_blocks")


def closest_points(structure, points, max_distance=None, normals=None, workers=1, parallel="threads"):
    """:meth:`SearchStructure.closest_points` of a dask array of points."""
    check_count("workers", workers)
    check_parallel(parallel)
    if normals is not None and not structure.is_mesh:
        raise TypeError("normals filter triangles by facing; a point cloud has none: leave normals=None")
    points = _points(points)
    per_point = {"max_distance": max_distance, "normals": normals}
    options = {"workers": workers, "parallel": parallel}
    return _answers(structure, _map(structure, "closest_points", points, per_point, options, _packed,
                                    (_columns(structure),)))


def signed_distances(structure, points, method="pseudonormal", max_distance=None):
    """:meth:`SearchStructure.signed_distances` of a dask array of points."""
    from .measures.signed import METHODS

    if not structure.is_mesh:
        raise TypeError("signed distances need a mesh (triangles): a point cloud has no inside")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}; got {method!r}")
    points = _points(points)
    return _answers(structure, _map(structure, "signed_distances", points, {"max_distance": max_distance},
                                    {"method": method}, _packed, (_columns(structure),)))


def k_closest(structure, points, k, max_distance=None):
    """:meth:`SearchStructure.k_closest` of a dask array of points: arrays (..., k)."""
    points = _points(points)
    return _answers(structure, _map(structure, "k_closest", points, {"max_distance": max_distance}, {"k": k},
                                    _packed, (k, _columns(structure))))


def count_within(structure, points, max_distance):
    """:meth:`SearchStructure.count_within` of a dask array of points."""
    if max_distance is None:
        raise TypeError("count_within needs max_distance, the reach within which items count")
    points = _points(points)
    return _map(structure, "count_within", points, {"max_distance": max_distance}, {}, None, (), np.int64)


def winding_numbers(structure, points, tolerance):
    """:meth:`SearchStructure.winding_numbers` of a dask array of points."""
    if not structure.is_mesh:
        raise TypeError("winding numbers need a mesh (triangles)")
    check_length("tolerance", tolerance)
    points = _points(points)
    return _map(structure, "winding_numbers", points, {}, {"tolerance": tolerance}, None, ())


def _points(points):
    """The dask array of points with x, y, z in one chunk, checked for its last axis."""
    if points.ndim == 0 or points.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), x, y, z along the last axis; got shape {points.shape}")
    return points.rechunk({points.ndim - 1: 3})


def _columns(structure):
    return _MESH_COLUMNS if structure.is_mesh else _CLOUD_COLUMNS


def _map(structure, method, points, per_point, options, pack, trailing, dtype=np.float64):
    """``structure.method`` on each block of ``points`` (with the blocks of the
    ``per_point`` arrays that have the points' shape, the rest passed whole), each
    block's answer made one array by ``pack`` and shaped ``(...) + trailing``."""
    import dask.array as da

    aligned, whole = {}, dict(options)
    for name, value in per_point.items():
        if value is None or np.ndim(value) == 0:
            whole[name] = value
            continue
        value = da.asarray(value)
        width = 3 if name == "normals" else 1
        expected = points.shape if name == "normals" else points.shape[:-1]
        if value.shape != expected:
            raise ValueError(f"{name} must be one value per point, shape {expected}; got shape {value.shape}")
        # A trailing axis of one chunk, so that its blocks line up with the points' one to one.
        aligned[name] = (value if width == 3 else value[..., None]).rechunk(points.chunks[:-1] + ((width,),))
    leading = points.chunks[:-1]
    chunks = leading + tuple((size,) for size in trailing)
    drop = [points.ndim - 1] if not trailing else []
    new = list(range(points.ndim, points.ndim + len(trailing) - 1))
    return da.map_blocks(_block, points, *aligned.values(), structure=_shared(structure), method=method,
                         names=tuple(aligned), options=whole, pack=pack, dtype=dtype, chunks=chunks,
                         drop_axis=drop, new_axis=new or None, meta=np.empty((0,) * len(chunks), dtype=dtype))


def _block(points, *aligned, structure, method, names, options, pack):
    """One block's answer (the task each block of points becomes)."""
    given = {name: (value if name == "normals" else value[..., 0]) for name, value in zip(names, aligned)}
    answer = getattr(structure, method)(points, **given, **options)
    return answer if pack is None else pack(answer)


def _packed(result):
    """A :class:`ClosestPoints` as one float64 array: the columns of ``_MESH_COLUMNS``."""
    columns = [result.points, result.distances[..., None], result.indices[..., None].astype(np.float64)]
    if result.barycentric is not None:
        columns.append(result.barycentric)
    return np.concatenate(columns, axis=-1)


def _answers(structure, packed):
    """The :class:`ClosestPoints` of dask arrays that ``packed`` holds."""
    return ClosestPoints(points=packed[..., 0:3], distances=packed[..., 3], indices=packed[..., 4].astype(np.int64),
                         barycentric=packed[..., 5:8] if structure.is_mesh else None)


def _shared(structure):
    """The structure as the blocks' tasks take it: scattered to every worker of the
    distributed client in use, once, or (no client) one node of the graph."""
    try:
        from distributed import default_client

        client = default_client()
    except (ImportError, ValueError):  # no distributed, or no client: dask's local schedulers
        from dask import delayed

        # Named, so that dask does not hash the structure's arrays to name it.
        return delayed(structure, name=f"closest-surface-structure-{uuid4().hex}", traverse=False)
    return client.scatter(structure, broadcast=True, hash=False)
